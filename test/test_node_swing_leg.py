"""The swing_leg node in-process: foot targets for synthetic controller state + footsteps +
IMU equal SwingLegStage's; a large IMU-CoM deviation (or, with ``tipping.enabled`` false, a
large observer error) gives a step modification; the switch and bad inputs."""

from __future__ import annotations

import numpy as np
import pytest
import rclpy
from geometry_msgs.msg import PoseArray
from nav_msgs.msg import Path
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from ros_helpers import spin_until
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import Header

from walk_control.core.rotations import matrix_to_pose
from walk_control.core.stages import PatternStage, SwingLegStage
from walk_control.nodes.common import LOCKSTEP_QOS, sim_time_parameter
from walk_control.nodes.swing_leg import SwingLegNode
from walk_control.nodes.wire.controller_state import CONTROLLER_STATE_NAMES
from walk_control.nodes.wire.foot_targets import pose_msg_matrix as pose_to_matrix
from walk_control.nodes.wire.footsteps import timeline_from_path, timeline_to_path
from walk_control.nodes.wire.stamps import sample_time
from walk_control.nodes.wire.step_modification import modifications_from_path

DT = 0.01


class Driver(Node):
    """Controller/planner stand-in: publishes the three inputs, records the two outputs."""

    def __init__(self) -> None:
        super().__init__("sl_driver")
        self.targets: dict[int, PoseArray] = {}
        self.mods: dict[int, Path] = {}
        self.state = self.create_publisher(JointState, "/walk/controller_state", LOCKSTEP_QOS)
        self.steps = self.create_publisher(Path, "/walk/footsteps", LOCKSTEP_QOS)
        self.imu = self.create_publisher(Imu, "/imu", LOCKSTEP_QOS)
        self.create_subscription(PoseArray, "/walk/foot_targets", self._t, LOCKSTEP_QOS)
        self.create_subscription(Path, "/walk/step_modification", self._m, LOCKSTEP_QOS)

    @staticmethod
    def _k(h: Header) -> int:
        return round((h.stamp.sec * 1e9 + h.stamp.nanosec) / 1e7)

    def _t(self, m: PoseArray) -> None:
        self.targets[self._k(m.header)] = m

    def _m(self, m: Path) -> None:
        self.mods[self._k(m.header)] = m


@pytest.fixture
def graph():
    rclpy.init(args=[])
    executor = SingleThreadedExecutor()
    nodes: list[Node] = []

    def make(**overrides) -> tuple[SwingLegNode, Driver]:
        params = [sim_time_parameter(True)]
        params += [Parameter(k, value=v) for k, v in overrides.items()]
        sl = SwingLegNode(parameter_overrides=params)
        drv = Driver()
        for n in (sl, drv):
            nodes.append(n)
            executor.add_node(n)
        for pub in (drv.state, drv.steps, drv.imu):
            spin_until(executor, lambda pub=pub: pub.get_subscription_count() > 0, 5.0)
        return sl, drv

    yield executor, make
    for n in nodes:
        executor.remove_node(n)
        n.destroy_node()
    executor.shutdown(timeout_sec=1.0)
    rclpy.try_shutdown()


def state_msg(
    k: int, x_next: np.ndarray, error: np.ndarray, imu_com: np.ndarray | None = None
) -> JointState:
    """/walk/controller_state with x̂_{k+1} and e_k (3, 2); measurements NaN (not available)
    except the IMU CoM if given."""
    vals = dict.fromkeys(CONTROLLER_STATE_NAMES, float("nan"))
    if imu_com is not None:
        vals["imu_com_x"], vals["imu_com_y"] = (float(v) for v in imu_com)
    rows = ("com_{}", "com_v{}", "zmp_{}")
    for r, name in enumerate(rows):
        for a, ax in enumerate("xy"):
            vals[name.format(ax)] = float(x_next[r, a])
            vals["err_" + name.format(ax)] = float(error[r, a])
    return JointState(
        header=Header(stamp=sample_time(k, DT), frame_id="odom"),
        name=list(vals),
        position=list(vals.values()),
    )


