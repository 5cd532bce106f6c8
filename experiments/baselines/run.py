"""Brax PPO and SAC, and DDPG on Brax's blocks, on the project's MJX reaching task, at the
paper's Tables 2–4 settings or (PPO and SAC) at those Brax's own examples use on one GPU.

The task runs through :mod:`bgcb_jax.env.brax_env` (the task's own step, observation and
reward; fresh start and target every episode). ``--task-variant paper`` is the ``paper``
preset's task (raw observations, bonus 1000); ``departures`` the ``gpu`` preset's (scaled
observations with the muscles' activations, bonus 10 and the graded bonus; docs/design.md
§10). Each seed is one call of Brax's ``train``
(:func:`experiments.baselines.ddpg.train` for DDPG, called the same way):

- PPO (Table 3): 2 × 256 policy and value networks, Adam 3e-4, γ 0.99, GAE λ 0.95, 10 epochs
  over each rollout, clip 0.2, minibatches of 256 transitions (``--ppo.minibatch-size``: Brax's
  ``batch_size`` counts unrolls, so it is 256 / ``unroll_length`` unrolls).
- SAC (Table 4): 2 × 256 networks, Adam 3e-4, γ 0.99, τ 0.005, replay of 10⁶, batch 256. Brax
  fixes the target entropy at −|A|/2 = −4.5 (``brax.training.agents.sac.losses``), not the
  paper's −9: Brax has no option for it. Its α learning rate is 3e-4, as the paper's.
- DDPG (Table 2): 2 × 256 networks (ReLU), Adam 3e-4 for actor and critic, γ 0.99, τ 0.005,
  exploration noise N(0, 0.1²) on the action clipped to [−1, 1], replay of 10⁶, batch 256
  (``experiments.baselines.ddpg``: Brax has none).

``--settings brax-gpu`` (PPO and SAC; DDPG has no Brax example) gives every option below its
value in Brax's own GPU examples instead; an option given on the command line still wins.
Brax's training colab (google/brax ``notebooks/training.ipynb``, the "Training" cell) has a
``reacher`` for PPO only, tuned with ``action_repeat=4``, which the adapter cannot take, and SAC
only for ``hopper`` and ``walker2d``. MuJoCo Playground's DM Control Suite configs
(google-deepmind/mujoco_playground ``mujoco_playground/config/dm_control_suite_params.py``
at commit 0b06a59, ``brax_ppo_config`` and ``brax_sac_config``) have both algorithms for
``ReacherEasy`` and ``ReacherHard``, MJX reaching tasks at one action per control step, which
both take the functions' base values; those are the values here:

- PPO (``brax_ppo_config``): num_timesteps 6 × 10⁷ (``--total-env-steps``), num_evals 10,
  reward_scaling 10, normalize_observations, action_repeat 1, unroll_length 30,
  num_minibatches 32, num_updates_per_batch 16 (``--ppo.epochs``), discounting 0.995
  (``--gamma``), learning_rate 1e-3, entropy_cost 1e-2, num_envs 2048, batch_size 1024 unrolls
  (``--ppo.minibatch-size`` 30 720 transitions), num_resets_per_eval 10
  (``--ppo.resets-per-eval``). Left to Brax's ``ppo.train`` there: clipping_epsilon 0.3,
  gae_lambda 0.95, no gradient clipping; and to ``ppo.networks.make_ppo_networks``: a 4 × 32
  policy and a 5 × 256 value network (``--ppo.policy-hidden``, ``--ppo.value-hidden``).
- SAC (``brax_sac_config``): num_timesteps 5 × 10⁶, num_evals 10, reward_scaling 1,
  normalize_observations, action_repeat 1, discounting 0.99, learning_rate 1e-3, num_envs 128,
  batch_size 512, grad_updates_per_step 8, max_replay_size 4 × 2²⁰ = 4 194 304
  (``--sac.buffer-size``), min_replay_size 8192 (``--sac.learning-starts``), Q networks with
  layer norm (``--sac.q-layer-norm``). Left to Brax's ``sac.train`` and ``make_sac_networks``:
  tau 0.005 and 2 × 256 networks. The target entropy stays Brax's −|A|/2.
- Not carried over: episode_length (the Reacher tasks' 1000): an episode is the task's own
  ``env.episode_steps`` = 500 steps, at whose end the final error and the 3 mm criterion are
  read (the adapter's ``wrap`` refuses another length). SAC's num_resets_per_eval 10: Brax
  0.14.2's ``sac.train`` has no such argument. num_eval_envs and the seed: every evaluation is
  on the ``--pairs`` held-out pairs and every run on ``--seeds``, as at the paper's settings.

The network sizes, reward scaling and the rest of ``train``'s arguments are in the output JSON
(``networks``, ``brax_settings``).

Every ``--num-evals`` evaluations Brax's evaluator runs the deterministic policy on the
``--pairs`` held-out pairs of ``experiments.baselines.time_to_accuracy`` (seed 777); the mean
final error
of each gives the curve and the wall-clock to 10, 5 and 3 mm (clock started before the first
compile, evaluation inside it), and its share within the task's threshold the wall-clock to
99 % (``reached_s["99pct"]``, ``success_pairs`` = ``--pairs``): on those held-out pairs, the
ones Brax's evaluator scores, with the task's own test (error ≤ δ in metres), not on the eval
command's 1000; compare it with BG–CB's only at ``--pairs 1000``, as many pairs of the same
distribution. The final policy is scored on the 20- and 1000-pair protocols
of ``python -m bgcb_jax.eval`` (:func:`bgcb_jax.training.evaluation.evaluate_policy`).
Under ``--budget-s`` a run ends at the first evaluation past the budget and that evaluation's
policy is the one scored; its wall-clock and environment steps are each run's ``wall_clock_s``
and ``env_steps`` in the JSON. The stop can come as late as one evaluation interval
(``--total-env-steps`` / (``--num-evals`` − 1) steps) past the budget: for a comparison at equal
wall-clock, raise ``--num-evals`` above the settings' 10 or 20.

    python -m experiments.baselines.run --algo ppo --task-variant departures --out ppo.json
    python -m experiments.baselines.run --algo sac --seeds 0 1 --total-env-steps 2_000_000
    python -m experiments.baselines.run --algo ddpg --task-variant departures --out ddpg.json
    python -m experiments.baselines.run --algo ppo --total-env-steps 40_000 --ppo.num-envs 32 \
        --pairs 16 --final-pairs 20 --num-evals 3
    python -m experiments.baselines.run --settings brax-gpu --algo sac --budget-s 1800 \
        --num-evals 100 --out sac_gpu.json
"""

