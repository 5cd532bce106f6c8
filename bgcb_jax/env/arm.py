"""The arm: loading and validating an MJCF model, and its kinematics in the plane of motion.

Any two-hinge muscle arm can be plugged in through :class:`~bgcb_jax.config.EnvConfig`
(docs/arms.md): the joint and site names are looked up here, and everything the task needs
is read off the model itself at its reference posture (``qpos0``), not typed in:

- The plane of motion. Its normal n is the mean of the two hinge axes in the world frame
  (``data.xaxis``); the axes may be up to ``env.axis_tolerance_deg`` apart. In the plane,
  v points up (against gravity's in-plane part) and u = v × n, so positive shoulder angles
  turn u towards v. The task's 2-D coordinates of a point p are (p·u, p·v); for arm9 (both
  axes +z, gravity −y) that is (x, y).
- Kinematics. With parallel axes the wrist moves in the plane and the planar two-link
  formulas are exact. With axes a few degrees apart it does not: the wrist is then the
  rigid two-hinge chain MuJoCo computes (rotations about the world-frame axes through the
  anchors ``data.xanchor``, composed as ``mj_kinematics`` does), projected into the plane.
  :func:`forward_kinematics`, :func:`wrist_velocity` and :func:`inverse_kinematics` pick
  the formula from the :class:`Geometry`, so every caller shares one kinematics.
- The task circle and the start posture (:func:`check_arm`): the circle is checked, or
  computed when ``env.center`` / ``env.radius`` is None, so that every point of it is
  reachable within the joint ranges on the chosen inverse-kinematics branch and holdable
  against gravity by some muscle activation in [0, 1].
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import os
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from scipy import ndimage

from bgcb_jax.config import ConfigError, EnvConfig, resolve_model_path


def _import_mjx():
    # mjx probes for its optional warp backend at import and prints the failure; silence it.
    with contextlib.redirect_stdout(io.StringIO()):
        from mujoco import mjx
    return mjx


mjx = _import_mjx()

# Hinge axes closer than this (radians) count as parallel: the planar formulas are then exact
# to within 1e-9 × the arm's length, far below float32 resolution.
PARALLEL_RAD = 1e-9
REACH_TOL = 5e-4
"""A circle point counts as reached when the wrist at IK(p) is within this of p, metres."""
HOLD_TOL = 0.01
"""A posture counts as holdable when muscles balance gravity to this, N·m per joint."""
AUTO_MARGIN_DEG = 5.0
"""A computed circle keeps its postures this far inside the joint limits and this far from a
straight or fully folded elbow, degrees."""
IK_NEWTON_STEPS = 6
"""Newton steps refining planar IK on the chain (quadratic convergence; 3 reach 1e-12 m)."""
MIN_LINK = 0.01
"""Shortest upper arm or forearm (in the plane of motion) taken for a two-link arm, metres."""
REACH_POINTS, HOLD_POINTS = 50, 20
"""Points of the circle (:func:`circle_grid`) checked for reach and for holdability."""


class Chain(NamedTuple):
    """The rigid two-hinge chain at the reference posture, world frame (metres, unit axes).
    Wrist at q: s + R₁(Δq₁)[(e − s) + R₂(Δq₂)(w − e)], Rᵢ about axisᵢ, Δq = q − q0."""

    shoulder: tuple[float, float, float]
    axis1: tuple[float, float, float]
    elbow: tuple[float, float, float]
    axis2: tuple[float, float, float]
    wrist: tuple[float, float, float]
    q0: tuple[float, float]


class Geometry(NamedTuple):
    """Kinematics read off the model, in the plane's 2-D coordinates.

    Planar form (exact for parallel axes, an initial guess for IK otherwise):
    elbow = S + L1·e(β1 + q1); wrist = elbow + L2·e(β1 + q1 + β2 + σ·q2), σ = ``elbow_sign``.
    """

    shoulder: tuple[float, float]
    l1: float
    l2: float
    beta1: float
    beta2: float
    elbow_sign: float = 1.0
    """+1 when the elbow's hinge axis points along n, −1 when opposite (angles mirror)."""
    branch: int = 1
    """IK solution: +1 puts the forearm counter-clockwise of the upper arm (relative in-plane
    angle in [0, π]; arm9's flexed elbow), −1 clockwise."""
    wrap: tuple[float | None, float | None] = (0.0, None)
    """Centre of the 2π window IK angles are wrapped into, per joint; None: no wrapping."""
    plane: tuple[tuple[float, float, float], ...] = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0),
                                                     (0.0, 0.0, 1.0))
    """(u, v, n) in the world frame: 2-D coordinates are (p·u, p·v)."""
    chain: Chain | None = None
    """Set when the axes are not parallel: FK then follows the chain, not the planar form."""


