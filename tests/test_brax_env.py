"""The Brax adapter of the task (bgcb_jax.env.brax_env) on the real arm: its step is the task's
step; episodes end at the task's length with the truncation flag and begin at a fresh start
and target; Brax's PPO and SAC train on it (tiny budgets); experiments.baselines.run runs end to
end with PPO, SAC and DDPG (slow), takes Brax's GPU settings with --settings brax-gpu and stops
on a wall-clock budget."""

from __future__ import annotations

import dataclasses
import functools
import json

import jax
import numpy as np
import pytest

pytest.importorskip("brax", reason="Brax is the optional extra .[brax]")

from bgcb_jax.config import preset
from bgcb_jax.env import make_env, task
from bgcb_jax.env.brax_env import BraxArmReach, wrap
from bgcb_jax.training.evaluation import eval_pairs

SHORT = 6  # steps per episode of the short-episode arm (same arm, same physics)


@pytest.fixture(scope="module")
def short_env():
    return make_env(dataclasses.replace(preset("gpu").env, episode_steps=SHORT))


def _close(a, b):
    """Equal pytrees: integers and keys exactly, floats to a few ulp (the two copies of the
    step in one program may be fused differently by XLA)."""
    la, lb = jax.tree.leaves(a), jax.tree.leaves(b)
    assert len(la) == len(lb)
    for x, y in zip(la, lb, strict=True):
        x, y = np.asarray(x), np.asarray(y)
        if np.issubdtype(x.dtype, np.floating):
            np.testing.assert_allclose(x, y, rtol=1e-5, atol=1e-7)
        else:
            np.testing.assert_array_equal(x, y)


def test_adapter_steps_as_the_task_and_episodes_restart_fresh(short_env):
    """Two environments of wrap() against the task's own step_batch from the same states and
    actions, over two episodes (the `gpu` preset's task: scaled observations with the nine
    activations, bonus 10 and the graded bonus): the
    same physics states, observations and rewards; done and truncation at the task's episode
    length and nowhere else; a new target after each episode (Brax's AutoResetWrapper would
    return to the first); the episode sum of final_distance the task's final error."""
    brax_env = BraxArmReach(short_env)
    assert (brax_env.observation_size, brax_env.action_size) == (11 + 9, 9)
    assert brax_env.backend == "mjx"
    env = wrap(brax_env, SHORT)
    steps = 2 * SHORT
    actions = jax.random.uniform(jax.random.PRNGKey(4), (steps, 2, 9), minval=-1, maxval=1)

    @jax.jit
    def run(key):
        state = env.reset(jax.random.split(key, 2))
        ref = task.reset_batch(short_env, key, 2)

        def body(carry, a):
            s, r = carry
            s = env.step(s, a)
            r, tr = task.step_batch(short_env, r, a)
            seen = (s.pipeline_state, s.obs, s.reward, s.done, s.info["truncation"],
                    s.info["episode_metrics"]["final_distance"])
            return (s, r), (seen, (r, task.observe_batch(short_env, r), tr))

        _, out = jax.lax.scan(body, (state, ref), actions)
        return state, ref, out

    state0, ref0, ((p, obs, reward, done, trunc, final), (ref, ref_obs, tr)) = run(
        jax.random.PRNGKey(3))
    _close(state0.pipeline_state, ref0)
    _close(p, ref)
    _close(obs, ref_obs)
    _close(reward, tr.reward)
    ends = np.zeros((steps, 2))
    ends[[SHORT - 1, steps - 1]] = 1
    np.testing.assert_array_equal(done, ends)
    np.testing.assert_array_equal(trunc, ends)
    np.testing.assert_array_equal(np.asarray(tr.done), ends.astype(bool))
    mid = ~ends.astype(bool)
    _close(np.asarray(obs)[mid], np.asarray(tr.next_obs)[mid])
    target = np.asarray(p.target)
    assert np.all(target[SHORT - 1] != target[SHORT - 2])  # a fresh target, not the first
    assert np.all(target[SHORT - 1] != np.asarray(state0.pipeline_state.target))
    _close(np.asarray(final)[ends.astype(bool)], np.asarray(tr.final_distance)[ends.astype(bool)])
    assert np.all(np.asarray(final)[SHORT - 1] > 0)
    with pytest.raises(ValueError, match="episode_length"):
        wrap(brax_env, SHORT + 1)


