"""Polar-star mechanism kinematics and the physics of what the pilot feels at the head.

Pure numerics: no clocks, sockets, threads, UI, jsbsim, pymavlink or viser.
"""

from .constants import G_MPS2
from .head import body_rates, head_cues, head_cues_from_history
from .polarstar import (
    SINGULAR_TILT_RAD,
    MotorSolution,
    MotorState,
    continuous_inverse,
    continuous_inverse_step,
    forward,
    inverse,
    motors_from_zyz,
    rotation_xyz,
    rotation_zyz,
    tilt,
    xyz_from_matrix,
    zyz_from_matrix,
    zyz_from_motors,
)

__all__ = [
    "G_MPS2",
    "SINGULAR_TILT_RAD",
    "MotorSolution",
    "MotorState",
    "body_rates",
    "continuous_inverse",
    "continuous_inverse_step",
    "forward",
    "head_cues",
    "head_cues_from_history",
    "inverse",
    "motors_from_zyz",
    "rotation_xyz",
    "rotation_zyz",
    "tilt",
    "xyz_from_matrix",
    "zyz_from_matrix",
    "zyz_from_motors",
]