class ArmCheck(NamedTuple):
    """What :func:`check_arm` found (MuJoCo C only)."""

    model: mujoco.MjModel
    joint_ids: tuple[int, int]
    site_id: int
    geometry: Geometry
    joint_range: np.ndarray  # (2, 2) radians; (−π, π) for an unlimited hinge
    cfg: EnvConfig  # the config with `center` and `radius` resolved to numbers


@dataclass(frozen=True, eq=False)
class Arm:
    """A loaded arm: the MuJoCo C model, its MJX copy, and the indices the task needs."""

    mj_model: mujoco.MjModel
    mjx_model: object
    qpos_adr: tuple[int, int]
    dof_adr: tuple[int, int]
    geometry: Geometry
    joint_range: np.ndarray  # (2, 2) radians
    nu: int
    cfg: EnvConfig
    """The config it was loaded from, with ``center`` and ``radius`` resolved to numbers."""

    @property
    def action_dim(self) -> int:
        return self.nu


def validate_model_path(path: str) -> Path:
    p = resolve_model_path(path)
    if not p.is_file():
        raise ConfigError(f"env.model_path: {path!r} does not exist; give an MJCF (.xml) file")
    head = p.read_text(errors="replace")[:4096]
    if "<mujoco" not in head:
        raise ConfigError(f"env.model_path: {path!r} is not MJCF (no <mujoco> element)")
    return p


def load_arm(cfg: EnvConfig, check: ArmCheck | None = None) -> Arm:
    """Load and check the model named by ``cfg``; every failure names the config field.
    ``check``: :func:`check_arm`'s result for ``cfg`` where the caller has it already (the
    start-up checks before it starts JAX), so the model is compiled and its circle found
    once."""
    c = check_arm(cfg) if check is None else check
    m = c.model
    try:
        # On this process's own device: MJX's default, jax.devices()[0], belongs to process
        # 0 in a multi-process run, and a jitted function cannot close over an array that
        # lives on another process's device.
        mjx_model = mjx.put_model(m, device=jax.local_devices()[0])
    except NotImplementedError as e:
        raise ConfigError(f"env.model_path: {cfg.model_path!r} uses a feature MJX does not "
                          f"simulate: {e}") from e
    return Arm(
        mj_model=m,
        mjx_model=mjx_model,
        qpos_adr=tuple(int(m.jnt_qposadr[j]) for j in c.joint_ids),
        dof_adr=tuple(int(m.jnt_dofadr[j]) for j in c.joint_ids),
        geometry=c.geometry,
        joint_range=c.joint_range,
        nu=int(m.nu),
        cfg=c.cfg,
    )


