"""The learner: one iteration = step N environments, insert N transitions, n_g updates.

Iterations run under ``jax.lax.scan`` in chunks; Python runs only between chunks (logging,
checkpoints). :func:`make_train` returns a pure ``train(key, hparams=None)`` that
``jax.jit`` and ``jax.vmap`` (over seeds and float hyperparameters) accept.

Data parallelism: given a ``mesh`` (``bgcb_jax.training.sharding``), the state keeps the layout of
:func:`~bgcb_jax.training.sharding.state_shardings` through every iteration (environments and replay
split over the devices, the rest replicated) and every minibatch is split on its sample axis,
so XLA's partitioner spreads the per-sample work and all-reduces (averages) the gradients of
the replicated parameters. Without a mesh (the default) no constraint is placed.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import jax
import jax.numpy as jnp
from jax.sharding import Mesh

from bgcb_jax.agent import nstep, replay
from bgcb_jax.agent import update as agent_lib
from bgcb_jax.agent.hparams import HParams
from bgcb_jax.agent.losses import draw_noise, sample_action
from bgcb_jax.config import TrainConfig
from bgcb_jax.env import Env, make_env, observe_batch, reset_batch, step_batch
from bgcb_jax.training import sharding as sharding_lib
from bgcb_jax.training.evaluation import eval_pairs, evaluate
from bgcb_jax.training.state import TrainState


def init_state(cfg: TrainConfig, env: Env, key: jnp.ndarray,
               hp: HParams | None = None) -> TrainState:
    """A fresh train state; keys split by name so each piece has its own stream.

    The N environments start at staggered times within their first episode (environment i
    at step ⌊i·T/N⌋), so episodes end spread over the iterations instead of all at once: in
    lockstep, every minibatch of DAER's recent set would come from one phase of the episode.
    """
    hp = HParams.from_config(cfg.agent, cfg.env) if hp is None else hp
    key, k_agent, k_env = jax.random.split(key, 3)
    i32 = lambda: jnp.zeros((), jnp.int32)  # noqa: E731
    env_state = reset_batch(env, k_env, cfg.num_envs)
    t0 = (jnp.arange(cfg.num_envs) * env.cfg.episode_steps) // cfg.num_envs
    agent = agent_lib.init_agent(k_agent, cfg.agent, env.obs_dim, env.action_dim)
    n = cfg.agent.n_step
    return TrainState(
        agent=agent.replace(rho=jnp.asarray(hp.rho_init, jnp.float32)),
        buffer=replay.init(cfg.agent.buffer_size, env.obs_dim, env.action_dim,
                           discount=n > 1),
        env_state=env_state.replace(t=t0.astype(jnp.int32)),
        key=key,
        hparams=hp,
        iteration=i32(),
        inserted=i32(),
        diverged_resets=i32(),
        episodes=i32(),
        nstep=nstep.init(n, cfg.num_envs, env.obs_dim, env.action_dim) if n > 1 else None,
    )


def _score_optimal(cfg: TrainConfig, buf: replay.ReplayBuffer, agent, hp, key,
                   mesh: Mesh | None = None) -> tuple[jnp.ndarray, jnp.ndarray]:
    """DAER's B_o (eqs 29–30) under ``agent``: the newest 2m rows scored by |δ| (data-parallel
    over the devices of ``mesh``, if any), as :func:`replay.optimal_rows` returns it."""
    a = cfg.agent

    def td_fn(batch):
        return agent_lib.td_abs(agent, sharding_lib.constrain_batch(batch, mesh), key, hp,
                                a.log_std_bound)

    return replay.optimal_rows(buf, a.batch_size, td_fn)


def _update_keys(key) -> tuple[jnp.ndarray, jnp.ndarray]:
    """(minibatch key, update key) of one of an iteration's updates."""
    k_batch, k_update = jax.random.split(key)
    return k_batch, k_update


def _daer_keys(k_batch) -> tuple[jnp.ndarray, jnp.ndarray]:
    """(draw key, TD key) of a DAER minibatch from its minibatch key: the draws from B_r and
    B_o, and the scoring of B_o's candidates."""
    k_sample, k_td = jax.random.split(k_batch)
    return k_sample, k_td


def _sample_batch(cfg: TrainConfig, buf: replay.ReplayBuffer, agent, hp, key,
                  mesh: Mesh | None = None, optimal=None) -> replay.Transition:
    """A minibatch (split over the devices of ``mesh``, if any): by DAER where both the config
    and the agent's ``hp.use_daer`` have it on, else uniform over D. B_o is scored here under
    ``agent`` unless ``optimal`` gives it (:func:`_score_optimal`'s, scored once for several
    minibatches)."""
    a = cfg.agent

    def uniform(key):
        return replay.sample_uniform(buf, key, a.batch_size)

    def daer(key):
        k_sample, k_td = _daer_keys(key)
        bo = _score_optimal(cfg, buf, agent, hp, k_td, mesh) if optimal is None else optimal
        idx, _ = replay.draw_daer(buf, k_sample, a.batch_size, agent.rho, a.recent_size,
                                  a.sampling_ratio, bo)
        return replay.gather(buf, idx)

    if not a.use_daer:
        batch = uniform(key)
    else:  # under a sweep's vmap both run and each agent keeps its own
        batch = jax.lax.cond(hp.use_daer > 0.5, daer, uniform, key)
    return sharding_lib.constrain_batch(batch, mesh)


