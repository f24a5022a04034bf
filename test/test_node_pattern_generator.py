"""The pattern_generator node in-process: reference and footsteps per /clock tick, walking and
the /cmd_vel timeout stop, bad commands counted, parameters refused with a reason, the
lockstep wait for /walk/step_modification (applied before the next tick; wall timeout)."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Twist, TwistStamped
from nav_msgs.msg import Path
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from ros_helpers import spin_until
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import String

from walk_control.core.foot_timeline import rows_equal
from walk_control.core.gait import Side
from walk_control.core.stages import PatternStage
from walk_control.nodes.common import LOCKSTEP_QOS, RELIABLE_QOS, sim_time_parameter
from walk_control.nodes.pattern_generator import PatternGeneratorNode
from walk_control.nodes.wire.footsteps import timeline_from_path
from walk_control.nodes.wire.stamps import sample_time
from walk_control.nodes.wire.step_modification import modifications_to_path
from walk_control.nodes.wire.zmp_reference import zmp_reference_from_cloud

DT = 0.01


class Driver(Node):
    """Bridge + swing-leg stand-in: /clock, /cmd_vel, /walk/step_modification; records."""

    def __init__(self, stamped: bool = False) -> None:
        super().__init__("pg_driver")
        self.refs: dict[int, PointCloud2] = {}
        self.steps: dict[int, Path] = {}
        self.phases: list[str] = []
        self.diags: list[DiagnosticArray] = []
        self.clock = self.create_publisher(Clock, "/clock", LOCKSTEP_QOS)
        self.cmd = self.create_publisher(
            TwistStamped if stamped else Twist, "/cmd_vel", RELIABLE_QOS
        )
        self.mod = self.create_publisher(Path, "/walk/step_modification", LOCKSTEP_QOS)
        self.create_subscription(PointCloud2, "/walk/zmp_reference", self._ref, LOCKSTEP_QOS)
        self.create_subscription(Path, "/walk/footsteps", self._steps, LOCKSTEP_QOS)
        self.create_subscription(String, "/walk/support_phase", self._phase, RELIABLE_QOS)
        self.create_subscription(DiagnosticArray, "/diagnostics", self.diags.append, RELIABLE_QOS)

    def _ref(self, m: PointCloud2) -> None:
        self.refs[round((m.header.stamp.sec * 1e9 + m.header.stamp.nanosec) / 1e7)] = m

    def _steps(self, m: Path) -> None:
        self.steps[round((m.header.stamp.sec * 1e9 + m.header.stamp.nanosec) / 1e7)] = m

    def _phase(self, m: String) -> None:
        self.phases.append(m.data)


@pytest.fixture
def graph():
    rclpy.init(args=[])
    executor = SingleThreadedExecutor()
    nodes: list[Node] = []

    def make(**overrides) -> tuple[PatternGeneratorNode, Driver]:
        params = [sim_time_parameter(True)]
        params += [Parameter(k, value=v) for k, v in overrides.items()]
        pg = PatternGeneratorNode(parameter_overrides=params)
        drv = Driver(stamped=bool(overrides.get("cmd_vel_stamped", False)))
        for n in (pg, drv):
            nodes.append(n)
            executor.add_node(n)
        spin_until(executor, lambda: drv.clock.get_subscription_count() > 0, 5.0)
        spin_until(executor, lambda: drv.cmd.get_subscription_count() > 0, 5.0)
        return pg, drv

    yield executor, make
    for n in nodes:
        executor.remove_node(n)
        n.destroy_node()
    executor.shutdown(timeout_sec=1.0)
    rclpy.try_shutdown()


def tick(executor, drv: Driver, k: int, wall: float = 2.0) -> bool:
    drv.clock.publish(Clock(clock=sample_time(k, DT)))
    return spin_until(executor, lambda: k in drv.refs and k in drv.steps, wall)


def twist(vx: float, vy: float = 0.0, w: float = 0.0) -> Twist:
    t = Twist()
    t.linear.x, t.linear.y, t.angular.z = vx, vy, w
    return t


def settle(executor, n: int = 5) -> None:
    for _ in range(n):
        executor.spin_once(timeout_sec=0.001)


def test_reference_and_footsteps_for_a_tick(graph) -> None:
    """One /clock tick: a reference cloud of N+1 points (samples k..k+N, stamp t_k, exact
    float64), footsteps equal to the stage's timeline, support phase 'stand'."""
    executor, make = graph
    pg, drv = make()
    assert tick(executor, drv, 7)
    ref, steps = drv.refs[7], drv.steps[7]
    n = pg.node_params.preview_samples
    k_ref = round((ref.header.stamp.sec * 1e9 + ref.header.stamp.nanosec) / 1e7)
    print(ref.width, ref.point_step, k_ref, len(steps.poses), drv.phases)
    assert ref.height == 1 and ref.width == n + 1 and k_ref == 7 and ref.is_dense
    assert ref.header.frame_id == "odom" and steps.header.frame_id == "odom"
    stage = PatternStage(pg.planner_params)
    want_ref, want_tl = stage.tick(7, (0.0, 0.0, 0.0))
    got = zmp_reference_from_cloud(ref, n + 1)
    assert np.array_equal(got, want_ref)
    z = np.frombuffer(ref.data, dtype="<f8").reshape(n + 1, 3)[:, 2]
    assert np.all(z == 0.0)
    tl = timeline_from_path(steps, DT)
    assert tl.k_now == 7 and rows_equal(tl.rows(), want_tl.rows(), tol=1e-15)
    spin_until(executor, lambda: drv.phases, 1.0)
    assert drv.phases[-1] == "stand"


