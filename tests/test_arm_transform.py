"""Arms from other libraries, simulated by transformed copies of assets/arm9.xml: the whole
arm rotated in space, a hinge axis tilted, hinge axes mirrored, gravity along the hinges.

The plane of motion, gravity's direction in it and the zero-angle directions are read from
the model (bgcb_jax.env.arm), so a rotated copy is the same task in the same 2-D coordinates,
and a tilted one follows MuJoCo's own kinematics."""

import dataclasses
import math
import xml.etree.ElementTree as ET
from pathlib import Path

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from scipy.optimize import lsq_linear
from scipy.spatial.transform import Rotation

from bgcb_jax import train
from bgcb_jax.config import PROJECT_ROOT, ConfigError, EnvConfig
from bgcb_jax.env import arm as A
from bgcb_jax.env import make_env, observe, reset_to, reward

ARM9 = PROJECT_ROOT / "assets" / "arm9.xml"
RESULTS = PROJECT_ROOT / "experiments" / "results"
ROT = Rotation.from_rotvec([0.7, -1.1, 0.4])  # an arbitrary rotation, 77° about a skew axis


def _write(tmp: Path, name: str, edit) -> str:
    tree = ET.parse(ARM9)
    edit(tree.getroot())
    path = tmp / name
    tree.write(path)
    return str(path)


def _body(root, name):
    return root.find(f".//body[@name='{name}']")


def _joint(root, name):
    return root.find(f".//joint[@name='{name}']")


def _rotate(root, rot=ROT):
    """The whole arm (its root body, so every body, site and wrap geom) and gravity."""
    torso = _body(root, "torso")
    pos = np.array(torso.get("pos").split(), float)
    torso.set("pos", " ".join(f"{x:.17g}" for x in rot.apply(pos)))
    x, y, z, w = rot.as_quat()
    torso.set("quat", f"{w:.17g} {x:.17g} {y:.17g} {z:.17g}")
    opt = root.find("option")
    g = np.array(opt.get("gravity").split(), float)
    opt.set("gravity", " ".join(f"{x:.17g}" for x in rot.apply(g)))


def _tilt_elbow(deg):
    def edit(root):
        t = math.radians(deg)
        _joint(root, "elbow").set("axis", f"0 {math.sin(t):.17g} {math.cos(t):.17g}")
    return edit


def _mirror_elbow(root):
    """Elbow axis −z with the range negated: the same arm, elbow angles of opposite sign."""
    _joint(root, "elbow").set("axis", "0 0 -1")
    _joint(root, "elbow").set("range", "-150 0")


def _offset_elbow_reference(root):
    """The elbow's angle as drawn is 30° (MJCF ``ref``), its range shifted to match: the same
    arm, elbow angles 30° larger."""
    _joint(root, "elbow").set("ref", "30")
    _joint(root, "elbow").set("range", "30 180")


def _gravity_along_axes(root):
    root.find("option").set("gravity", "0 0 -9.81")


