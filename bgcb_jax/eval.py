"""``python -m bgcb_jax.eval RUN_DIR`` (or ``--checkpoint RUN_DIR/checkpoints/STEP``).

Restores the policy from the checkpoint alone (its config travels in the checkpoint's
metadata), runs the 20-pair and the 1000-pair protocols of design.md §8 with the deterministic
policy, prints mean ± std final error in mm and the success rate, and writes ``results.json``
and a trajectory plot like the paper's Fig. 8 (``trajectories.png``) into ``--out``. The run
directory is only read, never written, so this works while training still writes there.

``--video out.mp4`` (or ``.gif``) instead renders the first ``--episodes`` episodes of the
first protocol (of the first ``--noise`` protocol when given, the burst shown on screen) with
MuJoCo's renderer (``bgcb_jax.env.render``; GL backend ``MUJOCO_GL``, OSMesa by default;
docs/video.md), its frames set by ``--video.width``, ``--video.fps``, ... (``config.RenderConfig``).
It runs only that protocol and writes only the video, into ``--out`` when given a bare file
name; ``--score`` runs and writes every protocol as well. The options are :class:`EvalArgs`,
parsed by tyro as the train command's are (``bgcb_jax.cli``).

What it restores is checked: every leaf of the policy must have the shape and dtype the
checkpoint's config implies. Given a run directory, a newest step that does not restore is
passed over (one warning line) for the newest that does; given a step folder that does not
restore, or no step that restores, it exits with code 2. A failed write of the results exits
with 3, running out of device memory with 4.
"""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import tyro

from bgcb_jax import cli, video
from bgcb_jax import config as config_lib
from bgcb_jax.compile_cache import CacheOptions
from bgcb_jax.config import BurstWindow, ConfigError, NoiseReading, RenderConfig

# JAX and NumPy are imported where they are used, so that a bad command is refused before
# JAX starts (a second, not the several that its import takes).


def abstract_policy(meta: dict):
    """The actor parameters the config in a checkpoint's ``meta`` builds, as shapes and dtypes
    only (what :func:`policy_file.load_policy` checks a stored policy against)."""
    import jax

    from bgcb_jax.agent.networks import init_actor
    from bgcb_jax.env import make_env

    cfg = config_lib.from_dict(meta["config"])
    env = make_env(cfg.env)
    return jax.eval_shape(lambda: init_actor(
        jax.random.PRNGKey(0), env.obs_dim, env.action_dim, cfg.agent.hidden))