def check_arm(cfg: EnvConfig) -> ArmCheck:
    """MuJoCo C only (no device memory, no compile): the model compiles; it has the named
    hinges, in one chain from the world to the named wrist site, with axes parallel within
    ``env.axis_tolerance_deg``; and the task circle (given, or computed when None) is
    reachable and holdable. Every failure is a :class:`ConfigError` naming the field."""
    path = validate_model_path(cfg.model_path)
    try:
        m = mujoco.MjModel.from_xml_path(os.fspath(path))
    except (ValueError, mujoco.FatalError) as e:
        raise ConfigError(f"env.model_path: {str(path)!r} does not compile: {e}") from e
    m.opt.iterations = cfg.solver_iterations
    jids = []
    for field, name in (("env.shoulder_joint", cfg.shoulder_joint),
                        ("env.elbow_joint", cfg.elbow_joint)):
        j = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)
        if j < 0:
            names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, i) for i in range(m.njnt)]
            raise ConfigError(f"{field}: joint {name!r} is not in the model; it has {names}")
        if m.jnt_type[j] != mujoco.mjtJoint.mjJNT_HINGE:
            kind = mujoco.mjtJoint(m.jnt_type[j]).name.removeprefix("mjJNT_").lower()
            raise ConfigError(f"{field}: joint {name!r} is a {kind} joint; allowed: a hinge")
        jids.append(j)
    sid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, cfg.wrist_site)
    if sid < 0:
        names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_SITE, i) for i in range(m.nsite)]
        raise ConfigError(f"env.wrist_site: site {cfg.wrist_site!r} is not in the model; "
                          f"it has {names}")
    if m.nu < 1:
        raise ConfigError(f"env.model_path: {str(path)!r} has no actuators")
    _check_chain(cfg, m, jids, sid)
    joint_range = np.stack([m.jnt_range[j] if m.jnt_limited[j] else (-np.pi, np.pi)
                            for j in jids])
    geometry = _read_geometry(cfg, m, jids, sid, joint_range)
    dofs = [int(m.jnt_dofadr[j]) for j in jids]
    qadr = [int(m.jnt_qposadr[j]) for j in jids]
    center, radius = _task_circle(cfg, m, qadr, dofs, geometry, joint_range)
    resolved = dataclasses.replace(cfg, center=center, radius=radius)
    return ArmCheck(m, (jids[0], jids[1]), sid, geometry, joint_range, resolved)


def _check_chain(cfg: EnvConfig, m: mujoco.MjModel, jids: list[int], sid: int) -> None:
    """The joints between the world and the wrist site are the elbow, then the shoulder."""
    found, b = [], int(m.site_bodyid[sid])
    while b > 0:
        adr, num = int(m.body_jntadr[b]), int(m.body_jntnum[b])
        found += reversed(range(adr, adr + num))
        b = int(m.body_parentid[b])
    if found != [jids[1], jids[0]]:
        names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j) for j in reversed(found)]
        raise ConfigError(
            f"env.wrist_site: the bodies from the world to site {cfg.wrist_site!r} carry the "
            f"joints {names}; allowed: exactly [env.shoulder_joint, env.elbow_joint] = "
            f"{[cfg.shoulder_joint, cfg.elbow_joint]}, in that order")


def _unit(x: np.ndarray) -> np.ndarray:
    return x / np.linalg.norm(x)


