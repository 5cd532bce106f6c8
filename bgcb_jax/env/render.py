"""Frames of reaching episodes from MuJoCo's own renderer (``mujoco.Renderer``), and video files.

Input is what an evaluation rollout records (``bgcb_jax.training.evaluation.evaluate`` with
``record_states=True``): per step the joint positions q and the muscle activations, and the
episode's target. Each frame sets them into MuJoCo C data, runs ``mj_forward`` (bones, tendon
paths with their wrapping) and renders:

- an orthographic camera on the +z side of the plane of motion (x forward to the right, y up),
  framing the task circle O and the shoulder, so millimetres on screen are the same everywhere
  and nothing drawn off the plane shifts;
- each muscle (its tendon path) coloured and thickened by its activation, blue-grey at 0 to red
  at 1;
- the target as a gold disc with the wrist as a green dot in front of it (both drawn off the
  plane, towards the camera, so the bones never hide them), the circle O dashed, the wrist
  path so far as a thin green line;
- a text line with the time and the wrist-to-target error in mm, and while a command-noise
  burst is on (robustness protocol) a red frame border and the word "noise".

The GL backend is MuJoCo's ``MUJOCO_GL`` (``bgcb_jax.env.gl`` defaults it to OSMesa on
Linux); :func:`open_renderer` turns a backend that cannot open a context into a
:class:`NoGLError` that says what to install. Text is drawn with Pillow (a dependency of
imageio), videos are written with imageio: ``.mp4`` through imageio-ffmpeg's bundled ffmpeg
(H.264), ``.gif`` through Pillow.
"""

from __future__ import annotations

import contextlib
import copy
import ctypes.util
import os
import warnings
from pathlib import Path

import mujoco
import numpy as np

from bgcb_jax.config import ConfigError, EnvConfig, RenderConfig
from bgcb_jax.env.arm import Arm, forward_kinematics
from bgcb_jax.env.gl import NEEDS

VIDEO_SUFFIXES = (".mp4", ".gif")
IDLE_RGB = np.array([0.45, 0.55, 0.80])  # activation 0
ACTIVE_RGB = np.array([1.00, 0.12, 0.08])  # activation 1
TENDON_WIDTH = (0.003, 0.005)  # metres at activation 0, added at 1
TARGET_RGBA = np.array([1.0, 0.82, 0.1, 1.0])
TARGET_RADIUS = 0.008
WRIST_RGBA = np.array([0.2, 0.95, 0.3, 1.0])
WRIST_RADIUS = 0.004
CIRCLE_RGBA = np.array([0.75, 0.75, 0.75, 1.0])
TRAIL_RGBA = np.array([0.3, 0.85, 0.35, 1.0])
BURST_RGB = np.array([230, 30, 30], np.uint8)
MARGIN = 0.06  # metres around the circle and the shoulder


class NoGLError(ConfigError):
    """MuJoCo's renderer finds no working OpenGL backend (``MUJOCO_GL``) where it runs."""


def backend() -> str:
    """The GL backend MuJoCo picked when it was imported: osmesa, egl, glfw, … or 'none'."""
    try:
        from mujoco.rendering.classic import gl_context
    except ImportError:
        return "none"
    ctx = getattr(gl_context, "GLContext", None)
    return ctx.__module__.rsplit(".", 1)[-1] if ctx is not None else "none"


def open_renderer(model: mujoco.MjModel, height: int, width: int) -> mujoco.Renderer:
    """``mujoco.Renderer(model, height, width)``, or :class:`NoGLError` naming the backend,
    the ``MUJOCO_GL`` value and what to install."""
    name = backend()
    hint = (f"MUJOCO_GL={os.environ.get('MUJOCO_GL', '')!r} gives MuJoCo the {name!r} GL "
            f"backend")

    def fail(why: str) -> NoGLError:
        need = NEEDS.get(name, "a working OpenGL")
        return NoGLError(f"video: no OpenGL context for MuJoCo's renderer ({why}); {hint}, "
                         f"which needs {need}. Set MUJOCO_GL before Python starts: osmesa "
                         f"(software, CPU-only hosts) or egl (GPU hosts)")

    if name == "none" or not hasattr(mujoco, "Renderer"):
        raise fail("MuJoCo loaded no renderer")
    if name == "osmesa" and ctypes.util.find_library("OSMesa") is None:
        raise fail("libOSMesa is not installed")
    if name == "glfw" and not os.environ.get("DISPLAY"):
        raise fail("no display")
    try:
        return mujoco.Renderer(model, height, width)
    except Exception as e:  # each backend fails its own way (FatalError, GL errors, ...)
        raise fail(f"{type(e).__name__}: {e}") from e


