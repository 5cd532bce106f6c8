"""Typed, frozen configuration: one source of defaults, presets by name.

Three dataclasses nest: :class:`EnvConfig` (the arm and the reaching task), :class:`AgentConfig`
(the BG–CB learner, paper Table 1) and :class:`TrainConfig` (vectorisation, budget, logging).
Float hyperparameters that a sweep may vary per agent are also gathered at run time into
:class:`bgcb_jax.agent.hparams.HParams` (a pytree), so ``jax.vmap`` can map over them.
:class:`RenderConfig` (video of evaluation episodes) stands apart: no run records it.

Configs are never edited after creation; derive variants with :func:`dataclasses.replace`.
"""

from __future__ import annotations

import dataclasses
import functools
import importlib.resources
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, Literal, get_args

import tyro

PROJECT_ROOT = Path(__file__).resolve().parent.parent
"""The source tree's root when the package runs from a checkout (an editable install too)."""
DEFAULT_MODEL = "assets/arm9.xml"
"""The bundled arm: ``assets/`` in the source tree, the package ``bgcb_jax.assets`` in a wheel."""


def _bundled(rel: Path) -> Path | None:
    """``assets/<name>`` inside the installed package ``bgcb_jax.assets``, if it is there."""
    if len(rel.parts) < 2 or rel.parts[0] != "assets":
        return None
    try:
        root = importlib.resources.files("bgcb_jax.assets")
    except ModuleNotFoundError:  # a source tree on sys.path: assets/ is no package there
        return None
    res = root.joinpath(*rel.parts[1:])
    return Path(str(res)) if res.is_file() else None


def hparam(default: float | bool, compiled_where_on: bool = False) -> Any:
    """A field that :class:`~bgcb_jax.agent.hparams.HParams` carries as a traced float at run
    time, so a sweep may give each agent its own (``jax.vmap`` over HParams); a bool is carried
    as 1.0 or 0.0. ``compiled_where_on``: a program compiles what the field switches only
    where the config's value is on (not 0), so an agent may turn it off but not on
    (:data:`HPARAM_COMPILED_WHERE_ON`)."""
    return field(default=default,
                 metadata={"hparam": True, "compiled_where_on": compiled_where_on})


def resolve_model_path(path: str) -> Path:
    """An absolute path as given; a relative one from the working directory if it exists
    there, else from the source tree's root, else (``assets/…``) from the installed package
    ``bgcb_jax.assets``. So configs and checkpoints that name the bundled ``assets/arm9.xml``
    stay valid from any directory, in a checkout as in an installed wheel."""
    p = Path(path)
    if p.is_absolute() or p.exists():
        return p
    if (PROJECT_ROOT / p).exists():
        return PROJECT_ROOT / p
    return _bundled(p) or PROJECT_ROOT / p


