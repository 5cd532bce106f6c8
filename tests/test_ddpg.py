"""experiments.baselines.ddpg: its two losses and the Polyak update against NumPy on a hand-built
batch,
the exploration policy's bounds, a tiny training run on the real arm through the Brax adapter,
and ``--algo ddpg``'s refusal of bad options."""

from __future__ import annotations

import dataclasses
import functools
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

pytest.importorskip("brax", reason="Brax is the optional extra .[brax]")
from brax.envs.base import Env as BraxEnv
from brax.envs.base import State
from brax.training.types import Transition

from experiments.baselines import ddpg

OBS, ACT, H = 3, 2, 4
GAMMA = 0.9


@pytest.fixture(scope="module")
def nets():
    """Tiny networks (one hidden layer of 4) and their parameters: online and target."""
    net = ddpg.make_ddpg_networks(OBS, ACT, hidden_layer_sizes=(H,))
    k = jax.random.split(jax.random.PRNGKey(0), 4)
    return (net, net.policy_network.init(k[0]), net.q_network.init(k[1]),
            net.policy_network.init(k[2]), net.q_network.init(k[3]))


def _batch() -> Transition:
    """Four transitions: an ordinary one, a termination (discount 0), a truncation and one
    with both flags clear but a large reward."""
    obs = np.array([[0.1, -0.2, 0.3], [1.0, 0.5, -0.5], [-0.3, 0.2, 0.9], [0.0, 0.0, 1.0]])
    return Transition(
        observation=jnp.asarray(obs, jnp.float32),
        action=jnp.asarray([[0.5, -0.5], [0.9, 0.1], [-1.0, 1.0], [0.0, 0.3]], jnp.float32),
        reward=jnp.asarray([1.0, -2.0, 3.0, 10.0], jnp.float32),
        discount=jnp.asarray([1.0, 0.0, 0.0, 1.0], jnp.float32),
        next_observation=jnp.asarray(obs[::-1] * 0.5, jnp.float32),
        extras={"state_extras": {"truncation": jnp.asarray([0.0, 0.0, 1.0, 0.0])},
                "policy_extras": {}})


def _mlp(params, x):
    """NumPy forward pass of a Brax MLP (ReLU between Dense layers, none after the last)."""
    layers = [params[f"hidden_{i}"] for i in range(len(params))]
    for i, p in enumerate(layers):
        x = x @ np.asarray(p["kernel"]) + np.asarray(p["bias"])
        if i < len(layers) - 1:
            x = np.maximum(x, 0.0)
    return x


def _mu(pp, s):
    return np.tanh(_mlp(pp["params"], s))


def _q(qp, s, a):
    return _mlp(qp["params"]["MLP_0"], np.concatenate([s, a], -1))[:, 0]


def test_critic_and_actor_losses_match_numpy(nets):
    net, pp, qp, tpp, tqp = nets
    b = _batch()
    s, a, r = (np.asarray(x, np.float64) for x in (b.observation, b.action, b.reward))
    s2, d = np.asarray(b.next_observation, np.float64), np.asarray(b.discount)
    trunc = np.asarray(b.extras["state_extras"]["truncation"])
    y = r + GAMMA * d * _q(tqp, s2, _mu(tpp, s2))
    ref = np.mean((1 - trunc) * (_q(qp, s, a) - y) ** 2)
    got = ddpg.critic_loss(qp, None, tqp, tpp, b, net=net, discounting=GAMMA)
    np.testing.assert_allclose(float(got), ref, rtol=1e-5)
    # the target is held fixed: no gradient reaches the target networks
    g = jax.grad(ddpg.critic_loss, argnums=(2, 3))(qp, None, tqp, tpp, b, net=net,
                                                   discounting=GAMMA)
    assert all(float(jnp.abs(x).max()) == 0 for x in jax.tree.leaves(g))
    got = ddpg.actor_loss(pp, None, qp, b, net=net)
    np.testing.assert_allclose(float(got), -np.mean(_q(qp, s, _mu(pp, s))), rtol=1e-5)


def test_polyak_and_exploration_policy(nets):
    target = {"w": jnp.array([1.0, 2.0]), "b": jnp.array(-4.0)}
    online = {"w": jnp.array([3.0, -2.0]), "b": jnp.array(4.0)}
    new = ddpg.polyak(target, online, 0.25)
    np.testing.assert_allclose(new["w"], [1.5, 1.0])
    np.testing.assert_allclose(new["b"], -2.0)
    net, pp, *_ = nets
    make_policy = ddpg.make_inference_fn(net, exploration_noise=0.5)
    obs = jnp.asarray(_batch().observation)
    mu, _ = make_policy((None, pp), deterministic=True)(obs, jax.random.PRNGKey(1))
    np.testing.assert_allclose(mu, _mu(pp, np.asarray(obs)), rtol=1e-5, atol=1e-6)
    big = jnp.tile(obs, (500, 1))
    a, _ = make_policy((None, pp))(big, jax.random.PRNGKey(1))
    assert float(jnp.abs(a).max()) <= 1.0 and float(jnp.abs(a).max()) == 1.0  # clipped
    inside = np.abs(np.asarray(a)) < 1
    noise = (np.asarray(a) - np.tile(np.asarray(mu), (500, 1)))[inside]
    assert 0.4 < noise.std() < 0.6