def probe() -> str:
    """Open and close a tiny renderer: the backend's name, or :class:`NoGLError` (cheap, so
    commands call it before compiling anything)."""
    open_renderer(mujoco.MjModel.from_xml_string("<mujoco/>"), 16, 16).close()
    return backend()


def muscle_rgb(activation: np.ndarray) -> np.ndarray:
    """(…, 3) colours for activations in [0, 1]: blue-grey at rest to red at full."""
    a = np.clip(np.asarray(activation, np.float64), 0.0, 1.0)[..., None]
    return (1.0 - a) * IDLE_RGB + a * ACTIVE_RGB


def view_box(cfg: EnvConfig, shoulder: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
    """(lower-left, upper-right) corners, metres: the task circle and the shoulder with a
    margin."""
    c = np.asarray(cfg.center, np.float64)
    s = np.asarray(shoulder, np.float64)
    lo = np.minimum(c - cfg.radius, s) - MARGIN
    hi = np.maximum(c + cfg.radius, s) + MARGIN
    return lo, hi


class ArmRenderer:
    """Renders poses of one arm with MuJoCo's renderer; use as a context manager (or call
    :meth:`close`) so the GL context is freed before the interpreter exits."""

    def __init__(self, arm: Arm, cfg: EnvConfig, rcfg: RenderConfig | None = None):
        rcfg = RenderConfig() if rcfg is None else rcfg
        self.arm, self.cfg, self.rcfg = arm, cfg, rcfg
        m = copy.copy(arm.mj_model)  # colours, widths and camera change per frame: a copy
        lo, hi = view_box(cfg, arm.geometry.shoulder)
        aspect = rcfg.width / rcfg.height
        extent = max(hi[1] - lo[1], (hi[0] - lo[0]) / aspect)
        m.vis.global_.orthographic = 1
        m.vis.global_.fovy = float(extent)  # an orthographic free camera's fovy is a height
        m.vis.global_.offwidth = max(m.vis.global_.offwidth, rcfg.width)  # offscreen buffer
        m.vis.global_.offheight = max(m.vis.global_.offheight, rcfg.height)
        self.model, self.data = m, mujoco.MjData(m)
        self.camera = mujoco.MjvCamera()
        self.camera.type = mujoco.mjtCamera.mjCAMERA_FREE
        self.camera.orthographic = 1
        # The box sits at the right of a landscape frame; the free column on the left holds
        # the text, so it never covers the arm.
        free = extent * aspect - (hi[0] - lo[0])
        self.camera.lookat[:] = [0.5 * (lo[0] + hi[0]) - 0.5 * max(free, 0.0),
                                 0.5 * (lo[1] + hi[1]), 0.0]
        self.camera.azimuth, self.camera.elevation = 90.0, -90.0  # from +z, y up on screen
        self.camera.distance = 1.0
        self.view = (self.camera.lookat[0] - 0.5 * extent * aspect,
                     self.camera.lookat[1] + 0.5 * extent, extent * aspect, extent)
        # Activation index of each tendon's muscle (-1: no muscle pulls that tendon).
        self._act_of_tendon = np.full(m.ntendon, -1)
        for i in range(m.nu):
            if m.actuator_trntype[i] == mujoco.mjtTrn.mjTRN_TENDON and m.actuator_actadr[i] >= 0:
                self._act_of_tendon[m.actuator_trnid[i, 0]] = m.actuator_actadr[i]
        self._renderer = open_renderer(m, rcfg.height, rcfg.width)
        self._font = _font(max(10, rcfg.height // 18))

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def to_pixel(self, xy) -> np.ndarray:
        """(column, row) in the frame of the point (x, y) of the plane of motion."""
        left, top, w, h = self.view
        return np.array([(xy[0] - left) / w * self.rcfg.width,
                         (top - xy[1]) / h * self.rcfg.height])

    def frame(self, qpos, act, target, trail=None, text: tuple[str, ...] = (),
              burst: bool = False) -> np.ndarray:
        """One (height, width, 3) uint8 frame of the pose (qpos, act) with ``target`` (x, y),
        the wrist ``trail`` (k, 2) so far and ``text`` lines top left."""
        m, d = self.model, self.data
        d.qpos[:] = qpos
        d.act[:] = act
        mujoco.mj_forward(m, d)
        has = self._act_of_tendon >= 0
        a = np.where(has, np.asarray(act)[np.maximum(self._act_of_tendon, 0)], 0.0)
        m.tendon_rgba[has, :3] = muscle_rgb(a[has])
        m.tendon_width[has] = TENDON_WIDTH[0] + TENDON_WIDTH[1] * np.clip(a[has], 0, 1)
        r = self._renderer
        r.update_scene(d, self.camera)
        r.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = int(self.rcfg.shadows)
        r.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
        self._add_circle(r.scene)
        if trail is not None and len(trail) > 1:
            self._add_polyline(r.scene, np.asarray(trail), TRAIL_RGBA, 1.5)
        self._add_sphere(r.scene, target, TARGET_RADIUS, TARGET_RGBA, z=0.03)
        wrist = forward_kinematics(self.arm.geometry, np.asarray(qpos)[list(self.arm.qpos_adr)],
                                   xp=np)
        self._add_sphere(r.scene, wrist, WRIST_RADIUS, WRIST_RGBA, z=0.04)
        px = r.render()
        if burst:
            b = max(2, self.rcfg.height // 40)
            px[:b], px[-b:], px[:, :b], px[:, -b:] = BURST_RGB, BURST_RGB, BURST_RGB, BURST_RGB
        return self.overlay(px, text, burst)

    def episode(self, qpos, act, target, noise_on=None, title: tuple[str, ...] = ()
                ) -> np.ndarray:
        """(F, height, width, 3) frames of one episode: the recorded states t = 0 … T − 1 ms
        every ``frame_ms`` and the last one, which is then held ``hold_frames`` frames."""
        qpos, act = np.asarray(qpos), np.asarray(act)
        steps = qpos.shape[0]
        ts = list(range(0, steps, self.rcfg.frame_ms))
        if ts[-1] != steps - 1:
            ts.append(steps - 1)
        wrist = np.asarray(forward_kinematics(self.arm.geometry, qpos[:, list(self.arm.qpos_adr)],
                                              xp=np))
        err_mm = 1e3 * np.linalg.norm(wrist - np.asarray(target)[None], axis=-1)
        frames = []
        for t in ts:
            burst = bool(noise_on[t]) if noise_on is not None else False
            lines = (*title, f"t = {t} ms", f"error {err_mm[t]:.1f} mm")
            trail = wrist[:t + 1] if self.rcfg.trail else None
            frames.append(self.frame(qpos[t], act[t], target, trail,
                                     lines, burst))
        frames += [frames[-1]] * self.rcfg.hold_frames
        return np.stack(frames)

    # ------------------------------------------------------------------ scene decorations

    def _add_sphere(self, scene, xy, radius, rgba, z: float = 0.0) -> None:
        g = _new_geom(scene)
        mujoco.mjv_initGeom(g, mujoco.mjtGeom.mjGEOM_SPHERE, np.array([radius, 0, 0]),
                            np.array([xy[0], xy[1], z]), np.eye(3).ravel(), rgba)

    def _add_polyline(self, scene, pts, rgba, width_px, every: int = 1) -> None:
        for i in range(0, len(pts) - 1, every):
            if scene.ngeom >= scene.maxgeom:
                return
            g = _new_geom(scene)
            mujoco.mjv_initGeom(g, mujoco.mjtGeom.mjGEOM_LINE, np.zeros(3), np.zeros(3),
                                np.eye(3).ravel(), rgba)
            mujoco.mjv_connector(g, mujoco.mjtGeom.mjGEOM_LINE, width_px,
                                 np.array([*pts[i], 0.0]), np.array([*pts[i + 1], 0.0]))

    def _add_circle(self, scene) -> None:
        th = np.linspace(0.0, 2.0 * np.pi, 97)
        pts = np.asarray(self.cfg.center) + self.cfg.radius * np.stack([np.cos(th), np.sin(th)], 1)
        self._add_polyline(scene, pts, CIRCLE_RGBA, 1.0, every=2)  # every other segment: dashed

    def overlay(self, px: np.ndarray, lines: tuple[str, ...], burst: bool) -> np.ndarray:
        """Text lines top left, the activation colour scale bottom left, and "noise burst"
        under it while a burst is on; each on a darkened box so it reads over anything."""
        from PIL import Image, ImageDraw

        h = self.rcfg.height
        pad = max(4, h // 40) + 2
        step = int(1.3 * self._font.size)
        white, red = (240, 240, 240), tuple(int(v) for v in BURST_RGB)
        spots = [((pad, pad + i * step), line, white) for i, line in enumerate(lines)]
        y_scale = h - pad - (3 if burst else 2) * step
        spots.append(((pad, y_scale), "activation 0", white))
        if burst:
            spots.append(((pad, h - pad - step), "noise burst", red))
        draw = ImageDraw.Draw(Image.fromarray(px))
        boxes = [draw.textbbox(xy, line, font=self._font) for xy, line, _ in spots]
        x_bar = boxes[len(lines)][2] + 4  # the colour bar follows "activation 0", then "1"
        bar_w = max(20, self.rcfg.width // 8)
        boxes.append(draw.textbbox((x_bar + bar_w + 4, y_scale), "1", font=self._font))
        out = px.copy()
        for x0, y0, x1, y1 in boxes:
            sl = np.s_[max(0, y0 - 2):y1 + 2, max(0, x0 - 3):x1 + 3]
            out[sl] = (out[sl] * 0.2).astype(np.uint8)
        y0, y1 = boxes[len(lines)][1], boxes[len(lines)][3]
        out[y0:y1, x_bar - 2:x_bar + bar_w + 2] = 0
        bar = out[y0:y1, x_bar:x_bar + bar_w]  # clipped where a small frame ends first
        bar[...] = (255 * muscle_rgb(np.linspace(0, 1, bar_w))).astype(np.uint8)[None,
                                                                                 :bar.shape[1]]
        img = Image.fromarray(out)
        draw = ImageDraw.Draw(img)
        for xy, line, fill in [*spots, ((x_bar + bar_w + 4, y_scale), "1", white)]:
            draw.text(xy, line, fill=fill, font=self._font)
        return np.asarray(img)

def _new_geom(scene):
    g = scene.geoms[scene.ngeom]
    scene.ngeom += 1
    return g


def _font(size: int):
    from PIL import ImageFont

    return ImageFont.load_default(size=size)


def check_video_path(path: str | Path) -> Path:
    """The output path, or :class:`ConfigError` if its suffix is not a format written here."""
    p = Path(path)
    if p.suffix.lower() not in VIDEO_SUFFIXES:
        raise ConfigError(f"video: {str(path)!r} has suffix {p.suffix!r}; allowed: "
                          f"{', '.join(VIDEO_SUFFIXES)}")
    return p


def write_video(path: str | Path, frames: np.ndarray, fps: int) -> Path:
    """Write (F, H, W, 3) uint8 frames: H.264 ``.mp4`` (imageio-ffmpeg's ffmpeg) or ``.gif``
    (Pillow, looping)."""
    import imageio.v3 as iio

    p = check_video_path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    if p.suffix.lower() == ".gif":
        iio.imwrite(p, frames, plugin="pillow", duration=1000.0 / fps, loop=0)
        return p
    with _ffmpeg_child():
        iio.imwrite(p, frames, plugin="FFMPEG", fps=fps, codec="libx264",
                    pixelformat="yuv420p", macro_block_size=2)
    return p


@contextlib.contextmanager
def _ffmpeg_child():
    """imageio-ffmpeg starts ffmpeg with subprocess (fork + exec at once); JAX warns about any
    fork in a process that loaded it, which does not apply to an immediate exec."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=r"os\.fork\(\) was called",
                                category=RuntimeWarning)
        yield


def read_video(path: str | Path) -> np.ndarray:
    """(F, H, W, 3) uint8: the frames a written ``.mp4`` or ``.gif`` holds, read back."""
    import imageio.v3 as iio

    p = Path(path)
    if p.suffix.lower() == ".gif":
        return np.asarray(iio.imread(p, plugin="pillow", index=None, mode="RGB"))
    with _ffmpeg_child():
        return np.stack(list(iio.imiter(p, plugin="FFMPEG")))


def render_episodes(arm: Arm, cfg: EnvConfig, rcfg: RenderConfig, qpos, act, targets,
                    noise_on=None, titles=None) -> np.ndarray:
    """Frames of P episodes one after another: ``qpos`` (P, T, nq), ``act`` (P, T, na),
    ``targets`` (P, 2), ``noise_on`` (P, T) or None, ``titles`` text lines per episode."""
    out = []
    with ArmRenderer(arm, cfg, rcfg) as r:
        for i in range(len(targets)):
            out.append(r.episode(qpos[i], act[i], np.asarray(targets[i]),
                                 None if noise_on is None else np.asarray(noise_on[i]),
                                 tuple(titles[i]) if titles else ()))
    return np.concatenate(out)
