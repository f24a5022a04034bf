"""The ``zmp_controller`` node in-process: same numbers as ControllerStage, NaN input, parameters.

Plus the closed loop: sim_bridge + zmp_controller + ik + a fake planner/swing leg publishing a
standing reference; the simulated Nao stands 3 s.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np
import pytest
from geometry_msgs.msg import PointStamped, PoseArray
from nav_msgs.msg import Path
from rclpy.node import Node
from rclpy.parameter import Parameter
from ros_helpers import spin_until
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu, JointState, PointCloud2
from std_msgs.msg import Header

from walk_control.core.foot_timeline import FootTimeline, Keyframe, Mark
from walk_control.core.gait import Side
from walk_control.core.robot_model import FSR_FRAMES
from walk_control.core.rotations import pose_to_matrix as pose6_to_matrix
from walk_control.core.stages import ControllerStage, FootTargets, Measurement
from walk_control.core.walking_pose import initial_walking_pose
from walk_control.nodes.common import LOCKSTEP_QOS, RELIABLE_QOS
from walk_control.nodes.wire.controller_state import (
    CONTROLLER_STATE_NAMES,
    controller_state_values,
)
from walk_control.nodes.wire.foot_targets import foot_targets_from_msg
from walk_control.nodes.wire.foot_targets import foot_targets_msg as _foot_targets_msg
from walk_control.nodes.wire.footsteps import timeline_to_path
from walk_control.nodes.wire.stamps import ns_to_time, stamp_to_ns
from walk_control.nodes.wire.zmp_reference import zmp_reference_to_cloud

TICK_NS = 10_000_000
FOOT_Y = 0.05
POSE = initial_walking_pose(0.26)


def foot_targets_msg(stamp, left, right, com, torso_rotation=None):
    """The foot targets message of 4×4 soles, a CoM and a torso rotation."""
    return _foot_targets_msg(stamp, FootTargets.from_matrices(left, right, com, torso_rotation))


# -- message builders ------------------------------------------------------------------------


def sole(x: float, y: float, yaw: float = 0.0) -> np.ndarray:
    return pose6_to_matrix(np.array([x, y, 0.0, 0.0, 0.0, yaw]))


def footsteps_path(
    keys: list[tuple[str, int, np.ndarray]], stamp_ns: int, mark: Mark = Mark.START
) -> Path:
    """Keyframes ``(frame, time_ns, 4x4)`` → ``/walk/footsteps`` (pattern generator's format)
    with a phase mark at 0 (``START``: weight shift onto the first stance foot; ``STAND``)."""
    side = {"l_sole": Side.LEFT, "r_sole": Side.RIGHT}
    frames = [
        Keyframe(t // TICK_NS, side[f], T[0, 3], T[1, 3], math.atan2(T[1, 0], T[0, 0]))
        for f, t, T in keys
    ]
    return timeline_to_path(FootTimeline(frames, [(0, mark)]), 0.01, ns_to_time(stamp_ns))


def reference_path(ref: np.ndarray, stamp_ns: int) -> PointCloud2:
    return zmp_reference_to_cloud(ref, ns_to_time(stamp_ns))


def sensor_msgs(stamp_ns: int, q: dict[str, float], quat, acc, fsr) -> tuple[Any, Any, Any]:
    h = Header(stamp=ns_to_time(stamp_ns), frame_id="torso")
    js = JointState(header=h, name=list(q), position=[float(v) for v in q.values()])
    imu = Imu(header=h)
    imu.orientation.x, imu.orientation.y, imu.orientation.z, imu.orientation.w = map(float, quat)
    a = imu.linear_acceleration
    a.x, a.y, a.z = map(float, acc)
    raw = JointState(header=h, name=list(FSR_FRAMES), effort=[float(v) for v in fsr])
    return js, imu, raw


class Driver(Node):
    """Publishes the controller's five inputs; records its outputs."""

    def __init__(self) -> None:
        super().__init__("test_zmp_driver")
        self.pubs = {
            t: self.create_publisher(m, t, LOCKSTEP_QOS)
            for t, m in (
                ("/joint_states", JointState),
                ("/imu", Imu),
                ("/fsr/raw", JointState),
                ("/walk/zmp_reference", PointCloud2),
                ("/walk/footsteps", Path),
            )
        }
        self.pub_targets = self.create_publisher(PoseArray, "/walk/foot_targets", LOCKSTEP_QOS)
        self.state: list[JointState] = []
        self.points: dict[str, list[PointStamped]] = {}
        self.create_subscription(
            JointState, "/walk/controller_state", self.state.append, LOCKSTEP_QOS
        )
        for t in ("/walk/com", "/walk/zmp", "/walk/zmp_measured"):
            self.points[t] = []
            self.create_subscription(PointStamped, t, self.points[t].append, RELIABLE_QOS)

    def ready(self) -> bool:
        return all(p.get_subscription_count() > 0 for p in self.pubs.values())


def _scenario(k: int, rng: np.random.Generator) -> dict[str, Any]:
    """Sensors of tick k: the walking pose with noise, level IMU, load shifting to the left."""
    q = {n: v + float(rng.normal(0, 0.002)) for n, v in POSE.items()}
    quat = np.array([0.01 * math.sin(k), 0.0, 0.0, 1.0])
    quat /= np.linalg.norm(quat)
    acc = np.array([0.05 * k, -0.1, 9.81])
    share = min(1.0, 0.5 + 0.1 * k)
    fsr = np.concatenate([np.full(4, 12.0 * share), np.full(4, 12.0 * (1 - share))])
    fsr += rng.uniform(0, 0.5, 8)
    return {"q": q, "quat": quat, "acc": acc, "fsr": fsr}


def test_controller_node_equals_stage_and_handles_nan(ros) -> None:
    """Node output == direct ControllerStage calls (exact) for 8 ticks incl. NaN joints/IMU/FSR."""
    from walk_control.nodes.zmp_controller import ZmpControllerNode

    executor, add = ros
    node = add(ZmpControllerNode())
    drv = add(Driver())
    assert spin_until(executor, drv.ready, 10.0)
    stage = ControllerStage(node.stage.params, node.stage.feedback)
    n1 = stage.params.preview_samples + 1
    rng = np.random.default_rng(3)
    left0, right0 = sole(0.0, FOOT_Y), sole(0.0, -FOOT_Y)
    left1 = sole(0.04, FOOT_Y)
    # weight shift onto the right foot (start), the left foot lifts off at t = 30 ms and
    # lands at 0.5 s: stance right throughout
    keys = [("l_sole", 0, left0), ("r_sole", 0, right0), ("l_sole", 3 * TICK_NS, left0)]
    keys.append(("l_sole", 50 * TICK_NS, left1))
    expected_stance = ["right"] * 8
    nan_at = {4: "joint_states", 5: "imu", 6: "fsr"}
    expected_rows = []
    for k in range(8):
        s = _scenario(k, rng)
        if nan_at.get(k) == "joint_states":
            s["q"]["LKneePitch"] = math.nan
        if nan_at.get(k) == "imu":
            s["quat"] = np.array([math.nan, 0, 0, 1.0])
        if nan_at.get(k) == "fsr":
            s["fsr"][2] = math.nan
        ns = k * TICK_NS
        ref = np.column_stack([np.linspace(0, 0.02, n1) + 0.001 * k, np.full(n1, 0.01)])
        js, imu, raw = sensor_msgs(ns, s["q"], s["quat"], s["acc"], s["fsr"])
        left_k = left0  # planned left sole of sample k: lift-off pose unless the swing leg
        if k >= 5:  # published its target for sample k (foot_targets of tick k-1)
            lifted = sole(0.004 * k, FOOT_Y + 0.001 * k)
            lifted[2, 3] = 0.01
            targets = foot_targets_msg(ns_to_time(ns - TICK_NS), lifted, right0, np.zeros(3))
            drv.pub_targets.publish(targets)
            got = lambda t=ns - TICK_NS: node.previous("/walk/foot_targets", t) is not None  # noqa: E731
            assert spin_until(executor, got, 5.0)
            left_k = foot_targets_from_msg(targets).left
        drv.pubs["/walk/footsteps"].publish(footsteps_path(keys, ns))
        drv.pubs["/walk/zmp_reference"].publish(reference_path(ref, ns))
        drv.pubs["/joint_states"].publish(js)
        drv.pubs["/imu"].publish(imu)
        drv.pubs["/fsr/raw"].publish(raw)
        assert spin_until(executor, lambda n=k + 1: len(drv.state) >= n, 10.0), k
        # the same call directly; a non-finite part is NaN in the Measurement
        if k == 0:
            stage.reset(np.zeros(2), ref[0])
        quat = s["quat"] if np.all(np.isfinite(s["quat"])) else np.full(4, np.nan)
        acc = s["acc"] if np.all(np.isfinite(s["quat"])) else np.full(3, np.nan)
        fsr = s["fsr"] if np.all(np.isfinite(s["fsr"])) else np.full(8, np.nan)
        meas = Measurement(s["q"], quat, acc, fsr)
        out = stage.step(ref, meas, expected_stance[k], left_k, right0)
        expected_rows.append(controller_state_values(out))
    assert spin_until(
        executor,
        lambda: min(len(drv.points[t]) for t in ("/walk/com", "/walk/zmp")) >= 8,
        5.0,
    )
    got = np.array([m.position for m in drv.state])
    want = np.array(expected_rows)
    print(
        "controller_state k=7:", dict(zip(CONTROLLER_STATE_NAMES, got[-1].round(6), strict=True))
    )
    print("counters:", node.counters)
    assert list(drv.state[0].name) == list(CONTROLLER_STATE_NAMES)
    assert [stamp_to_ns(m.header.stamp) for m in drv.state] == [k * TICK_NS for k in range(8)]
    np.testing.assert_array_equal(got, want)  # exact, NaN where not measured
    idx = {n: i for i, n in enumerate(CONTROLLER_STATE_NAMES)}
    assert math.isnan(got[4, idx["meas_com_x"]]) and math.isnan(got[4, idx["imu_com_x"]])
    assert math.isnan(got[5, idx["imu_com_x"]]) and math.isfinite(got[5, idx["meas_com_x"]])
    assert math.isnan(got[6, idx["meas_zmp_x"]]) and math.isfinite(got[6, idx["meas_com_x"]])
    assert node.counters["bad_joint_states"] == 1
    assert node.counters["swing_pose_from_footsteps"] == 2  # ticks 3, 4 (no targets yet)
    assert node.counters["bad_imu"] == 1 and node.counters["bad_fsr"] == 1
    # com/zmp points: x̂_{k+1}, z = c_z, never NaN; zmp_measured only when measured
    com = np.array([[p.point.x, p.point.y, p.point.z] for p in drv.points["/walk/com"]])
    np.testing.assert_array_equal(com[:, :2], got[:, [idx["com_x"], idx["com_y"]]])
    assert np.all(com[:, 2] == stage.params.com_height) and np.all(np.isfinite(com))
    zmp = np.array([[p.point.x, p.point.y] for p in drv.points["/walk/zmp"]])
    np.testing.assert_array_equal(zmp, got[:, [idx["zmp_x"], idx["zmp_y"]]])
    spin_until(executor, lambda: len(drv.points["/walk/zmp_measured"]) >= 7, 2.0)
    meas_stamps = [stamp_to_ns(p.header.stamp) for p in drv.points["/walk/zmp_measured"]]
    print("zmp_measured stamps [ms]:", [s // 1_000_000 for s in meas_stamps])
    assert 6 * TICK_NS not in meas_stamps and len(meas_stamps) == 7
    d = node.diagnostics()
    print("compute [ms]: median", d["compute_median_ms"], "p99", d["compute_p99_ms"])
    assert d["ticks"] == 8 and d["compute_median_ms"] > 0 and d["compute_n"] == 8


def test_stance_from_footsteps() -> None:
    """Stance and planned soles of sample k from the footsteps timeline (contract format)."""
    from walk_control.core.stages import feet_of_sample as stage_feet
    from walk_control.nodes.wire.footsteps import TimelineCache

    def feet_of_sample(path, k, dt, cache=None):
        return stage_feet((cache or TimelineCache()).get(path, dt), k)

    left0, right0 = sole(0, FOOT_Y), sole(0, -FOOT_Y)
    left1, right1 = sole(0.05, FOOT_Y), sole(0.1, -FOOT_Y)
    keys = [("l_sole", 0, left0), ("r_sole", 0, right0)]
    keys += [("l_sole", 20 * TICK_NS, left0), ("l_sole", 60 * TICK_NS, left1)]
    keys += [("r_sole", 80 * TICK_NS, right0), ("r_sole", 120 * TICK_NS, right1)]
    path = footsteps_path(keys, 0)
    ks = (0, 19, 20, 59, 60, 79, 80, 119, 120, 150)
    got = {k: feet_of_sample(path, k, 0.01) for k in ks}
    print({k: v[0] for k, v in got.items()})
    assert [got[k][0] for k in ks] == ["right"] * 6 + ["left"] * 4
    np.testing.assert_allclose(got[59][1], left0, atol=1e-12)  # swinging: its lift-off pose
    np.testing.assert_allclose(got[60][1], left1, atol=1e-12)
    np.testing.assert_allclose(got[150][2], right1, atol=1e-12)
    bad = footsteps_path(keys, 0)
    bad.poses[0].header.frame_id = "x_sole"
    with pytest.raises(ValueError, match="frame_id"):
        feet_of_sample(bad, 0, 0.01)
    # the cache rebuilds only for changed keyframes; the answers are the same
    cache = TimelineCache()
    for k in ks:
        assert feet_of_sample(footsteps_path(keys, k * TICK_NS), k, 0.01, cache)[0] == got[k][0]
    assert cache.rebuilds == 1
    moved = footsteps_path([*keys[:-1], ("r_sole", 120 * TICK_NS, sole(0.12, -FOOT_Y))], 0)
    np.testing.assert_allclose(feet_of_sample(moved, 150, 0.01, cache)[2][0, 3], 0.12)
    with pytest.raises(ValueError, match="frame_id"):
        feet_of_sample(bad, 0, 0.01, cache)
    print("timeline rebuilds:", cache.rebuilds)
    assert cache.rebuilds == 2
    # the nodes subscribe raw: RawFootsteps reads the stamp from the CDR bytes and the cache
    # compares the bytes after it (same answers, one rebuild per keyframe change)
    from rclpy.serialization import serialize_message

    from walk_control.nodes.wire.footsteps import RawFootsteps

    raw_cache = TimelineCache()
    for k in ks:
        raw = RawFootsteps(serialize_message(footsteps_path(keys, k * TICK_NS)))
        assert stamp_to_ns(raw.header.stamp) == k * TICK_NS
        feet = feet_of_sample(raw, k, 0.01, raw_cache)
        assert feet[0] == got[k][0] and np.array_equal(feet[1], got[k][1])
    assert raw_cache.rebuilds == 1
    with pytest.raises(ValueError, match="frame_id"):
        feet_of_sample(RawFootsteps(serialize_message(bad)), 0, 0.01, raw_cache)
    assert raw_cache.rebuilds == 1


def test_reference_cloud_round_trip_and_refusals() -> None:
    """/walk/zmp_reference as PointCloud2: exact float64 round trip through serialization
    (odd values: subnormal, -0.0), stamp and layout per the contract; bad layouts, sizes,
    non-finite values, values beyond the physical range (1e300, a 1e30 preview point) and a
    jump of more than MAX_ZMP_SAMPLE_STEP between samples are refused with ValueError."""
    import array

    from rclpy.serialization import deserialize_message, serialize_message
    from sensor_msgs.msg import PointField

    from walk_control.nodes.wire.zmp_reference import zmp_reference_from_cloud

    rng = np.random.default_rng(3)
    ref = np.cumsum(rng.normal(scale=0.01, size=(101, 2)), axis=0)  # a continuous path
    ref[0] = (5e-324, -0.0)
    ref[1] = (0.1, -1e-300)
    for far in (1e300, 1e30, 1001.0):  # a finite point beyond the world, in the preview
        bad = ref.copy()
        bad[57] = (far, 0.0)
        with pytest.raises(ValueError, match="beyond"):
            zmp_reference_from_cloud(reference_path(bad, 0), 101)
    bad = ref.copy()
    bad[30:] += 0.5  # a 0.5 m jump between two samples
    with pytest.raises(ValueError, match="jumps"):
        zmp_reference_from_cloud(reference_path(bad, 0), 101)
    msg = reference_path(ref, 123 * TICK_NS)
    back = deserialize_message(serialize_message(msg), PointCloud2)
    got = zmp_reference_from_cloud(back, 101)
    print(back.width, back.point_step, back.row_step, [(f.name, f.offset) for f in back.fields])
    assert got.tobytes() == ref.tobytes()  # bit-exact, including -0.0
    assert stamp_to_ns(back.header.stamp) == 123 * TICK_NS and back.header.frame_id == "odom"
    assert back.height == 1 and back.is_dense and not back.is_bigendian
    got[0, 0] = 7.0  # the returned window is an independent, writable array
    with pytest.raises(ValueError, match="expected 1x100"):
        zmp_reference_from_cloud(back, 100)
    cases = {}
    m = reference_path(ref, 0)
    m.fields[1].datatype = PointField.FLOAT32
    cases["fields"] = m
    m = reference_path(ref, 0)
    m.data = array.array("B", bytes(m.data)[:-8])
    cases["data bytes"] = m
    m = reference_path(ref, 0)
    m.is_bigendian = True
    cases["big-endian"] = m
    m = reference_path(ref, 0)
    m.point_step = 32
    cases["point_step"] = m
    bad = ref.copy()
    bad[50, 1] = np.nan
    cases["non-finite"] = reference_path(bad, 0)
    for match, m in cases.items():
        with pytest.raises(ValueError, match=match):
            zmp_reference_from_cloud(m, 101)
    with pytest.raises(ValueError, match="shape"):
        zmp_reference_to_cloud(np.zeros((5, 3)), ns_to_time(0))


def test_controller_parameters_refused_with_reason(ros) -> None:
    """Bad feedback values and run-time changes of the design parameters are refused."""
    from walk_control.nodes.zmp_controller import ZmpControllerNode

    _, add = ros
    node = add(ZmpControllerNode())
    for name, value in (
        ("zmp_source", "magic"),
        ("com_source", "gps"),
        ("observer_gain_scale", math.nan),
        ("min_fsr_force", -1.0),
        ("dt", 0.02),
        ("q_e", 5.0),
    ):
        (res,) = node.set_parameters([Parameter(name, value=value)])
        print(name, value, "->", res.successful, res.reason)
        assert not res.successful and name in res.reason
    fb = node.stage.feedback
    assert fb.zmp_source == "fsr" and node.stage.params.dt == 0.01
    (res,) = node.set_parameters([Parameter("com_source", value="imu")])
    assert res.successful, res.reason
    (res,) = node.set_parameters([Parameter("observer_gain_scale", value=0.0)])
    assert res.successful, res.reason
    print(node.stage.feedback)
    assert node.stage.feedback.com_source == "imu"
    assert node.stage.feedback.observer_gain_scale == 0.0 and not node.stage.feedback.observer_on


# -- closed loop with the simulator ------------------------------------------------------------


class FakePlanner(Node):
    """pattern_generator + swing_leg stand-in: standing reference, feet fixed, CoM target = x̂."""

    def __init__(self, n1: int, com_height: float) -> None:
        super().__init__("test_fake_planner")
        self.n1, self.cz = n1, com_height
        self.left, self.right = sole(0.0, FOOT_Y), sole(0.0, -FOOT_Y)
        self.pub_ref = self.create_publisher(PointCloud2, "/walk/zmp_reference", LOCKSTEP_QOS)
        self.pub_steps = self.create_publisher(Path, "/walk/footsteps", LOCKSTEP_QOS)
        self.pub_targets = self.create_publisher(PoseArray, "/walk/foot_targets", LOCKSTEP_QOS)
        self.create_subscription(Clock, "/clock", self._on_clock, LOCKSTEP_QOS)
        self.create_subscription(
            JointState, "/walk/controller_state", self._on_state, LOCKSTEP_QOS
        )
        self.states: list[JointState] = []

    def _on_clock(self, msg: Clock) -> None:
        ns = stamp_to_ns(msg.clock)
        keys = [("l_sole", 0, self.left), ("r_sole", 0, self.right)]
        self.pub_steps.publish(footsteps_path(keys, ns, Mark.STAND))
        self.pub_ref.publish(reference_path(np.zeros((self.n1, 2)), ns))

    def _on_state(self, msg: JointState) -> None:
        self.states.append(msg)
        v = dict(zip(msg.name, msg.position, strict=True))
        com = np.array([v["com_x"], v["com_y"], self.cz])
        self.pub_targets.publish(foot_targets_msg(msg.header.stamp, self.left, self.right, com))


def test_closed_loop_stands_3s_with_sim_bridge(ros) -> None:
    """sim_bridge (lockstep) + zmp_controller + ik + fake planner: 300 ticks, no fall."""
    from sim_bridge.node import SimBridgeNode
    from walk_control.nodes.ik import IkNode
    from walk_control.nodes.zmp_controller import ZmpControllerNode

    executor, add = ros
    ctrl = add(ZmpControllerNode())
    ik = add(IkNode(parameter_overrides=[Parameter("require_footsteps", value=False)]))
    planner = add(FakePlanner(ctrl.stage.params.preview_samples + 1, ctrl.stage.params.com_height))
    bridge = add(SimBridgeNode())
    t0 = time.monotonic()
    ok = spin_until(executor, lambda: bridge.obs.tick >= 300 or bridge.obs.truth.fallen, 300.0)
    wall = time.monotonic() - t0
    obs = bridge.obs
    st = np.array([m.position for m in planner.states])
    idx = {n: i for i, n in enumerate(CONTROLLER_STATE_NAMES)}
    meas = st[:, [idx["meas_com_x"], idx["meas_com_y"]]]
    print(
        f"ticks {obs.tick} in {wall:.1f} s wall, fallen {obs.truth.fallen}, "
        f"true CoM {obs.truth.com.round(4)}, model CoM {st[-1, :2].round(4)}, "
        f"measured CoM range x {np.nanmin(meas[:, 0]):.4f}..{np.nanmax(meas[:, 0]):.4f}"
    )
    print("bridge", bridge.counters())
    print("zmp_controller", ctrl.diagnostics())
    print("ik", ik.diagnostics())
    assert ok and obs.tick >= 300 and not obs.truth.fallen
    assert bridge.counters()["timeouts"] == 0 and bridge.counters()["stale_commands"] == 0
    assert ctrl.counters["ticks"] >= 300 and ik.counters["ticks"] >= 300
    assert ik.counters["unreachable"] == 0 and ik.counters["held"] == 0
    assert np.all(np.isfinite(st[:, :12]))
    # standing still: the model CoM stays within 2 cm of the start point between the feet
    assert np.max(np.abs(st[:, [idx["com_x"], idx["com_y"]]])) < 0.02


def test_controller_republished_tick_and_restart(ros) -> None:
    """A re-published tick gets the same answer without a second step; a new simulation epoch
    (/sim/reset) with time going back resets."""
    from std_msgs.msg import Header

    from walk_control.nodes.common import LATCHED_QOS
    from walk_control.nodes.wire.epoch import EPOCH_TOPIC, SimEpoch, epoch_msg
    from walk_control.nodes.zmp_controller import ZmpControllerNode

    executor, add = ros
    node = add(ZmpControllerNode())
    drv = add(Driver())
    pub_epoch = drv.create_publisher(Header, EPOCH_TOPIC, LATCHED_QOS)
    pub_epoch.publish(epoch_msg(SimEpoch(1, False, 0, "lockstep")))
    assert spin_until(executor, lambda: drv.ready() and node.epoch == 1, 10.0)
    n1 = node.stage.params.preview_samples + 1
    keys = [("l_sole", 0, sole(0, FOOT_Y)), ("r_sole", 0, sole(0, -FOOT_Y))]
    rng = np.random.default_rng(5)
    scen = [_scenario(k, rng) for k in range(2)]

    def tick(k: int, plan: bool = True) -> None:
        ns = k * TICK_NS
        s = scen[k]
        if plan:
            drv.pubs["/walk/footsteps"].publish(footsteps_path(keys, ns))
            drv.pubs["/walk/zmp_reference"].publish(reference_path(np.zeros((n1, 2)), ns))
        for topic, msg in zip(
            SENSOR, sensor_msgs(ns, s["q"], s["quat"], s["acc"], s["fsr"]), strict=True
        ):
            drv.pubs[topic].publish(msg)

    tick(0)
    assert spin_until(executor, lambda: len(drv.state) >= 1, 10.0)
    tick(0, plan=False)  # the bridge re-publishes tick 0 (its command was lost)
    assert spin_until(executor, lambda: len(drv.state) >= 4, 5.0)
    k_after = node.stage.k
    tick(1)
    assert spin_until(executor, lambda: len(drv.state) >= 5, 5.0)
    pub_epoch.publish(epoch_msg(SimEpoch(2, False, 0, "lockstep")))  # /sim/reset
    assert spin_until(executor, lambda: node.epoch == 2, 5.0)
    tick(0)  # the simulation was reset: time goes back
    assert spin_until(executor, lambda: len(drv.state) >= 6, 5.0)
    got = [np.array(m.position) for m in drv.state]
    print("counters:", node.counters, "stage.k after the re-published tick:", k_after)
    assert k_after == 1 and node.counters["republished"] == 3  # one per sensor message

    def same(a: np.ndarray, b: np.ndarray) -> bool:  # NaN: "no footstep change" fields
        return np.array_equal(a, b, equal_nan=True)

    assert same(got[1], got[0]) and same(got[3], got[0]) and not same(got[4], got[0])
    assert node.counters["restarts"] == 1 and same(got[5], got[0])


SENSOR = ("/joint_states", "/imu", "/fsr/raw")


@pytest.mark.slow
def test_full_graph_reproduces_walk_loop(ros) -> None:
    """sim_bridge + pattern_generator + zmp_controller + swing_leg + ik vs ``run_walk``.

    Same world start (the bridge's spawn pose), the shipped parameters (observer, step
    modification and tilt compensation on), 0.1 m/s forward from 0.2 s, then turning: the
    loop hands the stages what the topics carry (the footsteps' yaws and the foot targets'
    orientations as quaternions), so model state, measurements and joint commands are
    bit-identical to the graph's, modifications included.
    """

    from dataclasses import replace

    from geometry_msgs.msg import Twist

    from sim_bridge.node import SimBridgeNode
    from sim_bridge.world import NaoWorld
    from walk_control.core.robot_model import BODY_JOINTS
    from walk_control.core.stages import load_walk_params
    from walk_control.nodes.ik import IkNode
    from walk_control.nodes.pattern_generator import PatternGeneratorNode
    from walk_control.nodes.swing_leg import SwingLegNode
    from walk_control.nodes.zmp_controller import ZmpControllerNode
    from walk_control.walk_loop import run_walk

    n_ticks = 500

    def profile(t: float) -> tuple[float, float, float]:
        if t < 0.2:
            return (0.0, 0.0, 0.0)
        return (0.1, 0.0, 0.0) if t < 3.0 else (0.05, 0.02, 0.3)

    class Driver(Node):
        def __init__(self) -> None:
            super().__init__("test_graph_driver")
            self.pub = self.create_publisher(Twist, "/cmd_vel", RELIABLE_QOS)
            self.create_subscription(Clock, "/clock", self._on_clock, LOCKSTEP_QOS)
            self.create_subscription(JointState, "/walk/controller_state", self._on, LOCKSTEP_QOS)
            self.create_subscription(JointState, "/joint_commands", self._on_cmd, LOCKSTEP_QOS)
            self.states: dict[int, np.ndarray] = {}
            self.commands: dict[int, dict[str, float]] = {}

        def _on_clock(self, msg: Clock) -> None:
            tw = Twist()
            tw.linear.x, tw.linear.y, tw.angular.z = profile(stamp_to_ns(msg.clock) * 1e-9 + 0.01)
            self.pub.publish(tw)

        def _on(self, msg: JointState) -> None:
            self.states[stamp_to_ns(msg.header.stamp)] = np.array(msg.position)

        def _on_cmd(self, msg: JointState) -> None:
            self.commands[stamp_to_ns(msg.header.stamp)] = dict(
                zip(msg.name, msg.position, strict=True)
            )

    executor, add = ros
    drv = add(Driver())
    # a 2 mm tipping deadband (shipped: 5 mm) so that this short walk modifies steps
    deadband = 0.002
    nodes = [
        add(PatternGeneratorNode()),
        add(ZmpControllerNode()),
        add(SwingLegNode(parameter_overrides=[Parameter("tipping.deadband", value=deadband)])),
        add(IkNode()),
    ]
    bridge = add(SimBridgeNode(NaoWorld))
    assert spin_until(executor, lambda: len(drv.commands) >= n_ticks, 600.0)
    params = load_walk_params()
    params = replace(params, tipping=replace(params.tipping, deadband=deadband))
    log = run_walk(profile, n_ticks * 0.01, planner_params=params)
    a = log.arrays()
    g = np.array([drv.states[k * TICK_NS] for k in range(n_ticks)])
    idx = {n: i for i, n in enumerate(CONTROLLER_STATE_NAMES)}
    names = sorted(BODY_JOINTS)
    cmd = np.array([[drv.commands[k * TICK_NS][n] for n in names] for k in range(n_ticks)])
    pairs = {
        "joint_commands": (cmd, a["joint_commands"]),
        "com": (g[:, [idx["com_x"], idx["com_y"]]], a["com_model"]),
        "zmp": (g[:, [idx["zmp_x"], idx["zmp_y"]]], a["zmp_model"]),
        "meas_com": (g[:, [idx["meas_com_x"], idx["meas_com_y"]]], a["com_measured"]),
        "meas_zmp": (g[:, [idx["meas_zmp_x"], idx["meas_zmp_y"]]], a["zmp_measured"]),
    }
    swing = {s: int(np.sum(a[s][:, 2] > 0)) for s in ("left", "right")}
    print(f"swing samples in the loop: {swing}")
    print("ik", nodes[3].diagnostics(), "zmp", nodes[1].diagnostics())
    worst = {}
    for name, (x, y) in pairs.items():
        both_nan = np.isnan(x) & np.isnan(y)
        d = np.where(both_nan, 0.0, np.abs(x - y))
        d = np.where(np.isnan(d), np.inf, d)
        first = int(np.argmax(d.max(axis=1) > 0)) if np.max(d) > 0 else None
        print(f"{name}: max |graph - loop| = {np.max(d):.3g}, first differing tick {first}")
        if first is not None:
            print("   graph", x[first], "loop", y[first])
        worst[name] = float(np.max(d))
    print(
        f"modifications: graph {nodes[2].counters['modifications']}, loop {len(log.modifications)}"
    )
    assert max(worst.values()) == 0.0, worst
    assert min(swing.values()) > 10  # the comparison covers swings of both feet
    assert len(log.modifications) >= 3  # ... and step modifications
    assert nodes[1].counters["swing_pose_from_footsteps"] == 0
    assert nodes[3].counters["stance_from_targets"] == 0
    assert not bridge.obs.truth.fallen