def _read_geometry(cfg: EnvConfig, m: mujoco.MjModel, jids: list[int], sid: int,
                   joint_range: np.ndarray) -> Geometry:
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)  # the reference posture qpos0
    a1, a2 = d.xaxis[jids[0]].copy(), d.xaxis[jids[1]].copy()
    cos = float(np.dot(a1, a2))
    sign = 1.0 if cos >= 0 else -1.0
    angle = float(np.arccos(np.clip(abs(cos), 0.0, 1.0)))
    if np.degrees(angle) > cfg.axis_tolerance_deg:
        raise ConfigError(
            f"env.axis_tolerance_deg: the hinge axes of env.shoulder_joint {cfg.shoulder_joint!r}"
            f" {_fmt(a1, 3)} and env.elbow_joint {cfg.elbow_joint!r} {_fmt(a2, 3)} are "
            f"{np.degrees(angle):.2f}° apart (world frame, reference posture); allowed: at most "
            f"env.axis_tolerance_deg = {cfg.axis_tolerance_deg:g}° (a planar arm)")
    n = _unit(a1 + sign * a2)
    g = np.asarray(m.opt.gravity, np.float64)
    g_in = g - np.dot(g, n) * n
    s3 = d.xanchor[jids[0]].copy()
    e3 = d.xanchor[jids[1]].copy()
    w3 = d.site_xpos[sid].copy()
    if np.linalg.norm(g_in) > 1e-6 * np.linalg.norm(g):
        v = -g_in / np.linalg.norm(g_in)
        u = np.cross(v, n)
    else:  # gravity along n (or none): u along the upper arm at the reference posture
        u = _unit((e3 - s3) - np.dot(e3 - s3, n) * n)
        v = np.cross(n, u)
    basis = np.stack([u, v])  # (2, 3)
    s, e, w = basis @ s3, basis @ e3, basis @ w3
    u1, u2 = e - s, w - e
    for field, name, link, what in (("env.elbow_joint", cfg.elbow_joint, u1, "shoulder's"),
                                    ("env.wrist_site", cfg.wrist_site, u2, "elbow's")):
        if np.linalg.norm(link) < MIN_LINK:
            raise ConfigError(
                f"{field}: {name!r} lies {np.linalg.norm(link) * 1e3:.2f} mm from the {what} "
                f"anchor in the plane of motion; allowed: a two-link arm, links of at least "
                f"{MIN_LINK * 1e3:g} mm")
    b1 = float(np.arctan2(u1[1], u1[0]))
    b2 = float(np.arctan2(u2[1], u2[0]) - b1)
    q0 = (float(m.qpos0[m.jnt_qposadr[jids[0]]]), float(m.qpos0[m.jnt_qposadr[jids[1]]]))
    # MuJoCo turns a hinge by q − qpos0; fold qpos0 into the zero-angle directions.
    beta1, beta2 = b1 - q0[0], b2 - sign * q0[1]
    branch = _branch(cfg, beta2, sign, joint_range[1])
    wrap1 = 0.0 if joint_range[0, 0] >= -np.pi and joint_range[0, 1] <= np.pi else float(
        joint_range[0].mean())
    # IK's elbow angle σ(φ2 − β2), φ2 ∈ branch·[0, π]: wrap it only if that window can miss
    # the joint range's 2π window.
    lo2 = min(sign * (-beta2), sign * (branch * np.pi - beta2))
    c2 = float(joint_range[1].mean())
    wrap2 = None if c2 - np.pi <= lo2 and lo2 + np.pi <= c2 + np.pi else c2
    chain = None
    if angle > PARALLEL_RAD:
        chain = Chain(*(tuple(float(x) for x in p) for p in (s3, a1, e3, a2, w3)), q0=q0)
    return Geometry((float(s[0]), float(s[1])), float(np.linalg.norm(u1)),
                    float(np.linalg.norm(u2)), beta1, beta2, sign, branch, (wrap1, wrap2),
                    tuple(tuple(float(x) for x in p) for p in (u, v, n)), chain)


def _branch(cfg: EnvConfig, beta2: float, sign: float, elbow_range: np.ndarray) -> int:
    if cfg.elbow_branch == "positive":
        return 1
    if cfg.elbow_branch == "negative":
        return -1
    # auto: the side on which most of the elbow's range bends the forearm
    q2 = np.linspace(elbow_range[0], elbow_range[1], 181)
    phi = np.mod(beta2 + sign * q2 + np.pi, 2 * np.pi) - np.pi
    return 1 if np.mean(phi > 0) >= np.mean(phi < 0) else -1


def _fmt(x, digits: int = 4) -> str:
    return "(" + ", ".join(f"{float(v):.{digits}f}" for v in x) + ")"


# ----------------------------------------------------------------------------- kinematics

def _elbow(g: Geometry, q2):
    return q2 if g.elbow_sign > 0 else -q2


def _rotate(axis, angle, x, xp):
    """Rodrigues: x turned by ``angle`` about the unit ``axis`` (broadcast over leading axes)."""
    a = xp.asarray(axis)
    c, s = xp.cos(angle)[..., None], xp.sin(angle)[..., None]
    return x * c + xp.cross(a, x) * s + a * xp.sum(a * x, axis=-1, keepdims=True) * (1 - c)


