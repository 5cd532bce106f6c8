"""Draw the arm and its nine muscle paths with matplotlib (no OpenGL needed).

Positions come from MuJoCo C's ``mj_forward`` at given joint angles: the bones run
shoulder → elbow → wrist (``xanchor`` of the two hinges, ``site_xpos`` of the wrist site),
each tendon's wrapped path is the polyline ``wrap_xpos[ten_wrapadr[i] : ten_wrapadr[i] +
ten_wrapnum[i]]`` (sites and the tangent points on the wrapping cylinders; ``wrap_obj`` is −1
for a site and the geom id for a tangent point), and the wrapping cylinders are drawn as
circles at their geom position. The task circle O and its centre P0 are drawn dashed.

    python -m experiments.figures.draw_arm                      # writes docs/arm9.png
    python -m experiments.figures.draw_arm --poses -10,90 10,50 -26,125 --out /tmp/arm.png
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Circle  # noqa: E402

from bgcb_jax.config import EnvConfig  # noqa: E402
from bgcb_jax.env import load_arm  # noqa: E402
from experiments.common import cli, parse  # noqa: E402

REPO = Path(__file__).resolve().parents[2]
# Extensors blue, elbow flexors red/orange, deltoids purple/teal, brachioradialis gold.
COLORS = {
    "TRIlong": "#1f3b99", "TRIlat": "#3b6fd6", "TRImed": "#74a7f2",
    "BIClong": "#b2182b", "BICshort": "#e8575a", "BRA": "#f4a261",
    "DELT1": "#7b2d8b", "DELT3": "#2a9d8f", "BRD": "#c9a227",
}


def pose(cfg: EnvConfig, q_deg: tuple[float, float]):
    """MuJoCo C model and data after mj_forward at (shoulder, elbow) in degrees."""
    arm = load_arm(cfg)
    m = arm.mj_model
    d = mujoco.MjData(m)
    d.qpos[list(arm.qpos_adr)] = np.deg2rad(q_deg)
    mujoco.mj_forward(m, d)
    return arm, m, d


def draw_pose(ax, cfg: EnvConfig, q_deg: tuple[float, float], label_muscles: bool,
              alpha: float = 1.0) -> None:
    """Bones, wrapping cylinders and muscle paths of one pose on ``ax``."""
    arm, m, d = pose(cfg, q_deg)
    jids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n)
            for n in (cfg.shoulder_joint, cfg.elbow_joint)]
    wid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, cfg.wrist_site)
    s, e = d.xanchor[jids[0], :2], d.xanchor[jids[1], :2]
    w = d.site_xpos[wid, :2]

    # Wrapping cylinders (any cylinder geom that some tendon wraps around).
    wrap_geoms = {int(g) for g, t in zip(m.wrap_objid, m.wrap_type, strict=True)
                  if t == mujoco.mjtWrap.mjWRAP_CYLINDER}
    for g in sorted(wrap_geoms):
        c = d.geom_xpos[g, :2]
        ax.add_patch(Circle(c, m.geom_size[g, 0], fill=True, fc="#9aa7d8", ec="#4b5aa0",
                            lw=1.0, alpha=0.45 * alpha, zorder=2))

    # Bones.
    bones = np.stack([s, e, w])
    ax.plot(bones[:, 0], bones[:, 1], "-", color="#8c8273", lw=9, solid_capstyle="round",
            alpha=0.55 * alpha, zorder=1)
    ax.plot(bones[:, 0], bones[:, 1], "o", color="#4d4639", ms=6, alpha=alpha, zorder=5)

    # Muscle paths: the wrapped polylines MuJoCo computed.
    xpos = np.asarray(d.wrap_xpos).reshape(-1, 3)
    for i in range(m.ntendon):
        name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_TENDON, i)
        a, k = int(d.ten_wrapadr[i]), int(d.ten_wrapnum[i])
        pts = xpos[a:a + k, :2]
        ax.plot(pts[:, 0], pts[:, 1], "-", color=COLORS.get(name, f"C{i}"), lw=2.2,
                alpha=alpha, zorder=4, label=name if label_muscles else None)
        ax.plot(pts[[0, -1], 0], pts[[0, -1], 1], ".", color=COLORS.get(name, f"C{i}"),
                ms=5, alpha=alpha, zorder=4)
    ax.plot(*w, "o", color="#1a7f37", ms=8, alpha=alpha, zorder=6)


@dataclass(frozen=True)
class DrawArmArgs:
    """Options of ``python -m experiments.figures.draw_arm``."""

    poses: tuple[str, ...] = ("-10,90", "10,50")
    """``shoulder,elbow`` in degrees, one panel each."""
    out: str = str(REPO / "docs" / "arm9.png")
    """Output image."""
    dpi: int = 130
    """Resolution of the image."""


def main(argv: list[str] | None = None) -> Path:
    args = parse(DrawArmArgs, argv, "python -m experiments.figures.draw_arm", __doc__)
    cfg = EnvConfig()
    poses = [tuple(float(v) for v in s.split(",")) for s in args.poses]

    k = len(poses)
    fig, axes = plt.subplots(1, k, layout="constrained", figsize=(4.9 * k + 1.8, 5.6),
                             sharex=True, sharey=True, squeeze=False)
    c = np.asarray(cfg.center)
    for j, (ax, q) in enumerate(zip(axes[0], poses, strict=True)):
        draw_pose(ax, cfg, q, label_muscles=j == 0)
        ax.add_patch(Circle(c, cfg.radius, fill=False, ls="--", ec="k", lw=1.3, zorder=3,
                            label=f"task circle O (r = {cfg.radius} m)" if j == 0 else None))
        ax.plot(*c, "k+", ms=14, mew=2, zorder=7,
                label=f"P0 = ({c[0]:.3f}, {c[1]:.3f})" if j == 0 else None)
        ax.set_title(f"shoulder {q[0]:g}°, elbow {q[1]:g}°", fontsize=11)
        ax.set_aspect("equal")
        ax.set_xlabel("x (m), forward")
        ax.grid(True, lw=0.4, alpha=0.5)
    axes[0, 0].set_ylabel("y (m), up")
    ax0 = axes[0, 0]
    ax0.plot([], [], "o", color="#1a7f37", ms=8, label="wrist")
    ax0.plot([], [], "o", color="#9aa7d8", mec="#4b5aa0", ms=10, alpha=0.6,
             label="wrapping cylinder")
    ax0.autoscale_view()
    x0, x1 = ax0.get_xlim()
    y0, y1 = ax0.get_ylim()
    ax0.set_xlim(x0 - 0.02, x1 + 0.02)
    ax0.set_ylim(y0 - 0.01, y1 + 0.02)
    fig.legend(*ax0.get_legend_handles_labels(), loc="outside right center", fontsize=9,
               frameon=False)
    fig.suptitle("arm9: two hinges, nine muscles (MuJoCo tendon paths with wrapping)",
                 fontsize=12)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=args.dpi)
    print(f"wrote {out} ({out.stat().st_size / 1024:.0f} kB)")
    return out


if __name__ == "__main__":
    cli(main)