from __future__ import annotations

import functools
import sys
from dataclasses import dataclass, field, replace
from typing import Literal, get_args

import jax
import numpy as np

from bgcb_jax import config as config_lib
from bgcb_jax.config import ConfigError, EnvConfig
from bgcb_jax.env import make_env
from bgcb_jax.env.brax_env import BraxArmReach, wrap
from bgcb_jax.training.evaluation import eval_pairs, evaluate_policy, summary
from experiments.baselines.brax_compat import evaluated_policies, install
from experiments.baselines.time_to_accuracy import Clock
from experiments.common import (
    HELD_OUT_SEED,
    THRESHOLDS_MM,
    at_least_one,
    cli,
    hardware,
    parse,
    report,
)

VARIANT_PRESET = {"paper": "paper", "departures": "gpu"}
"""The preset whose task (``EnvConfig``) each ``--task-variant`` trains on."""

Settings = Literal["paper", "brax-gpu"]
"""The names ``--settings`` takes."""
SETTINGS = get_args(Settings)
Algo = Literal["ppo", "sac", "ddpg"]
"""The names ``--algo`` takes."""
ALGOS = get_args(Algo)


@dataclass(frozen=True)
class PPOSettings:
    """Brax PPO's options (Table 3 where it gives them)."""

    num_envs: int = 256
    """Environments stepped together."""
    unroll_length: int = 32
    """Steps each environment runs per unroll (GAE is computed within an unroll)."""
    num_minibatches: int = 32
    """Minibatches per epoch; a rollout is minibatch_size × num_minibatches transitions."""
    minibatch_size: int = 256
    """Transitions per minibatch (Table 3: 256); a multiple of unroll_length."""
    epochs: int = 10
    """Passes over each rollout (Table 3: 10; Brax's num_updates_per_batch)."""
    clip: float = 0.2
    """Clip ratio ε (Table 3: 0.2)."""
    gae_lambda: float = 0.95
    """GAE λ (Table 3: 0.95)."""
    entropy_cost: float = 1e-4
    """Entropy bonus weight (the paper gives none; Brax's default)."""
    normalize_observations: bool = False
    """Brax's running observation normalisation (the paper gives none)."""
    resets_per_eval: int = 0
    """Brax's num_resets_per_eval: times every training environment is reset (a fresh start and
    target) between two evaluations (0: never, Brax's default)."""
    policy_hidden: tuple[int, ...] | None = None
    """Units of each hidden layer of the policy network (None: --layers layers of --hidden)."""
    value_hidden: tuple[int, ...] | None = None
    """Units of each hidden layer of the value network (None: --layers layers of --hidden)."""