@pytest.mark.slow
def test_brax_ppo_trains_on_the_adapter(short_env):
    """Brax PPO (two tiny iterations, wrap as its wrap_env_fn, 4 fixed pairs as its evaluation
    environment) returns finite parameters and metrics."""
    from brax.training.agents.ppo import networks
    from brax.training.agents.ppo.train import train

    from experiments.baselines import brax_compat

    brax_compat.install()
    starts, targets = eval_pairs(short_env, 4)
    seen = []
    _, params, metrics = train(
        environment=BraxArmReach(short_env), wrap_env_fn=wrap, num_timesteps=64,
        eval_env=BraxArmReach(short_env, pairs=(starts, targets)), episode_length=SHORT,
        num_envs=4, unroll_length=4, batch_size=4, num_minibatches=2, num_updates_per_batch=2,
        num_evals=2, num_eval_envs=4, learning_rate=3e-4, discounting=0.99, seed=0,
        network_factory=functools.partial(networks.make_ppo_networks,
                                          policy_hidden_layer_sizes=(8,),
                                          value_hidden_layer_sizes=(8,)),
        progress_fn=lambda step, m: seen.append(step))
    assert seen[-1] >= 64
    assert all(np.all(np.isfinite(np.asarray(x))) for x in jax.tree.leaves(params))
    assert np.isfinite(metrics["eval/episode_reward"])
    assert 0 < metrics["eval/episode_final_distance"] < 1  # metres: a real final error


@pytest.mark.parametrize("argv, field", [
    (["--ppo.unroll-length", "48"], "ppo.minibatch_size"),
    (["--ppo.num-envs", "7"], "ppo.num_envs"),
    (["--algo", "sac", "--total-env-steps", "5000"], "sac.learning_starts"),
    (["--seeds"], "seeds"),
    (["--num-evals", "1"], "num_evals"),
    (["--budget-s", "0"], "budget_s"),
    (["--final-noise", "0"], "final_noise"),
    (["--settings", "brax-gpu", "--algo", "ddpg"], "settings"),
    (["--reward-scaling", "0"], "reward_scaling"),
    (["--ppo.resets-per-eval", "-1"], "ppo.resets_per_eval"),
    (["--ppo.policy-hidden", "0"], "ppo.policy_hidden"),
    (["--settings", "brax-gpu", "--ppo.num-envs", "1000"], "ppo.num_envs"),
])
def test_baselines_refuses_bad_options_before_compiling(argv, field):
    from bgcb_jax.config import ConfigError
    from experiments.baselines import run as baselines

    with pytest.raises(ConfigError, match=field.replace(".", r"\.")):
        baselines.main(argv)


def test_brax_gpu_settings_are_brax_examples():
    """--settings brax-gpu: train's arguments and the networks of MuJoCo Playground's Brax PPO
    and SAC configs for its Reacher tasks (Brax's defaults where they set none), the task's own
    episode length kept; an option on the command line still wins; the paper's untouched."""
    from experiments.baselines import run as baselines

    def resolved(argv):
        a = baselines.parse_args(argv, None)
        return a, baselines.brax_settings(a), baselines.networks(a)

    common = {"learning_rate": 1e-3, "num_evals": 10, "num_eval_envs": 100,
              "deterministic_eval": True, "normalize_observations": True}
    a, ppo, nets = resolved(["--settings", "brax-gpu"])
    assert a.algo == "ppo" and a.task_variant == "paper"
    assert ppo == {**common, "num_timesteps": 60_000_000, "discounting": 0.995,
                   "reward_scaling": 10.0, "num_envs": 2048, "unroll_length": 30,
                   "batch_size": 1024, "num_minibatches": 32, "num_updates_per_batch": 16,
                   "clipping_epsilon": 0.3, "gae_lambda": 0.95, "entropy_cost": 1e-2,
                   "num_resets_per_eval": 10}
    assert nets == {"policy": [32] * 4, "value": [256] * 5}
    a, sac, nets = resolved(["--algo=sac", "--settings", "brax-gpu"])
    assert sac == {**common, "num_timesteps": 5_000_000, "discounting": 0.99,
                   "reward_scaling": 1.0, "num_envs": 128, "grad_updates_per_step": 8,
                   "batch_size": 512, "tau": 0.005, "max_replay_size": 4_194_304,
                   "min_replay_size": 8192}
    assert nets == {"policy": [256, 256], "q": [256, 256], "q_layer_norm": True}
    _, sac, _ = resolved(["--settings", "brax-gpu", "--algo", "sac", "--sac.num-envs", "64",
                          "--learning-rate", "3e-4"])
    assert (sac["num_envs"], sac["learning_rate"], sac["batch_size"]) == (64, 3e-4, 512)
    a, ppo, nets = resolved([])
    assert a.settings == "paper" and a == baselines.BaselinesArgs()
    assert (ppo["num_envs"], ppo["reward_scaling"], ppo["num_resets_per_eval"]) == (256, 1.0, 0)
    assert nets == {"policy": [256, 256], "value": [256, 256]}


