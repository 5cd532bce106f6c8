"""The batched MJX arm environment: pure reset/step functions over a frozen config."""

# Before anything imports mujoco: the renderer's GL backend (MUJOCO_GL) is read at that import.
from bgcb_jax.env import gl  # noqa: F401

# isort: split
from bgcb_jax.env.arm import Arm, Geometry, forward_kinematics, inverse_kinematics, load_arm
from bgcb_jax.env.task import (
    OBS_DIM,
    Env,
    EnvState,
    Transition,
    make_env,
    observe,
    observe_batch,
    reset,
    reset_batch,
    reset_to,
    reward,
    sample_in_circle,
    step,
    step_batch,
)

__all__ = [
    "OBS_DIM", "Arm", "Env", "EnvState", "Geometry", "Transition", "forward_kinematics",
    "inverse_kinematics", "load_arm", "make_env", "observe", "observe_batch", "reset",
    "reset_batch", "reset_to", "reward", "sample_in_circle", "step", "step_batch",
]
