"""The ``ik`` node in-process: same joints as IkStage, stamps, odometry, bad input, parameters."""

from __future__ import annotations

import math

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PoseArray
from nav_msgs.msg import Odometry, Path
from rclpy.node import Node
from rclpy.parameter import Parameter
from ros_helpers import spin_until
from sensor_msgs.msg import JointState
from std_msgs.msg import Header

from walk_control.core.robot_model import BODY_JOINTS
from walk_control.core.rotations import pose_to_matrix, rot_z
from walk_control.core.stages import FootTargets, IkStage
from walk_control.core.walking_pose import initial_walking_pose
from walk_control.nodes.common import LOCKSTEP_QOS, RELIABLE_QOS
from walk_control.nodes.wire.foot_targets import foot_targets_from_msg
from walk_control.nodes.wire.foot_targets import foot_targets_msg as _foot_targets_msg
from walk_control.nodes.wire.foot_targets import pose_msg_matrix as msg_pose_to_matrix
from walk_control.nodes.wire.stamps import ns_to_time, stamp_to_ns

TICK_NS = 10_000_000
POSE = initial_walking_pose(0.26)


def foot_targets_msg(stamp, left, right, com, torso_rotation=None):
    """The foot targets message of 4×4 soles, a CoM and a torso rotation."""
    return _foot_targets_msg(stamp, FootTargets.from_matrices(left, right, com, torso_rotation))


class Driver(Node):
    def __init__(self) -> None:
        super().__init__("test_ik_driver")
        self.pub_targets = self.create_publisher(PoseArray, "/walk/foot_targets", LOCKSTEP_QOS)
        self.pub_joints = self.create_publisher(JointState, "/joint_states", LOCKSTEP_QOS)
        self.pub_steps = self.create_publisher(Path, "/walk/footsteps", LOCKSTEP_QOS)
        self.cmds: list[JointState] = []
        self.odom: list[Odometry] = []
        self.diag: list[DiagnosticArray] = []
        self.create_subscription(JointState, "/joint_commands", self.cmds.append, LOCKSTEP_QOS)
        self.create_subscription(Odometry, "/odom", self.odom.append, RELIABLE_QOS)
        self.create_subscription(DiagnosticArray, "/diagnostics", self.diag.append, RELIABLE_QOS)

    def ready(self) -> bool:
        return (
            self.pub_targets.get_subscription_count() > 0
            and self.pub_joints.get_subscription_count() > 0
            and self.count_publishers("/joint_commands") > 0
        )

    def send(self, ns: int, targets: PoseArray, q: dict[str, float]) -> None:
        h = Header(stamp=ns_to_time(ns), frame_id="torso")
        self.pub_joints.publish(JointState(header=h, name=list(q), position=list(q.values())))
        self.pub_targets.publish(targets)


def _right_swing_footsteps(start_ns: int, k_from: int):
    """Footsteps in which the right foot swings from tick ``k_from`` on (stance left)."""
    from walk_control.core.foot_timeline import FootTimeline, Keyframe, Mark
    from walk_control.core.gait import Side
    from walk_control.nodes.wire.footsteps import timeline_to_path

    k0 = start_ns // TICK_NS
    keys = [Keyframe(0, Side.LEFT, 0.0, 0.05, 0.0), Keyframe(0, Side.RIGHT, 0.0, -0.05, 0.0)]
    keys += [Keyframe(k0 + k_from, Side.RIGHT, 0.0, -0.05, 0.0)]
    keys += [Keyframe(k0 + 40, Side.RIGHT, 0.05, -0.05, 0.0)]
    return timeline_to_path(FootTimeline(keys, [(0, Mark.START)]), 0.01, ns_to_time(start_ns))