def test_brax_gpu_ppo_stops_at_the_budget_and_scores_the_protocols(tmp_path):
    """Brax PPO at --settings brax-gpu (shrunk to a tiny net and batch) under a budget the
    compile alone outlasts: it stops at its first evaluation (before any training), and that
    evaluation's policy is scored on every --final-pairs protocol, as a finished run is; the
    JSON has the wall-clock, the steps reached and the settings."""
    from experiments.baselines import run as baselines

    out = tmp_path / "ppo_gpu.json"
    res = baselines.main(["--settings", "brax-gpu", "--algo", "ppo", "--budget-s", "0.5",
                          "--total-env-steps", "1000000", "--num-evals", "50", "--pairs", "4",
                          "--final-pairs", "3", "5", "--ppo.num-envs", "4",
                          "--ppo.unroll-length", "4", "--ppo.minibatch-size", "8",
                          "--ppo.num-minibatches", "2", "--ppo.policy-hidden", "8",
                          "--ppo.value-hidden", "8", "--out", str(out)])
    assert json.loads(out.read_text()) == json.loads(json.dumps(res))
    assert res["settings"] == "brax-gpu" and res["budget_s"] == 0.5
    assert res["networks"] == {"policy": [8], "value": [8]}
    s = res["brax_settings"]
    assert (s["reward_scaling"], s["num_resets_per_eval"], s["normalize_observations"],
            s["discounting"], s["num_updates_per_batch"]) == (10.0, 10, True, 0.995, 16)
    (run,) = res["runs"]
    assert run["stopped_by"] == "budget" and run["env_steps"] == 0 and len(run["curve"]) == 1
    assert run["wall_clock_s"] >= 0.5 and run["params_finite"]
    # The share within 3 mm of the same held-out evaluation: untrained, none of the 4 pairs.
    assert run["success_pairs"] == 4 and run["curve"][0]["success_rate"] == 0.0
    assert run["reached_s"]["99pct"] is None
    assert set(run["final"]) == {"3", "5"}
    for n, v in run["final"].items():
        assert v["pairs"] == int(n) and 50 < v["mean_mm"] < 600  # untrained: far off


@pytest.mark.slow
def test_brax_gpu_settings_train_ppo_and_sac():
    """Brax's PPO (its environment resets between evaluations, observation normalisation,
    reward scaling) and SAC (layer-normed Q networks) train through the adapter at
    --settings brax-gpu, shrunk to tiny budgets: finite parameters and final scores."""
    from experiments.baselines import run as baselines

    for algo, extra in (("ppo", ["--ppo.num-envs", "8", "--ppo.unroll-length", "4",
                                 "--ppo.minibatch-size", "16", "--ppo.num-minibatches", "4",
                                 "--ppo.policy-hidden", "8", "--ppo.value-hidden", "8"]),
                        ("sac", ["--hidden", "16", "--sac.num-envs", "8",
                                 "--sac.batch-size", "32", "--sac.grad-updates-per-step", "1",
                                 "--sac.learning-starts", "256", "--sac.buffer-size", "4096"])):
        res = baselines.main(["--settings", "brax-gpu", "--algo", algo, "--total-env-steps",
                              "2048", "--num-evals", "2", "--pairs", "4", "--final-pairs", "5",
                              *extra])
        (run,) = res["runs"]
        assert run["stopped_by"] == "steps" and run["env_steps"] >= 2048, algo
        assert run["params_finite"] and np.isfinite(run["final"]["5"]["mean_mm"]), algo


