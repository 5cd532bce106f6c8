"""DDPG (Lillicrap et al. 2016) in JAX on Brax's building blocks, for the paper's Table 2 baseline.

Brax has no DDPG. This one runs where Brax's PPO and SAC run: on the batched MJX task through
:mod:`bgcb_jax.env.brax_env`, on the accelerator, and :func:`train` is called as Brax's
``train`` is (same arguments where they apply, ``progress_fn(step, metrics)`` with Brax's metric
names, returns ``(make_policy, params, metrics)``). Its loop is that of
``brax.training.agents.sac.train``: a prefill of the replay with the initial (noisy) policy,
then epochs of ``[one batched environment step, grad_updates_per_step updates]`` scanned on the
device, Brax's ``Evaluator`` between epochs. Taken from Brax as they are: the networks
(``brax.training.networks``: MLPs, lecun-uniform initialisation), the replay
(``UniformSamplingQueue``), the acting (``acting.actor_step``, ``acting.Evaluator``), the
gradient step (``gradients.gradient_update_fn``), the running observation normaliser and the
``Transition`` type. New here: the deterministic actor and its exploration noise, the two
losses and the Polyak update of both target networks. One device (``jax.jit``; Brax SAC
``pmap``-s over devices).

- actor μ(s) = tanh(MLP(s)) ∈ [−1, 1]^|A|; exploration a = clip(μ(s) + σ ε, −1, 1), ε ~ N(0, I);
- one critic Q(s, a) = MLP([s, a]); target copies μ', Q' follow by Polyak τ after each update;
- a transition cut by the time limit (``truncation`` = 1, whose next observation is the next
  episode's first) is left out of the critic loss, as Brax SAC does; a termination
  (``discount`` = 1 − done = 0) is kept, without bootstrap.
"""

from __future__ import annotations

import functools
import time
from collections.abc import Callable, Sequence
from typing import Any

import flax
import jax
import jax.numpy as jnp
import optax
from brax import envs
from brax.training import acting, gradients, networks, replay_buffers, types
from brax.training.acme import running_statistics, specs
from flax import linen

Transition = types.Transition
Metrics = types.Metrics


@flax.struct.dataclass
class DDPGNetworks:
    """The deterministic actor (pre-tanh outputs) and the critic (one head)."""

    policy_network: networks.FeedForwardNetwork
    q_network: networks.FeedForwardNetwork


def make_ddpg_networks(
        observation_size: int, action_size: int,
        preprocess_observations_fn: types.PreprocessObservationFn =
        types.identity_observation_preprocessor,
        hidden_layer_sizes: Sequence[int] = (256, 256),
        activation: networks.ActivationFn = linen.relu) -> DDPGNetworks:
    """Brax's policy MLP (|A| outputs) and Q network (one critic), ReLU (Table 2: 2 × 256)."""
    policy = networks.make_policy_network(
        action_size, observation_size, preprocess_observations_fn=preprocess_observations_fn,
        hidden_layer_sizes=hidden_layer_sizes, activation=activation)
    q = networks.make_q_network(
        observation_size, action_size, preprocess_observations_fn=preprocess_observations_fn,
        hidden_layer_sizes=hidden_layer_sizes, activation=activation, n_critics=1)
    return DDPGNetworks(policy_network=policy, q_network=q)


def actor(net: DDPGNetworks, normalizer_params, policy_params, obs) -> jax.Array:
    """μ(s) = tanh(MLP(s)), the deterministic action in [−1, 1]."""
    return jnp.tanh(net.policy_network.apply(normalizer_params, policy_params, obs))


def critic(net: DDPGNetworks, normalizer_params, q_params, obs, action) -> jax.Array:
    """Q(s, a), one value per row."""
    return net.q_network.apply(normalizer_params, q_params, obs, action)[..., 0]


def make_inference_fn(net: DDPGNetworks, exploration_noise: float):
    """Brax's ``make_policy(params, deterministic)``: μ(s), or clip(μ(s) + σ ε, −1, 1)."""

    def make_policy(params: types.PolicyParams, deterministic: bool = False) -> types.Policy:
        def policy(obs, key):
            a = actor(net, *params, obs)
            if not deterministic:
                a = jnp.clip(a + exploration_noise * jax.random.normal(key, a.shape), -1, 1)
            return a, {}

        return policy

    return make_policy


