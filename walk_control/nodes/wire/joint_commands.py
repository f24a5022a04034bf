"""``/joint_commands`` (``sensor_msgs/JointState``, frame ``torso``): every BODY_JOINT's
target [rad] in ``position``, ``header.stamp`` = the sensor tick's (it advances the lockstep
bridge). Written as CDR bytes (``publish(bytes)``: ~10x cheaper than a message object)."""

from __future__ import annotations

from collections.abc import Mapping

from walk_control.core.robot_model import BODY_JOINTS
from walk_control.nodes.wire.cdr import JointStateWriter
from walk_control.nodes.wire.frames import TORSO_FRAME

__all__ = ["joint_command_cdr"]

_COMMAND_CDR = JointStateWriter(TORSO_FRAME, BODY_JOINTS)


def joint_command_cdr(stamp_ns: int, angles: Mapping[str, float]) -> bytes:
    """The command of tick ``stamp_ns``: ``angles`` of every BODY_JOINT."""
    return _COMMAND_CDR(stamp_ns, [float(angles[n]) for n in BODY_JOINTS])
