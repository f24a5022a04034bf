"""The lockstep node base through real topics: synchronisation, previous-tick inputs with
their wall timeout, fire-ahead, re-publish, restart and the diagnostics cadence."""

from __future__ import annotations

import time

import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped

from walk_control.nodes.common import LOCKSTEP_QOS, RELIABLE_QOS
from walk_control.nodes.lockstep import Input, LockstepNode, Outputs
from walk_control.nodes.wire.stamps import stamp_to_ns

TICK_NS = 10_000_000


def _msg(ns: int, x: float = 0.0) -> PointStamped:
    m = PointStamped()
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(ns, 1_000_000_000)
    m.point.x = x
    return m


class Recorder:
    """A stand-in publisher: what compute's outputs were published as."""

    def __init__(self) -> None:
        self.sent: list[object] = []

    def publish(self, m: object) -> None:
        self.sent.append(m)


class Echo(LockstepNode):
    """Sums /a and /b of a tick (and the previous tick's /p if it came)."""

    def __init__(self, previous: bool = False, ahead: bool = False) -> None:
        super().__init__("echo", counters=("computed",))
        self.out = Recorder()
        self.restarted: list[int] = []
        inputs = [Input("/a", PointStamped, restart=True), Input("/b", PointStamped)]
        if previous:
            inputs.append(Input("/p", PointStamped, previous="p"))
        self.listen(inputs, dt=0.01, fire_ahead=ahead, ahead_counter="ahead")

    def compute(self, stamp_ns: int, msgs: dict) -> Outputs:
        self.counters["computed"] += 1
        s = sum(m.point.x for t, m in msgs.items() if t in ("/a", "/b"))
        p = msgs.get("/p")
        return [(self.out, (stamp_ns, s, None if p is None else stamp_to_ns(p.header.stamp)))]

    def on_restart(self, stamp_ns: int) -> None:
        self.restarted.append(stamp_ns)


@pytest.fixture
def graph(ros):
    from rclpy.node import Node

    executor, add = ros

    def make(**kw):
        node = add(Echo(**kw))
        drv = add(Node("driver"))
        pubs = {t: drv.create_publisher(PointStamped, t, LOCKSTEP_QOS) for t in ("/a", "/b", "/p")}
        diags: list[DiagnosticArray] = []
        drv.create_subscription(DiagnosticArray, "/diagnostics", diags.append, RELIABLE_QOS)
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline and any(
            p.get_subscription_count() == 0 for p in pubs.values() if p.topic_name in node.inputs
        ):
            executor.spin_once(timeout_sec=0.05)
        return node, pubs, diags

    def spin(cond, wall: float = 5.0) -> bool:
        deadline = time.monotonic() + wall
        while time.monotonic() < deadline:
            if cond():
                return True
            executor.spin_once(timeout_sec=0.02)
        return cond()

    return make, spin


def _send(pubs, topic: str, k: int, x: float = 0.0) -> None:
    pubs[topic].publish(_msg(k * TICK_NS, x))