def evaluate_checkpoint(ckpt: str | Path, pairs: tuple[int, ...] = (20, 1000),
                        noise_sigmas: tuple[float, ...] = (),
                        record_states: bool = False, noise_reading: str = "std",
                        noise_window: str = "random") -> tuple[dict, dict]:
    """(results, paths): results per protocol; the first protocol's pairs, wrist paths and
    final errors, with the task's circle and success threshold. The noise protocols read
    each σ as ``noise_reading`` and place the burst by ``noise_window`` (design.md §11).
    ``record_states`` adds
    ``paths["states"]``: the env and the per-step qpos, activations and burst flags of the
    first protocol's episodes (of the first noise protocol's, if any), for a video."""
    import jax
    import numpy as np

    from bgcb_jax.env import make_env
    from bgcb_jax.training import policy_file
    from bgcb_jax.training.evaluation import eval_pairs, evaluate, summary

    params, meta, skipped = policy_file.load_policy(ckpt, abstract_policy)
    for e in skipped:
        print(f"warning: {e}; evaluating step {meta['step']}, the newest that restores",
              file=sys.stderr)
    cfg = config_lib.from_dict(meta["config"])
    env = make_env(cfg.env)
    results = {"checkpoint": str(ckpt), "step": meta["step"], "env_steps": meta["env_steps"],
               "version": meta["version"], "device": jax.devices()[0].device_kind}
    if skipped:
        results["skipped_bad_steps"] = [e.step for e in skipped]
    paths = {}
    run = jax.jit(lambda p, s, t, sig, k, rec: evaluate(env, p, s, t, record_path=True,
                                                        noise_sigma=sig, noise_key=k,
                                                        record_states=rec),
                  static_argnums=(3, 5))
    # The noise protocols: σ traced, one program for every level (the noise-free protocols
    # keep the program above; a traced zero differs from it in the last float bits).
    run_noise = jax.jit(lambda p, s, t, sig, k, rec: evaluate(
        env, p, s, t, record_path=True, noise_sigma=sig, noise_key=k, record_states=rec,
        noise_reading=noise_reading, noise_window=noise_window), static_argnums=(5,))

    def recorded(res, targets, sigma):  # episode-major: (P, T, ...)
        return {"env": env, "targets": np.asarray(targets), "sigma": sigma,
                "reading": noise_reading,
                "error": np.asarray(res.final_error),
                **{k: np.asarray(getattr(res, k)).swapaxes(0, 1)
                   for k in ("qpos", "act", "noise_on")}}

    for i, n in enumerate(pairs):
        starts, targets = eval_pairs(env, n)
        rec = record_states and i == 0 and not noise_sigmas
        res = run(params, starts, targets, 0.0, jax.random.PRNGKey(1), rec)
        results[f"pairs_{n}"] = summary(res.final_error, env.cfg.threshold)
        if not paths:
            paths = {"starts": np.asarray(starts), "targets": np.asarray(targets),
                     "wrist": np.asarray(res.wrist_path), "error": np.asarray(res.final_error)}
        if rec:
            paths["states"] = recorded(res, targets, 0.0)
    if noise_sigmas:
        results["noise_protocol"] = {"reading": noise_reading, "window": noise_window,
                                     "pairs": pairs[0], "noise_key": 2}
    for j, sig in enumerate(noise_sigmas):
        starts, targets = eval_pairs(env, pairs[0])
        rec = record_states and j == 0
        res = run_noise(params, starts, targets, np.float32(sig), jax.random.PRNGKey(2), rec)
        results[f"noise_{sig:g}"] = summary(res.final_error, env.cfg.threshold)
        if rec:
            paths["states"] = recorded(res, targets, float(sig))
    return results, {**paths, "center": env.cfg.center, "radius": env.cfg.radius,
                     "threshold": env.cfg.threshold}


def plot_trajectories(paths: dict, out_png: str | Path, title: str = "") -> None:
    """Fig. 8 style: the circle O, each pair's start, target and wrist path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 6))
    c, r = paths["center"], paths["radius"]
    ax.add_patch(plt.Circle(c, r, fill=False, ls="--", color="0.5"))
    cmap = plt.get_cmap("tab20")
    for i in range(paths["starts"].shape[0]):
        col = cmap(i % 20)
        w = paths["wrist"][:, i]
        ax.plot(w[:, 0], w[:, 1], color=col, lw=1.2)
        ax.plot(*paths["starts"][i], "o", color=col, ms=4)
        ax.plot(*paths["targets"][i], "x", color=col, ms=7, mew=2)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(title or "wrist paths: o start, x target")
    fig.tight_layout()
    fig.savefig(out_png, dpi=120)
    plt.close(fig)


@dataclass(frozen=True)
class EvalArgs:
    """Options of ``python -m bgcb_jax.eval``."""

    run_dir: Annotated[tyro.conf.Positional[str | None], tyro.conf.arg(
        metavar="RUN_DIR", help_behavior_hint="(or --checkpoint)")] = None
    """A run directory: its newest checkpoint step that restores."""
    checkpoint: str | None = None
    """A checkpoint step folder RUN_DIR/checkpoints/STEP (instead of RUN_DIR)."""
    pairs: tuple[int, ...] = (20, 1000)
    """Protocol sizes: pairs from a fixed evaluation seed, one protocol per size."""
    noise: Annotated[tuple[float, ...], tyro.conf.arg(help_behavior_hint="(default: none)")] = ()
    """Robustness protocol (paper Fig. 11): the level x of one command-noise burst on each of
    the first --pairs protocol's pairs, one protocol per level."""
    noise_reading: NoiseReading = "std"
    """x of the paper's N(0, x): std N(0, x^2), variance N(0, x), uniform U(-x, x);
    docs/design.md section 11."""
    noise_window: BurstWindow = "random"
    """The burst: random (10-100 ms at a random time) or fixed (from 10 to 100 ms of every
    episode)."""
    out: str | None = None
    """Output folder (default eval-<run>-<step> in the working directory)."""
    video: str | None = None
    """Render evaluation episodes to this .mp4 or .gif file (docs/video.md): a bare file name
    goes into the output folder, a path with a folder is used as given. Only the episodes'
    protocol runs, and results.json is not written, unless --score is given."""
    score: bool = False
    """With --video: also run every protocol and write results.json and trajectories.png
    (without --video they are always written)."""
    episodes: int | None = None
    """Episodes in the video: the first K pairs of the first --pairs protocol (of the first
    --noise protocol when given); default 4, or all its pairs if fewer."""
    render: Annotated[RenderConfig, tyro.conf.arg(name="video")] = RenderConfig()
    """How the video is drawn (--video.width, --video.fps, ...)."""
    cache: Annotated[CacheOptions, tyro.conf.arg(name="")] = CacheOptions()
    """The persistent compilation cache."""