@dataclass(frozen=True)
class ReplaySettings:
    """The replay and update options that SAC and DDPG share (Tables 2 and 4 where they give
    them; the two tables agree on each)."""

    num_envs: int = 16
    """Environments stepped together (16: the `gpu` preset's)."""
    grad_updates_per_step: int = 2
    """Updates after each batched environment step (2: the `gpu` preset's; the paper's one
    update per environment step is num-envs 1 with grad-updates-per-step 1)."""
    batch_size: int = 256
    """Minibatch size (Tables 2 and 4: 256)."""
    tau: float = 0.005
    """Target smoothing (Polyak) coefficient (Tables 2 and 4: 0.005)."""
    buffer_size: int = 1_000_000
    """Replay capacity (Tables 2 and 4: 10⁶)."""
    learning_starts: int = 10_000
    """Transitions collected by the initial policy (Brax's prefill; DDPG's with its exploration
    noise) before the first update."""
    normalize_observations: bool = False
    """Brax's running observation normalisation (the paper gives none)."""


@dataclass(frozen=True)
class SACSettings(ReplaySettings):
    """Brax SAC's options (Table 4 where it gives them)."""

    q_layer_norm: bool = False
    """Layer normalisation in the Q networks (Brax's q_network_layer_norm; the paper gives
    none)."""


@dataclass(frozen=True)
class DDPGSettings(ReplaySettings):
    """DDPG's options (Table 2 where it gives them; experiments.baselines.ddpg); the targets of
    both the
    actor and the critic follow by ``tau``."""

    exploration_noise: float = 0.1
    """σ of the Gaussian noise on the action, clipped to [−1, 1] (Table 2: 0.1)."""