def critic_loss(q_params, normalizer_params, target_q_params, target_policy_params,
                transitions: Transition, *, net: DDPGNetworks, discounting: float,
                reward_scaling: float = 1.0) -> jax.Array:
    """Mean over the batch of (Q(s, a) − y)², y = c r + γ (1 − d) Q'(s', μ'(s')) held fixed.

    ``transitions.discount`` is 1 − d (Brax's ``actor_step``); c = ``reward_scaling``. A row with
    ``extras["state_extras"]["truncation"]`` = 1 counts 0 (its s' begins the next episode), as
    in Brax SAC's critic loss; the mean is still over all rows."""
    next_q = critic(net, normalizer_params, target_q_params, transitions.next_observation,
                    actor(net, normalizer_params, target_policy_params,
                          transitions.next_observation))
    y = jax.lax.stop_gradient(transitions.reward * reward_scaling
                              + transitions.discount * discounting * next_q)
    q = critic(net, normalizer_params, q_params, transitions.observation, transitions.action)
    keep = 1.0 - transitions.extras["state_extras"]["truncation"]
    return jnp.mean(keep * jnp.square(q - y))


def actor_loss(policy_params, normalizer_params, q_params, transitions: Transition, *,
               net: DDPGNetworks) -> jax.Array:
    """−mean Q(s, μ(s)) over the batch (the gradient reaches the actor through μ only)."""
    obs = transitions.observation
    return -jnp.mean(critic(net, normalizer_params, q_params, obs,
                            actor(net, normalizer_params, policy_params, obs)))


def polyak(target, online, tau: float):
    """θ' ← (1 − τ) θ' + τ θ, leaf by leaf."""
    return jax.tree.map(lambda t, o: (1.0 - tau) * t + tau * o, target, online)


@flax.struct.dataclass
class TrainingState:
    """The learner's state (Brax SAC's, with a target actor and without α)."""

    policy_optimizer_state: optax.OptState
    policy_params: types.Params
    target_policy_params: types.Params
    q_optimizer_state: optax.OptState
    q_params: types.Params
    target_q_params: types.Params
    gradient_steps: types.UInt64
    env_steps: types.UInt64
    normalizer_params: running_statistics.RunningStatisticsState


def _init_training_state(key, obs_size: int, net: DDPGNetworks, policy_optimizer,
                         q_optimizer) -> TrainingState:
    key_policy, key_q = jax.random.split(key)
    policy_params = net.policy_network.init(key_policy)
    q_params = net.q_network.init(key_q)
    copy = functools.partial(jax.tree.map, jnp.copy)  # own buffers: the state is donated
    return TrainingState(
        policy_optimizer_state=policy_optimizer.init(policy_params),
        policy_params=policy_params, target_policy_params=copy(policy_params),
        q_optimizer_state=q_optimizer.init(q_params), q_params=q_params,
        target_q_params=copy(q_params), gradient_steps=types.UInt64(hi=0, lo=0),
        env_steps=types.UInt64(hi=0, lo=0),
        normalizer_params=running_statistics.init_state(
            specs.Array((obs_size,), jnp.dtype("float32"))))