def _chain_points(g: Geometry, q, xp):
    """World-frame (wrist − shoulder, wrist − elbow, turned elbow axis) at q."""
    ch = g.chain
    s, e, w = (xp.asarray(p) for p in (ch.shoulder, ch.elbow, ch.wrist))
    dq1, dq2 = q[..., 0] - ch.q0[0], q[..., 1] - ch.q0[1]
    fore = _rotate(ch.axis2, dq2, w - e, xp)
    sw = _rotate(ch.axis1, dq1, (e - s) + fore, xp)
    ew = _rotate(ch.axis1, dq1, fore, xp)
    a2 = _rotate(ch.axis1, dq1, xp.asarray(ch.axis2), xp)
    return sw, ew, a2


def _project(g: Geometry, p, xp):
    u, v = xp.asarray(g.plane[0]), xp.asarray(g.plane[1])
    return xp.stack([xp.sum(p * u, axis=-1), xp.sum(p * v, axis=-1)], axis=-1)


def _chain_jacobian(g: Geometry, q, xp):
    """(wrist, ∂wrist/∂q1, ∂wrist/∂q2), each in 2-D plane coordinates."""
    sw, ew, a2 = _chain_points(g, q, xp)
    wrist = xp.asarray(g.chain.shoulder) + sw
    d1 = xp.cross(xp.asarray(g.chain.axis1), sw)
    d2 = xp.cross(a2, ew)
    return _project(g, wrist, xp), _project(g, d1, xp), _project(g, d2, xp)


def forward_kinematics(g: Geometry, q, xp=jnp):
    """Wrist position in the plane's 2-D coordinates for joint angles q = (shoulder, elbow),
    radians. ``xp`` is the array module (``jax.numpy``, or ``numpy`` for the MuJoCo-C
    Gymnasium env)."""
    if g.chain is not None:
        return _chain_jacobian(g, q, xp)[0]
    a1 = g.beta1 + q[..., 0]
    a2 = a1 + g.beta2 + _elbow(g, q[..., 1])
    x = g.shoulder[0] + g.l1 * xp.cos(a1) + g.l2 * xp.cos(a2)
    y = g.shoulder[1] + g.l1 * xp.sin(a1) + g.l2 * xp.sin(a2)
    return xp.stack([x, y], axis=-1)


def wrist_velocity(g: Geometry, q, qdot, xp=jnp):
    """Linear wrist velocity J(q)·q̇ in the plane (analytic Jacobian of
    :func:`forward_kinematics`)."""
    if g.chain is not None:
        _, j1, j2 = _chain_jacobian(g, q, xp)
        return j1 * qdot[..., 0:1] + j2 * qdot[..., 1:2]
    a1 = g.beta1 + q[..., 0]
    a2 = a1 + g.beta2 + _elbow(g, q[..., 1])
    w1, w2 = qdot[..., 0], qdot[..., 0] + _elbow(g, qdot[..., 1])
    vx = -g.l1 * xp.sin(a1) * w1 - g.l2 * xp.sin(a2) * w2
    vy = g.l1 * xp.cos(a1) * w1 + g.l2 * xp.cos(a2) * w2
    return xp.stack([vx, vy], axis=-1)


def _wrap(q, centre, xp):
    if centre is None:
        return q
    if centre == 0.0:
        return xp.mod(q + xp.pi, 2 * xp.pi) - xp.pi
    return xp.mod(q - centre + xp.pi, 2 * xp.pi) - xp.pi + centre


def _planar_ik(g: Geometry, p, xp):
    d = p - xp.asarray(g.shoulder)
    r2 = xp.sum(d * d, axis=-1)
    c2 = (r2 - g.l1**2 - g.l2**2) / (2 * g.l1 * g.l2)
    phi2 = xp.arccos(xp.clip(c2, -1.0, 1.0))
    if g.branch < 0:
        phi2 = -phi2
    phi1 = xp.arctan2(d[..., 1], d[..., 0]) - xp.arctan2(
        g.l2 * xp.sin(phi2), g.l1 + g.l2 * xp.cos(phi2)
    )
    q1 = _wrap(phi1 - g.beta1, g.wrap[0], xp)
    q2 = _wrap(_elbow(g, phi2 - g.beta2), g.wrap[1], xp)
    return xp.stack([q1, q2], axis=-1)