def _optimal_once(cfg: TrainConfig, state: TrainState, buf, first_key, mesh: Mesh | None):
    """B_o for all n_g updates of an iteration (``daer_scoring = "iteration"``), scored under the
    agent before the first update with the TD key that update's own scoring would draw, so at
    n_g = 1 the minibatch is the per-update scoring's, bit for bit. None where each update
    scores its own."""
    a = cfg.agent
    if not (a.use_daer and a.daer_scoring == "iteration"):
        return None
    _, k_td = _daer_keys(_update_keys(first_key)[0])
    hp = state.hparams

    def skip():  # an agent of a sweep with DAER off draws uniformly and needs no B_o
        return (jnp.zeros((a.batch_size,), jnp.int32), jnp.ones((), jnp.int32))

    return jax.lax.cond(hp.use_daer > 0.5,
                        lambda: _score_optimal(cfg, buf, state.agent, hp, k_td, mesh), skip)


def _updates(cfg: TrainConfig, state: TrainState, buf, key, mesh: Mesh | None = None,
             unroll: bool = False):
    """n_g updates on minibatches from ``buf``: (agent state, mean metrics). ``unroll``: the
    scan over them unrolled (for a cost count that sees every update: XLA counts a loop's
    body once)."""
    keys = jax.random.split(key, cfg.updates_per_iter)
    optimal = _optimal_once(cfg, state, buf, keys[0], mesh)

    def one(agent, k):
        k_batch, k_update = _update_keys(k)
        batch = _sample_batch(cfg, buf, agent, state.hparams, k_batch, mesh, optimal)
        return agent_lib.update(agent, batch, k_update, state.hparams, cfg.agent)

    agent, metrics = jax.lax.scan(one, state.agent, keys, unroll=unroll)
    return agent, jax.tree.map(jnp.mean, metrics)


def _update_metrics_template() -> dict:
    """The metrics of :func:`_updates` before learning starts: every name of
    ``agent.update.METRIC_NAMES`` a float32 zero (each is the mean of a scalar over the
    iteration's updates), built without tracing the updates a second time."""
    return {k: jnp.zeros((), jnp.float32) for k in agent_lib.METRIC_NAMES}


def iteration(cfg: TrainConfig, env: Env, state: TrainState,
              mesh: Mesh | None = None) -> tuple[TrainState, dict]:
    """One learner iteration (design.md §7). Returns the new state and per-iteration metrics.

    With a ``mesh`` the new state is constrained to the layout of
    :func:`~bgcb_jax.training.sharding.state_shardings` and minibatches are split over the
    devices."""
    key, k_act, k_rand, k_upd = jax.random.split(state.key, 4)
    obs = observe_batch(env, state.env_state)
    warm = state.inserted >= cfg.learning_starts
    hp = state.hparams
    eps = draw_noise(k_act, obs, env.action_dim)
    policy_a, _ = sample_action(state.agent.actor_params, obs, eps, cfg.agent.log_std_bound)
    random_a = jax.random.uniform(k_rand, policy_a.shape, minval=-1.0, maxval=1.0)
    action = jnp.where(warm, policy_a, random_a)

    env_state, tr = step_batch(env, state.env_state, action, hp.bonus, hp.graded_bonus)
    one_step = replay.Transition(tr.obs, tr.action, tr.reward, tr.next_obs, tr.terminal)
    queue = state.nstep
    if queue is None:
        new, store = one_step, tr.valid
    else:  # n-step transitions whose window closed at this step (design.md §12)
        queue, new, store = nstep.push(queue, one_step, tr.valid, tr.done, hp.gamma)
    buf = replay.insert(state.buffer, new, store)
    inserted = state.inserted + jnp.sum(store).astype(jnp.int32)
    ready = (inserted >= cfg.learning_starts) & (buf.size >= cfg.agent.batch_size)

    agent, upd = jax.lax.cond(
        ready,
        lambda: _updates(cfg, state, buf, k_upd, mesh),
        lambda: (state.agent, _update_metrics_template()),
    )
    done = tr.done & tr.valid
    n_done = jnp.sum(done)
    n_diverged = jnp.sum(~tr.valid).astype(jnp.int32)
    metrics = {
        **upd,
        "learning": ready.astype(jnp.float32),
        "reward_mean": jnp.mean(jnp.where(tr.valid, tr.reward, 0.0)),
        "episodes": n_done.astype(jnp.float32),
        "final_error_sum": jnp.sum(jnp.where(done, tr.final_distance, 0.0)),
        "success_sum": jnp.sum(done & (tr.final_distance <= env.cfg.threshold)).astype(jnp.float32),
        "return_sum": jnp.sum(jnp.where(done, tr.ep_return, 0.0)),
        "diverged": n_diverged.astype(jnp.float32),
    }
    new_state = state.replace(
        agent=agent,
        buffer=buf,
        env_state=env_state,
        key=key,
        iteration=state.iteration + 1,
        inserted=inserted,
        diverged_resets=state.diverged_resets + n_diverged,
        episodes=state.episodes + n_done.astype(jnp.int32),
        nstep=queue,
    )
    if mesh is not None:
        new_state = sharding_lib.constrain(
            new_state, sharding_lib.state_shardings(new_state, mesh, cfg.num_envs))
    return new_state, metrics