@dataclass(frozen=True)
class EnvConfig:
    """The musculoskeletal arm and the reaching task (design.md §1–§2)."""

    model_path: str = DEFAULT_MODEL
    """MJCF file of the arm. Any planar two-joint arm with muscles can be plugged in here.
    Relative paths are tried from the working directory, then from the source tree's root,
    then (``assets/…``) from the installed package ``bgcb_jax.assets``."""
    shoulder_joint: str = "shoulder"
    """Name of the proximal hinge joint in the MJCF."""
    elbow_joint: str = "elbow"
    """Name of the distal hinge joint in the MJCF."""
    wrist_site: str = "wrist"
    """Name of the end-effector site whose position is x."""
    axis_tolerance_deg: float = 5.0
    """Largest angle, degrees, between the two hinge axes (world frame, reference posture
    ``qpos0``) for the arm to count as planar. Their mean is the normal n of the plane of
    motion; axes not exactly parallel make the wrist follow MuJoCo's two-hinge chain,
    projected into the plane (docs/arms.md)."""
    center: tuple[float, float] | None = (0.177, 0.461)
    """Centre P0 of the task circle O, metres, in the plane's 2-D coordinates (p·u, p·v): v up
    against gravity, u = v × n (arm9: x forward, y up). None: computed, the centre of the
    largest circle in the arm's reachable, holdable workspace (docs/arms.md)."""
    radius: float | None = 0.14
    """Radius r of the task circle O, metres. None: computed, the largest circle around
    `center` (or anywhere, when `center` is None too) inside the arm's reachable, holdable
    workspace."""
    elbow_branch: Literal["auto", "positive", "negative"] = "auto"
    """Start posture: which of the two inverse-kinematics solutions an episode starts in at
    its start point. positive: forearm counter-clockwise of the upper arm in the plane (arm9's
    flexed elbow); negative: clockwise; auto: the side most of the elbow's range bends to."""
    episode_steps: int = 500
    """Steps per episode (1 ms each); the episode ends by time limit only (a truncation)."""
    threshold: float = 0.003
    """Success distance δ of eq 34, metres."""
    w_distance: float = 10.0
    """Weight of ‖x* − x‖ in the reward (eq 33)."""
    w_velocity: float = 1.0
    """Weight of the wrist speed ‖v‖ in the reward (eq 33)."""
    w_energy: float = 0.01
    """Weight of the muscle energy ‖u‖² in the reward (eq 33)."""
    bonus: float = hparam(1000.0)
    """Reward added per step inside the threshold (−ζ of eq 34). The `cpu` and `gpu` presets
    use 10 (a departure from the paper, measured in docs/results.md §3)."""
    obs_scaling: bool = False
    """Departure from the paper: feed the network scaled observations (positions relative to
    the circle over its radius, x* − x ×30, velocities ÷10). Off in the `paper` preset."""
    solver_iterations: int = 1
    """Constraint-solver iterations; only joint limits constrain the arm, so 1 suffices."""
    obs_activations: bool = False
    """Departure from the paper: append the muscles' activations (MuJoCo's ``act``, one per
    muscle, in [0, 1]) to s_t. They are state of the arm's dynamics that s_t otherwise lacks
    (design.md §17). Off = the paper's 11 numbers; on in the `cpu` and `gpu` presets."""
    graded_bonus: float = hparam(0.0)
    """Departure from the paper: extra reward per step inside the threshold δ, graded from
    this value at the target down to 0 at δ: graded_bonus·(1 − ‖x* − x‖/δ), so a wrist nearer
    the centre earns more (design.md §17). 0 = the paper's flat bonus only; 10 in the `cpu`
    and `gpu` presets."""


NoiseReading = Literal["std", "variance", "uniform"]
"""How the robustness protocol reads x in the paper's labels N(0, x) (design.md §11): ``std``
N(0, x²), ``variance`` N(0, x), ``uniform`` U(−x, x)."""
BurstWindow = Literal["random", "fixed"]
"""Where the burst lies (design.md §11): ``random`` 10–100 steps long at a random time,
``fixed`` from step 10 to step 100 of every episode."""
CerebellumStep = Literal["sgd", "adam"]
"""The readings of :attr:`AgentConfig.cerebellum_step` (a ``Literal``, so ``--help`` lists
them)."""
CEREBELLUM_STEPS = get_args(CerebellumStep)
EntropyMax = Literal["uniform", "squashed"]
"""The readings of :attr:`AgentConfig.entropy_max`."""
ENTROPY_MAXES = get_args(EntropyMax)
"""Allowed values of :attr:`AgentConfig.entropy_max`."""
LogStdBound = Literal["clip", "soft"]
"""The readings of :attr:`AgentConfig.log_std_bound`."""
LOG_STD_BOUNDS = get_args(LogStdBound)
"""Allowed values of :attr:`AgentConfig.log_std_bound`."""
DaerScoring = Literal["update", "iteration"]
"""The readings of :attr:`AgentConfig.daer_scoring`."""
DAER_SCORINGS = get_args(DaerScoring)
"""Allowed values of :attr:`AgentConfig.daer_scoring`."""