def _targets(k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A left step in the making (left foot lifted and turned), CoM moving over the right."""
    s = k / 10.0
    left = pose_to_matrix(np.array([0.03 * s, 0.05, 0.01 * s, 0.0, 0.0, 0.15 * s]))
    right = pose_to_matrix(np.array([0.0, -0.05, 0.0, 0.0, 0.0, 0.0]))
    com = np.array([0.005 * s, -0.01 * s, 0.25])
    return left, right, com, rot_z(0.05 * s)


def test_ik_node_equals_stage_stamps_odometry(ros) -> None:
    """Commands == IkStage.step on the decoded targets (exact), stamp t_k, odom by differences."""
    from walk_control.nodes.ik import IkNode

    executor, add = ros
    node = add(IkNode(parameter_overrides=[Parameter("require_footsteps", value=False)]))
    drv = add(Driver())
    assert spin_until(executor, drv.ready, 10.0)
    stage = IkStage(arms=node.stage.arms, ik_params=node.stage.ik.params)
    rng = np.random.default_rng(1)
    want: list[list[float]] = []
    torsos: list[np.ndarray] = []
    start = 7 * TICK_NS  # any stamp: the command carries the input's
    # ticks 4, 5 come with footsteps whose timeline has the right foot swinging at k+1: the
    # stance then comes from them (left), not from the lower sole target (right)
    steps = _right_swing_footsteps(start, 4)
    for k in range(6):
        ns = start + k * TICK_NS
        left, right, com, R = _targets(k)
        msg = foot_targets_msg(ns_to_time(ns), left, right, com, R)
        q = {n: v + float(rng.normal(0, 0.003)) for n, v in POSE.items()}
        if k >= 4:
            steps.header.stamp = ns_to_time(ns)
            drv.pub_steps.publish(steps)
            assert spin_until(
                executor,
                lambda ns=ns: "/walk/footsteps" in node.sync.pending.get(ns, {}),
                5.0,
            )
        drv.send(ns, msg, q)
        assert spin_until(executor, lambda n=k + 1: len(drv.cmds) >= n, 10.0), k
        ft = foot_targets_from_msg(msg)
        # left sole lifted from k = 1 on; before: the start rule; k >= 4: the footsteps
        side = "left" if k >= 4 else "right" if k else "left"
        out = stage.step(ft.com, ft.left, ft.right, q, ft.torso_rotation, hip_yaw_from=side)
        want.append([out.angles[n] for n in BODY_JOINTS])
        torsos.append(out.torso_world)
    assert spin_until(executor, lambda: len(drv.odom) >= 6, 5.0)
    got = np.array([m.position for m in drv.cmds])
    print("commands tick 5 (legs):", dict(zip(BODY_JOINTS, got[-1].round(4), strict=True)))
    print("counters:", node.counters)
    assert all(list(m.name) == list(BODY_JOINTS) for m in drv.cmds)
    stamps = [stamp_to_ns(m.header.stamp) for m in drv.cmds]
    assert stamps == [start + k * TICK_NS for k in range(6)]
    np.testing.assert_array_equal(got, np.array(want))
    assert node.counters["yaw_coupling"] >= 1  # the turned left foot: the swing leg's residual
    assert node.counters["unreachable"] == 0 and node.counters["stance_from_targets"] == 4
    # odometry: torso pose of eq. 5.1, twist from consecutive poses (child frame torso)
    o = drv.odom
    assert [stamp_to_ns(m.header.stamp) for m in o] == stamps
    assert o[0].header.frame_id == "odom" and o[0].child_frame_id == "torso"
    for m, T in zip(o, torsos, strict=True):
        np.testing.assert_allclose(msg_pose_to_matrix(m.pose.pose), T, atol=1e-12)
    dt = TICK_NS * 1e-9
    v_world = (torsos[3][:3, 3] - torsos[2][:3, 3]) / dt
    v_body = torsos[3][:3, :3].T @ v_world
    tw = o[3].twist.twist
    print("odom twist tick 3:", tw.linear, tw.angular.z, "expected v_body", v_body)
    np.testing.assert_allclose([tw.linear.x, tw.linear.y, tw.linear.z], v_body, atol=1e-9)
    assert tw.angular.z == pytest.approx(0.005 / dt, rel=1e-6)  # rot_z(0.05 s) per tick
    assert o[0].twist.twist.linear.x == 0.0  # no previous pose
    # diagnostics (sim time = stamps): published at the first tick with the timing keys
    assert spin_until(executor, lambda: len(drv.diag) >= 1, 2.0)
    kv = {v.key: v.value for v in drv.diag[0].status[0].values}
    print("diagnostics:", drv.diag[0].status[0].name, kv)
    assert drv.diag[0].status[0].name == "ik" and "compute_median_ms" in kv
    assert drv.diag[0].status[0].level == DiagnosticStatus.OK  # no fault counter yet
    d = node.diagnostics()
    print(f"ik compute: median {d['compute_median_ms']:.3f} ms, p99 {d['compute_p99_ms']:.3f} ms")


def test_ik_node_bad_input_never_nan(ros) -> None:
    """NaN targets/joints and unreachable targets: finite commands within limits, counted."""
    from walk_control.nodes.ik import IkNode

    executor, add = ros
    node = add(IkNode(parameter_overrides=[Parameter("require_footsteps", value=False)]))
    drv = add(Driver())
    assert spin_until(executor, drv.ready, 10.0)
    limits = node.stage.kin.joint_limits
    left, right, com, _ = _targets(0)
    far = left.copy()
    far[:3, 3] = (0.25, 0.25, 0.1)  # out of reach (within MAX_LEG_SPAN: not a bad message)
    nan_com = np.array([math.nan, 0.0, 0.25])
    q_nan = dict(POSE, LKneePitch=math.nan)
    cases = [
        ("nan_before_any", foot_targets_msg(ns_to_time(0), left, right, nan_com), POSE),
        ("good", foot_targets_msg(ns_to_time(TICK_NS), left, right, com), POSE),
        ("nan_target", foot_targets_msg(ns_to_time(2 * TICK_NS), left, right, nan_com), POSE),
        ("nan_joints", foot_targets_msg(ns_to_time(3 * TICK_NS), left, right, com), q_nan),
        ("unreachable", foot_targets_msg(ns_to_time(4 * TICK_NS), far, right, com), POSE),
    ]
    short = PoseArray(header=Header(stamp=ns_to_time(5 * TICK_NS)), poses=cases[1][1].poses[:2])
    cases.append(("two_poses", short, POSE))
    for k, (_, msg, q) in enumerate(cases):
        drv.send(k * TICK_NS, msg, q)
        assert spin_until(executor, lambda n=k + 1: len(drv.cmds) >= n, 10.0), k
    got = np.array([m.position for m in drv.cmds])
    print("counters:", node.counters)
    assert np.all(np.isfinite(got))
    for j, n in enumerate(BODY_JOINTS):
        lo, hi = limits[n]
        assert np.all(got[:, j] >= lo - 1e-9) and np.all(got[:, j] <= hi + 1e-9), n
    # before any solution: the walking pose; afterwards the previous command is repeated
    pose = initial_walking_pose(0.26)
    np.testing.assert_array_equal(got[0], [pose[n] for n in BODY_JOINTS])
    np.testing.assert_array_equal(got[2], got[1])
    np.testing.assert_array_equal(got[3], got[1])
    np.testing.assert_array_equal(got[5], got[4])
    assert not np.array_equal(got[4], got[1])  # unreachable: the nearest solution, not a hold
    assert node.counters["bad_targets"] == 3  # nan_before_any, nan_target, two_poses
    assert node.counters["bad_joint_states"] == 1 and node.counters["unreachable"] == 1
    assert [stamp_to_ns(m.header.stamp) for m in drv.cmds] == [k * TICK_NS for k in range(6)]


def test_ik_node_parameters_refused_with_reason(ros) -> None:
    """Bad values are refused with a reason naming the parameter; good ones reach the stage."""
    from walk_control.nodes.ik import IkNode

    _, add = ros
    node = add(IkNode())
    for name, value in (
        ("hip_yaw_from", "up"),
        ("leg_ik.yaw_tolerance", -1.0),
        ("arm_swing.gain", math.nan),
    ):
        (res,) = node.set_parameters([Parameter(name, value=value)])
        print(name, value, "->", res.reason)
        assert not res.successful and name in res.reason
    (res,) = node.set_parameters([Parameter("leg_ik.yaw_tolerance", value=0.05)])
    assert res.successful, res.reason
    (res,) = node.set_parameters([Parameter("arm_swing.gain", value=1.0)])
    assert res.successful, res.reason
    assert node.stage.ik.params.yaw_tolerance == 0.05 and node.stage.arms.gain == 1.0


def test_stance_from_targets() -> None:
    from walk_control.core.stages import stance_from_targets

    got = [
        stance_from_targets(0.0, 0.02, "right"),
        stance_from_targets(0.01, 0.0, "left"),
        stance_from_targets(0.0, 0.00005, "right"),  # double support: keep
    ]
    print(got)
    assert got == ["left", "right", "right"]