@dataclass(frozen=True)
class BaselinesArgs:
    """Options of ``python -m experiments.baselines.run``."""

    algo: Algo = "ppo"
    """Brax's PPO or SAC, or DDPG (experiments.baselines.ddpg, on Brax's building blocks)."""
    settings: Settings = "paper"
    """The defaults of the other options: the paper's Tables 2–4, or (PPO and SAC) those of
    Brax's own GPU examples, MuJoCo Playground's Reacher configs (the module docstring has each
    value and its source; --help with --settings brax-gpu --algo ALGO shows them). An option
    given on the command line overrides either."""
    task_variant: Literal["paper", "departures"] = "paper"
    """The task: the `paper` preset's (raw observations, bonus 1000) or the `gpu` preset's
    (env.obs_scaling and env.obs_activations on, bonus 10, graded bonus 10)."""
    total_env_steps: int = 2_000_000
    """Training budget in environment steps (Brax rounds it up to whole epochs)."""
    budget_s: float | None = None
    """Wall-clock budget in seconds, compile and evaluations included: training stops at the
    first held-out evaluation past it, and the policy that evaluation scored is the final one
    (None: the whole --total-env-steps). Set --total-env-steps beyond what the budget reaches
    and --num-evals so that evaluations are a minute or two apart."""
    seeds: tuple[int, ...] = (0,)
    """One run per seed (Brax's ``seed``)."""
    hidden: int = 256
    """Units per hidden layer (Tables 2–4: 256)."""
    layers: int = 2
    """Hidden layers (Tables 2–4: 2)."""
    learning_rate: float = 3e-4
    """Adam learning rate (Tables 2–4: 3e-4)."""
    gamma: float = 0.99
    """Discount factor (Tables 2–4: 0.99)."""
    reward_scaling: float = 1.0
    """Brax's reward_scaling: the factor on the rewards the losses see (the paper: none, 1)."""
    num_evals: int = 20
    """Evaluations on the held-out pairs over the run, the first before training."""
    pairs: int = 100
    """Held-out pairs each evaluation scores (seed 777, as
    experiments.baselines.time_to_accuracy)."""
    final_pairs: tuple[int, ...] = (20, 1000)
    """Protocols the final policy is scored on (pairs from bgcb_jax.eval's seed)."""
    final_noise: tuple[float, ...] = ()
    """And under the eval command's noise bursts of these σ (std reading, random window,
    noise key 2), on --noise-pairs pairs."""
    noise_pairs: int = 200
    """Pairs of the --final-noise evaluations."""
    ppo: PPOSettings = field(default_factory=PPOSettings)
    sac: SACSettings = field(default_factory=SACSettings)
    ddpg: DDPGSettings = field(default_factory=DDPGSettings)
    out: str | None = None
    """Write the result as JSON here."""


BRAX_GPU = {
    "ppo": {"total_env_steps": 60_000_000, "num_evals": 10, "learning_rate": 1e-3,
            "gamma": 0.995, "reward_scaling": 10.0,
            "ppo": PPOSettings(num_envs=2048, unroll_length=30, num_minibatches=32,
                               minibatch_size=1024 * 30, epochs=16, clip=0.3, gae_lambda=0.95,
                               entropy_cost=1e-2, normalize_observations=True,
                               resets_per_eval=10, policy_hidden=(32,) * 4,
                               value_hidden=(256,) * 5)},
    "sac": {"total_env_steps": 5_000_000, "num_evals": 10, "learning_rate": 1e-3,
            "gamma": 0.99, "reward_scaling": 1.0, "hidden": 256, "layers": 2,
            "sac": SACSettings(num_envs=128, grad_updates_per_step=8, batch_size=512,
                               tau=0.005, buffer_size=4 * 1_048_576, learning_starts=8192,
                               normalize_observations=True, q_layer_norm=True)},
}
"""``--settings brax-gpu``: the options each algorithm's settings change from their defaults,
MuJoCo Playground's ``brax_ppo_config`` and ``brax_sac_config`` for its Reacher tasks with
Brax's own defaults for what they leave unset (module docstring)."""


def defaults(settings: str = "paper", algo: str = "ppo") -> BaselinesArgs:
    """The options' defaults under ``--settings settings`` for ``--algo algo``."""
    chosen = BRAX_GPU.get(algo, {}) if settings == "brax-gpu" else {}
    return replace(BaselinesArgs(), algo=algo, settings=settings, **chosen)


def _given(argv: list[str], name: str, allowed, default: str) -> str:
    """The value of option ``--name`` in ``argv`` (its last, as tyro reads it), or ``default``
    where it is absent or not one of ``allowed`` (tyro then refuses it)."""
    value = default
    for i, arg in enumerate(argv):
        if arg == f"--{name}" and i + 1 < len(argv):
            value = argv[i + 1]
        elif arg.startswith(f"--{name}="):
            value = arg.split("=", 1)[1]
    return value if value in allowed else default


def _require(ok: bool, name: str, value, allowed: str) -> None:
    if not ok:
        raise ConfigError(f"{name}: got {value!r}; allowed: {allowed}")


