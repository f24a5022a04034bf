"""``/walk/controller_state`` (``sensor_msgs/JointState`` as a named vector): ``x̂_{k+1}``,
``e_k`` and the measurements of tick k, names :data:`CONTROLLER_STATE_NAMES` in ``position``
(NaN where not measured); and, from a controller with footstep variables (the MPC), its new
target of the next footstep: ``step_side`` +1 left / −1 right / 0 no change, ``step_k`` its
touchdown sample, ``step_x``, ``step_y`` world [m] (all NaN from preview control, which leaves
the modification to the swing leg's Fig. 5.5); ``int_x``, ``int_y``: the preview controller's
integral ``s_k`` after the step (NaN from the MPC) — with ``x̂_{k+1}`` what a restarted
controller takes over (:func:`controller_takeover_from_msg`). Written as CDR bytes on the hot
path."""

from __future__ import annotations

import math

import numpy as np
from sensor_msgs.msg import JointState

from walk_control.core.gait import Side
from walk_control.core.stages import ControllerOutput
from walk_control.nodes.wire.cdr import JointStateWriter
from walk_control.nodes.wire.frames import ODOM_FRAME
from walk_control.nodes.wire.ranges import MAX_COM_SPEED, MAX_CONTROL_ERROR, WORLD_EXTENT

__all__ = [
    "CONTROLLER_STATE_NAMES",
    "check_controller_state",
    "controller_error_from_msg",
    "controller_footstep_from_msg",
    "controller_imu_com_from_msg",
    "controller_state_cdr",
    "controller_state_values",
    "controller_takeover_from_msg",
]

#: ``/walk/controller_state`` names, in this order (docs/interfaces.md).
CONTROLLER_STATE_NAMES: tuple[str, ...] = (
    "com_x",
    "com_y",
    "com_vx",
    "com_vy",
    "zmp_x",
    "zmp_y",
    "err_com_x",
    "err_com_y",
    "err_com_vx",
    "err_com_vy",
    "err_zmp_x",
    "err_zmp_y",
    "meas_com_x",
    "meas_com_y",
    "meas_zmp_x",
    "meas_zmp_y",
    "imu_com_x",
    "imu_com_y",
    "step_side",
    "step_k",
    "step_x",
    "step_y",
    "int_x",
    "int_y",
)

#: Row names of ``e_k`` and ``x̂_{k+1}`` in ``/walk/controller_state`` (rows c, ċ, p).
ERROR_NAMES = (
    ("err_com_x", "err_com_y"),
    ("err_com_vx", "err_com_vy"),
    ("err_zmp_x", "err_zmp_y"),
)
STATE_NAMES = (("com_x", "com_y"), ("com_vx", "com_vy"), ("zmp_x", "zmp_y"))
_ERROR_FLAT = tuple(n for row in ERROR_NAMES for n in row)  # row-major (3, 2)
_STATE_FLAT = tuple(n for row in STATE_NAMES for n in row)

_STATE_CDR = JointStateWriter(ODOM_FRAME, CONTROLLER_STATE_NAMES)


def controller_state_values(out: ControllerOutput) -> list[float]:
    """The named vector's values in :data:`CONTROLLER_STATE_NAMES` order."""
    x, e = out.state_next, out.error
    vals = [*x[0], *x[1], *x[2], *e[0], *e[1], *e[2]]
    vals += [*out.measured_com, *out.measured_zmp, *out.com_imu]
    if not out.adapts_footsteps:
        vals += [math.nan] * 4
    elif out.footstep is None:
        vals += [0.0, math.nan, math.nan, math.nan]
    else:
        side, k_td, (fx, fy) = out.footstep
        vals += [float(int(side)), float(k_td), fx, fy]
    vals += [math.nan, math.nan] if out.integral is None else [*out.integral]
    return [float(v) for v in vals]


def controller_state_cdr(stamp_ns: int, out: ControllerOutput) -> bytes:
    """The message as CDR bytes (``publish(bytes)``: ~10x cheaper than a message object)."""
    return _STATE_CDR(stamp_ns, controller_state_values(out))