def test_walks_then_stops_after_cmd_timeout(graph) -> None:
    """/cmd_vel 0.1 m/s every tick for 1.5 s: the footsteps advance; then silence: after the
    0.5 s timeout the command is zero and the walk ends with the feet side by side."""
    executor, make = graph
    pg, drv = make()
    first_x = None
    n_cmd, n = 150, 410
    stand_from = None
    for k in range(n):
        if k < n_cmd:
            drv.cmd.publish(twist(0.1))
            settle(executor, 1)
        assert tick(executor, drv, k), k
        if k == 0:
            first_x = timeline_from_path(drv.steps[0], DT).future_steps(0)
        if k == n_cmd:
            walked = timeline_from_path(drv.steps[n_cmd], DT)
        if pg.stage.phase_name(k) == "stand" and k > n_cmd and stand_from is None:
            stand_from = k
    tl = timeline_from_path(drv.steps[n - 1], DT)
    left, right = tl.ground_pose(Side.LEFT, n - 1), tl.ground_pose(Side.RIGHT, n - 1)
    fut = walked.future_steps(n_cmd)
    d = pg.diagnostics()
    print(f"at tick {n_cmd}: {len(fut)} future footsteps, last x {fut[-1].pose[0]:.3f} m")
    print(f"standing again from tick {stand_from}; plan time {pg.timer.stats()}")
    print(f"end: left {left}, right {right}, phase {drv.phases[-1]}; {d}")
    assert first_x  # the command came before tick 0: the first step is planned at once
    assert fut and max(f.pose[0] for f in fut) > 0.1
    assert d["cmd_timeouts"] == 1 and d["cmd_received"] == n_cmd
    assert drv.phases[-1] == "stand" and stand_from is not None
    assert left[0] == pytest.approx(right[0], abs=1e-9) and left[0] > 0.1
    assert left[1] - right[1] == pytest.approx(pg.planner_params.pattern.foot_width, abs=1e-9)
    # the footsteps poses are rebuilt only when the rows change (the checks above read them)
    rebuilds = pg._steps_cache.rebuilds
    print(f"footsteps rebuilt {rebuilds} times in {n} ticks")
    assert 1 < rebuilds < n // 4


def test_bad_cmd_vel_rejected_or_clamped_and_counted(graph) -> None:
    """NaN and inf are rejected (previous command kept), beyond-limit values clamped; all
    counted, and the counters reach /diagnostics."""
    executor, make = graph
    pg, drv = make()
    lim = pg.filter.params
    sent = [twist(0.05), twist(math.nan), twist(0.05, math.inf), twist(0.05, 0.0, -math.inf)]
    sent += [twist(10.0, 0.0, 0.0), twist(0.05, -1.0, 0.0)]
    for i, msg in enumerate(sent):
        drv.cmd.publish(msg)
        spin_until(executor, lambda i=i: pg.counters["cmd_received"] > i, 2.0)
        if i == 3:
            cur = pg.filter.current(0.0)
            print("after NaN/inf:", cur)
            assert (cur.v_x, cur.v_y, cur.omega) == (0.05, 0.0, 0.0)
    cur = pg.filter.current(0.0)
    d = pg.diagnostics()
    print("after clamps:", cur, d)
    assert d["cmd_rejected"] == 3 and d["cmd_clamped"] == 2
    # the clamp keeps the direction (onto the envelope): (0.05, -1.0) scales both axes, so
    # v_x counts twice (10.0 and this one), v_y once
    assert d["cmd_clamped_v_x"] == 2 and d["cmd_clamped_v_y"] == 1
    e = lim.exponent  # on the envelope's surface
    assert (cur.v_x / lim.v_x) ** e + (-cur.v_y / lim.v_y) ** e == pytest.approx(1.0)
    assert cur.v_y == pytest.approx(-lim.v_y, rel=1e-2) and cur.v_x > 0
    assert cur.v_x / cur.v_y == pytest.approx(0.05 / -1.0, rel=1e-9)
    assert tick(executor, drv, 0)
    assert spin_until(executor, lambda: drv.diags, 2.0)
    vals = {kv.key: kv.value for kv in drv.diags[-1].status[0].values}
    print(drv.diags[-1].status[0].message, vals)
    assert vals["cmd_rejected"] == "3" and vals["cmd_clamped"] == "2"