def summarise_chunk(per_iter: dict) -> dict:
    """Reduce stacked per-iteration metrics to one scalar each for the log."""
    learn = per_iter["learning"]
    w = jnp.maximum(jnp.sum(learn), 1.0)
    skip = {"learning", "reward_mean", "episodes", "final_error_sum", "success_sum",
            "return_sum", "diverged"}
    out = {k: jnp.sum(v * learn) / w for k, v in per_iter.items() if k not in skip}
    eps = jnp.sum(per_iter["episodes"])
    n = jnp.maximum(eps, 1.0)
    out.update(
        reward_mean=jnp.mean(per_iter["reward_mean"]),
        train_episodes=eps,
        train_final_error_mm=1e3 * jnp.sum(per_iter["final_error_sum"]) / n,
        train_success_rate=jnp.sum(per_iter["success_sum"]) / n,
        episode_return=jnp.sum(per_iter["return_sum"]) / n,
        diverged=jnp.sum(per_iter["diverged"]),
        learning_fraction=jnp.mean(learn),
    )
    return out


def make_eval(cfg: TrainConfig, env: Env, pairs=None) -> Callable:
    """``eval(actor_params) -> metrics``: the deterministic policy on ``cfg.eval_pairs`` fixed
    pairs (the learning curves' accuracy), or on ``pairs`` = (starts, targets) when given."""
    starts, targets = eval_pairs(env, max(cfg.eval_pairs, 1)) if pairs is None else pairs

    def run_eval(actor_params) -> dict:
        e = evaluate(env, actor_params, starts, targets).final_error * 1e3
        return {"eval_error_mm": jnp.mean(e), "eval_median_mm": jnp.median(e),
                "eval_success_rate": jnp.mean(e <= env.cfg.threshold * 1e3)}

    return run_eval


def make_chunk(cfg: TrainConfig, env: Env, with_eval: bool = True,
               mesh: Mesh | None = None) -> Callable:
    """``chunk(state) -> (state, metrics)``: ``cfg.iters_per_chunk`` scanned iterations, then
    (``with_eval`` and ``cfg.eval_pairs`` > 0) the evaluation of :func:`make_eval`. ``mesh``:
    data parallelism as in :func:`iteration` (jit the chunk with
    ``in_shardings``/``out_shardings`` from :func:`~bgcb_jax.training.sharding.state_shardings`).

    On a CPU, compiling the evaluation inside the chunk costs far more than compiling it
    apart, so the runner passes ``with_eval=False`` and calls :func:`make_eval` itself.
    """
    run_eval = make_eval(cfg, env) if with_eval and cfg.eval_pairs else None

    def chunk(state: TrainState):
        state, per_iter = jax.lax.scan(lambda s, _: iteration(cfg, env, s, mesh), state, None,
                                       cfg.iters_per_chunk)
        m = summarise_chunk(per_iter)
        if run_eval is not None:
            m.update(run_eval(state.agent.policy))
        m.update(rho_state=state.agent.rho, alpha_state=jnp.exp(state.agent.log_alpha),
                 skipped_updates=state.agent.skipped_updates.astype(jnp.float32),
                 diverged_resets=state.diverged_resets.astype(jnp.float32))
        return state, m

    return chunk


def num_chunks(cfg: TrainConfig) -> int:
    return max(1, math.ceil(cfg.num_iterations / cfg.iters_per_chunk))


def make_train(cfg: TrainConfig, env: Env | None = None, mesh: Mesh | None = None,
               with_eval: bool = True) -> Callable:
    """``train(key, hparams=None) -> (final TrainState, metrics [num_chunks])``.

    A pure function of its inputs: jit it, or ``jax.vmap`` it over a batch of keys and a
    batched :class:`HParams` to train many agents in one program. The budget is rounded up to
    whole chunks of ``cfg.iters_per_chunk`` iterations. ``mesh``: data parallelism of one
    run over its devices (see :func:`iteration`). ``with_eval=False`` leaves the per-chunk
    evaluation out (much cheaper to compile on a CPU).
    """
    env = make_env(cfg.env) if env is None else env
    chunk = make_chunk(cfg, env, with_eval=with_eval, mesh=mesh)
    n = num_chunks(cfg)

    def train(key: jnp.ndarray, hparams: HParams | None = None):
        state = init_state(cfg, env, key, hparams)
        return jax.lax.scan(lambda s, _: chunk(s), state, None, n)

    return train