def imu_msg(k: int, roll: float, pitch: float) -> Imu:
    # orientation Ry(pitch) Rx(roll) as a quaternion (w, x, y, z)
    cr, sr, cp, sp = np.cos(roll / 2), np.sin(roll / 2), np.cos(pitch / 2), np.sin(pitch / 2)
    m = Imu(header=Header(stamp=sample_time(k, DT), frame_id="torso"))
    m.orientation.w, m.orientation.x = cp * cr, cp * sr
    m.orientation.y, m.orientation.z = sp * cr, -sp * sr
    return m


def publish(executor, drv: Driver, k: int, steps: Path, state: JointState, imu: Imu) -> bool:
    drv.steps.publish(steps)
    drv.imu.publish(imu)
    drv.state.publish(state)
    return spin_until(executor, lambda: k in drv.targets and k in drv.mods, 2.0)


def pose6(p) -> np.ndarray:
    return matrix_to_pose(pose_to_matrix(p))


def test_foot_targets_equal_the_stage(graph) -> None:
    """Walking footsteps, zero error, a small tilt: the node's foot targets and CoM target are
    SwingLegStage's (through the message conversions); no modification (empty Path)."""
    executor, make = graph
    sl, drv = make()
    ps = PatternStage(sl.planner_params)
    ref_stage = SwingLegStage(sl.planner_params, sl.gain_table)
    worst, z_max = 0.0, 0.0
    com = np.zeros((3, 2))
    for k in range(260):
        _, tl = ps.tick(k, (0.1, 0.0, 0.0))
        if k < 100:  # standing: nothing to compare before the start
            continue
        steps = timeline_to_path(tl, DT, sample_time(k, DT))
        com[0] = (0.001 * k, 0.0)
        roll, pitch = 0.01 * np.sin(0.1 * k), -0.02
        assert publish(
            executor, drv, k, steps, state_msg(k, com, np.zeros((3, 2))), imu_msg(k, roll, pitch)
        )
        left, right, c_z, mod, _ = ref_stage.step(
            k, timeline_from_path(steps, DT), np.zeros((3, 2)), (roll, pitch)
        )
        got = drv.targets[k]
        gl, gr, gc = (pose6(p) for p in got.poses)
        d = max(np.abs(gl[:3] - left[:3]).max(), np.abs(gr[:3] - right[:3]).max())
        d = max(
            d, np.abs(np.sin(gl[3:] - left[3:])).max(), np.abs(np.sin(gr[3:] - right[3:])).max()
        )
        worst = max(worst, d)
        z_max = max(z_max, gl[2], gr[2])
        assert np.allclose(gc[:3], (com[0, 0], com[0, 1], c_z), atol=1e-12)
        assert mod is None and drv.mods[k].poses == []
    print(
        f"160 ticks: worst pose difference node vs stage {worst:.2e}, max sole height {z_max:.4f}"
    )
    print(sl.diagnostics())
    assert worst < 1e-9 and z_max > 0.015 and sl.counters["ticks"] == 160


def test_sole_height_from_the_imu_roll(graph) -> None:
    """``sole_height.enabled`` with ``use_imu_tilt`` false: the node reads the roll from /imu
    for the estimate only, and its foot targets are the stage's fed the same roll (the
    soles moved apart in z by the estimate)."""
    executor, make = graph
    # per tick, no deadband: 100 ticks move the soles (the shipped cycle mean and deadband
    # are the core's, test_sole_height.py)
    sl, drv = make(
        **{
            "use_imu_tilt": False,
            "sole_height.enabled": True,
            "sole_height.gain": 0.05,
            "sole_height.window": 1,
            "sole_height.deadband": 0.0,
        }
    )
    assert sl.planner_params.sole_height.enabled
    ps = PatternStage(sl.planner_params)
    ref_stage = SwingLegStage(sl.planner_params, sl.gain_table)
    worst = 0.0
    com = np.zeros((3, 2))
    for k in range(200):
        _, tl = ps.tick(k, (0.1, 0.0, 0.0))
        if k < 100:
            continue
        steps = timeline_to_path(tl, DT, sample_time(k, DT))
        com[0] = (0.001 * k, 0.0)
        assert publish(
            executor, drv, k, steps, state_msg(k, com, np.zeros((3, 2))), imu_msg(k, 0.05, 0.0)
        )
        left, right, _, _, _ = ref_stage.step(
            k, timeline_from_path(steps, DT), np.zeros((3, 2)), None, imu_roll=0.05
        )
        gl, gr, _ = (pose6(p) for p in drv.targets[k].poses)
        worst = max(worst, np.abs(gl[:3] - left[:3]).max(), np.abs(gr[:3] - right[:3]).max())
    h = sl.stage.sole_height.offset
    print(f"100 ticks: sole height estimate {h * 1e3:.2f} mm, worst difference {worst:.2e}")
    assert h > 0.001 and h == ref_stage.sole_height.offset and worst < 1e-9


