"""Message ↔ core conversions of the ``zmp_controller`` and ``ik`` nodes (no scheduling here).

- sensors (``/joint_states``, ``/imu``, ``/fsr/raw``) → :class:`Measurement` plus the list of
  inputs that were not finite (the stage then measures nothing from them, see
  :meth:`ControllerStage.measure`),
- ``/walk/zmp_reference`` (PointCloud2) → ``(N+1, 2)`` reference window,
- ``/walk/footsteps`` (Path) → stance side and planned sole poses of one sample (through
  :class:`~walk_control.core.foot_timeline.FootTimeline`),
- :class:`ControllerOutput` → ``/walk/controller_state`` named vector (contracts.md),
- ``/walk/foot_targets`` (PoseArray) ↔ left/right sole 4×4, CoM target, torso rotation,
- joint targets → ``/joint_commands``; torso pose → ``/odom``.

Pure functions on message objects; rclpy is not imported (the message packages are).
"""

from __future__ import annotations

import functools
import math
import struct
from collections.abc import Mapping, Sequence

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point, PointStamped, Pose, PoseArray
from nav_msgs.msg import Odometry, Path
from sensor_msgs.msg import Imu, JointState, PointCloud2, PointField
from std_msgs.msg import Header

from walk_control.core.foot_timeline import FootTimeline
from walk_control.core.robot_model import BODY_JOINTS, FSR_FRAMES
from walk_control.core.rotations import log_so3, quaternion_rotation
from walk_control.core.stages import ControllerOutput, FootTargets, Measurement
from walk_control.nodes.cdr import JointStateWriter
from walk_control.nodes.conversions import (
    pose_msg,
    timeline_from_cdr,
    timeline_from_path,
)

ODOM_FRAME = "odom"
TORSO_FRAME = "torso"

#: ``/walk/controller_state`` names, in this order (contracts.md, "The walk graph's own topics").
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
)
_STATE_CDR = JointStateWriter(ODOM_FRAME, CONTROLLER_STATE_NAMES)
_COMMAND_CDR = JointStateWriter(TORSO_FRAME, BODY_JOINTS)


def ns_to_time(ns: int) -> Time:
    sec, nsec = divmod(int(ns), 1_000_000_000)
    return Time(sec=sec, nanosec=nsec)


def time_to_ns(t: Time) -> int:
    return int(t.sec) * 1_000_000_000 + int(t.nanosec)


# -- sensors ---------------------------------------------------------------------------------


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


_ZMP_CLOUD_LAYOUT = (("x", 0), ("y", 8), ("z", 16))
_ZMP_CLOUD_FIELDS = tuple((n, o, PointField.FLOAT64, 1) for n, o in _ZMP_CLOUD_LAYOUT)


@functools.lru_cache(maxsize=8)
def _name_set(names: tuple[str, ...]) -> frozenset[str]:
    return frozenset(names)


def zmp_reference_from_cloud(msg: PointCloud2, expected: int) -> np.ndarray:
    """``(N+1, 2)`` reference window from ``/walk/zmp_reference`` (PointCloud2, see
    :func:`walk_control.nodes.conversions.zmp_reference_to_cloud`); ``ValueError`` unless the
    layout is x/y/z float64 at 0/8/16, little-endian, point_step 24, height 1, width
    ``expected``, the data size matches and every value is finite."""
    fields = tuple((f.name, f.offset, f.datatype, f.count) for f in msg.fields)
    if fields != _ZMP_CLOUD_FIELDS:
        raise ValueError(f"zmp_reference: fields {fields} are not x/y/z float64 at 0/8/16")
    if msg.is_bigendian:
        raise ValueError("zmp_reference: big-endian data is not supported")
    if msg.height != 1 or msg.width != expected:
        raise ValueError(
            f"zmp_reference has {msg.height}x{msg.width} points, expected 1x{expected} (N+1)"
        )
    if msg.point_step != 24 or msg.row_step != 24 * msg.width:
        raise ValueError(f"zmp_reference: point_step {msg.point_step} / row_step {msg.row_step}")
    data = msg.data
    if len(data) != 24 * expected:
        raise ValueError(f"zmp_reference: {len(data)} data bytes, expected {24 * expected}")
    pts = np.frombuffer(data, dtype="<f8").reshape(expected, 3)
    ref = pts[:, :2].astype(float)  # a writable native copy
    if not np.isfinite(ref).all():
        raise ValueError("zmp_reference contains non-finite values")
    return ref


# -- footsteps: stance side and planned soles of one sample -----------------------------------


def pose_to_matrix(p: Pose) -> np.ndarray:
    """geometry_msgs/Pose → 4×4."""
    q, t = p.orientation, p.position
    r = quaternion_rotation(q.x, q.y, q.z, q.w)
    return np.array(  # row-major, flat: one array build
        [*r[0:3], t.x, *r[3:6], t.y, *r[6:9], t.z, 0.0, 0.0, 0.0, 1.0]
    ).reshape(4, 4)