def test_ticks_resend_restart_and_diagnostics(graph) -> None:
    """A tick fires when /a and /b of its stamp are in (in stamp order); the same stamp again
    re-sends the same outputs without computing; an older /a restarts (on_restart, counted);
    diagnostics once per second of stamp time, again at once after the restart."""
    make, spin = graph
    node, pubs, diags = make()
    for k in range(0, 250):
        _send(pubs, "/b", k, 1.0)
        _send(pubs, "/a", k, 2.0)
        assert spin(lambda k=k: len(node.out.sent) == k + 1), k
    assert node.out.sent[7] == (7 * TICK_NS, 3.0, None)
    _send(pubs, "/a", 249)  # the bridge re-publishes the newest tick
    assert spin(lambda: node.counters["republished"] == 1)
    assert node.out.sent[-1] == node.out.sent[-2] and node.counters["computed"] == 250
    # per tick once per second of stamp time; a tick waiting long in wall time (a loaded
    # machine) publishes its diagnostics again while it waits: same stamp, counted once here
    distinct = lambda: list(dict.fromkeys(stamp_to_ns(d.header.stamp) // TICK_NS for d in diags))  # noqa: E731
    assert spin(lambda: len(distinct()) >= 3)
    stamps = [stamp_to_ns(d.header.stamp) // TICK_NS for d in diags]
    print("diagnostics at ticks", stamps, node.counters)
    assert distinct()[:3] == [0, 100, 200]
    # time goes back: a simulation reset
    _send(pubs, "/b", 0, 5.0)  # the new run's first message, before the one that shows it
    _send(pubs, "/a", 0, 5.0)
    assert spin(lambda: node.counters["restarts"] == 1 and len(node.out.sent) == 252)
    print("after the restart:", node.out.sent[-1], node.restarted)
    assert node.out.sent[-1] == (0, 10.0, None) and node.restarted == [0]
    assert spin(lambda: stamp_to_ns(diags[-1].header.stamp) == 0)


def test_previous_tick_input_waited_for_then_timeout(graph) -> None:
    """Once /p has been seen, tick k waits for /p of tick k-1 and gets it in compute; without
    it the tick goes on after the wall timeout (counted)."""
    make, spin = graph
    node, pubs, _ = make(previous=True)
    node.wait_timeout = 0.3
    _send(pubs, "/a", 0)
    _send(pubs, "/b", 0)
    assert spin(lambda: len(node.out.sent) == 1)  # before any /p: no waiting
    _send(pubs, "/p", 0)
    assert spin(lambda: node.previous("/p", 0) is not None)
    _send(pubs, "/a", 1)
    _send(pubs, "/b", 1)
    assert spin(lambda: len(node.out.sent) == 2)  # /p of tick 0 is in: no wait
    assert node.out.sent[1] == (TICK_NS, 0.0, 0)
    _send(pubs, "/a", 2)
    _send(pubs, "/b", 2)
    assert not spin(lambda: len(node.out.sent) == 3, 0.1)  # waits for /p of tick 1
    _send(pubs, "/p", 1)
    assert spin(lambda: len(node.out.sent) == 3)
    assert node.out.sent[2] == (2 * TICK_NS, 0.0, TICK_NS)
    # /p of tick 2 never comes: tick 3 waits, then goes on after the timeout
    _send(pubs, "/a", 3)
    _send(pubs, "/b", 3)
    t0 = time.monotonic()
    assert not spin(lambda: len(node.out.sent) == 4, 0.1)
    assert spin(lambda: len(node.out.sent) == 4, 3.0)
    print("waited", time.monotonic() - t0, node.counters, node.out.sent)
    assert time.monotonic() - t0 >= 0.3
    assert node.out.sent[3] == (3 * TICK_NS, 0.0, None)
    assert node.counters["p_timeouts"] == 1


def test_lockstep_waits_for_a_late_message_of_a_live_producer(graph, ros) -> None:
    """Lockstep (/sim/epoch): a previous-tick input later than the wall timeout is waited for
    while its producer is there (counted ``p_late``): going on without it would change the
    run on a loaded machine. Once the producer is gone the timeout lets the tick go on."""
    from rclpy.node import Node
    from std_msgs.msg import Header

    from walk_control.nodes.common import LATCHED_QOS
    from walk_control.nodes.wire.epoch import EPOCH_TOPIC, SimEpoch, epoch_msg

    executor, add = ros
    make, spin = graph
    node, pubs, _ = make(previous=True)
    node.wait_timeout = 0.3
    bridge = add(Node("epoch_source"))
    epoch = bridge.create_publisher(Header, EPOCH_TOPIC, LATCHED_QOS)
    epoch.publish(epoch_msg(SimEpoch(7, False, 0, "lockstep")))
    assert spin(lambda: node.epoch_mode == "lockstep")
    # the chain runs with /p until the node has looked at who produces it (after 1 s)
    k = 0
    until = time.monotonic() + 5.0  # the look comes 1 s after the start, then every 2 s
    while time.monotonic() < until:
        _send(pubs, "/a", k)
        _send(pubs, "/b", k)
        assert spin(lambda k=k: len(node.out.sent) == k + 1), k
        _send(pubs, "/p", k)
        assert spin(lambda k=k: node.previous("/p", k * TICK_NS) is not None), k
        spin(lambda: False, 0.05)
        k += 1
    _send(pubs, "/a", k)
    _send(pubs, "/b", k)
    assert spin(lambda: len(node.out.sent) == k + 1)
    k += 1
    # /p of tick k-1 comes 1 s late (> the 0.3 s timeout): tick k waits for it and uses it
    _send(pubs, "/a", k)
    _send(pubs, "/b", k)
    assert not spin(lambda: len(node.out.sent) == k + 1, 1.0)
    print("late /p:", node.counters)
    assert node.counters["p_late"] == 1 and node.counters["p_timeouts"] == 0
    _send(pubs, "/p", k - 1)
    assert spin(lambda: len(node.out.sent) == k + 1)
    assert node.out.sent[k] == (k * TICK_NS, 0.0, (k - 1) * TICK_NS)
    # the producer is gone: the next tick goes on without /p after the timeout
    driver = next(n for n in executor.get_nodes() if n.get_name() == "driver")
    driver.destroy_publisher(pubs["/p"])
    k += 1
    _send(pubs, "/a", k)
    _send(pubs, "/b", k)
    assert spin(lambda: len(node.out.sent) == k + 1, 10.0)
    print("producer gone:", node.counters)
    assert node.out.sent[k] == (k * TICK_NS, 0.0, None)
    assert node.counters["p_timeouts"] == 1


def test_fire_ahead(graph) -> None:
    """fire_ahead: /p of the last tick alone computes the next one; its own inputs then count
    as 'ahead' and a repeated one re-sends it."""
    make, spin = graph
    node, pubs, _ = make(previous=True, ahead=True)
    _send(pubs, "/a", 0)
    _send(pubs, "/b", 0)
    assert spin(lambda: len(node.out.sent) == 1)
    _send(pubs, "/p", 0)
    assert spin(lambda: len(node.out.sent) == 2)
    assert node.out.sent[1] == (TICK_NS, 0, 0)  # no /a, /b of tick 1: computed ahead of them
    _send(pubs, "/a", 1)
    _send(pubs, "/b", 1)
    assert spin(lambda: node.counters["ahead"] == 2)
    assert node.counters["republished"] == 0
    _send(pubs, "/a", 1)
    assert spin(lambda: node.counters["republished"] == 1)
    assert len(node.out.sent) == 3 and node.counters["computed"] == 2