@pytest.fixture(scope="module")
def arms(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("arms")
    return {
        "rotated": _write(tmp, "rotated.xml", _rotate),
        "tilted": _write(tmp, "tilted.xml", _tilt_elbow(3.0)),
        "tilted_rotated": _write(tmp, "tilted_rotated.xml",
                                 lambda r: (_tilt_elbow(3.0)(r), _rotate(r))),
        "too_tilted": _write(tmp, "too_tilted.xml", _tilt_elbow(8.0)),
        "mirrored": _write(tmp, "mirrored.xml", _mirror_elbow),
        "horizontal": _write(tmp, "horizontal.xml", _gravity_along_axes),
        "offset": _write(tmp, "offset.xml", _offset_elbow_reference),
    }


def _site_2d(m, g, q):
    """MuJoCo's wrist site at q, projected into the arm's plane basis (u, v)."""
    d = mujoco.MjData(m)
    d.qpos[:] = q
    mujoco.mj_kinematics(m, d)
    return np.asarray(g.plane[:2]) @ d.site("wrist").xpos


def _posture_grid(arm, n=9):
    lo, hi = arm.joint_range[:, 0], arm.joint_range[:, 1]
    return np.stack(np.meshgrid(*(np.linspace(lo[i], hi[i], n) for i in range(2)),
                                indexing="ij"), -1).reshape(-1, 2)


# ----------------------------------------------------------------------------- rotation

def test_rotated_arm_is_the_same_task_in_the_same_coordinates(env, arms):
    rot = make_env(dataclasses.replace(env.cfg, model_path=arms["rotated"]))
    g0, g = env.arm.geometry, rot.arm.geometry
    assert g.chain is None, "rotation keeps the axes parallel: the planar formulas stay exact"
    np.testing.assert_allclose(g.plane, ROT.apply(np.asarray(g0.plane)), atol=1e-12)
    planar = [np.r_[x.shoulder, x.l1, x.l2, x.beta1, x.beta2] for x in (g, g0)]
    np.testing.assert_allclose(*planar, atol=1e-12)  # shoulder, lengths, zero angles
    assert rot.cfg.center == env.cfg.center and rot.cfg.radius == env.cfg.radius
    for q in _posture_grid(env.arm, 5):
        np.testing.assert_allclose(_site_2d(rot.arm.mj_model, g, q),
                                   _site_2d(env.arm.mj_model, g0, q), atol=1e-9)
        np.testing.assert_allclose(A.forward_kinematics(g, q, np),
                                   _site_2d(rot.arm.mj_model, g, q), atol=1e-9)
    # The circle computed from the reach is the same circle: reach and holdability are
    # properties of the arm, not of where it stands.
    auto = dict(center=None, radius=None)
    assert (A.check_arm(dataclasses.replace(rot.cfg, **auto)).cfg
            == dataclasses.replace(A.check_arm(dataclasses.replace(env.cfg, **auto)).cfg,
                                   model_path=arms["rotated"]))


def _p7():
    from bgcb_jax import config as config_lib
    from bgcb_jax.training import policy_file

    params, meta = policy_file.restore_policy(
        RESULTS / "policies" / "cpu_onestep_seed0_2026-12-14.msgpack")
    return params, config_lib.from_dict(meta["config"]).env


def _gym_episode(cfg, act, start, target):
    """One episode of the Gymnasium (MuJoCo C) task: final error, return, wrist path."""
    from bgcb_jax.env.gym import ArmReachEnv

    g = ArmReachEnv(cfg)
    obs, info = g.reset(seed=0, options={"start": start, "target": target})
    ret, path = 0.0, [info["wrist"]]
    for _ in range(cfg.episode_steps):
        obs, r, _, trunc, info = g.step(np.asarray(act(obs)))
        ret += r
        path.append(info["wrist"])
    assert trunc and not info["diverged"]
    return info["distance"], ret, np.stack(path)


def test_published_policy_reaches_the_same_on_the_rotated_arm(arms):
    """P7's policy (the cpu preset, 2.4 M steps) on 4 evaluation pairs, on arm9 and on its
    rotated copy, stepped by MuJoCo C (the Gymnasium env: no MJX compile): physics in a
    rotated world frame differs only by rounding, so the final errors, returns and wrist
    paths agree. (The same through MJX: the slow test below.)"""
    pytest.importorskip("gymnasium")
    from bgcb_jax.agent.losses import deterministic_action
    from bgcb_jax.training.evaluation import eval_pairs

    params, cfg = _p7()
    act = jax.jit(lambda o: deterministic_action(params, o))
    starts, targets = (np.asarray(x, np.float64) for x in eval_pairs(make_env(cfg), 4))
    out = [[_gym_episode(c, act, s, t) for s, t in zip(starts, targets, strict=True)]
           for c in (cfg, dataclasses.replace(cfg, model_path=arms["rotated"]))]
    (err0, ret0, path0), (err1, ret1, path1) = (map(np.asarray, zip(*o, strict=True))
                                                for o in out)
    assert np.all(err0 < 0.01), err0  # the policy reaches on its own arm (< 10 mm)
    np.testing.assert_allclose(err1, err0, atol=1e-4)
    np.testing.assert_allclose(ret1, ret0, rtol=1e-4)
    np.testing.assert_allclose(path1, path0, atol=1e-4)


@pytest.mark.slow
def test_published_policy_reaches_the_same_on_the_rotated_arm_in_mjx(arms):
    """As above through the MJX task and the evaluation protocol (two compiles, minutes on a
    2-core CPU): float32 physics in a rotated frame, so a closed loop of 500 steps drifts by
    a fraction of a millimetre, and a threshold crossing may shift by a step."""
    from bgcb_jax.training.evaluation import eval_pairs, evaluate

    params, cfg = _p7()
    envs = [make_env(cfg), make_env(dataclasses.replace(cfg, model_path=arms["rotated"]))]
    starts, targets = eval_pairs(envs[0], 4)
    res = [evaluate(e, params, starts, targets, record_path=True) for e in envs]
    err = [np.asarray(r.final_error) for r in res]
    assert np.all(err[0] < 0.01), err[0]
    np.testing.assert_allclose(err[1], err[0], atol=5e-4)
    # the return counts the bonus per step inside δ: a crossing a few steps apart is allowed
    np.testing.assert_allclose(res[1].ep_return, res[0].ep_return, rtol=1e-3,
                               atol=3 * cfg.bonus)
    np.testing.assert_allclose(res[1].wrist_path, res[0].wrist_path, atol=1e-3)


def test_rotated_arm_observes_and_rewards_the_same(env, arms):
    """The MJX task at the same starts: observation (q, q̇, x*, x, x* − x, ‖u‖²) and reward
    agree to float32 rounding (the coordinates are the plane's, so no rotation remains)."""
    from bgcb_jax.training.evaluation import eval_pairs

    envs = [env, make_env(dataclasses.replace(env.cfg, model_path=arms["rotated"]))]
    starts, targets = eval_pairs(env, 4)
    u = jnp.linspace(0.0, 1.0, 9)
    for p, t in zip(starts, targets, strict=True):
        obs, rew = [], []
        for e in envs:
            s = reset_to(e, p, t, jax.random.PRNGKey(0))
            d = s.data.replace(qvel=jnp.array([0.8, -1.7]), ctrl=u)  # moving, muscles on
            obs.append(observe(e, d, s.target))
            rew.append(reward(e, d, s.target, u))
        np.testing.assert_allclose(obs[1], obs[0], atol=1e-6)
        np.testing.assert_allclose(rew[1], rew[0], rtol=1e-6)


# ----------------------------------------------------------------------------- tilted axes

@pytest.mark.parametrize("name", ["tilted", "tilted_rotated"])
def test_tilted_elbow_follows_mujoco_kinematics(arms, name):
    """Elbow axis 3° off the shoulder's: the arm loads, its circle passes the reach and
    holdability checks, and FK, the wrist velocity and IK equal MuJoCo's over a posture grid
    (float64 and the float32 JAX path)."""
    env = make_env(EnvConfig(model_path=arms[name]))
    g, m = env.arm.geometry, env.arm.mj_model
    assert g.chain is not None
    n = np.asarray(g.plane[2])
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    assert math.degrees(math.acos(abs(n @ d.xaxis[0]))) == pytest.approx(1.5, abs=1e-6)
    qs = _posture_grid(env.arm)
    site = np.stack([_site_2d(m, g, q) for q in qs])
    fk64 = A.forward_kinematics(g, qs, np)
    fk32 = np.asarray(jax.jit(lambda q: A.forward_kinematics(g, q))(jnp.float32(qs)))
    assert np.abs(fk64 - site).max() < 1e-9
    assert np.abs(fk32 - site).max() < 1e-4  # 0.1 mm
    planar = A.forward_kinematics(g._replace(chain=None), qs, np)
    assert np.abs(planar - site).max() > 1e-4, "the planar formulas would be off here"
    # Wrist velocity against MuJoCo's site Jacobian, projected into the plane.
    jacp = np.zeros((3, m.nv))
    qd = np.array([1.3, -0.7])
    for q in qs[::7]:
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        mujoco.mj_jacSite(m, d, jacp, None, d.site("wrist").id)
        np.testing.assert_allclose(A.wrist_velocity(g, q, qd, np),
                                   np.asarray(g.plane[:2]) @ jacp @ qd, atol=1e-9)
    # IK on the circle: MuJoCo puts the wrist back on each point, inside the joint ranges.
    pts = A.circle_grid(env.cfg.center, env.cfg.radius)
    q = np.asarray(jax.jit(lambda p: A.inverse_kinematics(g, p))(jnp.float32(pts)), np.float64)
    assert np.all((q >= env.arm.joint_range[:, 0]) & (q <= env.arm.joint_range[:, 1]))
    assert max(np.linalg.norm(_site_2d(m, g, qi) - p) for qi, p in zip(q, pts, strict=True)) < 1e-4
    # The MJX task's observation at a reset: x is the wrist MuJoCo puts at IK(start).
    s = reset_to(env, jnp.float32(pts[3]), jnp.float32(pts[7]), jax.random.PRNGKey(0))
    obs = np.asarray(observe(env, s.data, s.target))
    np.testing.assert_allclose(obs[6:8], _site_2d(m, g, obs[:2].astype(np.float64)), atol=1e-4)
    np.testing.assert_allclose(obs[6:8], pts[3], atol=1e-4)


def test_tilted_arm_in_the_gymnasium_env(arms):
    """MuJoCo C steps the tilted arm; the env's wrist is MuJoCo's site, projected."""
    pytest.importorskip("gymnasium")
    from bgcb_jax.env.gym import ArmReachEnv

    g = ArmReachEnv(EnvConfig(model_path=arms["tilted"]))
    _, info = g.reset(seed=3)
    rng = np.random.default_rng(0)
    for _ in range(50):
        obs, _, _, _, info = g.step(rng.uniform(-1, 1, g.action_space.shape))
        mujoco.mj_kinematics(g.model, g.data)
        site = np.asarray(g.geometry.plane[:2]) @ g.data.site("wrist").xpos
        np.testing.assert_allclose(info["wrist"], site, atol=1e-9)
        np.testing.assert_allclose(obs[6:8], site, atol=1e-6)


def test_tilted_circle_is_holdable_by_bounded_least_squares(arms):
    """An independent solver for the holdability check: scipy's bounded least squares finds
    activations in [0, 1]^9 that balance gravity wherever the zonotope test says so."""
    chk = A.check_arm(EnvConfig(model_path=arms["tilted"]))
    m, g = chk.model, chk.geometry
    qadr = [int(m.jnt_qposadr[j]) for j in chk.joint_ids]
    dofs = [int(m.jnt_dofadr[j]) for j in chk.joint_ids]
    q = A.inverse_kinematics(g, A.circle_grid(chk.cfg.center, chk.cfg.radius, 20), np)
    need, passive, cols = A.muscle_torques(m, qadr, dofs, q)
    assert np.all(A.holdable(need, passive, cols))
    for b, p, c in zip(need, passive, cols, strict=True):
        x = lsq_linear(c, b - p, bounds=(0, 1)).x
        assert np.abs(c @ x + p - b).max() < A.HOLD_TOL
    # and a torque beyond what the muscles span is refused by both
    far = need[0] + np.array([1e3, 0.0])
    assert not A.holdable(far, passive[0], cols[0])
    x = lsq_linear(cols[0], far - passive[0], bounds=(0, 1)).x
    assert np.abs(cols[0] @ x + passive[0] - far).max() > A.HOLD_TOL


def test_non_planar_or_degenerate_arms_are_refused(arms, tmp_path, capsys):
    cfg = EnvConfig(model_path=arms["too_tilted"])
    with pytest.raises(ConfigError, match=r"^env\.axis_tolerance_deg: .*'elbow'.* 8\.00° apart"
                                          r".*at most env\.axis_tolerance_deg = 5°"):
        A.check_arm(cfg)
    assert A.check_arm(dataclasses.replace(cfg, axis_tolerance_deg=10.0)).geometry.chain
    # A wrist site on the elbow's axis leaves no forearm.
    def no_forearm(root):
        root.find(".//site[@name='wrist']").set("pos", "0 0 0.01")
    with pytest.raises(ConfigError, match=r"^env\.wrist_site: 'wrist' lies 0\.00 mm from the "
                                          r"elbow's anchor .*links of at least 10 mm"):
        A.check_arm(EnvConfig(model_path=_write(tmp_path, "no_forearm.xml", no_forearm)))
    # A model MJX cannot simulate (here its implicit integrator).
    def implicit(root):
        root.find("option").set("integrator", "implicit")
    with pytest.raises(ConfigError, match=r"^env\.model_path: .* uses a feature MJX does not "
                                          r"simulate: .*IMPLICIT"):
        A.load_arm(EnvConfig(model_path=_write(tmp_path, "implicit.xml", implicit)))
    # The training command refuses it before anything compiles, exit code 2.
    rc = train.main(["--env.model-path", arms["too_tilted"], "--run-dir", str(tmp_path / "r")])
    assert rc == 2 and "env.axis_tolerance_deg" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()


# ----------------------------------------------------------------------------- other frames

@pytest.mark.parametrize("name, scale, shift", [("mirrored", -1.0, 0.0),
                                                 ("offset", 1.0, math.radians(30))])
def test_mirrored_or_offset_elbow_is_the_same_arm(env, arms, name, scale, shift):
    """Elbow angle q2' = scale·q2 + shift: FK, wrist velocity and IK follow, and the computed
    start posture is still the flexed elbow."""
    g0 = env.arm.geometry
    chk = A.check_arm(EnvConfig(model_path=arms[name]))
    g = chk.geometry
    assert g.elbow_sign == scale and g.branch == 1 and g.chain is None
    qs = _posture_grid(env.arm, 5)
    qs2 = qs * [1.0, scale] + [0.0, shift]
    qd = np.array([0.4, 0.9])
    np.testing.assert_allclose(A.forward_kinematics(g, qs2, np),
                               A.forward_kinematics(g0, qs, np), atol=1e-12)
    np.testing.assert_allclose(A.wrist_velocity(g, qs2, qd * [1.0, scale], np),
                               A.wrist_velocity(g0, qs, qd, np), atol=1e-12)
    for q, q2 in zip(qs, qs2, strict=True):
        np.testing.assert_allclose(_site_2d(chk.model, g, q2), _site_2d(env.arm.mj_model, g0, q),
                                   atol=1e-12)
    pts = A.circle_grid(env.cfg.center, env.cfg.radius)
    np.testing.assert_allclose(A.inverse_kinematics(g, pts, np),
                               A.inverse_kinematics(g0, pts, np) * [1.0, scale] + [0.0, shift],
                               atol=1e-12)


def test_gravity_along_the_hinges_takes_the_upper_arm_as_u(arms):
    """A horizontal-plane arm: no in-plane gravity, so u is the upper arm's direction at the
    reference posture; FK still equals MuJoCo's site and the computed circle is held."""
    chk = A.check_arm(EnvConfig(model_path=arms["horizontal"], center=None, radius=None))
    g = chk.geometry
    np.testing.assert_allclose(g.plane, [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-12)
    assert g.beta1 == pytest.approx(0.0, abs=1e-12)
    qs = _posture_grid(chk, 5)
    site = np.stack([_site_2d(chk.model, g, q) for q in qs])
    np.testing.assert_allclose(A.forward_kinematics(g, qs, np), site, atol=1e-9)
    assert chk.cfg.radius > 0.1


# ----------------------------------------------------------------------------- the circle

def test_computed_circle_fits_the_arm9_workspace(env):
    auto = A.check_arm(dataclasses.replace(env.cfg, center=None, radius=None)).cfg
    assert 0.1 < auto.radius < 0.3
    around = A.check_arm(dataclasses.replace(env.cfg, radius=None)).cfg
    assert around.center == env.cfg.center and around.radius >= env.cfg.radius
    placed = A.check_arm(dataclasses.replace(env.cfg, center=None, radius=0.1)).cfg
    assert placed.radius == 0.1 and placed.center == auto.center


def test_circles_that_do_not_fit_are_refused(env, arms, tmp_path):
    c = env.cfg
    with pytest.raises(ConfigError, match=r"^env\.center, env\.radius: .* leaves the arm's "
                                          r"reach: .* from the shoulder, outside the wrist's "
                                          r"reach .*e\.g\. env\.center = "):
        A.check_arm(dataclasses.replace(c, radius=0.3))
    with pytest.raises(ConfigError, match=r"needs env\.shoulder_joint 'shoulder' at -1\d\d\.\d°,"
                                          r" outside its range \[-90\.0°, 150\.0°\]"):
        A.check_arm(dataclasses.replace(c, center=(-0.25, 0.62), radius=0.05))
    with pytest.raises(ConfigError, match=r"^env\.radius: got 0\.5; allowed: at most 0\.\d+ m"):
        A.check_arm(dataclasses.replace(c, center=None, radius=0.5))
    with pytest.raises(ConfigError, match=r"^env\.center: got \(2\.0000, 0\.0000\); allowed: "
                                          r"a point inside"):
        A.check_arm(dataclasses.replace(c, center=(2.0, 0.0), radius=None))

    def weak(root):  # muscles at a tenth of their force: too weak to hold the arm up
        for mus in root.iter("muscle"):
            if mus.get("force"):
                mus.set("force", f"{float(mus.get('force')) / 10:g}")

    with pytest.raises(ConfigError, match=r"^env\.center, env\.radius: .* is not holdable "
                                          r"against gravity: .* gravity needs .* N·m"):
        A.check_arm(dataclasses.replace(c, model_path=_write(tmp_path, "weak.xml", weak)))
