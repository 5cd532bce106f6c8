"""The robustness protocol of the paper's Fig. 11 (docs/design.md §11), on the real arm.

One burst of command noise a pair: its length and start within the stated bounds, the noise
added to the policy's action before the clip to [−1, 1], the level x = 0 equal to the
noise-free evaluation bit for bit, the variance reading at x equal to the std reading at √x,
and the same pairs and bursts at every level.
"""

import json
import typing

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from bgcb_jax.agent.networks import init_actor
from bgcb_jax.config import ConfigError, EnvConfig
from bgcb_jax.eval import main as eval_main
from bgcb_jax.training import evaluation as ev
from experiments.studies import robustness, sweep

P7 = "experiments/results/policies/cpu_onestep_seed0_2026-12-14.msgpack"

STEPS = 500


def _windows(window: str, n: int = 20000):
    keys = jax.random.split(jax.random.PRNGKey(7), n)
    on, _ = jax.vmap(lambda k: ev.noise_schedule(k, STEPS, 1.0, window=window))(keys)
    on = np.asarray(on)
    start, length = on.argmax(axis=1), on.sum(axis=1)
    # one contiguous run of steps: [start, start + length)
    t = np.arange(STEPS)
    assert np.array_equal(on, (t >= start[:, None]) & (t < (start + length)[:, None]))
    return start, length


def test_random_burst_length_and_start_stay_within_bounds():
    start, length = _windows("random")
    assert length.min() == 10 and length.max() == 100  # 10–100 ms, both ends drawn
    assert start.min() == 0 and (start + length).max() == STEPS  # anywhere it fits
    assert np.all(start + length <= STEPS)
    assert len(np.unique(length)) == 91


def test_fixed_burst_is_the_window_from_10_to_100_ms():
    start, length = _windows("fixed", 50)
    assert np.all(start == 10) and np.all(length == 90)


@pytest.mark.parametrize("x", [0.25, 2.25, 4.0])
def test_variance_reading_at_x_is_the_std_reading_at_sqrt_x(x):
    key = jax.random.PRNGKey(3)
    var = ev.noise_values(key, (STEPS, 9), jnp.float32(x), "variance")
    std = ev.noise_values(key, (STEPS, 9), jnp.float32(np.sqrt(x)), "std")
    assert np.array_equal(np.asarray(var), np.asarray(std))


def test_each_reading_has_its_spread_and_none_at_zero():
    key = jax.random.PRNGKey(4)
    shape = (200_000,)
    for reading, want in (("std", 1.5), ("variance", np.sqrt(1.5)), ("uniform", 1.5 / 3**0.5)):
        v = np.asarray(ev.noise_values(key, shape, jnp.float32(1.5), reading))
        assert abs(v.mean()) < 0.01 and v.std() == pytest.approx(want, rel=0.01), reading
        assert not np.any(np.asarray(ev.noise_values(key, shape, 0.0, reading))), reading
    u = np.asarray(ev.noise_values(key, shape, 1.5, "uniform"))
    assert u.min() >= -1.5 and u.max() < 1.5


@pytest.fixture(scope="module")
def setup():
    from bgcb_jax.env import make_env

    env = make_env(EnvConfig())
    params = init_actor(jax.random.PRNGKey(0), env.obs_dim, env.action_dim, 16)
    starts, targets = ev.eval_pairs(env, 3)
    return env, params, starts, targets, jax.random.PRNGKey(2)


def _run(setup, x, reading, window="random"):
    """The robustness command's one program: every level, reading and window traced."""
    env, params, starts, targets, key = setup
    r, w = ev.NOISE_READINGS.index(reading), ev.BURST_WINDOWS.index(window)
    return robustness.program(env)(params, starts, targets, np.float32(x), key, np.int32(r),
                                   np.int32(w))


def test_noise_is_added_before_the_clip(setup):
    env, params, starts, targets, key = setup
    res = _run(setup, 2.0, "std")
    on, noise = jax.vmap(lambda k: ev.command_noise(k, STEPS, env.action_dim, 2.0))(
        jax.random.split(key, starts.shape[0]))
    on, noise = np.asarray(on).T, np.asarray(noise).swapaxes(0, 1)  # (T, P), (T, P, A)
    a_pi, cmd = np.asarray(res.policy_action), np.asarray(res.command)
    assert np.array_equal(np.asarray(res.noise_on), on)
    assert np.all(np.abs(cmd) <= 1.0)
    assert np.array_equal(cmd, np.clip(a_pi + noise, -1.0, 1.0))
    assert np.array_equal(cmd[~on], a_pi[~on])  # outside the burst: the policy's action
    burst = a_pi[on] + noise[on]
    assert np.any(np.abs(burst) > 1.0)  # the clip acts on noisy commands …
    assert np.any((np.abs(burst) < 1.0) & (cmd[on] != a_pi[on]))  # … and the rest move


