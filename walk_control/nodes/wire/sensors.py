"""The sensor topics of the simulated Nao as the walk reads them: ``/joint_states``,
``/imu`` (orientation x y z w, angular velocity, specific force), ``/fsr/raw`` (the eight FSR
forces [N] in ``effort``, names :data:`~walk_control.core.robot_model.FSR_FRAMES`); and the
bridge's CDR writer of ``/imu``."""

from __future__ import annotations

import functools
import math
import struct
from collections.abc import Sequence

import numpy as np
from sensor_msgs.msg import Imu, JointState

from walk_control.core.robot_model import BODY_JOINTS, FSR_FRAMES
from walk_control.core.rotations import quaternion_roll_pitch
from walk_control.core.stages import Measurement
from walk_control.nodes.wire.cdr import _Buffer, cdr_string

__all__ = ["imu_cdr", "measurement_from_msgs", "tilt_from_imu"]


def measurement_from_msgs(
    joints: JointState, imu: Imu, fsr_raw: JointState, known_joints: Sequence[str] = BODY_JOINTS
) -> tuple[Measurement, list[str]]:
    """One tick's :class:`Measurement` and the names of the inputs that are unusable.

    Unusable (``"joint_states"``, ``"imu"``, ``"fsr"``): a NaN/inf value, names and values of
    different lengths, missing FSR names. Such a part is passed on as NaN, so the stage
    measures nothing from it (no correction); joints of other names are ignored.
    """
    bad: list[str] = []
    names, pos = joints.name, joints.position
    if len(names) != len(pos):
        bad.append("joint_states")
        q = {n: math.nan for n in known_joints}
    else:
        known = _name_set(tuple(known_joints))
        q = {n: float(v) for n, v in zip(names, pos, strict=True) if n in known}
        if not all(map(math.isfinite, q.values())) or not q:
            bad.append("joint_states")
    o, a = imu.orientation, imu.linear_acceleration
    quat, lin = (o.x, o.y, o.z, o.w), (a.x, a.y, a.z)
    if all(map(math.isfinite, quat + lin)) and math.sqrt(sum(v * v for v in quat)) > 0.5:
        orientation = np.array(quat, dtype=float)
        acc = np.array(lin, dtype=float)
    else:
        bad.append("imu")
        orientation = np.full(4, np.nan)
        acc = np.full(3, np.nan)
    fsr = None
    fnames, forces = fsr_raw.name, fsr_raw.effort
    if len(fnames) == len(forces):
        if tuple(fnames) == FSR_FRAMES:  # the bridge's order: no lookup by name
            fsr = np.array(forces, dtype=float)
        else:
            by_name = dict(zip(fnames, forces, strict=True))
            if all(n in by_name for n in FSR_FRAMES):
                fsr = np.array([by_name[n] for n in FSR_FRAMES], dtype=float)
    if fsr is None or not np.isfinite(fsr).all():
        bad.append("fsr")
        fsr = np.full(len(FSR_FRAMES), np.nan)
    return Measurement(q, orientation, acc, fsr), bad


@functools.lru_cache(maxsize=8)
def _name_set(names: tuple[str, ...]) -> frozenset[str]:
    return frozenset(names)


def tilt_from_imu(msg: Imu) -> tuple[float, float] | None:
    """Torso tilt ``(roll, pitch)`` (ZYX Euler of the world orientation), ``None`` if the
    quaternion is not finite or not a unit quaternion."""
    q = msg.orientation
    return quaternion_roll_pitch(q.x, q.y, q.z, q.w)


_ZERO9 = (0.0,) * 9


def imu_cdr(
    stamp_ns: int,
    frame_id: str,
    orientation: Sequence[float],
    angular_velocity: Sequence[float],
    linear_acceleration: Sequence[float],
) -> bytes:
    """``sensor_msgs/Imu`` (x y z w orientation; covariances 0 = unknown, as the message's
    defaults)."""
    buf = _Buffer()
    buf.header(stamp_ns, cdr_string(frame_id))
    buf.align(8)
    values = (
        *orientation,
        *_ZERO9,
        *angular_velocity,
        *_ZERO9,
        *linear_acceleration,
        *_ZERO9,
    )
    buf.raw(struct.pack("<37d", *values))
    return buf.bytes()