def inverse_kinematics(g: Geometry, p, xp=jnp):
    """Joint angles putting the wrist at p on the branch ``g.branch`` (arm9: elbow flexed,
    relative elbow angle ≥ 0). On a chain, Newton steps refine the planar solution."""
    q = _planar_ik(g, p, xp)
    if g.chain is None:
        return q
    for _ in range(IK_NEWTON_STEPS):
        x, j1, j2 = _chain_jacobian(g, q, xp)
        r = p - x
        det = j1[..., 0] * j2[..., 1] - j2[..., 0] * j1[..., 1]
        ok = xp.abs(det) > 1e-12
        det = xp.where(ok, det, 1.0)
        dq1 = (j2[..., 1] * r[..., 0] - j2[..., 0] * r[..., 1]) / det
        dq2 = (j1[..., 0] * r[..., 1] - j1[..., 1] * r[..., 0]) / det
        q = q + xp.where(ok[..., None], xp.stack([dq1, dq2], axis=-1), 0.0)
    return q


# ----------------------------------------------------------------------------- the task circle

def circle_grid(center, radius: float, n: int = REACH_POINTS) -> np.ndarray:
    """n points covering the circle: a sunflower spiral (even by area) including the rim."""
    k = np.arange(n)
    r = radius * np.sqrt((k + 0.5) / n)
    r[-1] = radius
    th = k * np.pi * (3 - np.sqrt(5))
    return np.asarray(center, np.float64) + np.stack([r * np.cos(th), r * np.sin(th)], 1)


def muscle_torques(m: mujoco.MjModel, qadr, dofs, q: np.ndarray):
    """At rest in posture q (…, 2): the torque gravity asks of the muscles (qfrc_bias −
    qfrc_passive), the muscles' passive torque (all activations 0) and each actuator's extra
    torque at full activation, on the two arm joints: shapes (…, 2), (…, 2), (…, 2, nu)."""
    d = mujoco.MjData(m)
    flat = np.asarray(q, np.float64).reshape(-1, 2)
    need = np.zeros((len(flat), 2))
    passive = np.zeros((len(flat), 2))
    cols = np.zeros((len(flat), 2, m.nu))
    for k, qk in enumerate(flat):
        d.qpos[:] = m.qpos0
        d.qpos[qadr] = qk
        d.qvel[:] = 0
        d.act[:] = 0
        d.ctrl[:] = 0
        mujoco.mj_forward(m, d)
        need[k] = (d.qfrc_bias - d.qfrc_passive)[dofs]
        passive[k] = d.qfrc_actuator[dofs]
        for i in range(m.nu):
            adr = m.actuator_actadr[i]
            if adr >= 0:  # activation state (muscles): force follows act, not ctrl
                d.act[adr + m.actuator_actnum[i] - 1] = 1
            else:
                d.ctrl[i] = 1
            mujoco.mj_forward(m, d)
            cols[k, :, i] = d.qfrc_actuator[dofs] - passive[k]
            d.act[:] = 0
            d.ctrl[:] = 0
    lead = np.shape(q)[:-1]
    return need.reshape(*lead, 2), passive.reshape(*lead, 2), cols.reshape(*lead, 2, m.nu)


def holdable(need: np.ndarray, passive: np.ndarray, cols: np.ndarray,
             tol: float = HOLD_TOL) -> np.ndarray:
    """Whether some activation x ∈ [0, 1]^nu gives ‖cols·x + passive − need‖∞ ≤ tol, exactly:
    the reachable torques form a zonotope in the plane, widened by the tolerance box, and a
    2-D zonotope is the intersection of the slabs normal to its generators."""
    gens = np.concatenate([cols, np.broadcast_to(2 * tol * np.eye(2), cols.shape[:-1] + (2,))],
                          axis=-1)  # (…, 2, k)
    centre = passive + 0.5 * cols.sum(-1)
    normals = np.stack([-gens[..., 1, :], gens[..., 0, :]], axis=-1)  # (…, k, 2)
    lhs = np.abs(np.einsum("...kc,...c->...k", normals, need - centre))
    rhs = 0.5 * np.abs(np.einsum("...kc,...cj->...kj", normals, gens)).sum(-1)
    return np.all(lhs <= rhs + 1e-12, axis=-1)


