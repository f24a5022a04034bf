"""Physical ranges of what the walk's topics carry (contracts.md, Rejection rules).

A message is checked against these on arrival, not only for finiteness: a value far outside
(a 1e30 preview point, a foot target kilometres away) is as unusable as a NaN. The bounds are
generous multiples of what the simulated Nao produces, so that no real message is refused;
each names its physical reason.
"""

from __future__ import annotations

import math

import numpy as np
from sensor_msgs.msg import Imu, JointState

from walk_control.core.robot_model import BODY_JOINTS, FSR_FRAMES

__all__ = [
    "MAX_ACC",
    "MAX_COM_SPEED",
    "MAX_CONTROL_ERROR",
    "MAX_FSR_FORCE",
    "MAX_JOINT_ANGLE",
    "MAX_LEG_SPAN",
    "MAX_ZMP_SAMPLE_STEP",
    "WORLD_EXTENT",
    "fsr_problem",
    "imu_problem",
    "joint_state_problem",
]

#: [m] |x|, |y|, |z| of any world/odom position (the walk covers metres, not kilometres)
WORLD_EXTENT = 1000.0
#: [m] change of the reference ZMP from one 10 ms sample to the next (a foot change in double
#: support moves it ~0.1 m over several samples)
MAX_ZMP_SAMPLE_STEP = 0.2
#: [m] distance of a sole target from the CoM target (the Nao's leg is ~0.2 m long)
MAX_LEG_SPAN = 0.5
#: [rad] |joint angle| (every Nao joint stays within ±2.1 rad)
MAX_JOINT_ANGLE = 2 * math.pi
#: [m/s²] |specific force| (16 g: beyond any impact the accelerometer reports)
MAX_ACC = 160.0
#: [N] one FSR (the 5.3 kg robot weighs 52 N; impacts a few times that)
MAX_FSR_FORCE = 1000.0
#: [m/s] |CoM velocity| of the controller's model
MAX_COM_SPEED = 10.0
#: [m] |e_k| of the controller
MAX_CONTROL_ERROR = 10.0
_BODY = frozenset(BODY_JOINTS)

#: |‖q‖ − 1| of an orientation quaternion
QUATERNION_TOLERANCE = 1e-3


def joint_state_problem(msg: JointState) -> str | None:
    """``/joint_states``: names and positions of equal length, every position finite and
    within ±:data:`MAX_JOINT_ANGLE`."""
    if len(msg.name) != len(msg.position):
        return f"{len(msg.name)} names, {len(msg.position)} positions"
    if not len(msg.position):
        return "no joints"
    if not _BODY <= set(msg.name):
        return "joints of the body missing (unknown names)"
    q = np.asarray(msg.position, dtype=float)
    if not (np.abs(q) <= MAX_JOINT_ANGLE).all():  # NaN fails too
        return "joint position non-finite or beyond ±2π rad"
    return None


def imu_problem(msg: Imu) -> str | None:
    """``/imu``: a unit orientation quaternion, a finite specific force up to 16 g."""
    o, a = msg.orientation, msg.linear_acceleration
    n = math.sqrt(o.x * o.x + o.y * o.y + o.z * o.z + o.w * o.w)
    if not (abs(n - 1.0) <= QUATERNION_TOLERANCE):
        return f"orientation quaternion norm {n} is not 1"
    acc = math.sqrt(a.x * a.x + a.y * a.y + a.z * a.z)
    if not (acc <= MAX_ACC):
        return f"specific force {acc} m/s² non-finite or beyond {MAX_ACC}"
    return None


def fsr_problem(msg: JointState) -> str | None:
    """``/fsr/raw``: the eight FSR names with one force each, in [−1, :data:`MAX_FSR_FORCE`] N."""
    if len(msg.name) != len(msg.effort):
        return f"{len(msg.name)} names, {len(msg.effort)} efforts"
    if tuple(msg.name) != FSR_FRAMES and not set(FSR_FRAMES) <= set(msg.name):
        return "FSR names missing"
    f = np.asarray(msg.effort, dtype=float)
    if not ((f >= -1.0) & (f <= MAX_FSR_FORCE)).all():
        return "FSR force non-finite or outside [-1, 1000] N"
    return None
