"""Operator mistakes and faults (issue 13), one mechanism each: the bridge's run-time
parameters and ``/sim/*`` payloads, the lockstep base's epoch, stamp window, fall state and
diagnostics while waiting, the clock filter, physical parameter ranges, the second SIGINT."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time
from typing import Any

import pytest
from geometry_msgs.msg import PointStamped, WrenchStamped
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import Header, String

from sim_bridge.mock_world import MockWorld
from sim_bridge.node import SimBridgeNode
from walk_control.nodes.common import LATCHED_QOS, LOCKSTEP_QOS, RELIABLE_QOS
from walk_control.nodes.lockstep import Input, LockstepNode, Outputs
from walk_control.nodes.sync import ClockFilter
from walk_control.nodes.wire.epoch import SimEpoch, epoch_from_msg, epoch_msg

TICK_NS = 10_000_000


def spin_until(executor: Any, cond: Any, wall: float = 10.0) -> bool:
    """Spin until ``cond()``; ``wall`` [s] only bounds the wait for that event."""
    deadline = time.monotonic() + wall
    while time.monotonic() < deadline:
        if cond():
            return True
        executor.spin_once(timeout_sec=0.02)
    return cond()


# -- the bridge -----------------------------------------------------------------------------


def test_bridge_parameters_read_only_or_validated_and_applied(ros) -> None:
    """mode/dt/physics are read-only (refused, not "successful" and ignored); the run-time
    ones are validated as at start-up and take effect."""
    _, add = ros
    bridge = add(SimBridgeNode(MockWorld))
    for name, value in (
        ("mode", "warp"),
        ("dt", 0.0),
        ("actuator.position_gain", math.nan),
        ("gravity", 1e308),
    ):
        (res,) = bridge.set_parameters([Parameter(name, value=value)])
        print(name, value, "->", res.successful, res.reason)
        assert not res.successful
    assert bridge.get_parameter("mode").value == "lockstep"
    (res,) = bridge.set_parameters([Parameter("timeout", value=-1.0)])
    assert not res.successful and "timeout" in res.reason
    assert bridge.bridge.timeout == 0.5 and bridge.counts["param_refusals"] == 1
    (res,) = bridge.set_parameters([Parameter("timeout", value=0.25)])
    assert res.successful and bridge.bridge.timeout == 0.25  # applied


@pytest.mark.parametrize(
    "payload",
    [
        "5",
        "null",
        '"abc"',
        '{"actuator": {"position_gain": 5.0}}',
        '{"seed": -1}',
        '{"seed": Infinity}',
        '{"seed": 1.5}',
        '{"settle_time": 1e6}',
        '{"gravity": 1e308}',
        '{"dt": 0.02}',
        '{"nonsense": 1}',
        "[" * 50_000 + "]" * 50_000,
        "{" * 3000,
    ],
)
def test_bridge_rejects_bad_reset_payloads(ros, payload: str) -> None:
    """Each payload is refused and counted; the world is not reset, the bridge goes on."""
    executor, add = ros
    bridge = add(SimBridgeNode(MockWorld))
    drv = add(Node("drv"))
    pub = drv.create_publisher(String, "/sim/reset", RELIABLE_QOS)
    assert spin_until(executor, lambda: pub.get_subscription_count() > 0)
    params = bridge.world.params
    pub.publish(String(data=payload))
    assert spin_until(executor, lambda: bridge.counts["bad_resets"] == 1), bridge.counts
    assert bridge.counts["resets"] == 0 and bridge.world.params == params


def test_bridge_reset_nested_and_flat_keys_and_epoch(ros) -> None:
    """A valid reset (nested or flat keys) applies and announces a new epoch on /sim/epoch."""
    executor, add = ros
    bridge = add(SimBridgeNode(MockWorld))
    drv = add(Node("drv"))
    epochs: list[SimEpoch] = []
    drv.create_subscription(
        Header, "/sim/epoch", lambda m: epochs.append(epoch_from_msg(m)), LATCHED_QOS
    )
    pub = drv.create_publisher(String, "/sim/reset", RELIABLE_QOS)
    assert spin_until(executor, lambda: pub.get_subscription_count() > 0 and len(epochs) == 1)
    pub.publish(String(data='{"seed": 3, "actuator": {"delay_cycles": 1}}'))
    assert spin_until(executor, lambda: bridge.counts["resets"] == 1)
    assert bridge.world.params.actuator.delay_cycles == 1 and bridge.world.seed == 3
    assert spin_until(executor, lambda: len(epochs) == 2)  # (latched, depth 1)
    pub.publish(String(data='{"left_sole_extra": 0.01}'))
    assert spin_until(executor, lambda: bridge.counts["resets"] == 2 and len(epochs) == 3)
    assert len({e.epoch for e in epochs}) == 3 and not any(e.fallen for e in epochs)


def test_bridge_rejects_bad_pushes_and_obstacles(ros) -> None:
    """An impulse whose norm overflows (1e155), NaN, a zero push and an obstacle payload
    nested 50 000 deep are refused and counted; a good push goes through."""
    executor, add = ros
    bridge = add(SimBridgeNode(MockWorld))
    drv = add(Node("drv"))
    push = drv.create_publisher(WrenchStamped, "/sim/push", RELIABLE_QOS)
    obst = drv.create_publisher(String, "/sim/obstacle", RELIABLE_QOS)
    assert spin_until(
        executor, lambda: push.get_subscription_count() and obst.get_subscription_count()
    )
    for fx in (1e155, math.nan, 0.0, 60.0):
        m = WrenchStamped()
        m.wrench.force.x = fx
        push.publish(m)
    for data in ("[" * 50_000 + "]" * 50_000, '{"kind": "step", "height": 1e308}', "x" * 10_000):
        obst.publish(String(data=data))
    assert spin_until(executor, lambda: bridge.counts["bad_disturbances"] == 7), bridge.counts
    m = WrenchStamped()
    m.wrench.force.x = -1.0
    push.publish(m)
    assert spin_until(executor, lambda: bridge.counts["pushes"] == 1)


# -- the lockstep base ----------------------------------------------------------------------


def _point(ns: int) -> PointStamped:
    m = PointStamped()
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(ns, 1_000_000_000)
    return m


class Echo(LockstepNode):
    """One required input /a (the restart topic) and /b; outputs the stamp."""

    def __init__(self) -> None:
        super().__init__("echo")
        self.out: list[int] = []
        self.falls: list[int] = []
        self.restarted: list[int] = []
        self.listen([Input("/a", PointStamped, restart=True), Input("/b", PointStamped)], dt=0.01)

    def compute(self, stamp_ns: int, msgs: dict) -> Outputs:
        self.out.append(stamp_ns)
        return []

    def on_restart(self, stamp_ns: int) -> None:
        self.restarted.append(stamp_ns)

    def on_fall(self, stamp_ns: int) -> None:
        self.falls.append(stamp_ns)


@pytest.fixture
def echo(ros):
    executor, add = ros
    node = add(Echo())
    drv = add(Node("driver"))
    pubs = {t: drv.create_publisher(PointStamped, t, LOCKSTEP_QOS) for t in ("/a", "/b")}
    epoch = drv.create_publisher(Header, "/sim/epoch", LATCHED_QOS)
    assert spin_until(executor, lambda: all(p.get_subscription_count() for p in pubs.values()))

    def tick(k: int) -> None:
        for p in pubs.values():
            p.publish(_point(k * TICK_NS))

    return executor, node, pubs, epoch, tick


def test_epoch_gates_restarts_and_the_stamp_window_protects_the_synchroniser(echo) -> None:
    """With an epoch known, a stamp going back is no reset (counted) and far-future stamps
    (60 of them: more than the synchroniser's 50 slots) are rejected before it, so the real
    next tick still completes; a new epoch restarts the node at its stamp."""
    executor, node, pubs, epoch, tick = echo
    epoch.publish(epoch_msg(SimEpoch(7, False, 0)))
    assert spin_until(executor, lambda: node.epoch == 7)
    for k in range(5):
        tick(k)
        assert spin_until(executor, lambda k=k: len(node.out) == k + 1)
    pubs["/a"].publish(_point(0))  # an odd stamp going back
    for j in range(60):  # future-stamped messages (the queue keeps 10: a few at a time)
        pubs["/b"].publish(_point((1000 + j) * TICK_NS))
        if j % 5 == 4:
            assert spin_until(executor, lambda j=j: node.counters["stamp_future"] == j + 1)
    tick(5)
    assert spin_until(executor, lambda: node.out[-1] == 5 * TICK_NS)
    assert node.counters["restarts"] == 0 and node.counters["stamp_past"] == 1
    assert node.sync.counters.dropped_overflow == 0
    epoch.publish(epoch_msg(SimEpoch(8, False, 0)))  # /sim/reset
    assert spin_until(executor, lambda: node.counters["restarts"] == 1)
    tick(0)
    assert spin_until(executor, lambda: node.out[-1] == 0) and node.restarted == [0]


class SimTimeEcho(Echo):
    """:class:`Echo` on sim time (``/clock``)."""

    def __init__(self) -> None:
        LockstepNode.__init__(
            self, "echo", parameter_overrides=[Parameter("use_sim_time", value=True)]
        )
        self.out, self.falls, self.restarted = [], [], []
        self.listen([Input("/a", PointStamped, restart=True), Input("/b", PointStamped)], dt=0.01)


@pytest.mark.parametrize("mode", ["realtime", "lockstep"])
def test_a_stall_of_more_than_the_stamp_window_in_real_time_is_a_skipped_stretch(
    ros, mode: str
) -> None:
    """Real time: inputs 30 ticks after the last computed one that agree with the sim clock
    (the node's inputs stalled while the bridge went on) are computed at once, not rejected
    for 2 s until a resync; a stamp beyond the clock still is. Lockstep: the same jump is
    rejected (nothing legitimate runs 20 ticks ahead there)."""
    from rosgraph_msgs.msg import Clock

    from walk_control.nodes.wire.stamps import ns_to_time

    executor, add = ros
    node = add(SimTimeEcho())
    drv = add(Node("driver"))
    pubs = {t: drv.create_publisher(PointStamped, t, LOCKSTEP_QOS) for t in ("/a", "/b")}
    clock = drv.create_publisher(Clock, "/clock", LOCKSTEP_QOS)
    epoch = drv.create_publisher(Header, "/sim/epoch", LATCHED_QOS)
    assert spin_until(executor, lambda: all(p.get_subscription_count() for p in pubs.values()))
    assert spin_until(executor, lambda: clock.get_subscription_count() > 0)
    epoch.publish(epoch_msg(SimEpoch(3, False, 0, mode)))
    assert spin_until(executor, lambda: node.epoch_mode == mode)

    def tick(k: int) -> None:
        clock.publish(Clock(clock=ns_to_time(k * TICK_NS)))
        assert spin_until(executor, lambda: node.get_clock().now().nanoseconds == k * TICK_NS)
        for p in pubs.values():
            p.publish(_point(k * TICK_NS))

    for k in range(5):
        tick(k)
        assert spin_until(executor, lambda k=k: len(node.out) == k + 1)
    for k in range(5, 35):  # the clock goes on, the inputs stall (ticks 5..33 never come)
        clock.publish(Clock(clock=ns_to_time(k * TICK_NS)))
    tick(35)
    if mode == "realtime":
        assert spin_until(executor, lambda: node.out[-1] == 35 * TICK_NS)
        assert node.counters["skipped_ahead"] == 2  # /a and /b of tick 35
        pubs["/b"].publish(_point(80 * TICK_NS))  # not now by the clock: rejected
        assert spin_until(executor, lambda: node.counters["stamp_future"] == 1)
    else:
        assert spin_until(executor, lambda: node.counters["stamp_future"] == 2)
        assert node.out[-1] == 4 * TICK_NS and node.counters["skipped_ahead"] == 0
    assert node.counters["resyncs"] == 0 and node.counters["restarts"] == 0


def test_fall_reported_once_and_cleared_by_a_new_epoch(echo) -> None:
    """A fallen epoch sets ``fallen`` and calls on_fall once (repeats ignored, bad epoch
    messages counted); the next run clears it."""
    executor, node, _, epoch, tick = echo
    epoch.publish(epoch_msg(SimEpoch(1, False, 0)))
    tick(0)
    assert spin_until(executor, lambda: node.out == [0])
    for _ in range(3):  # (latched, depth 1: one at a time)
        epoch.publish(epoch_msg(SimEpoch(1, True, 0)))
        assert spin_until(executor, lambda: node.fallen)
    epoch.publish(Header(frame_id="1 sideways"))
    assert spin_until(executor, lambda: node.counters["bad_epoch"] == 1)
    assert node.falls == [0] and node.counters["falls"] == 1
    epoch.publish(epoch_msg(SimEpoch(2, False, 0)))
    assert spin_until(executor, lambda: not node.fallen and node.counters["restarts"] == 1)


def test_diagnostics_while_waiting_name_the_missing_topic(ros) -> None:
    """A tick waiting for /b: /diagnostics keeps coming (wall cadence) and says so."""
    from diagnostic_msgs.msg import DiagnosticArray

    executor, add = ros
    node = add(Echo())
    drv = add(Node("driver"))
    pub = drv.create_publisher(PointStamped, "/a", LOCKSTEP_QOS)
    diags: list[DiagnosticArray] = []
    drv.create_subscription(DiagnosticArray, "/diagnostics", diags.append, RELIABLE_QOS)
    assert spin_until(executor, lambda: pub.get_subscription_count() > 0)
    pub.publish(_point(0))
    ok = spin_until(executor, lambda: any("/b" in d.status[0].message for d in diags), 30.0)
    assert ok and node.counters["input_stalls"] == 1 and node.out == []


def test_clock_filter() -> None:
    """A lone jump or one going back is dropped; a chain continuing it (a reset) is taken,
    also interleaved with forged values; negative never."""
    f = ClockFilter()
    ms = 1_000_000
    assert [f.accept(v * 10 * ms) for v in (0, 1, 2)] == [True] * 3
    assert not f.accept(100_000 * ms) and not f.accept(-5)
    assert f.accept(30 * ms)
    seq = [0, 10 * ms, 0, 100_000 * ms, 20 * ms]  # reset to 0, interleaved with forgeries
    assert [f.accept(v) for v in seq] == [False, False, False, False, True]
    assert f.last == 20 * ms


# -- parameters ----------------------------------------------------------------------------


def test_physical_parameter_ranges_refused_at_run_time(ros) -> None:
    """A 1 m (or 1e308) step height, samples_for_peak 2^40 and an arm pose of 100 rad are
    refused with the reason (they were accepted; 2^40 tried to allocate 8 TiB)."""
    from walk_control.nodes.ik import IkNode
    from walk_control.nodes.swing_leg import SwingLegNode

    _, add = ros
    sl = add(SwingLegNode())
    for name, value in (("step_height", 1.0), ("step_height", 1e308), ("samples_for_peak", 2**40)):
        (res,) = sl.set_parameters([Parameter(name, value=value)])
        print(name, value, "->", res.reason)
        assert not res.successful and name in res.reason
    (res,) = sl.set_parameters([Parameter("step_height", value=0.03)])
    assert res.successful
    ik = add(IkNode())
    (res,) = ik.set_parameters([Parameter("arm_swing.shoulder_pitch", value=100.0)])
    assert not res.successful and "shoulder_pitch" in res.reason


# -- shutdown ------------------------------------------------------------------------------


def test_second_sigint_during_shutdown_is_quiet() -> None:
    """SIGINT, then SIGINT again at once: exit 0, no KeyboardInterrupt traceback."""
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str((int(env.get("ROS_DOMAIN_ID", "120")) + 11) % 200 + 1)
    proc = subprocess.Popen(
        [sys.executable, "-m", "walk_control.nodes._exec", "walk_control.nodes.ik:main"],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env=env,
    )
    lines: list[str] = []
    assert proc.stdout is not None
    deadline = time.monotonic() + 120.0
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if not line:
            break
        lines.append(line)
        if "node ready" in line:
            break
    assert any("node ready" in x for x in lines), "".join(lines)
    proc.send_signal(signal.SIGINT)
    time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    out, _ = proc.communicate(timeout=60)
    text = "".join(lines) + out
    print(text[-1500:])
    assert proc.returncode == 0
    assert "Traceback" not in text and "KeyboardInterrupt" not in text