def test_sole_pitch_from_the_imu_pitch(graph) -> None:
    """``sole_pitch.enabled`` with ``use_imu_tilt`` false: the node reads the pitch from /imu
    for the estimate only, and its foot targets are the stage's fed the same pitch (the feet
    on the ground pitched toe-up by the estimate)."""
    from walk_control.nodes.wire.sensors import tilt_from_imu

    executor, make = graph
    sl, drv = make(**{"use_imu_tilt": False, "sole_pitch.enabled": True})
    assert sl.planner_params.sole_pitch.enabled
    ps = PatternStage(sl.planner_params)
    ref_stage = SwingLegStage(sl.planner_params, sl.gain_table)
    worst = 0.0
    com = np.zeros((3, 2))
    for k in range(200):
        _, tl = ps.tick(k, (0.1, 0.0, 0.0))
        if k < 100:
            continue
        steps = timeline_to_path(tl, DT, sample_time(k, DT))
        com[0] = (0.001 * k, 0.0)
        imu = imu_msg(k, 0.0, -0.05)
        assert publish(executor, drv, k, steps, state_msg(k, com, np.zeros((3, 2))), imu)
        pitch = tilt_from_imu(imu)[1]
        left, right, _, _, _ = ref_stage.step(
            k, timeline_from_path(steps, DT), np.zeros((3, 2)), None, imu_pitch=pitch
        )
        gl, gr, _ = (pose6(p) for p in drv.targets[k].poses)
        worst = max(worst, np.abs(gl - left).max(), np.abs(gr - right).max())
    th = sl.stage.sole_pitch.pitch
    print(f"100 ticks: ground pitch {np.degrees(th):.2f} deg, worst difference {worst:.2e}")
    assert th > 0.01 and th == ref_stage.sole_pitch.pitch and worst < 1e-9


@pytest.mark.parametrize("enabled", [True, False])
def test_large_error_gives_a_modification(graph, enabled: bool) -> None:
    """``tipping.enabled: false``: a 1 cm observer error while walking:
    /walk/step_modification carries the footstep chosen by Fig. 5.5 from ``e_k`` (foot,
    touchdown stamp, target = the stage's); step_modification=false: none."""
    executor, make = graph
    sl, drv = make(**{"step_modification.enabled": enabled, "tipping.enabled": False})
    ps = PatternStage(sl.planner_params)
    ref_stage = SwingLegStage(sl.planner_params, sl.gain_table)
    T = 230
    e = np.zeros((3, 2))
    e[0] = (0.01, -0.005)
    com = np.zeros((3, 2))
    for k in range(T + 1):
        _, tl = ps.tick(k, (0.1, 0.0, 0.0))
        steps = timeline_to_path(tl, DT, sample_time(k, DT))
        if k < T - 5:  # the node sees the last ticks only (its state builds up from there)
            continue
        err = e if k == T else np.zeros((3, 2))
        assert publish(executor, drv, k, steps, state_msg(k, com, err), imu_msg(k, 0.0, 0.0))
        out = ref_stage.step(k, timeline_from_path(steps, DT), err, (0.0, 0.0))
    mods = modifications_from_path(drv.mods[T], DT)
    print(f"step_modification={enabled}: {mods}; counters {sl.counters}")
    if not enabled:
        assert mods == [] and sl.counters["modifications"] == 0
        return
    m = out.modification
    assert m is not None and len(mods) == 1 and sl.counters["modifications"] == 1
    side, k_td, xy = mods[0]
    assert (side, k_td) == (m.side, m.touchdown_k) and k_td > T
    assert xy == pytest.approx(m.xy, abs=1e-12)
    print(f"modified step {m.step} of the {side.name} foot at {k_td}: offset {m.offset}")
    assert np.hypot(*m.offset) > 0.005


