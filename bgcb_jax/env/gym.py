"""The reaching task as a Gymnasium environment, stepped by MuJoCo C (for baselines, e.g. SB3).

Same asset, observation, reward, reset and time limit as the batched MJX task in
:mod:`bgcb_jax.env.task` (tested equal within float32 tolerance in ``tests/test_gym_env.py``):

- Model: ``load_arm(cfg).mj_model`` (so ``cfg.solver_iterations`` applies), one ``mj_step``
  (1 ms) per ``step``.
- Action a ∈ [−1, 1]^9, muscle control u = clip((a + 1)/2, 0, 1).
- Observation (11 numbers, float32): q, q̇, x*, x, x* − x, ‖u_{t−1}‖²; scaled as in the MJX
  env when ``cfg.obs_scaling`` is on. x is the planar kinematics of the new q (after
  ``mj_step`` MuJoCo's ``site_xpos`` still describes the pre-step pose).
- Reward (eqs 33–34) on the state reached with the command just applied:
  −w_d‖x* − x‖ − w_v‖v‖ − w_e‖u‖² + bonus·[‖x* − x‖ ≤ δ].
- Reset: start and target uniform by area in the circle O (from ``self.np_random``), q by
  inverse kinematics of the start (elbow flexed), zero velocity, activation and control;
  ``options={"start": (x, y), "target": (x, y)}`` fixes either or both.
- Episodes end by time limit only: ``truncated=True`` at ``cfg.episode_steps``,
  ``terminated`` is always False. A non-finite physics state also ends the episode with
  ``truncated=True``, a zero observation and reward, ``info["diverged"] = True`` and
  ``info["distance"] = inf`` (a failure: no distance is known, and 0 would read as a hit).

Importing this module registers ``bgcb_jax/ArmReach-v0``; the core package never imports
gymnasium (install the ``gym`` extra)::

    import gymnasium, bgcb_jax.env.gym
    env = gymnasium.make("bgcb_jax/ArmReach-v0")
"""

from __future__ import annotations

import gymnasium
import mujoco
import numpy as np
from gymnasium import spaces

from bgcb_jax.config import EnvConfig
from bgcb_jax.env.arm import forward_kinematics, inverse_kinematics, load_arm, wrist_velocity
from bgcb_jax.env.task import obs_dim, observation, reward_terms

ENV_ID = "bgcb_jax/ArmReach-v0"


class ArmReachEnv(gymnasium.Env):
    """One 9-muscle arm reaching from a start to a target point in the circle O."""

    metadata = {"render_modes": []}

    def __init__(self, cfg: EnvConfig | None = None, render_mode: str | None = None):
        if render_mode is not None:
            raise ValueError(f"render_mode: {render_mode!r} is not supported (None only)")
        self.cfg = cfg if cfg is not None else EnvConfig()
        arm = load_arm(self.cfg)
        self.cfg = arm.cfg  # the task circle resolved to numbers
        self.model: mujoco.MjModel = arm.mj_model
        self.data = mujoco.MjData(self.model)
        self.geometry = arm.geometry
        self._qadr = list(arm.qpos_adr)
        self._dadr = list(arm.dof_adr)
        self.render_mode = None
        self.action_space = spaces.Box(-1.0, 1.0, (arm.nu,), np.float32)
        self.obs_dim = obs_dim(self.cfg, self.model.na)
        self.observation_space = spaces.Box(-np.inf, np.inf, (self.obs_dim,), np.float32)
        self.target = np.asarray(self.cfg.center, np.float64)
        self.t = 0

    # ------------------------------------------------------------------ task pieces
    def _sample_in_circle(self) -> np.ndarray:
        r = self.cfg.radius * np.sqrt(self.np_random.uniform())
        th = 2.0 * np.pi * self.np_random.uniform()
        return np.asarray(self.cfg.center, np.float64) + r * np.array([np.cos(th), np.sin(th)])

    def _q(self) -> tuple[np.ndarray, np.ndarray]:
        return self.data.qpos[self._qadr].copy(), self.data.qvel[self._dadr].copy()

    def wrist(self) -> np.ndarray:
        return forward_kinematics(self.geometry, self._q()[0], np)

    def _observe(self) -> np.ndarray:
        q, qd = self._q()
        x = forward_kinematics(self.geometry, q, np)
        energy = np.array([np.sum(self.data.ctrl**2)])
        return observation(self.cfg, q, qd, x, self.target, energy, np,
                           act=self.data.act.copy())

    def _reward(self, u: np.ndarray) -> tuple[float, float]:
        q, qd = self._q()
        dist = float(np.linalg.norm(self.target - forward_kinematics(self.geometry, q, np)))
        speed = float(np.linalg.norm(wrist_velocity(self.geometry, q, qd, np)))
        r = float(reward_terms(self.cfg, dist, speed, u, xp=np))
        return r, dist

    def _info(self, dist: float, diverged: bool = False) -> dict:
        return {"distance": dist, "is_success": dist <= self.cfg.threshold,
                "wrist": self.wrist(), "target": self.target.copy(), "diverged": diverged}

    # ------------------------------------------------------------------ gymnasium API
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        options = options or {}
        # Draw both points every time so the stream of draws does not depend on options.
        start, target = self._sample_in_circle(), self._sample_in_circle()
        if options.get("start") is not None:
            start = np.asarray(options["start"], np.float64)
        if options.get("target") is not None:
            target = np.asarray(options["target"], np.float64)
        mujoco.mj_resetData(self.model, self.data)  # qpos0, zero qvel / act / ctrl
        self.data.qpos[self._qadr] = inverse_kinematics(self.geometry, start, np)
        self.target = target
        self.t = 0
        dist = float(np.linalg.norm(target - self.wrist()))
        return self._observe(), self._info(dist)

    def step(self, action):
        a = np.asarray(action, np.float64)
        u = np.clip((a + 1.0) * 0.5, 0.0, 1.0)
        self.data.ctrl[:] = u
        mujoco.mj_step(self.model, self.data)
        r, dist = self._reward(u)
        self.t += 1
        obs = self._observe()
        finite = (np.all(np.isfinite(self.data.qpos)) and np.all(np.isfinite(self.data.qvel))
                  and np.all(np.isfinite(self.data.act)) and np.all(np.isfinite(obs))
                  and np.isfinite(r) and np.all(np.isfinite(a)))
        if not finite:
            obs = np.zeros(self.obs_dim, np.float32)
            # The info of any step, with no distance known (a failure) and no wrist.
            info = self._info(float("inf"), diverged=True) | {"wrist": np.zeros(2)}
            return obs, 0.0, False, True, info
        deadline = self.t >= self.cfg.episode_steps  # a truncation: the task has no terminal
        return obs, float(r), False, deadline, self._info(dist)


if ENV_ID not in gymnasium.registry:
    gymnasium.register(ENV_ID, entry_point="bgcb_jax.env.gym:ArmReachEnv")
