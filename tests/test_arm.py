"""The arm asset itself (MuJoCo C): geometry, moment arms, reachability, holdability."""

import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from scipy.optimize import lsq_linear

from bgcb_jax.env import forward_kinematics, inverse_kinematics
from bgcb_jax.env.arm import circle_grid

FLEXORS = {  # muscle -> joints it flexes (+1) or extends (-1)
    "TRIlong": {"shoulder": -1, "elbow": -1},
    "TRIlat": {"elbow": -1},
    "TRImed": {"elbow": -1},
    "BIClong": {"shoulder": +1, "elbow": +1},
    "BICshort": {"shoulder": +1, "elbow": +1},
    "BRA": {"elbow": +1},
    "DELT1": {"shoulder": +1},
    "DELT3": {"shoulder": -1},
    "BRD": {"elbow": +1},
}


def _kin(m, d, q):
    d.qpos[:] = q
    d.qvel[:] = 0
    mujoco.mj_forward(m, d)


def moment_arms(m, q, h=1e-6):
    """−∂L/∂q per muscle and joint: positive means the muscle's pull flexes the joint."""
    d = mujoco.MjData(m)
    out = np.zeros((m.nu, m.nv))
    for j in range(m.nv):
        e = np.zeros(m.nv)
        e[j] = h
        _kin(m, d, q + e)
        lp = d.actuator_length.copy()
        _kin(m, d, q - e)
        lm = d.actuator_length.copy()
        out[:, j] = -(lp - lm) / (2 * h)
    return out


def test_model_compiles_and_is_what_spec_says(env):
    m = env.arm.mj_model
    assert m.opt.timestep == pytest.approx(0.001)
    assert np.allclose(m.opt.gravity, [0, -9.81, 0])
    assert m.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CONTACT
    assert m.nu == 9 and m.nq == 2
    names = {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_ACTUATOR, i) for i in range(m.nu)}
    assert names == set(FLEXORS)
    assert np.all(m.actuator_dyntype == mujoco.mjtDyn.mjDYN_MUSCLE)


def test_wrist_at_p0(env):
    m = env.arm.mj_model
    d = mujoco.MjData(m)
    _kin(m, d, np.deg2rad([-10.0, 90.0]))
    wrist = d.site("wrist").xpos[:2]
    assert np.linalg.norm(wrist - np.array([0.177, 0.461])) < 1e-3


def test_kinematics_match_mujoco_sites(env):
    m = env.arm.mj_model
    d = mujoco.MjData(m)
    rng = np.random.default_rng(0)
    for _ in range(20):
        q = rng.uniform(env.arm.joint_range[:, 0], env.arm.joint_range[:, 1])
        _kin(m, d, q)
        fk = np.asarray(forward_kinematics(env.arm.geometry, jnp.asarray(q)))
        assert np.linalg.norm(fk - d.site("wrist").xpos[:2]) < 1e-5


@pytest.mark.parametrize("muscle", sorted(FLEXORS))
def test_moment_arm_signs_mid_range(env, muscle):
    m = env.arm.mj_model
    mid = env.arm.joint_range.mean(axis=1)
    ma = moment_arms(m, mid)
    i = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, muscle)
    for joint, jid in (("shoulder", 0), ("elbow", 1)):
        sign = FLEXORS[muscle].get(joint, 0)
        if sign == 0:
            assert abs(ma[i, jid]) < 1e-6, f"{muscle} should not cross the {joint}"
        else:
            assert sign * ma[i, jid] > 0.005, f"{muscle} at the {joint}: {ma[i, jid]:+.4f} m"
            assert abs(ma[i, jid]) < 0.08


def test_circle_reachable_and_ik_exact(env):
    m = env.arm.mj_model
    d = mujoco.MjData(m)
    pts = circle_grid(env.cfg.center, env.cfg.radius)
    q = np.asarray(inverse_kinematics(env.arm.geometry, jnp.asarray(pts, jnp.float32)))
    lo, hi = env.arm.joint_range[:, 0], env.arm.joint_range[:, 1]
    assert np.all(q >= lo) and np.all(q <= hi), "a point of the circle is outside joint limits"
    assert np.all(q[:, 1] > 0), "IK must take the elbow-flexed branch"
    for p, qi in zip(pts, q, strict=True):
        _kin(m, d, qi.astype(np.float64))
        assert np.linalg.norm(d.site("wrist").xpos[:2] - p) < 5e-4


def test_circle_holdable_against_gravity(env):
    """Some activation in [0,1]^9 balances gravity at rest (bounded least squares)."""
    m = env.arm.mj_model
    d = mujoco.MjData(m)
    pts = circle_grid(env.cfg.center, env.cfg.radius, n=20)
    q = np.asarray(inverse_kinematics(env.arm.geometry, jnp.asarray(pts, jnp.float32)))
    for qi in q.astype(np.float64):
        d.qpos[:] = qi
        d.qvel[:] = 0
        d.act[:] = 0
        mujoco.mj_forward(m, d)
        need = d.qfrc_bias.copy()  # gravity torque to be supplied by the muscles
        passive = d.qfrc_actuator.copy()
        cols = []
        for i in range(m.nu):
            d.act[:] = 0
            d.act[i] = 1
            mujoco.mj_forward(m, d)
            cols.append(d.qfrc_actuator - passive)
        A = np.stack(cols, 1)
        res = lsq_linear(A, need - passive, bounds=(0, 1))
        assert np.all(np.abs(A @ res.x + passive - need) < 0.01), (qi, res.x)


def test_start_up_compiles_the_arm_once(monkeypatch):
    """The start-up's check of the arm (before JAX starts) is what builds the environment: the
    MJCF is compiled and the task circle found once."""
    import mujoco

    from bgcb_jax.config import preset
    from bgcb_jax.env import arm as arm_lib
    from bgcb_jax.training import startup

    calls = []
    real = mujoco.MjModel.from_xml_path
    monkeypatch.setattr(arm_lib.mujoco.MjModel, "from_xml_path",
                        lambda path: calls.append(path) or real(path))
    started = startup.start(preset("cpu"))
    assert len(calls) == 1 and started.env.cfg.radius > 0