def test_imu_com_deviation_gives_the_tipping_modification(graph) -> None:
    """Tipping on (shipped): the IMU CoM 3 cm behind the model CoM it shows, in one tick of
    walking, gives the modification of a SwingLegStage fed the same CoMs (its
    TippingObserver); the observer error in the message is ignored, and so is a deviation
    inside the deadband before it."""
    executor, make = graph
    sl, drv = make()
    assert sl.planner_params.tipping.enabled
    ps = PatternStage(sl.planner_params)
    ref_stage = SwingLegStage(sl.planner_params, sl.gain_table)
    T = 230
    big_e = np.full((3, 2), 0.05)  # must not matter
    com = np.zeros((3, 2))
    model = {k: np.array([0.1 * k * DT, 0.0]) for k in range(T + 1)}  # ĉ_{k+1} at tick k
    d = sl.planner_params.measurement_delay
    for k in range(T + 1):
        _, tl = ps.tick(k, (0.1, 0.0, 0.0))
        steps = timeline_to_path(tl, DT, sample_time(k, DT))
        if k < T - 5:
            continue
        # 3 mm (inside the deadband) until T, then 3 cm behind
        imu = model[k - 1 - d] + np.array([-0.03 if k == T else 0.003, 0.0])
        com[0] = model[k]
        assert publish(executor, drv, k, steps, state_msg(k, com, big_e, imu), imu_msg(k, 0, 0))
        out = ref_stage.step(
            k, timeline_from_path(steps, DT), big_e, (0.0, 0.0), imu_com=imu, model_com=model[k]
        )
        if k < T:
            assert out.modification is None and drv.mods[k].poses == []
    mods = modifications_from_path(drv.mods[T], DT)
    m = out.modification
    print(f"tipping modification: {mods}, reference {m}")
    assert m is not None and len(mods) == 1
    side, k_td, xy = mods[0]
    assert (side, k_td) == (m.side, m.touchdown_k) and xy == pytest.approx(m.xy, abs=1e-12)
    assert m.offset[0] < -0.005


def test_bad_inputs_counted(graph) -> None:
    """Unknown footstep frame → the last good timeline; NaN controller state → no decision,
    last CoM; bad IMU quaternion → no tilt; all counted, targets still published."""
    executor, make = graph
    sl, drv = make()
    ps = PatternStage(sl.planner_params)
    com = np.zeros((3, 2))
    for k in range(3):
        _, tl = ps.tick(k, (0.1, 0.0, 0.0))
        steps = timeline_to_path(tl, DT, sample_time(k, DT))
        imu_com = np.array([0.5, 0.0]) if k == 2 else np.zeros(2)  # 0.5 m off: implausible
        state, imu = state_msg(k, com, np.zeros((3, 2)), imu_com), imu_msg(k, 0.0, 0.0)
        if k == 1:
            steps.poses[0].header.frame_id = "somewhere"
            state.position[0] = float("nan")
            imu.orientation.w = float("nan")
        assert publish(executor, drv, k, steps, state, imu)
    print(sl.counters)
    assert sl.counters["bad_footsteps"] == 1 and sl.counters["bad_controller_state"] == 1
    assert sl.counters["bad_imu"] == 1 and sl.counters["ticks"] == 3
    assert sl.counters["bad_imu_com"] == 1  # k = 2 (k = 1 had no usable state at all)
    (res,) = sl.set_parameters([Parameter("step_modification.p_max_m", value=-1.0)])
    print("p_max_m -1 ->", res.reason)
    assert not res.successful and "p_max_m" in res.reason