def _reach_problem(g: Geometry, joint_range: np.ndarray, pts: np.ndarray, margin: float = 0.0):
    """Per point: IK's q, whether the wrist reaches it with q inside the joint ranges (shrunk
    by ``margin`` radians, which then also keeps the elbow that far from straight or folded),
    how far FK(IK(p)) misses p, and p's distance from the shoulder."""
    q = inverse_kinematics(g, pts, np)
    miss = np.linalg.norm(forward_kinematics(g, q, np) - pts, axis=-1)
    lo, hi = joint_range[:, 0] + margin, joint_range[:, 1] - margin
    d = np.linalg.norm(pts - np.asarray(g.shoulder), axis=-1)
    phi2 = np.abs(np.mod(g.beta2 + g.elbow_sign * q[:, 1] + np.pi, 2 * np.pi) - np.pi)
    ok = (miss <= REACH_TOL) & np.all((q >= lo - 1e-9) & (q <= hi + 1e-9), axis=-1)
    if margin > 0:
        ok &= (phi2 >= margin) & (phi2 <= np.pi - margin)
    return q, ok, miss, d


def _posture(cfg: EnvConfig, q) -> str:
    return (f"{cfg.shoulder_joint} {np.degrees(q[0]):.1f}°, "
            f"{cfg.elbow_joint} {np.degrees(q[1]):.1f}°")


def _task_circle(cfg: EnvConfig, m, qadr, dofs, g: Geometry, joint_range: np.ndarray):
    """(center, radius): the configured numbers, checked; None ones computed first."""
    center, radius = cfg.center, cfg.radius
    if center is None or radius is None:
        center, radius = _computed_circle(cfg, m, qadr, dofs, g, joint_range)
    center = (float(center[0]), float(center[1]))
    radius = float(radius)
    where = (f"env.center, env.radius: the task circle (center {_fmt(center)}, radius "
             f"{radius:g} m)")

    def hint() -> str:
        if cfg.center is None and cfg.radius is None:
            return "set env.center and env.radius to a smaller circle inside the workspace"
        try:
            c, r = _computed_circle(dataclasses.replace(cfg, center=None, radius=None), m,
                                    qadr, dofs, g, joint_range)
        except ConfigError as e:
            return str(e)
        return (f"e.g. env.center = {_fmt(c, 3)}, env.radius = {r:g} (the largest circle "
                "inside the workspace; env.center = None, env.radius = None computes it)")

    pts = circle_grid(center, radius, REACH_POINTS)
    q, ok, miss, dist = _reach_problem(g, joint_range, pts)
    for k in np.flatnonzero(~ok):
        if miss[k] > REACH_TOL:
            lo, hi = abs(g.l1 - g.l2), g.l1 + g.l2
            why = (f"is {dist[k]:.4f} m from the shoulder, outside the wrist's reach "
                   f"({lo:.4f}–{hi:.4f} m)")
        else:
            j = 0 if not joint_range[0, 0] <= q[k, 0] <= joint_range[0, 1] else 1
            name = (cfg.shoulder_joint, cfg.elbow_joint)[j]
            field = ("env.shoulder_joint", "env.elbow_joint")[j]
            why = (f"needs {field} {name!r} at {np.degrees(q[k, j]):.1f}°, outside its range "
                   f"[{np.degrees(joint_range[j, 0]):.1f}°, {np.degrees(joint_range[j, 1]):.1f}°]"
                   f" (env.elbow_branch {cfg.elbow_branch!r}: "
                   f"{'positive' if g.branch > 0 else 'negative'})")
        raise ConfigError(f"{where} leaves the arm's reach: its point {_fmt(pts[k])} {why}; "
                          f"allowed: a circle the wrist reaches everywhere within the joint "
                          f"ranges; {hint()}")
    hold_pts = circle_grid(center, radius, HOLD_POINTS)
    qh = inverse_kinematics(g, hold_pts, np)
    need, passive, cols = muscle_torques(m, qadr, dofs, qh)
    good = holdable(need, passive, cols)
    for k in np.flatnonzero(~good):
        lo = passive[k] + np.minimum(cols[k], 0).sum(-1)
        hi = passive[k] + np.maximum(cols[k], 0).sum(-1)
        raise ConfigError(
            f"{where} is not holdable against gravity: at its point {_fmt(hold_pts[k])} "
            f"({_posture(cfg, qh[k])}) gravity needs {_fmt(need[k], 2)} N·m, and no muscle "
            f"activation in [0, 1]^{m.nu} supplies it within {HOLD_TOL} N·m (one joint at a "
            f"time the muscles span "
            f"{lo[0]:.2f}…{hi[0]:.2f} N·m at {cfg.shoulder_joint!r}, {lo[1]:.2f}…{hi[1]:.2f} "
            f"N·m at {cfg.elbow_joint!r}); allowed: a circle whose every posture is holdable; "
            f"{hint()}")
    return center, radius