def main(argv: list[str] | None = None) -> int:
    args = cli.parse(EvalArgs, sys.argv[1:] if argv is None else argv,
                     "python -m bgcb_jax.eval", __doc__)
    ckpt = args.checkpoint or args.run_dir
    try:
        if ckpt is None:
            raise ConfigError("checkpoint: give RUN_DIR or --checkpoint PATH")
        if not Path(ckpt).exists():
            raise ConfigError(f"checkpoint: {ckpt!r} does not exist")
        if not args.pairs or any(n < 1 for n in args.pairs):
            raise ConfigError(f"pairs: got {list(args.pairs)}; allowed: integers ≥ 1")
        if any(not x >= 0 for x in args.noise):
            raise ConfigError(f"noise: got {list(args.noise)}; allowed: levels ≥ 0")
        checked = video.check(args.video, args.episodes, args.pairs[0] if args.pairs else 0,
                              args.render)  # None without --video; before anything compiles
        rcfg, episodes = checked if checked is not None else (None, 0)
        scored = rcfg is None or args.score
        args.cache.configure()  # starts JAX: after every check of the command line
        pairs, noise = ((tuple(args.pairs), tuple(args.noise)) if scored else
                        (tuple(args.pairs[:1]), tuple(args.noise[:1])))
        results, paths = evaluate_checkpoint(ckpt, pairs, noise,
                                             record_states=rcfg is not None,
                                             noise_reading=args.noise_reading,
                                             noise_window=args.noise_window)
        run_name = Path(ckpt).resolve()
        if run_name.parent.name == "checkpoints":
            run_name = run_name.parent.parent
        run_name = run_name.name
        out = Path(args.out or f"eval-{run_name}-{results['step']}")
        out.mkdir(parents=True, exist_ok=True)
        if scored:
            (out / "results.json").write_text(json.dumps(results, indent=2))
            plot_trajectories(paths, out / "trajectories.png",
                              f"{run_name}: {results['env_steps']:,} env steps")
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except OSError as e:  # the results could not be written
        print(f"error: {e}", file=sys.stderr)
        return 3
    except Exception as e:
        from bgcb_jax.training import faults, memory

        if not memory.is_out_of_memory(e):
            raise
        print(f"error: memory: XLA ran out of device memory ({faults.first_line(e)}); "
              "evaluate fewer pairs at a time (--pairs) or use a device with more memory",
              file=sys.stderr)
        return 4
    print(f"checkpoint {ckpt} (chunk {results['step']}, {results['env_steps']:,} env steps)")
    for k, v in results.items():
        if isinstance(v, dict) and "mean_mm" in v:
            print(f"  {k:12s} final error {v['mean_mm']:.3f} ± {v['std_mm']:.3f} mm "
                  f"(median {v['median_mm']:.3f}), success ≤ 3 mm {100 * v['success_rate']:.1f}%")
    if scored:
        print(f"wrote {out / 'results.json'} and {out / 'trajectories.png'}")
    if rcfg is not None:
        video.write(paths["states"], video.place(args.video, out), episodes, rcfg, run_name)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
