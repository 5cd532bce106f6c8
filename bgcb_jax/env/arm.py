"""The arm: loading and validating an MJCF model, and its planar kinematics.

Any planar two-hinge arm can be plugged in through :class:`~bgcb_jax.config.EnvConfig`:
the joint and site names are looked up here, and the link lengths and angle offsets used by
forward / inverse kinematics are read off the model itself (at q = 0), not typed in.
Assumption (checked): both hinge axes are along +z, so the arm moves in the x–y plane.
"""

from __future__ import annotations

import contextlib
import io
import os
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import jax.numpy as jnp
import mujoco
import numpy as np

from bgcb_jax.config import ConfigError, EnvConfig, resolve_model_path


def _import_mjx():
    # mjx probes for its optional warp backend at import and prints the failure; silence it.
    with contextlib.redirect_stdout(io.StringIO()):
        from mujoco import mjx
    return mjx


mjx = _import_mjx()


class Geometry(NamedTuple):
    """Planar kinematics read off the model: shoulder position, link lengths, zero-angle
    directions. FK: elbow = S + L1·e(β1 + q1); wrist = elbow + L2·e(β1 + q1 + β2 + q2)."""

    shoulder: tuple[float, float]
    l1: float
    l2: float
    beta1: float
    beta2: float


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


def load_arm(cfg: EnvConfig) -> Arm:
    """Load and check the model named by ``cfg``; every failure names the config field."""
    m, jids, sid = check_arm(cfg)
    geometry = _read_geometry(m, jids, sid)
    joint_range = np.stack([m.jnt_range[j] for j in jids])
    return Arm(
        mj_model=m,
        mjx_model=mjx.put_model(m),
        qpos_adr=tuple(int(m.jnt_qposadr[j]) for j in jids),
        dof_adr=tuple(int(m.jnt_dofadr[j]) for j in jids),
        geometry=geometry,
        joint_range=joint_range,
        nu=int(m.nu),
    )


def check_arm(cfg: EnvConfig) -> tuple[mujoco.MjModel, list[int], int]:
    """MuJoCo C only (no device memory, no compile): the model compiles and has the named
    joints (hinges about z) and wrist site. Returns (model, joint ids, site id)."""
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
        if m.jnt_type[j] != mujoco.mjtJoint.mjJNT_HINGE or not np.allclose(
            np.abs(m.jnt_axis[j]), (0, 0, 1)
        ):
            raise ConfigError(f"{field}: joint {name!r} must be a hinge about z")
        jids.append(j)
    sid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, cfg.wrist_site)
    if sid < 0:
        names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_SITE, i) for i in range(m.nsite)]
        raise ConfigError(f"env.wrist_site: site {cfg.wrist_site!r} is not in the model; "
                          f"it has {names}")
    if m.nu < 1:
        raise ConfigError(f"env.model_path: {str(path)!r} has no actuators")
    return m, jids, sid


def _read_geometry(m: mujoco.MjModel, jids: list[int], sid: int) -> Geometry:
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    s = d.xanchor[jids[0], :2].copy()
    e = d.xanchor[jids[1], :2].copy()
    w = d.site_xpos[sid, :2].copy()
    # Sign of rotation: hinge axis +z rotates x→y; an axis along −z mirrors the angles.
    u1, u2 = e - s, w - e
    b1 = float(np.arctan2(u1[1], u1[0]))
    b2 = float(np.arctan2(u2[1], u2[0]) - b1)
    return Geometry((float(s[0]), float(s[1])), float(np.linalg.norm(u1)),
                    float(np.linalg.norm(u2)), b1, b2)


def forward_kinematics(g: Geometry, q, xp=jnp):
    """Wrist position (x, y) for joint angles q = (shoulder, elbow), radians. ``xp`` is the
    array module (``jax.numpy``, or ``numpy`` for the MuJoCo-C Gymnasium env)."""
    a1 = g.beta1 + q[..., 0]
    a2 = a1 + g.beta2 + q[..., 1]
    x = g.shoulder[0] + g.l1 * xp.cos(a1) + g.l2 * xp.cos(a2)
    y = g.shoulder[1] + g.l1 * xp.sin(a1) + g.l2 * xp.sin(a2)
    return xp.stack([x, y], axis=-1)


def wrist_velocity(g: Geometry, q, qdot, xp=jnp):
    """Linear wrist velocity J(q)·q̇ (analytic Jacobian of :func:`forward_kinematics`)."""
    a1 = g.beta1 + q[..., 0]
    a2 = a1 + g.beta2 + q[..., 1]
    w1, w2 = qdot[..., 0], qdot[..., 0] + qdot[..., 1]
    vx = -g.l1 * xp.sin(a1) * w1 - g.l2 * xp.sin(a2) * w2
    vy = g.l1 * xp.cos(a1) * w1 + g.l2 * xp.cos(a2) * w2
    return xp.stack([vx, vy], axis=-1)


def inverse_kinematics(g: Geometry, p, xp=jnp):
    """Joint angles putting the wrist at p, elbow-flexed branch (relative elbow angle ≥ 0)."""
    d = p - xp.asarray(g.shoulder)
    r2 = xp.sum(d * d, axis=-1)
    c2 = (r2 - g.l1**2 - g.l2**2) / (2 * g.l1 * g.l2)
    phi2 = xp.arccos(xp.clip(c2, -1.0, 1.0))
    phi1 = xp.arctan2(d[..., 1], d[..., 0]) - xp.arctan2(
        g.l2 * xp.sin(phi2), g.l1 + g.l2 * xp.cos(phi2)
    )
    q1 = phi1 - g.beta1
    q1 = xp.mod(q1 + xp.pi, 2 * xp.pi) - xp.pi
    return xp.stack([q1, phi2 - g.beta2], axis=-1)