@dataclass(frozen=True)
class AgentConfig:
    """The basal-ganglia / cerebellum learner (design.md §3–§6, paper Table 1)."""

    hidden: int = 256
    """Units per layer (N_h), for every nucleus."""
    lr_critic: float = hparam(3e-4)
    """Adam learning rate λ_Q of the critics (eq 6)."""
    lr_actor: float = hparam(3e-4)
    """Adam learning rate λ_π of the actor (eq 13)."""
    lambda_nu: float = hparam(3e-4)
    """Step size λ_ν of the cerebellar correction of the feature layers (eqs 15–16); the
    direction it scales is set by `cerebellum_step`."""
    cerebellum_step: CerebellumStep = "sgd"
    """Reading of the cerebellar correction ψ ← ψ − λ_ν·d (eq 15), g = ∇_ψ μ_ω(ν_ψ(s)):
    "sgd", d = g (eq 15 as written); "adam", d = m̂/(√v̂ + ε), Adam's normalisation with its own
    moments of g carried across updates (Table 1 lists λ_ν among the Adam learning rates).
    Either step is a differentiable function of ω, as eq 18 needs."""
    cerebellum_max_step: float = hparam(0.0, compiled_where_on=True)
    """Departure from the paper: the largest global norm ‖λ_ν·d‖ of one cerebellar step on ψ
    (eq 15); a longer step is scaled down to it (``optax.clip_by_global_norm``). 0: unbounded,
    as eq 15 is written, and a program whose config has 0 compiles no bound (a sweep may still
    give an agent its own value only where the config's is above 0)."""
    lr_cerebellum: float = hparam(3e-4)
    """Adam learning rate λ_μ of the cerebellum (eq 18)."""
    lr_alpha: float = hparam(3e-4)
    """Adam learning rate λ_α of log α (eq 23)."""
    gamma: float = hparam(0.99)
    """Discount factor γ."""
    tau: float = hparam(0.005)
    """Polyak coefficient τ of the target critics, applied every update (n_u = 1)."""
    init_log_alpha: float = 0.0
    """Initial log temperature (α = 1)."""
    rho_init: float = hparam(0.01)
    """Initial dopamine proportion ρ."""
    iota: float = 1.001
    """Multiplicative increase ι of ρ (eq 27)."""
    xi: float = 0.01
    """Entropy threshold ξ: ρ grows when |H*(ρ) − H(π)| ≤ ξ."""
    kappa: int = 2000
    """ρ grows at least once every κ updates."""
    adaptive_entropy: bool = True
    """Dopamine-modulated target entropy (§3.3). Off: fixed target `target_entropy`."""
    entropy_max: EntropyMax = "uniform"
    """Reading of H*_max, the target entropy at ρ = 0 (eqs 24–26): "uniform", |A| ln 2, the
    uniform policy on [−1, 1]^|A| as the paper writes it; "squashed", the largest entropy the
    tanh-squashed Gaussian policy can reach, |A| × 0.6836 (``agent.entropy``)."""
    log_std_bound: LogStdBound = "clip"
    """How the actor's log σ head is held in [−20, 2] (the paper gives no bound): "clip", a
    hard clip as in SAC, which passes no gradient past the bound; "soft", 2 − softplus(2 − x)
    then −20 + softplus(· + 20), smooth, the identity well inside, its gradient never zero."""
    target_entropy: float = -9.0
    """Fixed target entropy used when `adaptive_entropy` is off (SAC baseline: −|A|)."""
    buffer_size: int = 1_000_000
    """Replay capacity n_D (transitions)."""
    recent_size: int = 100_000
    """Cap n_r of the recent set B_r."""
    sampling_ratio: float = 3.0
    """Γ: the share of the minibatch from the optimal set is ρ/Γ."""
    daer_scoring: DaerScoring = "update"
    """When DAER scores its optimal set B_o (the newest 2m rows ranked by |δ|, eqs 29–30):
    "update", before every update, as the paper (n_g = 1) has it; "iteration", a departure,
    once an iteration under the agent before its first update, the one B_o serving all n_g
    minibatches (no transition enters D between them, so only the agent that ranked them is
    up to n_g − 1 updates old). The same minibatches at n_g = 1."""
    batch_size: int = 256
    """Minibatch size m."""
    use_daer: bool = hparam(True, compiled_where_on=True)
    """Dopaminergic experience replay (§3.4). Off: uniform replay over D (ablation). A sweep may
    turn it off per agent (``use_daer=0``); a program whose config has it off compiles no DAER
    at all."""
    use_cerebellum: bool = True
    """Cerebellar correction of the actor's feature layers (eqs 14–18). Off: ablation."""
    critic_layernorm: bool = False
    """Departure from the paper: LayerNorm after each critic hidden layer."""
    actor_ema: float = hparam(0.0)
    """Departure from the paper: Polyak rate r of a copy of the actor, r·copy + (1 − r)·φ after
    every update, which evaluation and published policies use (0 = the actor itself)."""
    n_step: int = 1
    """Departure from the paper: n-step TD targets, ŷ = Σ_{k<n} γ^k r_{t+k} + γ^n(1 − done)
    V(s_{t+n}), the window cut at episode ends (a time limit bootstraps from the state it
    reached, as the one-step target does). The transitions are built as they are written to
    the replay, so DAER ranks and samples whole n-step transitions (design.md §12; 1 = the
    paper's one-step target)."""