def validate(a: BaselinesArgs) -> BaselinesArgs:
    """Refuse bad options before anything compiles (ConfigError naming the option)."""
    at_least_one("seeds", a.seeds)
    _require(a.settings == "paper" or a.algo != "ddpg", "settings", a.settings,
             "paper with --algo ddpg (Brax's examples have no DDPG); paper or brax-gpu with "
             "ppo and sac")
    at_least_one("final_pairs", a.final_pairs)
    _require(a.total_env_steps >= 1, "total_env_steps", a.total_env_steps, "an integer ≥ 1")
    _require(a.budget_s is None or a.budget_s > 0, "budget_s", a.budget_s,
             "a number of seconds > 0, or None")
    _require(all(s > 0 for s in a.final_noise), "final_noise", a.final_noise, "σ values > 0")
    _require(a.noise_pairs >= 1, "noise_pairs", a.noise_pairs, "an integer ≥ 1")
    _require(a.hidden >= 1, "hidden", a.hidden, "an integer ≥ 1")
    _require(a.layers >= 1, "layers", a.layers, "an integer ≥ 1")
    _require(a.learning_rate > 0, "learning_rate", a.learning_rate, "a number > 0")
    _require(0 < a.gamma < 1, "gamma", a.gamma, "0 < gamma < 1")
    _require(a.reward_scaling > 0, "reward_scaling", a.reward_scaling, "a number > 0")
    _require(a.num_evals >= 2, "num_evals", a.num_evals, "an integer ≥ 2")
    _require(a.pairs >= 1, "pairs", a.pairs, "an integer ≥ 1")
    _require(all(n >= 1 for n in a.final_pairs), "final_pairs", a.final_pairs,
             "integers ≥ 1")
    p = a.ppo
    if a.algo == "ppo":
        for name in ("num_envs", "unroll_length", "num_minibatches", "minibatch_size",
                     "epochs"):
            v = getattr(p, name)
            _require(v >= 1, f"ppo.{name}", v, "an integer ≥ 1")
        _require(p.minibatch_size % p.unroll_length == 0, "ppo.minibatch_size",
                 p.minibatch_size, f"a multiple of ppo.unroll_length = {p.unroll_length}")
        unrolls = p.minibatch_size // p.unroll_length * p.num_minibatches
        _require(unrolls % p.num_envs == 0, "ppo.num_envs", p.num_envs,
                 f"a divisor of the {unrolls} unrolls of a rollout "
                 "(minibatch_size / unroll_length × num_minibatches)")
        _require(0 < p.clip < 1, "ppo.clip", p.clip, "0 < clip < 1")
        _require(0 <= p.gae_lambda <= 1, "ppo.gae_lambda", p.gae_lambda, "0 ≤ λ ≤ 1")
        _require(p.entropy_cost >= 0, "ppo.entropy_cost", p.entropy_cost, "≥ 0")
        _require(p.resets_per_eval >= 0, "ppo.resets_per_eval", p.resets_per_eval,
                 "an integer ≥ 0")
        for name in ("policy_hidden", "value_hidden"):
            v = getattr(p, name)
            _require(v is None or (len(v) >= 1 and all(n >= 1 for n in v)), f"ppo.{name}", v,
                     "None, or one or more integers ≥ 1")
    else:  # sac and ddpg: the same replay and update options
        s, n = getattr(a, a.algo), a.algo
        for name in ("num_envs", "grad_updates_per_step", "batch_size"):
            v = getattr(s, name)
            _require(v >= 1, f"{n}.{name}", v, "an integer ≥ 1")
        _require(0 < s.tau <= 1, f"{n}.tau", s.tau, "0 < tau ≤ 1")
        _require(s.buffer_size >= s.batch_size, f"{n}.buffer_size", s.buffer_size,
                 f"at least {n}.batch_size = {s.batch_size}")
        _require(0 <= s.learning_starts < a.total_env_steps, f"{n}.learning_starts",
                 s.learning_starts, f"0 ≤ learning_starts < total_env_steps = "
                 f"{a.total_env_steps}")
        if a.algo == "ddpg":
            _require(s.exploration_noise >= 0, "ddpg.exploration_noise", s.exploration_noise,
                     "a number ≥ 0")
    return a


def task_config(variant: str) -> EnvConfig:
    """The task of a ``--task-variant``: the env of its preset (:data:`VARIANT_PRESET`)."""
    return config_lib.preset(VARIANT_PRESET[variant]).env