def test_bad_parameters_refused_with_reason(graph) -> None:
    """Invalid cmd_limits and read-only planner timing are refused; a valid limit is used."""
    _executor, make = graph
    pg, _ = make()
    for name, value in (("cmd_limits.v_x", -0.1), ("cmd_limits.timeout", 0.0), ("t_ss", 0.2)):
        (res,) = pg.set_parameters([Parameter(name, value=value)])
        print(name, value, "->", res.successful, res.reason)
        assert not res.successful
        assert name.split(".")[-1] in res.reason or "read-only" in res.reason
    (res,) = pg.set_parameters([Parameter("cmd_limits.v_x", value=0.08)])
    assert res.successful and pg.filter.params.v_x == 0.08


def test_lockstep_waits_for_the_modification_and_applies_it(graph) -> None:
    """Once the chain runs, tick k is planned only after /walk/step_modification t_(k-1); its
    footstep target is in the plan of tick k; without it the wall timeout lets the plan go on."""
    executor, make = graph
    pg, drv = make(modification_timeout=5.0)
    drv.cmd.publish(twist(0.1))
    settle(executor)
    k_walk = 130
    for k in range(k_walk):
        assert tick(executor, drv, k)
        if k < k_walk - 1:  # the swing leg answers every tick but the last
            drv.mod.publish(modifications_to_path([], DT, sample_time(k, DT)))
            spin_until(executor, lambda k=k: pg._mod_k == k, 1.0)
        drv.cmd.publish(twist(0.1))
    tl = timeline_from_path(drv.steps[k_walk - 1], DT)
    f = tl.future_steps(k_walk - 1)[1]
    # clock t_k without the modification of k-1: nothing is planned
    drv.clock.publish(Clock(clock=sample_time(k_walk, DT)))
    waited = spin_until(executor, lambda: k_walk in drv.refs, 0.3)
    print("planned without the modification:", waited)
    assert not waited
    new_xy = (float(f.pose[0]) + 0.02, float(f.pose[1]) - 0.01)
    # with a catching step's re-timing of the same footstep (applied after the modification)
    k_td = f.k_liftoff + 18
    retime = [(f.side, f.k_touchdown, f.k_liftoff, k_td)]
    drv.mod.publish(
        modifications_to_path(
            [(f.side, f.k_touchdown, new_xy)], DT, sample_time(k_walk - 1, DT), retime
        )
    )
    assert spin_until(executor, lambda: k_walk in drv.refs and k_walk in drv.steps, 2.0)
    after = timeline_from_path(drv.steps[k_walk], DT)
    moved = next(g for g in after.future_steps(k_walk) if g.k_touchdown == k_td)
    later = [g for g in after.future_steps(k_walk) if g.k_touchdown > k_td]
    print(f"footstep {f.side.name} @ {f.k_touchdown}: {f.pose[:2]} -> {moved.pose[:2]} @ {k_td}")
    assert moved.pose[:2] == pytest.approx(new_xy, abs=1e-12) and moved.side is f.side
    assert moved.k_liftoff == f.k_liftoff
    assert pg.counters["modifications_applied"] == 1 and later
    assert pg.counters["retimes_applied"] == 1
    # the wall-clock timeout: no modification for tick k_walk
    pg.set_parameters([Parameter("modification_timeout", value=0.2)])
    t0 = time.monotonic()
    assert tick(executor, drv, k_walk + 1, wall=3.0)
    waited = time.monotonic() - t0
    print(f"planned after {waited:.2f} s wall; counters {pg.counters}")
    assert pg.counters["modification_timeouts"] == 1 and waited >= 0.2
    # a duplicate modification message for an old tick is ignored
    drv.mod.publish(
        modifications_to_path([(f.side, f.k_touchdown, new_xy)], DT, sample_time(k_walk - 1, DT))
    )
    assert spin_until(executor, lambda: pg.counters["modifications_duplicate"] == 1, 2.0)
    assert pg.counters["modifications_applied"] == 1


