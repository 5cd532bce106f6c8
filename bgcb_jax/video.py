"""The ``--video`` options of ``python -m bgcb_jax.eval``: parse, check, render and write.

The frames come from ``bgcb_jax.env.render`` (MuJoCo's renderer) over the states that the
evaluation rollout itself recorded (``evaluate_checkpoint(..., record_states=True)``), so the
video shows exactly the episodes that were scored. docs/video.md has the details.
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path

from bgcb_jax import config as config_lib
from bgcb_jax.config import ConfigError, RenderConfig

DEFAULT_EPISODES = 4


def add_arguments(p: argparse.ArgumentParser) -> None:
    """``--video PATH``, ``--episodes K`` and one ``--video-<field>`` per RenderConfig field
    (defaults and help from the dataclass)."""
    g = p.add_argument_group("video (docs/video.md)")
    g.add_argument("--video", metavar="PATH",
                   help="also render evaluation episodes to this .mp4 or .gif file")
    g.add_argument("--episodes", type=int, default=None, metavar="K",
                   help="episodes in the video: the first K pairs of the first --pairs "
                        f"protocol (of the first --noise protocol when given); default "
                        f"{DEFAULT_EPISODES} or all its pairs if fewer")
    for f in dataclasses.fields(RenderConfig):
        flag = f"--video-{f.name.replace('_', '-')}"
        kw = {"default": f.default, "dest": f"video_{f.name}",
              "help": f"RenderConfig.{f.name} (default {f.default})"}
        if f.type in ("bool", bool):
            g.add_argument(flag, action=argparse.BooleanOptionalAction, **kw)
        else:
            g.add_argument(flag, type=int, metavar="N", **kw)


def check(args: argparse.Namespace) -> RenderConfig | None:
    """None without ``--video``; else the checked RenderConfig, after the output suffix, the
    episode count and a GL context (``render.probe``) passed: all before anything compiles.
    Raises ConfigError (NoGLError is one) naming what is wrong."""
    if not args.video:
        return None
    from bgcb_jax.env.render import check_video_path, probe

    check_video_path(args.video)
    n = args.pairs[0]
    if args.episodes is None:
        args.episodes = min(DEFAULT_EPISODES, n)
    if not 1 <= args.episodes <= n:
        raise ConfigError(f"episodes: got {args.episodes}; allowed: 1..{n} (the pairs of the "
                          "first --pairs protocol)")
    rcfg = config_lib.validate_render(RenderConfig(**{
        f.name: getattr(args, f"video_{f.name}") for f in dataclasses.fields(RenderConfig)}))
    probe()
    return rcfg


def write(states: dict, path: str | Path, episodes: int, rcfg: RenderConfig,
          label: str) -> dict:
    """Render the first ``episodes`` recorded episodes to ``path``, print and return what was
    written (frames, size, rendering ms per frame, GL backend)."""
    from bgcb_jax.env.render import backend, render_episodes, write_video

    env, k = states["env"], episodes
    noise = ((f"noise {states.get('reading', 'std')} {states['sigma']:g}",)
             if states["sigma"] else ())
    titles = [(label, f"episode {i + 1}/{k}", *noise) for i in range(k)]
    t0 = time.perf_counter()
    frames = render_episodes(env.arm, env.cfg, rcfg, states["qpos"][:k], states["act"][:k],
                             states["targets"][:k], states["noise_on"][:k], titles)
    ms = 1e3 * (time.perf_counter() - t0) / len(frames)
    write_video(path, frames, rcfg.fps)
    info = {"path": str(path), "frames": int(len(frames)), "width": rcfg.width,
            "height": rcfg.height, "ms_per_frame": round(ms, 2), "gl": backend()}
    print(f"wrote {path}: {k} episodes, {info['frames']} frames {rcfg.width}x{rcfg.height} "
          f"at {rcfg.fps} fps ({ms:.1f} ms/frame to render, MUJOCO_GL backend {info['gl']})")
    return info