def _marked(cls) -> tuple[str, ...]:
    return tuple(f.name for f in dataclasses.fields(cls) if f.metadata.get("hparam"))


HPARAM_AGENT_FIELDS = _marked(AgentConfig)
"""The :class:`AgentConfig` fields marked with :func:`hparam`, in declaration order."""
HPARAM_ENV_FIELDS = _marked(EnvConfig)
"""The :class:`EnvConfig` fields marked with :func:`hparam`, in declaration order."""
HPARAM_FIELDS = HPARAM_AGENT_FIELDS + HPARAM_ENV_FIELDS
"""Every field :class:`~bgcb_jax.agent.hparams.HParams` carries, in its pytree order."""
HPARAM_COMPILED_WHERE_ON = tuple(f.name for f in dataclasses.fields(AgentConfig)
                                 if f.metadata.get("compiled_where_on"))
"""The :class:`AgentConfig` hparams whose program is compiled only where the config's value is
on (``use_daer``, ``cerebellum_max_step``): a sweep's variant may set 0, not a value the
config's program leaves out."""


@dataclass(frozen=True)
class TrainConfig:
    """Vectorised training (design.md §7): N environments, n_g updates per iteration."""

    env: EnvConfig = field(default_factory=EnvConfig)
    agent: AgentConfig = field(default_factory=AgentConfig)
    num_envs: int = 16
    """N: environments stepped together each learner iteration."""
    updates_per_iter: int = 1
    """n_g: gradient updates after each batched environment step."""
    learning_starts: int = 5_000
    """Transitions collected with uniform random actions before the first update."""
    total_env_steps: int = 300_000
    """Training budget in environment steps (1 ms physics steps, all environments together)."""
    iters_per_chunk: int = 500
    """Learner iterations per jit-compiled chunk; Python logs and checkpoints between chunks."""
    checkpoint_every: int = 20
    """Write a checkpoint every this many chunks (and always at the end)."""
    keep_checkpoints: int = 5
    """How many of the newest checkpoints the run directory keeps (older ones are deleted
    when a new one is written): enough to score the last few and see the chunk-to-chunk swing
    (``python -m bgcb_jax.eval --checkpoint RUN/checkpoints/STEP``)."""
    eval_pairs: int = 32
    """(start, target) pairs evaluated deterministically after each chunk for the log."""
    select_pairs: int = 0
    """Validation pairs scoring each kept checkpoint; the best so far is kept beside the newest
    as ``RUN/best.msgpack`` (``bgcb_jax.training.selection``). 0: no selection."""
    seed: int = 0
    """PRNG seed of the whole run."""
    preset: Annotated[str, tyro.conf.Suppress] = "cpu"
    """Name of the preset this config came from (recorded in config.json). Not an option: a
    command line chooses the preset itself, as its first argument (``bgcb_jax.cli``)."""

    @property
    def env_steps_per_iter(self) -> int:
        """Physics steps one learner iteration makes: one for each of the N environments."""
        return self.num_envs

    @property
    def num_iterations(self) -> int:
        return max(1, self.total_env_steps // self.env_steps_per_iter)


@dataclass(frozen=True)
class RenderConfig:
    """Video of evaluation episodes (``bgcb_jax.env.render``, ``python -m bgcb_jax.eval
    --video``). Not part of a run's config: it changes no number, only the pictures."""

    width: int = 320
    """Frame width in pixels (even: the mp4 encoder's yuv420p needs even sizes)."""
    height: int = 240
    """Frame height in pixels (even)."""
    frame_ms: int = 10
    """Simulated milliseconds between two frames (the 1 ms steps are subsampled)."""
    fps: int = 25
    """Frames per second of the video (10 ms frames at 25 fps: a quarter of real speed)."""
    hold_frames: int = 12
    """Frames the last pose of each episode is held, so its final error can be read."""
    shadows: bool = False
    """MuJoCo's shadow pass: 2.5–4× the software-rendering time (docs/video.md) for a planar
    arm lit from the camera's side, where the shadows add little."""
    trail: bool = True
    """Draw the wrist path of the episode so far."""


def validate_render(r: RenderConfig) -> RenderConfig:
    """Check a :class:`RenderConfig`; raises :class:`ConfigError` naming the field."""
    for name in ("width", "height"):
        v = getattr(r, name)
        _require(isinstance(v, int) and 16 <= v <= 4096 and v % 2 == 0, f"render.{name}", v,
                 "an even integer in 16..4096")
    _require(r.frame_ms >= 1, "render.frame_ms", r.frame_ms, "an integer ≥ 1")
    _require(1 <= r.fps <= 240, "render.fps", r.fps, "an integer in 1..240")
    _require(r.hold_frames >= 0, "render.hold_frames", r.hold_frames, "an integer ≥ 0")
    return r


# ----------------------------------------------------------------------------- presets

def _paper() -> TrainConfig:
    return TrainConfig(
        num_envs=1,
        updates_per_iter=1,
        learning_starts=10_000,
        total_env_steps=1_000_000,
        iters_per_chunk=2_000,
        # eq 15 as printed (the plain step): the Adam reading collapses the policy's entropy
        # (results.md §6, "Why the Adam reading diverges").
        agent=AgentConfig(cerebellum_step="sgd"),
        preset="paper",
    )


# Departures from the paper in `cpu` and `gpu` (design.md §10); the current evidence is in
# docs/results.md §2–3, how each value was chosen, with its numbers, in docs/history.md:
# - observation scaling, critic LayerNorm: history.md §2, "How the presets were found", and
#   history.md §3, "The component runs";
# - κ = 10 (ρ reaches 1 in ≈ 46 k updates instead of ≈ 9 M): history.md §2, "How the presets
#   were found";
# - bonus 10 instead of 1000, learning rates 1e-3: history.md §3, "The component runs";
# - 3-step returns in `cpu` only: history.md §2, "The presets before the activations and the
#   graded bonus";
# - the muscles' activations in s_t and a bonus graded inside 3 mm: history.md §2, "The presets
#   before the actor average";
# - the evaluated actor an average of the learner's (actor_ema 0.999, `cpu` only; at the `gpu`
#   budget it did not help): results.md §3, "Five seeds of each component and lever".
_FAST_ENV = EnvConfig(obs_scaling=True, bonus=10.0, obs_activations=True, graded_bonus=10.0)


def _cpu() -> TrainConfig:
    # 2.4 M env steps: ≈ 30 minutes on 2 idle CPU cores (§4, "Against DDPG, PPO and SAC").
    return TrainConfig(
        num_envs=16,
        updates_per_iter=2,
        learning_starts=5_000,
        total_env_steps=2_400_000,
        iters_per_chunk=1_000,
        eval_pairs=32,
        env=_FAST_ENV,
        agent=AgentConfig(hidden=64, critic_layernorm=True, kappa=10, lr_critic=1e-3,
                          lr_actor=1e-3, n_step=3, actor_ema=0.999),
        preset="cpu",
    )


def _gpu() -> TrainConfig:
    # The cpu preset's small agent with a larger budget, one-step targets and the actor itself
    # evaluated (3-step returns and the actor average are not yet measured at this budget);
    # why small rather than wide: results.md §1, "Sweeps: many agents in one program".
    cpu = _cpu()
    return dataclasses.replace(cpu, total_env_steps=4_000_000, iters_per_chunk=2_000,
                               checkpoint_every=5, preset="gpu",
                               agent=dataclasses.replace(cpu.agent, n_step=1, actor_ema=0.0))


def _wide() -> TrainConfig:
    # The gpu preset's task and departures at the scale of one GPU: N = 1024 environments,
    # 256-unit nuclei, eight updates of 2048 samples a step (16 samples a stored transition) and
    # the cpu preset's 3-step returns; 16 chunks of 1 M environment steps, so that evaluations
    # come every few seconds of a GPU. Where four updates of 8192 with one-step targets first
    # held 99 % of the held-out pairs at chunks 24 and 22, this did at chunk 4–8 on three seeds of
    # four (results.md §4, "The wide agent on one GPU"; each change's own share: history.md §4).
    # The fourth diverged in chunk 5, its feature layers' weights grown to 10^9, which only the
    # cerebellar step, unnormalised and on ψ alone, can do in a chunk (Adam moves a weight by
    # about λ an update), so the step is bounded. A bound of 0.1 (above the 5e-4 the step takes
    # early in training, below the ≈ 0.37 of an Adam step on every ψ weight at λ_π = 1e-3) still
    # let 3 runs of 24 diverge; at 0.001 it shortens most steps from the third chunk, and no seed
    # of six diverged or missed the target (history.md §4, "The levers at the wide preset's scale"
    # and "The cerebellar bound at 0.001, each seed alone on one H200").
    gpu = _gpu()
    return dataclasses.replace(gpu, num_envs=1024, updates_per_iter=8,
                               total_env_steps=16_384_000, iters_per_chunk=1_000,
                               checkpoint_every=2, preset="wide",
                               agent=dataclasses.replace(gpu.agent, hidden=256,
                                                         batch_size=2048, n_step=3,
                                                         cerebellum_max_step=0.001))


PRESETS = {"paper": _paper, "cpu": _cpu, "gpu": _gpu, "wide": _wide}


def preset(name: str) -> TrainConfig:
    """A named preset; raises :class:`ConfigError` naming the allowed presets."""
    if name not in PRESETS:
        raise ConfigError(f"preset: unknown value {name!r}; allowed: {sorted(PRESETS)}")
    return PRESETS[name]()


# ----------------------------------------------------------------------------- (de)serialise

class ConfigError(ValueError):
    """A configuration value is outside what is allowed (field, value and the rule)."""


def to_dict(cfg: TrainConfig) -> dict[str, Any]:
    return dataclasses.asdict(cfg)


def diff_from_preset(cfg: dict[str, Any]) -> dict[str, Any]:
    """The fields of a saved config (:func:`to_dict`, a run's ``config.json``) that differ from
    its preset's, as dotted names (``agent.rho_init``); a tuple field saved as a list equals
    its tuple."""
    def walk(a: dict, b: dict, prefix: str = "") -> dict:
        out = {}
        for k, v in a.items():
            if isinstance(v, dict):
                out |= walk(v, b.get(k, {}), f"{prefix}{k}.")
            elif b.get(k) != v and not (isinstance(v, list) and tuple(v) == b.get(k)):
                out[prefix + k] = v
        return out

    return walk(cfg, to_dict(preset(cfg["preset"])))


_ANY = object()
"""In :data:`REMOVED`: a field that only configured a removed option, dropped whatever it holds."""

REMOVED: dict[str, dict[str, Any]] = {
    "env": {"action_repeat": 1, "failure_sampling": 0.0, "failure_memory": _ANY,
            "obs_time": False, "deadline_terminal": False, "reward_scale": 1.0},
    "agent": {"critic_atoms": 0, "critic_v_min": _ANY, "critic_v_max": _ANY, "obs_norm": False,
              "max_grad_norm": 0.0, "lr_decay_final": 1.0, "explore_scale_min": 1.0,
              "burst_sigma": 0.0},
}
"""Options that were measured, not kept and then removed (docs/results.md, "Tried, measured,
dropped", names the last commit that has each), by section, with the value that turned each
off. Configs saved before the removal (run directories, published policies) still carry
them; :func:`from_dict` drops them where they are off."""


def _drop_removed(section: str, d: dict[str, Any]) -> dict[str, Any]:
    """``d`` without the removed fields of ``section``; raises :class:`ConfigError` if one of
    them is on (this code no longer has what it configured)."""
    removed = REMOVED.get(section, {})
    for name, off in removed.items():
        if name in d and off is not _ANY and d[name] != off:
            where = f"{section}.{name}" if section else name
            raise ConfigError(f"{where}: got {d[name]!r}; this option was removed (docs/"
                              f"results.md, \"Tried, measured, dropped\"); allowed: {off!r}")
    return {k: v for k, v in d.items() if k not in removed}


def from_dict(d: dict[str, Any]) -> TrainConfig:
    """The config that :func:`to_dict` wrote; fields of removed options (:data:`REMOVED`) are
    dropped where they hold their off value, refused where they do not."""
    d = _drop_removed("", dict(d))
    env_d = _drop_removed("env", dict(d.pop("env", {})))
    if env_d.get("center") is not None:
        env_d["center"] = tuple(env_d["center"])
    agent = AgentConfig(**_drop_removed("agent", dict(d.pop("agent", {}))))
    return TrainConfig(env=EnvConfig(**env_d), agent=agent, **d)


def save(cfg: TrainConfig, path: str | Path) -> None:
    Path(path).write_text(json.dumps(to_dict(cfg), indent=2, sort_keys=True))


def load(path: str | Path) -> TrainConfig:
    return from_dict(json.loads(Path(path).read_text()))


# ----------------------------------------------------------------------------- validation

def _require(ok: bool, field_name: str, value: Any, allowed: str) -> None:
    if not ok:
        raise ConfigError(f"{field_name}: got {value!r}; allowed: {allowed}")


def validate(cfg: TrainConfig) -> TrainConfig:
    """Check every field a user can set, before anything is compiled or allocated.

    Raises :class:`ConfigError` naming the field, the value and what is allowed. The model
    file itself (existence, MJCF, joint and site names, hinge axes, the task circle's reach
    and holdability) is checked by ``env.arm.check_arm``. A config that passed is remembered
    (configs are frozen), so the command line's check and the start-up's are one check.
    """
    try:
        hash(cfg)
    except TypeError:  # a mutable field value given from Python: checked, not remembered
        return _check(cfg)
    return _remembered(cfg)


@functools.lru_cache(maxsize=64)
def _remembered(cfg: TrainConfig) -> TrainConfig:
    return _check(cfg)


def _check(cfg: TrainConfig) -> TrainConfig:
    a, e = cfg.agent, cfg.env
    for name in ("lr_critic", "lr_actor", "lr_cerebellum", "lr_alpha"):
        v = getattr(a, name)
        _require(isinstance(v, (int, float)) and v > 0, f"agent.{name}", v, "a number > 0")
    _require(a.lambda_nu >= 0, "agent.lambda_nu", a.lambda_nu, "a number ≥ 0")
    _require(isinstance(a.cerebellum_max_step, (int, float))
             and 0 <= a.cerebellum_max_step < math.inf, "agent.cerebellum_max_step",
             a.cerebellum_max_step, "a finite number ≥ 0 (0: no bound)")
    _require(a.cerebellum_step in CEREBELLUM_STEPS, "agent.cerebellum_step", a.cerebellum_step,
             " | ".join(CEREBELLUM_STEPS))
    _require(a.entropy_max in ENTROPY_MAXES, "agent.entropy_max", a.entropy_max,
             " | ".join(ENTROPY_MAXES))
    _require(a.log_std_bound in LOG_STD_BOUNDS, "agent.log_std_bound", a.log_std_bound,
             " | ".join(LOG_STD_BOUNDS))
    _require(a.daer_scoring in DAER_SCORINGS, "agent.daer_scoring", a.daer_scoring,
             " | ".join(DAER_SCORINGS))
    _require(0 < a.gamma < 1, "agent.gamma", a.gamma, "0 < gamma < 1")
    _require(0 < a.tau <= 1, "agent.tau", a.tau, "0 < tau ≤ 1")
    _require(a.hidden >= 1, "agent.hidden", a.hidden, "an integer ≥ 1")
    _require(a.batch_size >= 1, "agent.batch_size", a.batch_size, "an integer ≥ 1")
    _require(a.buffer_size >= a.batch_size, "agent.batch_size", a.batch_size,
             f"at most agent.buffer_size = {a.buffer_size}")
    _require(2 * a.batch_size <= a.buffer_size or not a.use_daer, "agent.buffer_size",
             a.buffer_size, f"at least 2·batch_size = {2 * a.batch_size} with DAER")
    _require(a.recent_size >= 1, "agent.recent_size", a.recent_size, "an integer ≥ 1")
    _require(0 < a.rho_init <= 1, "agent.rho_init", a.rho_init, "0 < rho_init ≤ 1")
    _require(a.iota >= 1, "agent.iota", a.iota, "a number ≥ 1")
    _require(a.kappa >= 1, "agent.kappa", a.kappa, "an integer ≥ 1")
    _require(a.sampling_ratio >= 1, "agent.sampling_ratio", a.sampling_ratio, "a number ≥ 1")
    _require(0 <= a.actor_ema < 1, "agent.actor_ema", a.actor_ema, "0 ≤ actor_ema < 1 (0 = off)")
    _require(isinstance(a.n_step, int) and not isinstance(a.n_step, bool) and a.n_step >= 1,
             "agent.n_step", a.n_step, "an integer ≥ 1 (1 = one-step targets)")
    _require(cfg.num_envs >= 1, "num_envs", cfg.num_envs, "an integer ≥ 1")
    _require(a.n_step * cfg.num_envs <= a.buffer_size, "agent.n_step", a.n_step,
             f"at most agent.buffer_size / num_envs = {a.buffer_size // max(cfg.num_envs, 1)}")
    _require(cfg.updates_per_iter >= 1, "updates_per_iter", cfg.updates_per_iter,
             "an integer ≥ 1")
    _require(cfg.learning_starts >= 0, "learning_starts", cfg.learning_starts, "≥ 0")
    _require(cfg.total_env_steps >= cfg.env_steps_per_iter, "total_env_steps",
             cfg.total_env_steps, f"at least num_envs = {cfg.env_steps_per_iter}")
    _require(cfg.iters_per_chunk >= 1, "iters_per_chunk", cfg.iters_per_chunk, "≥ 1")
    _require(cfg.checkpoint_every >= 1, "checkpoint_every", cfg.checkpoint_every, "≥ 1")
    _require(cfg.keep_checkpoints >= 1, "keep_checkpoints", cfg.keep_checkpoints, "≥ 1")
    _require(cfg.eval_pairs >= 0, "eval_pairs", cfg.eval_pairs, "≥ 0")
    _require(cfg.select_pairs >= 0, "select_pairs", cfg.select_pairs, "≥ 0")
    _require(e.episode_steps >= 1, "env.episode_steps", e.episode_steps, "≥ 1")
    _require(e.graded_bonus >= 0, "env.graded_bonus", e.graded_bonus, "a number ≥ 0")
    _require(e.radius is None or (isinstance(e.radius, (int, float)) and e.radius > 0),
             "env.radius", e.radius, "a number > 0, or None (computed from the arm's reach)")
    _require(e.threshold > 0, "env.threshold", e.threshold, "a number > 0")
    _require(e.solver_iterations >= 1, "env.solver_iterations", e.solver_iterations, "≥ 1")
    _require(e.center is None or len(e.center) == 2, "env.center", e.center,
             "two numbers (x, y), or None (computed from the arm's reach)")
    _require(e.elbow_branch in ("auto", "positive", "negative"), "env.elbow_branch",
             e.elbow_branch, "'auto', 'positive' or 'negative'")
    _require(isinstance(e.axis_tolerance_deg, (int, float)) and 0 <= e.axis_tolerance_deg <= 30,
             "env.axis_tolerance_deg", e.axis_tolerance_deg, "0 ≤ degrees ≤ 30")
    _require(cfg.preset in PRESETS, "preset", cfg.preset, str(sorted(PRESETS)))
    return cfg