def controller_error_from_msg(msg: JointState) -> tuple[np.ndarray, np.ndarray]:
    """``(e_k (3, 2), x̂_{k+1} (3, 2))`` from the named vector; ``ValueError`` if a name is
    missing, names and values differ in length, or a value is not finite."""
    if len(msg.name) != len(msg.position):
        raise ValueError("controller_state: names and positions differ in length")
    d = dict(zip(msg.name, msg.position, strict=True))
    out = []
    for names, flat in ((ERROR_NAMES, _ERROR_FLAT), (STATE_NAMES, _STATE_FLAT)):
        try:
            vals = [float(d[n]) for n in flat]
        except KeyError as exc:
            raise ValueError(f"controller_state: missing {exc.args[0]!r}") from None
        if not all(map(math.isfinite, vals)):
            raise ValueError(f"controller_state: non-finite values in {names}")
        out.append(np.array(vals).reshape(3, 2))
    e, x = out
    if not (np.abs(e) <= MAX_CONTROL_ERROR).all():
        raise ValueError(f"controller_state: |e_k| beyond {MAX_CONTROL_ERROR} m")
    if not (np.abs(x[[0, 2]]) <= WORLD_EXTENT).all() or not (np.abs(x[1]) <= MAX_COM_SPEED).all():
        raise ValueError("controller_state: x̂_(k+1) outside the physical range")
    return e, x


def check_controller_state(msg: JointState) -> None:
    """The contract check of a received controller state (docs/contracts.md, Rejection
    rules): every name of :data:`CONTROLLER_STATE_NAMES` in its order (the controller writes
    them all, NaN where not measured), ``e_k`` / ``x̂_{k+1}`` finite and in range, a footstep
    well formed; ``ValueError`` otherwise. A message with names missing and zeros elsewhere
    passed the range checks: a forged all-zero state then put the swing leg's CoM target at
    the origin (0.18 m behind the robot, which walked on a forged CoM target)."""
    if tuple(msg.name) != CONTROLLER_STATE_NAMES:
        raise ValueError(
            f"controller_state: {len(msg.name)} names, not the {len(CONTROLLER_STATE_NAMES)} "
            "of the contract in their order"
        )
    controller_error_from_msg(msg)
    controller_footstep_from_msg(msg)


def controller_takeover_from_msg(msg: JointState) -> tuple[np.ndarray, np.ndarray]:
    """``(x̂_{k+1} (3, 2), s_k (2,))`` of tick k for a controller joining the walk
    (:meth:`~walk_control.core.stages.ControllerStage.take_over`); ``ValueError`` if a field is
    missing or not finite (an MPC's message has no integral) or the state is out of range."""
    _, x = controller_error_from_msg(msg)
    d = dict(zip(msg.name, msg.position, strict=True))
    s = np.array([float(d.get("int_x", math.nan)), float(d.get("int_y", math.nan))])
    if not np.isfinite(s).all():
        raise ValueError("controller_state: no integral (not a preview controller's state)")
    return x, s


def controller_imu_com_from_msg(msg: JointState) -> np.ndarray:
    """The IMU CoM (Fig. 4.2) of tick k (2,), world; NaN where not measured or missing (an
    older sender), so the tipping observer counts it rejected instead of failing."""
    d = dict(zip(msg.name, msg.position, strict=False))
    vals = [float(d.get(n, math.nan)) for n in ("imu_com_x", "imu_com_y")]
    return np.array([v if abs(v) <= WORLD_EXTENT else math.nan for v in vals])


def controller_footstep_from_msg(
    msg: JointState,
) -> tuple[bool, tuple[Side, int, tuple[float, float]] | None]:
    """``(adapts_footsteps, footstep)``: whether the controller has footstep variables, and its
    new target ``(side, touchdown sample, (x, y))`` of the next footstep (``None``: none).
    Missing fields (an older sender) or NaN: no footstep variables. ``ValueError`` for a
    target that is not finite or a side that is not ±1."""
    d = dict(zip(msg.name, msg.position, strict=False))
    side = d.get("step_side", math.nan)
    if not math.isfinite(side):
        return False, None
    if side == 0.0:
        return True, None
    k_td, x, y = (d.get(n, math.nan) for n in ("step_k", "step_x", "step_y"))
    if side not in (1.0, -1.0) or not all(map(math.isfinite, (k_td, x, y))):
        raise ValueError(f"controller_state: bad footstep {side, k_td, x, y}")
    if not (abs(x) <= WORLD_EXTENT and abs(y) <= WORLD_EXTENT and abs(k_td) < 2**53):
        raise ValueError(f"controller_state: footstep {side, k_td, x, y} outside the world")
    return True, (Side(int(side)), round(k_td), (float(x), float(y)))