def matrix_to_pose(T: np.ndarray) -> Pose:
    """4×4 → geometry_msgs/Pose (quaternion from the rotation, w ≥ 0)."""
    T = np.asarray(T, float)
    x, y, z = T[:3, 3].tolist()
    return pose_msg(T[:3, :3], x, y, z)


class RawFootsteps:
    """``/walk/footsteps`` as received with ``raw=True`` (CDR bytes): ``header.stamp`` read from
    the bytes, the message deserialized only when asked (:meth:`message`).

    The footsteps change only when a step is committed or modified, but a ``Path`` of ~25
    ``PoseStamped`` costs each subscriber ~2 ms of Python object construction per tick; with
    the raw bytes the :class:`TimelineCache` compares everything after the stamp instead.
    """

    __slots__ = ("_msg", "data", "header")

    def __init__(self, data: bytes) -> None:
        data = bytes(data)
        if len(data) < 12 or data[1] != 1:  # CDR encapsulation: 0x00 0x01 = little-endian
            msg = _deserialize_path(data)
            self.data, self.header, self._msg = data, msg.header, msg
            return
        sec, nsec = struct.unpack_from("<iI", data, 4)
        self.data = data
        self.header = Header(stamp=Time(sec=sec, nanosec=nsec))
        self._msg: Path | None = None

    @property
    def body(self) -> bytes:
        """Everything after the header stamp (frame id and poses)."""
        return self.data[12:]

    def message(self) -> Path:
        if self._msg is None:
            self._msg = _deserialize_path(self.data)
        return self._msg


def _deserialize_path(data: bytes) -> Path:
    from rclpy.serialization import deserialize_message

    return deserialize_message(data, Path)


class TimelineCache:
    """``/walk/footsteps`` → :class:`FootTimeline`, rebuilt only when the keyframes change.

    The pattern generator sends the footsteps every tick but they change only when a step is
    committed or modified; comparing the raw fields is ~7× cheaper than rebuilding. The
    cached timeline's ``k_now`` is the first message's: query with explicit samples.
    """

    def __init__(self) -> None:
        self._key: object = None
        self._timeline: FootTimeline | None = None
        self.rebuilds = 0

    def get(self, path: Path | RawFootsteps, dt: float) -> FootTimeline:
        if isinstance(path, RawFootsteps):
            key: object = path.body
            if key != self._key or self._timeline is None:
                self._timeline = timeline_from_cdr(path.data, dt)  # raises first
                self._key = key
                self.rebuilds += 1
            return self._timeline
        key = tuple(
            (
                ps.header.frame_id,
                ps.header.stamp.sec,
                ps.header.stamp.nanosec,
                ps.pose.position.x,
                ps.pose.position.y,
                ps.pose.orientation.x,
                ps.pose.orientation.y,
                ps.pose.orientation.z,
                ps.pose.orientation.w,
            )
            for ps in path.poses
        )
        if key != self._key or self._timeline is None:
            self._timeline = timeline_from_path(path, dt)  # raises before the cache changes
            self._key = key
            self.rebuilds += 1
        return self._timeline


# -- controller output ----------------------------------------------------------------------


def controller_state_values(out: ControllerOutput) -> list[float]:
    """The named vector's values in :data:`CONTROLLER_STATE_NAMES` order."""
    x, e = out.state_next, out.error
    vals = [*x[0], *x[1], *x[2], *e[0], *e[1], *e[2]]
    vals += [*out.measured_com, *out.measured_zmp, *out.com_imu]
    return [float(v) for v in vals]


def controller_state_cdr(stamp_ns: int, out: ControllerOutput) -> bytes:
    """:func:`controller_state_msg` as CDR bytes (``publish(bytes)``: ~10x cheaper)."""
    return _STATE_CDR(stamp_ns, controller_state_values(out))


def controller_state_msg(stamp: Time, out: ControllerOutput) -> JointState:
    return JointState(
        header=Header(stamp=stamp, frame_id=ODOM_FRAME),
        name=list(CONTROLLER_STATE_NAMES),
        position=controller_state_values(out),
    )


def controller_state_from_msg(msg: JointState) -> dict[str, float]:
    return dict(zip(msg.name, msg.position, strict=True))


def point_msg(stamp: Time, x: float, y: float, z: float, frame: str = ODOM_FRAME) -> PointStamped:
    ps = PointStamped(header=Header(stamp=stamp, frame_id=frame))
    ps.point = Point(x=float(x), y=float(y), z=float(z))
    return ps


# -- foot targets, commands, odometry --------------------------------------------------------


def foot_targets_from_msg(msg: PoseArray) -> FootTargets:
    """``ValueError`` unless there are 3 poses with finite values and a unit quaternion."""
    if len(msg.poses) != 3:
        raise ValueError(f"foot_targets needs 3 poses (left, right, CoM), got {len(msg.poses)}")
    for i, p in enumerate(msg.poses):
        q = p.orientation
        n = math.sqrt(q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w)
        if not (abs(n - 1.0) < 1e-3):  # NaN fails too
            raise ValueError(f"foot_targets pose {i}: quaternion norm {n} is not 1")
    for name, p in zip(("left", "right", "com"), msg.poses, strict=True):
        t = p.position  # the unit quaternions are finite, so only the positions can be not
        if not (math.isfinite(t.x) and math.isfinite(t.y) and math.isfinite(t.z)):
            raise ValueError(f"foot_targets: {name} pose is not finite")
    TL, TR, TC = (pose_to_matrix(p) for p in msg.poses)
    return FootTargets(TL, TR, TC[:3, 3].copy(), TC[:3, :3].copy())


