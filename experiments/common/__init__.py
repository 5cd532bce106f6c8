"""What the experiment scripts share: their command line, the hardware they name, the MuJoCo C
reference rollout and Stable-Baselines3 SAC at the paper's settings or a preset's.

Every script is a module of this package, run from the repository root as
``python -m experiments.GROUP.NAME`` (``--help`` lists its options with their docstrings). Its
options are one frozen dataclass parsed by :func:`parse` with tyro, as
``python -m bgcb_jax.train`` parses its own (``bgcb_jax.cli``): a script that trains nests the
whole TrainConfig in a field ``train`` of type :data:`Train`; the preset is then the script's
first argument (``python -m experiments.studies.sweep gpu --seeds 0 1``; left out, the field's
default), and the options keep the train command's names (``--num-envs``,
``--agent.batch-size``, ``--env.bonus``, ...). Bad input raises
:class:`~bgcb_jax.config.ConfigError`, which :func:`cli` turns into a message and exit code 2,
before anything compiles.
"""

from __future__ import annotations

import json
import os
import platform
import sys
from collections.abc import Callable
from datetime import date
from pathlib import Path
from typing import TypeVar

from bgcb_jax import cli as cli_lib
from bgcb_jax import config as config_lib
from bgcb_jax.config import ConfigError, TrainConfig

T = TypeVar("T")

HELD_OUT_SEED = 777
"""Seed of the held-out pairs the time-to-accuracy and baseline scripts score: neither a training
seed nor ``evaluation.EVAL_SEED``."""
THRESHOLDS_MM = (10.0, 5.0, 3.0)
"""Errors at which time to accuracy is read."""
SUCCESS_PERCENT = 99
"""Share (in %) of the eval command's pairs within the task's threshold at which time to
accuracy is also read."""
SUCCESS_KEY = f"{SUCCESS_PERCENT}pct"
"""That share's name beside the thresholds' (``10mm``, ...): ``reached_99pct_s`` in tta.csv."""

Train = cli_lib.Presets
"""A script's training config: the preset as the script's first argument (default: the field's
default), then TrainConfig's own options, without a prefix (``bgcb_jax.cli``)."""


def train_presets(adjust: Callable[[TrainConfig], TrainConfig]) -> object:
    """:data:`Train` over presets that ``adjust`` changes first (a script's own defaults,
    which the command line may still override); the field's default is
    ``train_default(NAME, adjust)``."""
    return cli_lib.presets(adjust)


def train_default(name: str, adjust: Callable[[TrainConfig], TrainConfig] | None = None
                  ) -> TrainConfig:
    """Preset ``name`` (through ``adjust``): a script's default for its ``train`` field."""
    return cli_lib.default(name, adjust)


def parse(cls: type[T], argv: list[str] | None, prog: str, description: str | None,
          default: T | None = None) -> T:
    """``cls`` (a frozen dataclass whose fields all have defaults) from ``argv`` (default
    ``sys.argv[1:]``) with tyro, as the train command parses its options
    (:func:`bgcb_jax.cli.parse`): with a field ``train: Train`` the preset is the first
    argument and the chosen config is validated (:func:`bgcb_jax.config.validate`). Options
    not given take their values in ``default`` (an instance of ``cls``) when one is given."""
    return cli_lib.parse(cls, sys.argv[1:] if argv is None else argv, prog, description,
                         default)


def at_least_one(name: str, values: tuple) -> None:
    """Refuse an empty list of positional arguments (tyro accepts none)."""
    if not values:
        raise ConfigError(f"{name}: none given; allowed: one or more")


def cell(value, fmt: str, missing: str) -> str:
    """A table cell: ``value`` formatted with ``fmt``, or ``missing`` where it is None."""
    return missing if value is None else format(value, fmt)


def cli(main: Callable[[list[str] | None], object]) -> None:
    """Run a script's ``main`` on ``sys.argv``; exit 2 with the message on bad input."""
    try:
        main(None)
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        raise SystemExit(2) from None


def report(res: dict, out: str | None) -> dict:
    """Write a benchmark's result as JSON to ``out`` (when given), say so, and return it."""
    if out:
        Path(out).write_text(json.dumps(res, indent=2))
        print(f"wrote {out}")
    return res


def cpu_name() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def hardware() -> dict:
    """Host CPU, cores, the first JAX device, library versions, date and load average."""
    import jax
    import mujoco

    dev = jax.devices()[0]
    return {
        "cpu": cpu_name(),
        "cores": os.cpu_count(),
        "jax_platform": dev.platform,
        "jax_device": dev.device_kind,
        "jax": jax.__version__,
        "mujoco": mujoco.__version__,
        "python": platform.python_version(),
        "date": date.today().isoformat(),
        "loadavg_start": round(os.getloadavg()[0], 2),
    }