def test_conversions_round_trip_and_refusals() -> None:
    """Footsteps, modifications, controller state and IMU conversions: exact round trips,
    clear ValueErrors for unknown frames, missing names and NaN."""
    from walk_control.core.foot_timeline import TimelineError
    from walk_control.core.gait import Side
    from walk_control.nodes.wire.controller_state import (
        check_controller_state,
        controller_error_from_msg,
    )
    from walk_control.nodes.wire.sensors import tilt_from_imu
    from walk_control.nodes.wire.step_modification import (
        modifications_to_path,
        retimes_from_path,
    )

    ps = PatternStage()
    for k in range(260):
        _, tl = ps.tick(k, (0.08, 0.02, 0.3))
    path = timeline_to_path(tl, DT, sample_time(k, DT))
    back = timeline_from_path(path, DT)
    err = max(
        abs(a[i] - b[i]) for a, b in zip(tl.rows(), back.rows(), strict=True) for i in (2, 3, 4)
    )
    print(f"{len(path.poses)} footstep rows, worst round-trip error {err:.1e}, k_now {back.k_now}")
    assert err < 1e-15 and back.k_now == k
    assert [r[:2] for r in tl.rows()] == [r[:2] for r in back.rows()]
    path.poses[2].header.frame_id = "elsewhere"
    with pytest.raises(TimelineError, match="elsewhere"):
        timeline_from_path(path, DT)
    mods = [(Side.RIGHT, 301, (0.25, -0.04))]
    assert modifications_from_path(modifications_to_path(mods, DT, sample_time(k, DT)), DT) == mods
    bad = modifications_to_path(mods, DT, sample_time(k, DT))
    bad.poses[0].pose.position.x = float("nan")
    with pytest.raises(ValueError, match="non-finite"):
        modifications_from_path(bad, DT)
    # a catching step's re-timing rides along after the modifications
    retimes = [(Side.LEFT, 331, 309, 327)]
    both = modifications_to_path(mods, DT, sample_time(k, DT), retimes)
    assert modifications_from_path(both, DT) == mods
    assert retimes_from_path(both, DT) == retimes
    assert retimes_from_path(modifications_to_path(mods, DT, sample_time(k, DT)), DT) == []
    both.poses[1].pose.position.y = float("nan")
    with pytest.raises(ValueError, match="re-timing"):
        retimes_from_path(both, DT)
    both.poses[1].header.frame_id = "x_sole/retime"
    with pytest.raises(ValueError, match="unknown frame"):
        retimes_from_path(both, DT)
    x = np.arange(6.0).reshape(3, 2)
    e = -np.arange(6.0).reshape(3, 2) / 100
    got_e, got_x = controller_error_from_msg(state_msg(k, x, e))
    assert np.array_equal(got_e, e) and np.array_equal(got_x, x)
    msg = state_msg(k, x, e)
    msg.name = [n for n in msg.name if n != "err_zmp_y"]
    msg.position = list(msg.position)[: len(msg.name)]
    with pytest.raises(ValueError, match="err_zmp_y"):
        controller_error_from_msg(msg)
    # the contract check wants every name: a state with the last names missing and zeros
    # elsewhere passes the range checks of e_k and x̂ (a forged one moved the CoM target)
    check_controller_state(state_msg(k, x, e))
    msg = state_msg(k, np.zeros((3, 2)), np.zeros((3, 2)))
    msg.name, msg.position = list(msg.name)[:-3], [0.0] * (len(msg.name) - 3)
    controller_error_from_msg(msg)
    with pytest.raises(ValueError, match="names"):
        check_controller_state(msg)
    roll, pitch = tilt_from_imu(imu_msg(k, 0.05, -0.1))
    print(f"tilt from the IMU quaternion: roll {roll:.6f}, pitch {pitch:.6f}")
    assert roll == pytest.approx(0.05, abs=1e-12) and pitch == pytest.approx(-0.1, abs=1e-12)
    nan_imu = imu_msg(k, 0.0, 0.0)
    nan_imu.orientation.w = float("nan")
    assert tilt_from_imu(nan_imu) is None
