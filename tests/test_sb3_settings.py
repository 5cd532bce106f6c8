"""What SB3 SAC takes from a preset (experiments.common.sb3_settings): the paper's Tables 2–4
at ``paper``, the ``cpu`` preset's departures at ``cpu``, and a clear refusal of what SB3's
SAC cannot express. The settings need no torch; the last test builds the model where the
``baselines`` extra is installed."""

import dataclasses

import pytest

from bgcb_jax import config as config_lib
from bgcb_jax.config import ConfigError, EnvConfig
from experiments.common import sb3_sac, sb3_settings


def test_the_paper_preset_gives_sb3_the_papers_settings():
    s = sb3_settings(config_lib.preset("paper"))
    assert s["env"] == EnvConfig()
    assert s["n_envs"] == 1
    assert s["sac"] == {"learning_rate": 3e-4, "buffer_size": 1_000_000,
                        "learning_starts": 10_000, "batch_size": 256, "tau": 0.005,
                        "gamma": 0.99, "train_freq": 1, "gradient_steps": 1,
                        "ent_coef": "auto", "target_entropy": -9.0, "n_steps": 1,
                        "policy_kwargs": {"net_arch": [256, 256]}}
    assert "agent.critic_layernorm" not in s["not_carried"]


def test_the_cpu_preset_gives_sb3_its_departures_and_names_what_it_drops():
    s = sb3_settings(config_lib.preset("cpu"))
    assert s["env"].obs_scaling and s["env"].bonus == 10.0
    assert s["n_envs"] == 16
    sac = s["sac"]
    assert (sac["learning_rate"], sac["gradient_steps"], sac["n_steps"],
            sac["learning_starts"]) == (1e-3, 2, 3, 5_000)
    assert sac["policy_kwargs"] == {"net_arch": [64, 64]}
    assert "agent.critic_layernorm" in s["not_carried"]
    assert "agent.use_cerebellum" in s["not_carried"]
    assert any(f.startswith("agent.lr_alpha = 0.0003") for f in s["not_carried"])
    assert any(f.startswith("agent.actor_ema = 0.999") for f in s["not_carried"])


@pytest.mark.parametrize("change, field", [
    ({"lr_critic": 3e-4}, "agent.lr_critic"),
    ({"init_log_alpha": 1.0}, "agent.init_log_alpha"),
])
def test_what_sb3_cannot_express_is_refused_by_name(change, field):
    cfg = config_lib.preset("cpu")
    cfg = dataclasses.replace(cfg, agent=dataclasses.replace(cfg.agent, **change))
    with pytest.raises(ConfigError, match=field):
        sb3_settings(cfg)


def test_sb3_sac_builds_the_cpu_settings_on_sixteen_envs_with_n_step_returns():
    pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.buffers import NStepReplayBuffer

    model = sb3_sac(config_lib.preset("cpu"), seed=0)
    assert model.n_envs == 16
    assert isinstance(model.replay_buffer, NStepReplayBuffer)
    assert model.observation_space.shape == (11,)
    model.learn(total_timesteps=320)  # 20 batched steps, before learning starts
    assert model.num_timesteps == 320


def test_the_batched_sb3_evaluation_equals_one_pair_after_another():
    pytest.importorskip("stable_baselines3")
    import gymnasium
    import numpy as np

    from bgcb_jax.env import make_env
    from bgcb_jax.env.gym import ENV_ID
    from bgcb_jax.training.evaluation import eval_pairs
    from experiments.baselines.time_to_accuracy import score_sb3

    cfg = config_lib.preset("cpu")
    model = sb3_sac(cfg, seed=0)
    starts, targets = (np.asarray(a) for a in eval_pairs(make_env(cfg.env), 3, seed=5))
    batched, diverged = score_sb3(model, [gymnasium.make(ENV_ID, cfg=cfg.env) for _ in range(3)],
                                  starts, targets)
    one = gymnasium.make(ENV_ID, cfg=cfg.env)
    alone = [score_sb3(model, [one], starts[i:i + 1], targets[i:i + 1])[0][0] for i in range(3)]
    np.testing.assert_allclose(batched, alone, rtol=1e-4)  # batched and one-row matmuls
    assert diverged == 0 and np.all(batched > 0)


def test_time_to_accuracy_passes_the_seed_and_preset_to_sb3(monkeypatch):
    from experiments.baselines import time_to_accuracy as tta

    seen = {}

    def fake_run_sb3(preset, budget_s, pairs, eval_every, seed=0):
        seen.update(preset=preset, seed=seed, eval_every=eval_every)
        return {"preset": "SB3", "hardware": "-", "budget_s": budget_s, "pairs": pairs,
                "reached_s": {f"{t:g}mm": None for t in tta.THRESHOLDS_MM}, "curve": [],
                "best_mm": None}

    monkeypatch.setattr(tta, "run_sb3", fake_run_sb3)
    tta.main(["--system", "sb3", "--sb3-preset", "cpu", "--seed", "3",
              "--sb3-eval-every", "5000"])
    assert seen == {"preset": "cpu", "seed": 3, "eval_every": 5000}