def foot_targets_msg(
    stamp: Time,
    left: np.ndarray,
    right: np.ndarray,
    com: np.ndarray,
    torso_rotation: np.ndarray | None = None,
) -> PoseArray:
    """The inverse of :func:`foot_targets_from_msg` (swing_leg's side; tests)."""
    TC = np.eye(4)
    if torso_rotation is not None:
        TC[:3, :3] = torso_rotation
    TC[:3, 3] = com
    return PoseArray(
        header=Header(stamp=stamp, frame_id=ODOM_FRAME),
        poses=[matrix_to_pose(left), matrix_to_pose(right), matrix_to_pose(TC)],
    )


def joint_command_cdr(stamp_ns: int, angles: Mapping[str, float]) -> bytes:
    """:func:`joint_command_msg` as CDR bytes (``publish(bytes)``: ~10x cheaper)."""
    return _COMMAND_CDR(stamp_ns, [float(angles[n]) for n in BODY_JOINTS])


def joint_command_msg(stamp: Time, angles: Mapping[str, float]) -> JointState:
    """``/joint_commands``: every BODY_JOINT, ``header.stamp`` = the sensor tick's (lockstep)."""
    return JointState(
        header=Header(stamp=stamp, frame_id=TORSO_FRAME),
        name=list(BODY_JOINTS),
        position=[float(angles[n]) for n in BODY_JOINTS],
    )


def odometry_msg(
    stamp: Time, torso: np.ndarray, previous: np.ndarray | None, dt: float
) -> Odometry:
    """``/odom``: torso pose in ``odom``; twist (child frame ``torso``) by finite differences."""
    odom = Odometry(header=Header(stamp=stamp, frame_id=ODOM_FRAME), child_frame_id=TORSO_FRAME)
    odom.pose.pose = matrix_to_pose(torso)
    if previous is not None and dt > 0:
        R = torso[:3, :3]
        v_world = (torso[:3, 3] - previous[:3, 3]) / dt
        dR = previous[:3, :3].T @ R  # rotation from the previous to this pose, in the body
        w_body = log_so3(dR) / dt
        v_body = R.T @ v_world
        tw = odom.twist.twist
        tw.linear.x, tw.linear.y, tw.linear.z = (float(v) for v in v_body)
        tw.angular.x, tw.angular.y, tw.angular.z = (float(v) for v in w_body)
    return odom


# -- diagnostics -----------------------------------------------------------------------------


#: Counters whose non-zero value makes the diagnostics status WARN (others are informative).
FAULT_COUNTER_PREFIXES = ("bad_", "sync_dropped", "step_errors", "skipped", "unreachable", "held")


class CycleTimer:
    """Per-cycle compute times (perf_counter around the step) over the last ``window`` cycles."""

    def __init__(self, window: int = 1000) -> None:
        self._buf = np.zeros(int(window))
        self._n = 0

    def add(self, seconds: float) -> None:
        self._buf[self._n % len(self._buf)] = seconds
        self._n += 1

    @property
    def count(self) -> int:
        return self._n

    def stats(self) -> dict[str, float]:
        """``compute_{median,p99,max}_ms`` of the window (NaN before the first cycle) and
        ``compute_n`` (cycles in the window): the keys the demo report reads."""
        n = min(self._n, len(self._buf))
        if n == 0:
            med = p99 = mx = math.nan
        else:
            v = self._buf[:n] * 1e3
            med, p99, mx = float(np.median(v)), float(np.percentile(v, 99)), float(v.max())
        return {
            "compute_median_ms": med,
            "compute_p99_ms": p99,
            "compute_max_ms": mx,
            "compute_n": n,
        }


def diagnostics_msg(
    stamp: Time, name: str, counters: Mapping[str, int], timer: CycleTimer, message: str = ""
):  # -> DiagnosticArray
    """``/diagnostics``: one status named ``name``: counters and :meth:`CycleTimer.stats`."""
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

    warn = any(v for k, v in counters.items() if k.startswith(FAULT_COUNTER_PREFIXES))
    status = DiagnosticStatus(
        level=DiagnosticStatus.WARN if warn else DiagnosticStatus.OK,
        name=name,
        message=message or ("counters non-zero" if warn else "ok"),
        hardware_id="walk_control",
    )
    status.values = [KeyValue(key=k, value=str(v)) for k, v in counters.items()]
    for k, v in timer.stats().items():
        status.values.append(KeyValue(key=k, value=f"{v:.4f}" if isinstance(v, float) else str(v)))
    return DiagnosticArray(header=Header(stamp=stamp), status=[status])
