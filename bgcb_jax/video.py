"""The ``--video`` options of ``python -m bgcb_jax.eval``: check, render and write.

The frames come from ``bgcb_jax.env.render`` (MuJoCo's renderer) over the states that the
evaluation rollout itself recorded (``evaluate_checkpoint(..., record_states=True)``), so the
video shows exactly the episodes that were scored. docs/video.md has the details.
"""

from __future__ import annotations

import time
from pathlib import Path

from bgcb_jax import config as config_lib
from bgcb_jax.config import ConfigError, RenderConfig

DEFAULT_EPISODES = 4


def check(video: str | None, episodes: int | None, pairs: int,
          render: RenderConfig) -> tuple[RenderConfig, int] | None:
    """None without ``--video``; else the checked RenderConfig and the number of episodes
    (default :data:`DEFAULT_EPISODES`, or all ``pairs`` of the first protocol if fewer), after
    the output suffix, the episode count and a GL context (``render.probe``) passed: all before
    anything compiles. Raises ConfigError (NoGLError is one) naming what is wrong."""
    if not video:
        return None
    from bgcb_jax.env.render import check_video_path, probe

    check_video_path(video)
    if episodes is None:
        episodes = min(DEFAULT_EPISODES, pairs)
    if not 1 <= episodes <= pairs:
        raise ConfigError(f"episodes: got {episodes}; allowed: 1..{pairs} (the pairs of the "
                          "first --pairs protocol)")
    rcfg = config_lib.validate_render(render)
    probe()
    return rcfg, episodes


def place(video: str, out: Path) -> Path:
    """Where ``--video`` writes: a bare file name inside the output folder ``out``, a path with
    a folder as given."""
    return out / video if Path(video).name == video else Path(video)


def write(states: dict, path: str | Path, episodes: int, rcfg: RenderConfig,
          label: str) -> dict:
    """Render the first ``episodes`` recorded episodes to ``path``, print and return what was
    written: the frames the file holds (a GIF merges repeated frames into one, held longer),
    those rendered, size, rendering ms per frame, GL backend."""
    from bgcb_jax.env.render import backend, read_video, render_episodes, write_video

    env, k = states["env"], episodes
    noise = ((f"noise {states.get('reading', 'std')} {states['sigma']:g}",)
             if states["sigma"] else ())
    titles = [(label, f"episode {i + 1}/{k}", *noise) for i in range(k)]
    t0 = time.perf_counter()
    frames = render_episodes(env.arm, env.cfg, rcfg, states["qpos"][:k], states["act"][:k],
                             states["targets"][:k], states["noise_on"][:k], titles)
    ms = 1e3 * (time.perf_counter() - t0) / len(frames)
    path = write_video(path, frames, rcfg.fps)
    info = {"path": str(path), "frames": len(read_video(path)), "rendered": int(len(frames)),
            "width": rcfg.width, "height": rcfg.height, "ms_per_frame": round(ms, 2),
            "gl": backend()}
    merged = (f" ({info['rendered']} rendered, repeats merged)"
              if info["frames"] != info["rendered"] else "")
    print(f"wrote {path}: {k} episode{'s' if k != 1 else ''}, {info['frames']} frames{merged} "
          f"{rcfg.width}x{rcfg.height} at {rcfg.fps} fps ({ms:.1f} ms/frame to render, "
          f"MUJOCO_GL backend {info['gl']})")
    return info