def prepare_c(env, n: int, steps: int, nthread: int, chunk: int, seed: int = 0):
    """Return a runner for n × steps MuJoCo C steps (rollout in chunks), warmed up once."""
    import jax
    import mujoco
    import mujoco.rollout
    import numpy as np

    from bgcb_jax.env import reset_batch

    m = env.arm.mj_model
    rng = np.random.default_rng(seed)
    b = min(n, chunk)
    # Initial states: the reset's own starts (IK of points in the circle), zero velocity.
    state = reset_batch(env, jax.random.PRNGKey(seed), b)
    qpos = np.asarray(state.data.qpos, np.float64)
    d = mujoco.MjData(m)
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    x0 = np.empty((b, mujoco.mj_stateSize(m, spec)))
    for i in range(b):
        mujoco.mj_resetData(m, d)
        d.qpos[:] = qpos[i]
        mujoco.mj_getState(m, d, x0[i], spec)
    ctrl = rng.uniform(0.0, 1.0, (b, steps, m.nu))
    datas = [mujoco.MjData(m) for _ in range(nthread)]
    out = np.empty((b, steps, x0.shape[1]))
    sens = np.empty((b, steps, m.nsensordata))
    n_chunks, rest = divmod(n, b)
    if rest:
        raise ConfigError(f"sizes: N = {n} must be a multiple of the C chunk {b}")

    def run():
        for _ in range(n_chunks):
            mujoco.rollout.rollout(m, datas, x0, ctrl, state=out, sensordata=sens,
                                   persistent_pool=True)

    run()  # warm-up: thread pool, page-in
    assert np.all(np.isfinite(out[:, -1])), "MuJoCo C rollout diverged"
    return run


# What a TrainConfig sets that SB3's SAC has no place for: the model's own parts (cerebellum,
# DAER, the dopamine schedule and its κ), and LayerNorm in the critics where it is on (SB3's
# ContinuousCritic builds a plain MLP). sb3_settings names them for the record instead of
# dropping them silently.
SB3_NOT_CARRIED = ("agent.use_cerebellum", "agent.use_daer", "agent.kappa",
                   "agent.adaptive_entropy (the dopamine target-entropy schedule)")
# The trainer's levers SB3 has no counterpart for: refused unless at their defaults.
_SB3_LEVERS = ("init_log_alpha",)


def sb3_settings(cfg: TrainConfig) -> dict:
    """The settings of a TrainConfig that SB3 SAC can take, as SB3's names.

    ``num_envs`` environments stepped together, ``updates_per_iter`` gradient steps after each
    batched step (``train_freq`` 1), one learning rate for actor, critics and α (``lr_actor``;
    a different ``lr_critic`` is refused), ``hidden`` × 2 layers for actor and critics,
    ``n_step`` returns, and the task's EnvConfig (observation scaling, bonus, ...). At the
    ``paper`` preset these are SB3 at the paper's Tables 2–4: 1 env, 1 update per step,
    lr 3e-4, 2 × 256, batch 256, buffer 10⁶, τ 0.005, γ 0.99, target entropy −9, learning
    starts 10⁴, one-step targets. Raises :class:`ConfigError` for what SB3 cannot express."""
    a = cfg.agent
    if a.lr_critic != a.lr_actor:
        raise ConfigError(f"agent.lr_critic: {a.lr_critic} differs from agent.lr_actor = "
                          f"{a.lr_actor}; allowed with SB3: the same rate (SB3 SAC has one)")
    default = type(a)()
    for name in _SB3_LEVERS:
        if getattr(a, name) != getattr(default, name):
            raise ConfigError(f"agent.{name}: {getattr(a, name)}; allowed with SB3: "
                              f"{getattr(default, name)} (SB3 SAC has no such lever)")
    not_carried = (["agent.critic_layernorm"] if a.critic_layernorm else []) + list(SB3_NOT_CARRIED)
    if a.actor_ema:  # evaluation-side only: SB3 evaluates its actor itself
        not_carried.append(f"agent.actor_ema = {a.actor_ema} (SB3 evaluates its actor, not "
                           "an average of it)")
    if a.lr_alpha != a.lr_actor:
        not_carried.append(f"agent.lr_alpha = {a.lr_alpha} (SB3 adapts α at the one "
                           f"learning rate, {a.lr_actor})")
    return {"env": cfg.env, "n_envs": cfg.num_envs,
            "sac": {"learning_rate": a.lr_actor, "buffer_size": a.buffer_size,
                    "learning_starts": cfg.learning_starts, "batch_size": a.batch_size,
                    "tau": a.tau, "gamma": a.gamma, "train_freq": 1,
                    "gradient_steps": cfg.updates_per_iter, "ent_coef": "auto",
                    "target_entropy": a.target_entropy, "n_steps": a.n_step,
                    "policy_kwargs": {"net_arch": [a.hidden, a.hidden]}},
            "not_carried": not_carried}


def sb3_sac(cfg: TrainConfig | None = None, seed: int = 0, threads: int = 1,
            learning_starts: int | None = None):
    """Stable-Baselines3 SAC with :func:`sb3_settings` of ``cfg`` (default: the ``paper``
    preset, i.e. SB3 at the paper's settings) on the Gymnasium task ``bgcb_jax/ArmReach-v0``
    (MuJoCo C; ``cfg.num_envs`` of them in a DummyVecEnv), torch on the CPU with ``threads``
    threads; ``learning_starts`` overrides the config's. Raises ImportError without the
    ``baselines`` extra."""
    import gymnasium
    import torch
    from stable_baselines3 import SAC
    from stable_baselines3.common.vec_env import DummyVecEnv

    from bgcb_jax.env.gym import ENV_ID

    s = sb3_settings(cfg if cfg is not None else config_lib.preset("paper"))
    if learning_starts is not None:
        s["sac"]["learning_starts"] = learning_starts
    torch.set_num_threads(threads)
    env = (gymnasium.make(ENV_ID, cfg=s["env"]) if s["n_envs"] == 1 else
           DummyVecEnv([lambda: gymnasium.make(ENV_ID, cfg=s["env"])] * s["n_envs"]))
    return SAC("MlpPolicy", env, device="cpu", seed=seed, verbose=0, **s["sac"])