def test_republished_clock_and_stamped_cmd_vel(graph) -> None:
    """cmd_vel_stamped=true takes TwistStamped; a re-published /clock t_k re-sends tick k."""
    executor, make = graph
    pg, drv = make(cmd_vel_stamped=True)
    msg = TwistStamped()
    msg.twist.linear.x = 0.1
    drv.cmd.publish(msg)
    assert spin_until(executor, lambda: pg.counters["cmd_received"] == 1, 2.0)
    assert tick(executor, drv, 3)
    del drv.refs[3]
    assert tick(executor, drv, 3)
    print(pg.counters)
    assert pg.counters["republished"] == 1 and pg.counters["ticks"] == 1
    assert pg.filter.current(0.03).v_x == 0.1


def test_restart_drops_the_old_runs_stamped_commands(graph) -> None:
    """After a reset to 0 the queue keeps only commands that can be the new run's (within
    the restart window of its first tick), and the wait for commands starts again."""
    executor, make = graph
    pg, drv = make(cmd_vel_stamped=True, wait_for_commands=True)
    for ns in (4_500_000_000, 4_550_000_000, 20_000_000):  # two of the old run, one new
        msg = TwistStamped()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(ns, 1_000_000_000)
        msg.twist.linear.x = 0.1
        drv.cmd.publish(msg)
    assert spin_until(executor, lambda: pg.counters["cmd_received"] == 3, 2.0)
    pg.on_restart(0)
    assert [e[0] for e in pg._cmd_queue] == [20_000_000]
    assert pg.counters["cmd_dropped_on_restart"] == 2
    assert pg.missing(30_000_000) == ["command"] and pg.missing(20_000_000) == []


def test_forged_stamped_commands_do_not_end_the_wait_for_the_real_one(graph) -> None:
    """A NaN/inf TwistStamped is rejected on arrival and a stamp far ahead (or negative) is
    rejected: neither is queued, so neither counts as the command of a tick (the fuzz test's
    forged NaN stamped 100 s ahead ended the wait of every tick: the plan depended on the
    load)."""
    executor, make = graph
    pg, drv = make(cmd_vel_stamped=True, wait_for_commands=True)
    sent = [(10_000_000, 0.0)]  # the real one of ticks 0 and 1
    sent += [(30_000_000, math.nan), (100_000_000_000, math.inf), (100_000_000_000, 0.1)]
    for j, (ns, vx) in enumerate(sent):
        msg = TwistStamped()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(ns, 1_000_000_000)
        msg.twist.linear.x = vx
        drv.cmd.publish(msg)
        if j == 0:  # tick 0 computed: the stamp window's reference
            assert spin_until(executor, lambda: pg.counters["cmd_received"] == 1, 2.0)
            assert tick(executor, drv, 0)
    neg = TwistStamped()
    neg.header.stamp.sec = -5
    neg.twist.linear.x = 0.1
    drv.cmd.publish(neg)
    assert spin_until(executor, lambda: pg.counters["cmd_received"] == 5, 2.0)
    d = pg.diagnostics()
    print(d["cmd_rejected"], d["stamp_future"], d["stamp_past"], pg._cmd_queue)
    assert [e[0] for e in pg._cmd_queue] == [10_000_000] and d["cmd_rejected"] == 2
    assert d["stamp_future"] == 1 and d["stamp_past"] == 1
    assert pg.missing(10_000_000) == []
    assert pg.missing(20_000_000) == ["command"]  # still waits for the real one


@pytest.mark.parametrize("in_place", [True, False])
def test_step_in_place(graph, in_place: bool) -> None:
    """step_in_place=true: a zero /cmd_vel keeps (starts) stepping on the spot (6.5); false:
    zero means stand."""
    executor, make = graph
    pg, drv = make(step_in_place=in_place)
    drv.cmd.publish(twist(0.0))
    assert spin_until(executor, lambda: pg.counters["cmd_received"] == 1, 2.0)
    assert tick(executor, drv, 0)
    fut = timeline_from_path(drv.steps[0], DT).future_steps(0)
    print(f"step_in_place={in_place}: {[(f.side.name, f.k_touchdown, f.pose) for f in fut]}")
    assert bool(fut) == in_place
    for f in fut:
        lateral = np.array([0.0, 2 * int(f.side) * 0.05, 0.0])
        assert np.allclose(f.pose, f.stance + lateral, atol=1e-12)


