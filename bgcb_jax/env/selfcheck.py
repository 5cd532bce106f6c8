"""A short self-check of the arm and the batched environment, printed as a few lines."""

from __future__ import annotations

import time

import jax
import jax.numpy as jnp
import numpy as np

from bgcb_jax.config import EnvConfig
from bgcb_jax.env.arm import forward_kinematics, inverse_kinematics
from bgcb_jax.env.task import make_env, reset_batch, step_batch


def main(num_envs: int = 64, steps: int = 500) -> None:
    env = make_env(EnvConfig())
    g = env.arm.geometry
    m = env.arm.mj_model
    print(f"model      {env.cfg.model_path}")
    print(f"           {m.nq} joints, {m.nu} muscles, dt = {m.opt.timestep * 1e3:.1f} ms")
    p0 = np.asarray(forward_kinematics(g, jnp.deg2rad(jnp.array([-10.0, 90.0]))))
    print(f"wrist at (-10°, 90°) = ({p0[0]:.4f}, {p0[1]:.4f}) m; P0 = {env.cfg.center}")
    q = np.rad2deg(np.asarray(inverse_kinematics(g, jnp.asarray(env.cfg.center))))
    print(f"IK(P0) = ({q[0]:.2f}°, {q[1]:.2f}°)")

    @jax.jit
    def roll(key):
        k_reset, k_act = jax.random.split(key)
        s = reset_batch(env, k_reset, num_envs)
        acts = jax.random.uniform(k_act, (steps, num_envs, env.action_dim), minval=-1, maxval=1)
        s, tr = jax.lax.scan(lambda s, a: step_batch(env, s, a), s, acts)
        return tr.valid.all(), tr.reward.mean(), tr.final_distance[-1].mean()

    t0 = time.perf_counter()
    jax.block_until_ready(roll(jax.random.PRNGKey(0)))
    t1 = time.perf_counter()
    ok, r, dist = jax.block_until_ready(roll(jax.random.PRNGKey(1)))
    t2 = time.perf_counter()
    print(f"rollout    {num_envs} envs x {steps} steps, random muscles: all finite = {bool(ok)}, "
          f"mean reward {float(r):.2f}, final error {float(dist) * 1e3:.0f} mm")
    print(f"speed      compile {t1 - t0:.1f} s, {num_envs * steps / (t2 - t1):,.0f} steps/s "
          f"on {jax.devices()[0].device_kind}")
    if not bool(ok):
        raise SystemExit("self-check failed: non-finite physics under random actions")