def brax_settings(a: BaselinesArgs) -> dict:
    """``train``'s keyword arguments (numbers and switches) for ``a.algo`` (Brax's, or
    :func:`experiments.baselines.ddpg.train`'s)."""
    common = {"num_timesteps": a.total_env_steps, "learning_rate": a.learning_rate,
              "discounting": a.gamma, "num_evals": a.num_evals, "num_eval_envs": a.pairs,
              "deterministic_eval": True, "reward_scaling": a.reward_scaling}
    if a.algo == "ppo":
        p = a.ppo
        return {**common, "num_envs": p.num_envs, "unroll_length": p.unroll_length,
                "batch_size": p.minibatch_size // p.unroll_length,
                "num_minibatches": p.num_minibatches, "num_updates_per_batch": p.epochs,
                "clipping_epsilon": p.clip, "gae_lambda": p.gae_lambda,
                "entropy_cost": p.entropy_cost, "num_resets_per_eval": p.resets_per_eval,
                "normalize_observations": p.normalize_observations}
    s = getattr(a, a.algo)
    extra = {"exploration_noise": s.exploration_noise} if a.algo == "ddpg" else {}
    return {**common, "num_envs": s.num_envs, "grad_updates_per_step": s.grad_updates_per_step,
            "batch_size": s.batch_size, "tau": s.tau, "max_replay_size": s.buffer_size,
            "min_replay_size": s.learning_starts,
            "normalize_observations": s.normalize_observations, **extra}


def networks(a: BaselinesArgs) -> dict:
    """The hidden layer sizes of ``a.algo``'s networks (PPO's policy and value; SAC's and
    DDPG's policy and Q networks, one size for both) and SAC's Q-network layer norm."""
    sizes = [a.hidden] * a.layers
    if a.algo == "ppo":
        p = a.ppo
        return {"policy": sizes if p.policy_hidden is None else list(p.policy_hidden),
                "value": sizes if p.value_hidden is None else list(p.value_hidden)}
    out = {"policy": sizes, "q": sizes}
    return {**out, "q_layer_norm": a.sac.q_layer_norm} if a.algo == "sac" else out


def _network_factory(a: BaselinesArgs):
    n = networks(a)
    if a.algo == "ppo":
        from brax.training.agents.ppo import networks as ppo_networks
        return functools.partial(ppo_networks.make_ppo_networks,
                                 policy_hidden_layer_sizes=tuple(n["policy"]),
                                 value_hidden_layer_sizes=tuple(n["value"]))
    if a.algo == "ddpg":
        from experiments.baselines import ddpg
        return functools.partial(ddpg.make_ddpg_networks, hidden_layer_sizes=tuple(n["q"]))
    from brax.training.agents.sac import networks as sac_networks
    return functools.partial(sac_networks.make_sac_networks, hidden_layer_sizes=tuple(n["q"]),
                             q_network_layer_norm=n["q_layer_norm"])


def _scalars(metrics: dict) -> dict:
    out = {}
    for k, v in metrics.items():
        v = np.asarray(v)
        if v.shape == () and np.issubdtype(v.dtype, np.number):
            out[k] = float(f"{float(v):.6g}")
    return out


class BudgetSpent(Exception):
    """Raised from Brax's progress callback once ``--budget-s`` is spent."""