def test_zero_noise_is_the_clean_evaluation_exactly(setup):
    env, params, starts, targets, key = setup
    levels, raw = robustness.sweep_levels(env, params, starts, targets, (0.0,), key)
    clean = robustness.clean_program(env)(params, starts, targets)
    for k in ("final_error", "ep_return", "wrist_path", "command"):
        assert np.array_equal(np.asarray(getattr(raw["0"], k)), np.asarray(getattr(clean, k))), k
    # the noise-free program: the policy's own action is the command
    assert np.array_equal(np.asarray(clean.command), np.asarray(clean.policy_action))
    assert not np.asarray(clean.noise_on).any() and levels["0"]["bursts"] == [[0, 0]] * 3
    # the noisy program at a traced zero moves nothing either, but it is another compiled
    # program: its errors agree to float rounding, not bit for bit
    zero = _run(setup, 0.0, "std")
    assert np.array_equal(np.asarray(zero.command), np.clip(np.asarray(zero.policy_action),
                                                            -1, 1))
    np.testing.assert_allclose(zero.final_error, clean.final_error, atol=1e-6)


def test_variance_reading_runs_as_the_std_reading_at_sqrt_x(setup):
    env, params, starts, targets, key = setup
    var, std = _run(setup, 2.25, "variance"), _run(setup, 1.5, "std")
    assert np.array_equal(np.asarray(var.command), np.asarray(std.command))
    assert np.array_equal(np.asarray(var.final_error), np.asarray(std.final_error))


def test_uniform_reading_in_the_fixed_window(setup):
    res = _run(setup, 0.5, "uniform", "fixed")
    on = np.asarray(res.noise_on)
    assert np.all(on[10:100]) and not on[:10].any() and not on[100:].any()
    moved = np.abs(np.asarray(res.command) - np.asarray(res.policy_action))
    assert moved[10:100].max() <= 0.5 and moved[10:100].max() > 0.4 and moved[~on].max() == 0


def test_every_level_uses_the_same_pairs_and_bursts(setup):
    env, params, starts, targets, key = setup
    levels, raw = robustness.sweep_levels(env, params, starts, targets, (0.0, 0.5, 2.0), key)
    assert list(levels) == ["0", "0.5", "2"]
    assert levels["0"]["bursts"] == [[0, 0]] * 3  # no noise, no burst
    assert levels["0.5"]["bursts"] == levels["2"]["bursts"]
    for s, n in levels["2"]["bursts"]:
        assert 10 <= n <= 100 and 0 <= s <= STEPS - n
    # x only scales the unit noise: on the same pairs, the burst's commands move further at 2
    d = {x: np.abs(np.asarray(r.command) - np.asarray(r.policy_action)).sum()
         for x, r in raw.items()}
    assert d["0"] == 0 < d["0.5"] < d["2"]


def test_the_options_are_checked_before_anything_compiles(capsys, tmp_path):
    assert eval_main([P7, "--noise", "-1"]) == 2
    assert "noise: got [-1.0]" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        eval_main([P7, "--noise", "1", "--noise-reading", "sigma"])
    with pytest.raises(ValueError, match="noise reading"):
        ev.check_noise("sigma")
    with pytest.raises(ConfigError, match="sigmas"):
        robustness.main([P7, "--sigmas", "-0.5", "--out",
                         str(tmp_path / "r.json")])
    with pytest.raises(ConfigError, match="runs"):
        robustness.main([str(tmp_path / "missing")])
    # the sweep's and the robustness script's choices are the protocol's
    hints = typing.get_type_hints(sweep.SweepArgs)
    assert typing.get_args(hints["noise_reading"]) == ev.NOISE_READINGS
    assert typing.get_args(hints["noise_window"]) == ev.BURST_WINDOWS
    hints = typing.get_type_hints(robustness.RobustnessArgs)
    assert typing.get_args(typing.get_args(hints["readings"])[0]) == ev.NOISE_READINGS
    assert typing.get_args(typing.get_args(hints["windows"])[0]) == ev.BURST_WINDOWS


@pytest.mark.slow
def test_robustness_command_on_the_published_policy(tmp_path):
    """The command on P7 (2 pairs, x = 0 and 1, both readings): x = 0 is the eval command's
    noise-free score of the same pairs, and the readings agree at x = 1."""
    out = tmp_path / "r.json"
    robustness.main([P7, "--pairs", "2", "--sigmas", "0", "1",
                     "--out", str(out), "--plot", str(tmp_path / "t.png"), "--plot-pairs", "2"])
    res = json.loads(out.read_text())
    (pol,) = res["policies"]
    std, var = (p["levels"] for p in pol["protocols"])
    assert std["1"]["mean_mm"] == var["1"]["mean_mm"] and std["1"]["bursts"] == var["1"]["bursts"]
    assert eval_main([P7, "--pairs", "2", "--out",
                      str(tmp_path / "e")]) == 0
    clean = json.loads((tmp_path / "e" / "results.json").read_text())["pairs_2"]
    assert std["0"]["mean_mm"] == clean["mean_mm"] and std["0"]["std_mm"] == clean["std_mm"]
    assert (tmp_path / "t.png").stat().st_size > 10_000