def train(
        environment: envs.Env,
        num_timesteps: int,
        episode_length: int,
        wrap_env: bool = True,
        wrap_env_fn: Callable[..., Any] | None = None,
        action_repeat: int = 1,
        num_envs: int = 1,
        num_eval_envs: int = 128,
        learning_rate: float = 3e-4,
        discounting: float = 0.99,
        seed: int = 0,
        batch_size: int = 256,
        num_evals: int = 1,
        normalize_observations: bool = False,
        reward_scaling: float = 1.0,
        tau: float = 0.005,
        min_replay_size: int = 0,
        max_replay_size: int | None = None,
        grad_updates_per_step: int = 1,
        exploration_noise: float = 0.1,
        deterministic_eval: bool = True,
        network_factory: types.NetworkFactory[DDPGNetworks] = make_ddpg_networks,
        progress_fn: Callable[[int, Metrics], None] = lambda *args: None,
        eval_env: envs.Env | None = None,
):
    """DDPG training, as ``brax.training.agents.sac.train.train`` (same arguments, less
    domain randomisation, checkpoints and devices; plus ``exploration_noise``, σ of the
    Gaussian on the action). Adam at ``learning_rate`` for actor and critic.

    Returns ``(make_policy, (normalizer_params, policy_params), metrics)``, metrics those of the
    last evaluation."""
    if min_replay_size >= num_timesteps:
        raise ValueError("No training will happen because min_replay_size >= num_timesteps")
    if max_replay_size is None:
        max_replay_size = num_timesteps
    env_steps_per_actor_step = action_repeat * num_envs
    num_prefill_actor_steps = -(-min_replay_size // num_envs)
    num_prefill_env_steps = num_prefill_actor_steps * env_steps_per_actor_step
    num_evals_after_init = max(num_evals - 1, 1)
    num_training_steps_per_epoch = -(-(num_timesteps - num_prefill_env_steps)
                                     // (num_evals_after_init * env_steps_per_actor_step))

    wrap_for_training = wrap_env_fn or envs.training.wrap
    env = environment
    if wrap_env:
        env = wrap_for_training(env, episode_length=episode_length, action_repeat=action_repeat)
    obs_size, action_size = env.observation_size, env.action_size

    normalize_fn = running_statistics.normalize if normalize_observations else (
        lambda x, y: x)
    net = network_factory(observation_size=obs_size, action_size=action_size,
                          preprocess_observations_fn=normalize_fn)
    make_policy = make_inference_fn(net, exploration_noise)
    policy_optimizer = optax.adam(learning_rate=learning_rate)
    q_optimizer = optax.adam(learning_rate=learning_rate)

    dummy_obs, dummy_action = jnp.zeros((obs_size,)), jnp.zeros((action_size,))
    replay_buffer = replay_buffers.UniformSamplingQueue(
        max_replay_size=max_replay_size,
        dummy_data_sample=Transition(
            observation=dummy_obs, action=dummy_action, reward=0.0, discount=0.0,
            next_observation=dummy_obs,
            extras={"state_extras": {"truncation": 0.0}, "policy_extras": {}}),
        sample_batch_size=batch_size * grad_updates_per_step)

    critic_update = gradients.gradient_update_fn(
        functools.partial(critic_loss, net=net, discounting=discounting,
                          reward_scaling=reward_scaling), q_optimizer, pmap_axis_name=None)
    actor_update = gradients.gradient_update_fn(
        functools.partial(actor_loss, net=net), policy_optimizer, pmap_axis_name=None)

    def sgd_step(ts: TrainingState, transitions: Transition):
        c_loss, q_params, q_opt = critic_update(
            ts.q_params, ts.normalizer_params, ts.target_q_params, ts.target_policy_params,
            transitions, optimizer_state=ts.q_optimizer_state)
        a_loss, policy_params, policy_opt = actor_update(
            ts.policy_params, ts.normalizer_params, q_params, transitions,
            optimizer_state=ts.policy_optimizer_state)
        ts = ts.replace(
            q_params=q_params, q_optimizer_state=q_opt, policy_params=policy_params,
            policy_optimizer_state=policy_opt,
            target_q_params=polyak(ts.target_q_params, q_params, tau),
            target_policy_params=polyak(ts.target_policy_params, policy_params, tau),
            gradient_steps=ts.gradient_steps + 1)
        return ts, {"critic_loss": c_loss, "actor_loss": a_loss}

    def get_experience(ts: TrainingState, env_state, buffer_state, key):
        policy = make_policy((ts.normalizer_params, ts.policy_params))
        env_state, transitions = acting.actor_step(env, env_state, policy, key,
                                                   extra_fields=("truncation",))
        ts = ts.replace(
            normalizer_params=running_statistics.update(ts.normalizer_params,
                                                        transitions.observation),
            env_steps=ts.env_steps + env_steps_per_actor_step)
        return ts, env_state, replay_buffer.insert(buffer_state, transitions)

    def training_step(ts, env_state, buffer_state, key):
        ts, env_state, buffer_state = get_experience(ts, env_state, buffer_state, key)
        buffer_state, transitions = replay_buffer.sample(buffer_state)
        transitions = jax.tree.map(
            lambda x: x.reshape((grad_updates_per_step, -1) + x.shape[1:]), transitions)
        ts, metrics = jax.lax.scan(sgd_step, ts, transitions)
        metrics["buffer_current_size"] = replay_buffer.size(buffer_state)
        return ts, env_state, buffer_state, metrics

    @functools.partial(jax.jit, donate_argnums=(0, 1, 2))
    def prefill_replay_buffer(ts, env_state, buffer_state, key):
        def f(carry, key):
            return get_experience(*carry, key), ()

        keys = jax.random.split(key, num_prefill_actor_steps)
        return jax.lax.scan(f, (ts, env_state, buffer_state), keys)[0]

    @functools.partial(jax.jit, donate_argnums=(0, 1, 2))
    def training_epoch(ts, env_state, buffer_state, key):
        def f(carry, key):
            *carry, metrics = training_step(*carry, key)
            return tuple(carry), metrics

        keys = jax.random.split(key, num_training_steps_per_epoch)
        (ts, env_state, buffer_state), metrics = jax.lax.scan(
            f, (ts, env_state, buffer_state), keys)
        return ts, env_state, buffer_state, jax.tree.map(jnp.mean, metrics)

    def training_epoch_with_timing(ts, env_state, buffer_state, key):
        nonlocal training_walltime
        t = time.time()
        ts, env_state, buffer_state, metrics = training_epoch(ts, env_state, buffer_state, key)
        jax.tree.map(lambda x: x.block_until_ready(), metrics)
        epoch_time = time.time() - t
        training_walltime += epoch_time
        sps = env_steps_per_actor_step * num_training_steps_per_epoch / epoch_time
        metrics = {"training/sps": sps, "training/walltime": training_walltime,
                   **{f"training/{k}": v for k, v in metrics.items()}}
        return ts, env_state, buffer_state, metrics

    rng = jax.random.PRNGKey(seed)
    global_key, local_key = jax.random.split(rng)
    ts = _init_training_state(global_key, obs_size, net, policy_optimizer, q_optimizer)
    local_key, rb_key, env_key, eval_key = jax.random.split(local_key, 4)
    env_state = jax.jit(env.reset)(jax.random.split(env_key, num_envs))
    buffer_state = replay_buffer.init(rb_key)

    eval_env = eval_env or environment
    if wrap_env:
        eval_env = wrap_for_training(eval_env, episode_length=episode_length,
                                     action_repeat=action_repeat)
    evaluator = acting.Evaluator(
        eval_env, functools.partial(make_policy, deterministic=deterministic_eval),
        num_eval_envs=num_eval_envs, episode_length=episode_length,
        action_repeat=action_repeat, key=eval_key)

    metrics = {}
    if num_evals > 1:
        metrics = evaluator.run_evaluation((ts.normalizer_params, ts.policy_params), {})
        progress_fn(0, metrics)

    t = time.time()
    prefill_key, local_key = jax.random.split(local_key)
    ts, env_state, buffer_state = prefill_replay_buffer(ts, env_state, buffer_state,
                                                        prefill_key)
    training_walltime = time.time() - t

    current_step = 0
    for _ in range(num_evals_after_init):
        epoch_key, local_key = jax.random.split(local_key)
        ts, env_state, buffer_state, training_metrics = training_epoch_with_timing(
            ts, env_state, buffer_state, epoch_key)
        current_step = int(ts.env_steps)
        metrics = evaluator.run_evaluation((ts.normalizer_params, ts.policy_params),
                                           training_metrics)
        progress_fn(current_step, metrics)

    if current_step < num_timesteps:
        raise AssertionError(f"Total steps {current_step} is less than `num_timesteps`="
                             f" {num_timesteps}.")
    return make_policy, (ts.normalizer_params, ts.policy_params), metrics