def _computed_circle(cfg: EnvConfig, m, qadr, dofs, g: Geometry, joint_range: np.ndarray):
    """The largest circle in the workspace (reachable with ``AUTO_MARGIN_DEG`` to spare and
    holdable) on a grid of the arm's reach; around ``cfg.center`` when that is set, of radius
    ``cfg.radius`` when that is set. Centre rounded to 1 mm, radius down to 1 mm."""
    reach = g.l1 + g.l2
    h = reach / 40
    ticks = np.arange(-42, 43) * h
    xs, ys = g.shoulder[0] + ticks, g.shoulder[1] + ticks
    pts = np.stack(np.meshgrid(xs, ys, indexing="ij"), -1).reshape(-1, 2)
    q, ok, _, _ = _reach_problem(g, joint_range, pts, np.radians(AUTO_MARGIN_DEG))
    need, passive, cols = muscle_torques(m, qadr, dofs, q[ok])
    ok[np.flatnonzero(ok)] = holdable(need, passive, cols)
    mask = ok.reshape(len(xs), len(ys))
    clearance = ndimage.distance_transform_edt(mask) * h - h  # to the nearest infeasible cell
    if cfg.center is not None:
        i = int(np.argmin(np.abs(xs - cfg.center[0])))
        j = int(np.argmin(np.abs(ys - cfg.center[1])))
        room = float(clearance[i, j]) - float(np.hypot(xs[i] - cfg.center[0],
                                                        ys[j] - cfg.center[1]))
        if room <= 0:
            raise ConfigError(
                f"env.center: got {_fmt(cfg.center)}; allowed: a point inside the arm's "
                f"reachable, holdable workspace (with env.radius = None the radius is computed "
                f"around it); its deepest point is {_fmt(_deepest(xs, ys, clearance)[0], 3)}")
        return cfg.center, np.floor(room * 1e3) / 1e3
    (c, room) = _deepest(xs, ys, clearance)
    if room <= 0:
        raise ConfigError(f"env.model_path: {cfg.model_path!r} has no reachable, holdable "
                          "workspace (no posture inside the joint ranges is held against "
                          "gravity by the muscles)")
    if cfg.radius is not None:
        if cfg.radius > room:
            raise ConfigError(
                f"env.radius: got {cfg.radius!r}; allowed: at most {np.floor(room * 1e3) / 1e3}"
                f" m, the largest circle inside the arm's reachable, holdable workspace "
                f"(centre {_fmt(c, 3)})")
        return c, cfg.radius
    return c, np.floor(room * 1e3) / 1e3


def _deepest(xs, ys, clearance):
    i, j = np.unravel_index(int(np.argmax(clearance)), clearance.shape)
    c = (round(float(xs[i]), 3), round(float(ys[j]), 3))
    return c, float(clearance[i, j]) - 1e-3  # the rounding moved the centre by < 1 mm