@pytest.mark.parametrize("plan_ahead", [True, False])
def test_plan_ahead_publishes_tick_k_before_its_clock(graph, plan_ahead: bool) -> None:
    """plan_ahead: /walk/step_modification t_(k-1) alone plans tick k (before /clock t_k); the
    clock t_k then re-sends nothing, a re-published one (bridge watchdog) re-sends tick k.
    Without it tick k waits for its clock."""
    executor, make = graph
    pg, drv = make(plan_ahead=plan_ahead, modification_timeout=5.0)
    drv.cmd.publish(twist(0.1))
    settle(executor)
    assert tick(executor, drv, 0)
    for k in range(1, 40):
        drv.mod.publish(modifications_to_path([], DT, sample_time(k - 1, DT)))
        # with plan_ahead tick k comes without its clock (the generous wall bound only ends
        # the wait for that event); without, it must not come before the clock (checked
        # for 0.1 s: a slow machine can only hide a failure here, never make one)
        wall = 30.0 if plan_ahead else 0.1
        early = spin_until(executor, lambda k=k: k in drv.refs and k in drv.steps, wall)
        assert early == plan_ahead, f"tick {k} planned before its clock: {early}"
        assert tick(executor, drv, k)
        drv.cmd.publish(twist(0.1))
    sent = len(drv.refs)
    settle(executor, 20)
    assert len(drv.refs) == sent == 40  # one reference per tick, none twice
    print(pg.counters)
    assert pg.counters["planned_ahead"] == (39 if plan_ahead else 0)
    assert pg.counters["ticks"] == 40 and pg.counters["republished"] == 0
    del drv.refs[39]
    assert tick(executor, drv, 39)  # the watchdog's re-publish of the same tick
    assert pg.counters["republished"] == 1
    ref = zmp_reference_from_cloud(drv.refs[39], pg.planner_params.preview_samples + 1)
    assert np.all(np.isfinite(ref))


@pytest.mark.parametrize("ready", [0, 20])
def test_start_gate_stands_until_the_chain_commands_the_robot(graph, ready: int) -> None:
    """``start_ready_ticks`` (the real-time overlay): a walk command that comes while no
    /joint_commands reach the pattern generator (the chain is not up: real time steps on)
    plans no step — the plan stands, counted ``start_held`` — however long that lasts; once
    the commands of ``ready`` ticks in a row came, the walk begins. A gap longer than
    ``max_gap`` ticks starts the count again. 0 (lockstep, the default): walks at once."""
    from sensor_msgs.msg import JointState

    executor, make = graph
    pg, drv = make(start_ready_ticks=ready)
    jc = drv.create_publisher(JointState, "/joint_commands", LOCKSTEP_QOS)
    if ready:
        spin_until(executor, lambda: jc.get_subscription_count() > 0, 5.0)

    def joint_commands(k: int) -> None:
        msg = JointState()
        msg.header.stamp = sample_time(k, DT)
        msg.name, msg.position = ["HeadYaw"], [0.0]
        jc.publish(msg)
        settle(executor, 3)

    def steps(k: int) -> list:
        return timeline_from_path(drv.steps[k], DT).future_steps(k)

    drv.cmd.publish(twist(0.1))
    settle(executor)
    late = 250  # the chain comes 2.5 s late (e.g. a node waiting for a take-over)
    for k in range(late):
        drv.cmd.publish(twist(0.1))
        assert tick(executor, drv, k), k
        if k in (100, 110):  # a short burst, then a gap: not a running chain
            joint_commands(k)
    if not ready:
        assert steps(late - 1) and pg.counters["start_held"] == 0
        assert pg.start_gate.open
        return
    assert not steps(late - 1) and pg.stage.phase_name(late - 1) == "stand"
    assert pg.counters["start_held"] == late and not pg.start_gate.open
    opened = None
    for k in range(late, late + 60):
        drv.cmd.publish(twist(0.1))
        assert tick(executor, drv, k), k
        joint_commands(k)  # the ik answers tick k
        if opened is None and pg.start_gate.open:
            opened = k
    print(f"gate opened at tick {opened} (t = {pg.start_gate.opened_at}), {pg.counters}")
    assert opened is not None and late + ready - 1 <= opened <= late + ready + 1
    assert steps(late + 59), "walks once the chain commands the robot"
    assert pg._gate_sub is None  # no /joint_commands read once open
