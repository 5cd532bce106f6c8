"""Compute each muscle's tendon length range over the joint range and write it into the MJCF.

MuJoCo's own length-range computation simulates the model at compile time; explicit values
keep compilation deterministic and identical in MuJoCo C and MJX. Run after editing paths:

    python -m experiments.tools.make_lengthrange assets/arm9.xml
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import mujoco
import numpy as np
import tyro

from experiments.common import cli, parse


@dataclass(frozen=True)
class LengthRangeArgs:
    """Options of ``python -m experiments.tools.make_lengthrange``."""

    path: tyro.conf.Positional[str] = "assets/arm9.xml"
    """The MJCF file whose muscles get ``lengthrange`` (rewritten in place)."""


def tendon_lengths(model: mujoco.MjModel, n: int = 61) -> np.ndarray:
    """Tendon lengths on an n×n grid of the two joints' ranges, shape (n*n, ntendon)."""
    data = mujoco.MjData(model)
    q0 = np.linspace(*model.jnt_range[0], n)
    q1 = np.linspace(*model.jnt_range[1], n)
    out = []
    for a in q0:
        for b in q1:
            data.qpos[:] = (a, b)
            mujoco.mj_kinematics(model, data)
            mujoco.mj_comPos(model, data)
            mujoco.mj_tendon(model, data)
            out.append(data.ten_length.copy())
    return np.array(out)


def main(path: str) -> None:
    model = mujoco.MjModel.from_xml_path(path)
    lengths = tendon_lengths(model)
    lo, hi = lengths.min(0), lengths.max(0)
    text = open(path).read()
    for i in range(model.nu):
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_ACTUATOR, i)
        pattern = rf'(<muscle name="{name}"[^>]*lengthrange=")[^"]*(")'
        text, k = re.subn(pattern, rf"\g<1>{lo[i]:.5f} {hi[i]:.5f}\g<2>", text)
        assert k == 1, name
        print(f"{name:9s} {lo[i]:.4f} .. {hi[i]:.4f} m")
    open(path, "w").write(text)


if __name__ == "__main__":
    cli(lambda argv: main(parse(LengthRangeArgs, argv,
                                "python -m experiments.tools.make_lengthrange",
                                __doc__).path))