@pytest.mark.slow
def test_baselines_script_runs_ppo_sac_and_ddpg(tmp_path):
    """experiments.baselines.run end to end at tiny budgets on the full-length task: finite final
    scores on the held-out protocol and the JSON it writes."""
    from experiments.baselines import run as baselines

    for algo, extra in (("ppo", ["--ppo.num-envs", "8", "--ppo.num-minibatches", "4"]),
                        ("sac", ["--sac.learning-starts", "256", "--sac.buffer-size", "4096"]),
                        ("ddpg", ["--ddpg.learning-starts", "256", "--ddpg.buffer-size",
                                  "4096"])):
        out = tmp_path / f"{algo}.json"
        res = baselines.main(["--algo", algo, "--total-env-steps", "2048", "--hidden", "16",
                              "--pairs", "4", "--final-pairs", "5", "--num-evals", "2",
                              "--out", str(out), *extra])
        run = res["runs"][0]
        assert run["params_finite"] and run["env_steps"] >= 2048
        assert np.isfinite(run["final"]["5"]["mean_mm"])
        assert json.loads(out.read_text())["algo"] == algo
        assert len(run["curve"]) == 2 and "eval/episode_final_distance" in run["curve"][0]
        assert run["stopped_by"] == "steps" and run["noise"] == {}
    # A wall-clock budget: stopped at the first evaluation past it (here the one before any
    # training, compile being slower than the budget), that evaluation's policy scored, also
    # under noise bursts.
    res = baselines.main(["--algo", "ppo", "--total-env-steps", "1000000", "--hidden", "16",
                          "--pairs", "4", "--final-pairs", "5", "--num-evals", "50",
                          "--budget-s", "0.5", "--final-noise", "1", "--noise-pairs", "3",
                          "--ppo.num-envs", "8", "--ppo.num-minibatches", "4"])
    run = res["runs"][0]
    assert run["stopped_by"] == "budget" and run["env_steps"] == 0 and len(run["curve"]) == 1
    assert run["wall_clock_s"] >= 0.5
    assert run["noise"]["1"]["pairs"] == 3 and np.isfinite(run["noise"]["1"]["mean_mm"])
    untrained = run["final"]["5"]["mean_mm"]
    assert 50 < untrained < 600  # the untrained policy: far from every target
    # Its rows in copies of the tables: the held-out curve in tta.csv, the final protocols in
    # evals.csv, once however often it is added.
    import shutil

    from experiments.tools import results_data as rd
    (tmp_path / "ppo_budget.json").write_text(json.dumps(res))
    tables = tmp_path / "tables"
    tables.mkdir()
    for t in ("evals.csv", "tta.csv"):
        shutil.copy(rd.RESULTS / t, tables / t)
    n_evals = len(rd.read_csv(tables / "evals.csv"))
    for _ in range(2):
        assert rd.add_baseline(tmp_path / "ppo_budget.json", "probe", "PPO", "ppo_probe",
                               tables) == (1, 2)
    (point,) = rd.matching(rd.read_csv(tables / "tta.csv"), {"run": "PPO-s0"})
    assert point["preset"] == "brax ppo" and point["budget_s"] == 0.5
    assert point["error_mm"] == pytest.approx(run["curve"][0]["error_mm"])
    assert point["command"].startswith("python -m experiments.baselines.run --algo ppo")
    ev = rd.read_csv(tables / "evals.csv")
    assert len(ev) == n_evals + 2
    mine = {r["protocol"]: r for r in rd.matching(ev, {"study": "probe"})}
    assert mine["pairs"]["mean_mm"] == pytest.approx(untrained)
    assert mine["burst sigma 1"]["pairs"] == 3 and mine["pairs"]["note"].endswith("budget")
    assert mine["pairs"]["device"] == "cpu"
    # Another seed of the same run joins it; the first seed's rows stay. Its result names a
    # card: its rows name that card, as a trainer run's do.
    res["runs"][0]["seed"] = 1
    res["hardware"] |= {"jax_platform": "gpu", "jax_device": "NVIDIA H200"}
    (tmp_path / "ppo_budget_s1.json").write_text(json.dumps(res))
    assert rd.add_baseline(tmp_path / "ppo_budget_s1.json", "probe", "PPO", "ppo_probe",
                           tables) == (1, 2)
    mine = rd.matching(rd.read_csv(tables / "evals.csv"), {"study": "probe"})
    assert sorted(r["seed"] for r in mine) == [0, 0, 1, 1]
    assert {r["device"] for r in mine if r["seed"] == 1} == {"NVIDIA H200"}
    assert {r["run"] for r in rd.read_csv(tables / "tta.csv")} >= {"PPO-s0", "PPO-s1"}