def run_seed(a: BaselinesArgs, env, seed: int) -> dict:
    """One training run and the final policy's scores on the held-out protocols."""
    install()
    if a.algo == "ppo":
        from brax.training.agents.ppo.train import train
    elif a.algo == "sac":
        from brax.training.agents.sac.train import train
    else:
        from experiments.baselines.ddpg import train
    held_out = eval_pairs(env, a.pairs, seed=HELD_OUT_SEED)
    clock = Clock(budget_s=float("inf") if a.budget_s is None else a.budget_s,
                  success_pairs=a.pairs, threshold=env.cfg.threshold)

    def progress(step, metrics):
        # Brax's evaluator averages each episode's summed metric over the pairs; "success" is
        # 1 on an episode's last step alone (brax_env), so its mean is the share within δ.
        within = round(float(metrics["eval/episode_success"]) * a.pairs)
        clock.record(int(step), float(metrics["eval/episode_final_distance"]) * 1e3,
                     success_within=within)
        clock.curve[-1].update(_scalars(metrics))
        if clock.elapsed() >= clock.budget_s:
            raise BudgetSpent

    with evaluated_policies({}) as last:
        try:
            train(environment=BraxArmReach(env), eval_env=BraxArmReach(env, pairs=held_out),
                  wrap_env_fn=wrap, episode_length=env.cfg.episode_steps, seed=seed,
                  network_factory=_network_factory(a), progress_fn=progress,
                  **brax_settings(a))
            stopped = "steps"
        except BudgetSpent:
            stopped = "budget"
    wall_s = clock.elapsed()
    # The policy the last evaluation scored: at the end of the steps, Brax's final policy.
    params = last["params"]
    policy = last["policy_fn"](params)
    act = lambda obs: policy(obs, jax.random.PRNGKey(0))[0]  # noqa: E731

    def score(n: int, sigma: float = 0.0):
        starts, targets = eval_pairs(env, n)
        return summary(jax.jit(lambda s, t: evaluate_policy(
            env, act, s, t, noise_sigma=sigma,
            noise_key=jax.random.PRNGKey(2)).final_error)(starts, targets), env.cfg.threshold)

    final = {str(n): score(n) for n in a.final_pairs}
    noise = {f"{s:g}": score(a.noise_pairs, s) for s in a.final_noise}
    finite = bool(all(np.all(np.isfinite(np.asarray(x))) for x in jax.tree.leaves(params)))
    res = clock.result(a.algo if a.algo == "ddpg" else f"brax {a.algo}", a.pairs,
                       hw="see hardware")
    return {"seed": seed, "wall_clock_s": round(wall_s, 2), "stopped_by": stopped,
            "env_steps": clock.curve[-1]["env_steps"] if clock.curve else 0,
            "final": final, "noise": noise, "params_finite": finite, "reached_s": res["reached_s"],
            "success_pairs": a.pairs,
            "best_heldout_mm": res["best_mm"], "curve": clock.curve}


def parse_args(argv: list[str], description: str | None = __doc__) -> BaselinesArgs:
    """The checked options of ``argv``, each one not given taking its default under the
    ``--settings`` and ``--algo`` that ``argv`` names (:func:`defaults`)."""
    return validate(parse(BaselinesArgs, argv, "python -m experiments.baselines.run", description,
                          defaults(_given(argv, "settings", SETTINGS, "paper"),
                                   _given(argv, "algo", ALGOS, "ppo"))))


def main(argv: list[str] | None = None) -> dict:
    argv = sys.argv[1:] if argv is None else list(argv)
    a = parse_args(argv)
    env_cfg = task_config(a.task_variant)
    env = make_env(env_cfg)
    runs = []
    for seed in a.seeds:
        runs.append(run_seed(a, env, seed))
        r = runs[-1]
        f = " | ".join(f"{n} pairs {v['mean_mm']:.2f} mm (median {v['median_mm']:.2f}, "
                       f"{100 * v['success_rate']:.1f} % ≤ 3 mm)" for n, v in r["final"].items())
        print(f"seed {seed}: {r['wall_clock_s']:.0f} s, {r['env_steps']:,} env steps | {f}")
    res = {"algo": a.algo, "settings": a.settings, "task_variant": a.task_variant,
           "env": config_lib.to_dict(config_lib.TrainConfig(env=env_cfg))["env"],
           "brax_settings": brax_settings(a), "hidden": [a.hidden] * a.layers,
           "networks": networks(a),
           "sac_target_entropy": -0.5 * env.action_dim if a.algo == "sac" else None,
           "thresholds_mm": list(THRESHOLDS_MM), "heldout_seed": HELD_OUT_SEED,
           "hardware": hardware(), "runs": runs, "budget_s": a.budget_s,
           "command": "python -m experiments.baselines.run " + " ".join(argv)}
    return report(res, a.out)


if __name__ == "__main__":
    cli(main)