class Drift(BraxEnv):
    """A toy task in pure JAX (no physics, compiles in seconds): the observation is a point in
    [−1, 1]³ plus a constant, the action moves the first two coordinates, reward −|point|."""

    observation_size, action_size, backend = OBS, ACT, "jax"

    def reset(self, rng):
        obs = jnp.concatenate([jax.random.uniform(rng, (2,), minval=-1, maxval=1),
                               jnp.ones((1,))])
        return State(pipeline_state=None, obs=obs, reward=jnp.zeros(()), done=jnp.zeros(()),
                     metrics={})

    def step(self, state, action):
        obs = state.obs.at[:2].add(0.1 * action)
        return state.replace(obs=obs, reward=-jnp.linalg.norm(obs[:2]))


@pytest.mark.slow
def test_ddpg_train_loop_on_a_toy_task():
    """The loop (prefill, epochs, Brax's evaluator, Brax's own wrap with its truncation flag)
    on a pure-JAX task: the evaluations come at the promised step counts, with Brax's metric
    names, finite losses and parameters, and a policy of the shape the task wants."""
    seen = []
    make_policy, params, metrics = ddpg.train(
        environment=Drift(), episode_length=5, num_timesteps=64, num_envs=4, batch_size=8,
        min_replay_size=16, grad_updates_per_step=2, num_evals=2, num_eval_envs=4, seed=0,
        network_factory=functools.partial(ddpg.make_ddpg_networks, hidden_layer_sizes=(8,)),
        progress_fn=lambda step, m: seen.append(step))
    assert seen == [0, 64]
    assert all(np.all(np.isfinite(np.asarray(x))) for x in jax.tree.leaves(params))
    for k in ("training/critic_loss", "training/actor_loss", "training/sps",
              "eval/episode_reward"):
        assert np.isfinite(metrics[k]), k
    assert metrics["training/buffer_current_size"] == np.mean(np.arange(20, 65, 4))
    a, _ = make_policy(params, deterministic=True)(jnp.zeros((2, OBS)), jax.random.PRNGKey(0))
    assert a.shape == (2, ACT)


@pytest.mark.slow
def test_ddpg_trains_on_the_adapter():
    """A prefill and two epochs of DDPG on the real arm (episodes of 6 steps, 4 environments)
    through the Brax adapter, with 4 fixed pairs as its evaluation: finite parameters, Brax's
    metric names, the environment-step count at each evaluation."""
    from bgcb_jax.config import preset
    from bgcb_jax.env import make_env
    from bgcb_jax.env.brax_env import BraxArmReach, wrap
    from bgcb_jax.training.evaluation import eval_pairs

    env = make_env(dataclasses.replace(preset("gpu").env, episode_steps=6))
    seen = []
    _, params, metrics = ddpg.train(
        environment=BraxArmReach(env), eval_env=BraxArmReach(env, pairs=eval_pairs(env, 4)),
        wrap_env_fn=wrap, episode_length=6, num_timesteps=48, num_envs=4, batch_size=8,
        min_replay_size=16, grad_updates_per_step=2, num_evals=3, num_eval_envs=4, seed=0,
        network_factory=functools.partial(ddpg.make_ddpg_networks, hidden_layer_sizes=(8,)),
        progress_fn=lambda step, m: seen.append((step, m)))
    assert [s for s, _ in seen] == [0, 32, 48]
    assert all(np.all(np.isfinite(np.asarray(x))) for x in jax.tree.leaves(params))
    for k in ("training/critic_loss", "training/actor_loss", "training/sps"):
        assert np.isfinite(metrics[k]), k
    assert metrics["training/buffer_current_size"] == np.mean([36, 40, 44, 48])  # epoch mean
    assert 0 < metrics["eval/episode_final_distance"] < 1  # metres: a real final error


@pytest.mark.parametrize("argv, field", [
    (["--ddpg.exploration-noise", "-0.1"], "ddpg.exploration_noise"),
    (["--ddpg.buffer-size", "100"], "ddpg.buffer_size"),
    (["--total-env-steps", "5000"], "ddpg.learning_starts"),
])
def test_ddpg_cli_refuses_bad_options_with_exit_2(argv, field, monkeypatch, capsys):
    from experiments.baselines import run as baselines
    from experiments.common import cli

    def no_env(*_):
        raise AssertionError("the task was built before the options were checked")

    monkeypatch.setattr(baselines, "make_env", no_env)
    monkeypatch.setattr(sys, "argv", ["baselines", "--algo", "ddpg", *argv])
    with pytest.raises(SystemExit) as e:
        cli(baselines.main)
    assert e.value.code == 2
    assert field in capsys.readouterr().err
