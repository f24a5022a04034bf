"""A burst of malformed messages stamped ahead of the current tick must not cost more than
the tick it belongs to (contracts.md, Rejection rules): the lockstep graph stalled for good
when malformed messages on every input of tick k+1 were held past their grace while tick k
was still incomplete — released, they fired tick k+1, tick k was dropped as stale, and the
bridge waited for its command for ever."""

from __future__ import annotations

import math
import time

import pytest
from geometry_msgs.msg import PointStamped

from walk_control.nodes.common import LOCKSTEP_QOS
from walk_control.nodes.lockstep import Input, LockstepNode, Outputs

TICK_NS = 10_000_000


def _msg(k: int, x: float) -> PointStamped:
    m = PointStamped()
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(k * TICK_NS, 1_000_000_000)
    m.point.x = x
    return m


def _finite(msg: PointStamped) -> str | None:
    return None if math.isfinite(msg.point.x) else f"x = {msg.point.x}"


class Sum(LockstepNode):
    """Sums /a and /b of a tick; a non-finite x fails the contract check."""

    def __init__(self) -> None:
        super().__init__("sum")
        self.computed: list[tuple[int, float]] = []
        self.listen(
            [
                Input("/a", PointStamped, restart=True, check=_finite, bad="bad_a"),
                Input("/b", PointStamped, check=_finite, bad="bad_b"),
            ],
            dt=0.01,
        )

    def compute(self, stamp_ns: int, msgs: dict) -> Outputs | None:
        if msgs["/a"].point.x == 99.0:  # a valid message the node cannot use: no outputs
            return None
        self.computed.append((stamp_ns // TICK_NS, msgs["/a"].point.x + msgs["/b"].point.x))
        return []


@pytest.fixture
def sum_graph(ros):
    from rclpy.node import Node

    executor, add = ros
    node = add(Sum())
    drv = add(Node("burst_driver"))
    pubs = {t: drv.create_publisher(PointStamped, t, LOCKSTEP_QOS) for t in ("/a", "/b")}
    deadline = time.monotonic() + 10.0
    while time.monotonic() < deadline and any(
        p.get_subscription_count() == 0 for p in pubs.values()
    ):
        executor.spin_once(timeout_sec=0.05)

    def spin(cond, wall: float = 5.0) -> bool:
        end = time.monotonic() + wall
        while time.monotonic() < end and not cond():
            executor.spin_once(timeout_sec=0.02)
        return cond()

    return node, pubs, spin


def test_malformed_burst_for_the_next_tick_does_not_drop_the_current_one(sum_graph) -> None:
    node, pubs, spin = sum_graph
    pubs["/a"].publish(_msg(0, 1.0))
    pubs["/b"].publish(_msg(0, 2.0))
    assert spin(lambda: node.computed == [(0, 3.0)])
    pubs["/b"].publish(_msg(1, 2.0))  # tick 1: /b is in, /a still to come
    for topic in ("/a", "/b"):  # the burst: malformed on every input, stamped t_2
        for x in (math.nan, math.inf):
            pubs[topic].publish(_msg(2, x))
    # all in (the first malformed one per topic replaced by the second: rejected) ...
    assert spin(
        lambda: (
            node.sync.counters.received == 3
            and node.counters["bad_a"] + node.counters["bad_b"] == 2
        )
    ), (node.counters, node.sync.counters)
    # ... and well past the grace: the malformed tick-2 ones are not released ahead of tick 1
    end = time.monotonic() + 3 * LockstepNode.BAD_GRACE + 2 * LockstepNode.LIVENESS_PERIOD
    spin(lambda: time.monotonic() > end, wall=2.0)
    assert node.computed == [(0, 3.0)], node.computed
    pubs["/a"].publish(_msg(1, 1.0))  # tick 1 completes
    assert spin(lambda: len(node.computed) == 2), (node.computed, node.counters)
    pubs["/a"].publish(_msg(2, 1.0))  # the real tick 2 replaces the malformed ones
    pubs["/b"].publish(_msg(2, 2.0))
    assert spin(lambda: len(node.computed) == 3), (node.computed, node.counters)
    assert spin(lambda: node.counters["bad_a"] + node.counters["bad_b"] == 4), node.counters
    print("computed", node.computed, "counters", node.counters)
    assert node.computed == [(0, 3.0), (1, 3.0), (2, 3.0)]
    assert node.sync.counters.dropped_stale == 0


def test_a_tick_without_outputs_is_computed_again_when_re_published(sum_graph) -> None:
    """A tick whose compute produced nothing (skipped, or failed) is computed again when its
    restart topic is re-published (the bridge's watchdog), with the new message: before, the
    re-publish re-sent nothing and the lockstep graph waited for that tick for ever."""
    node, pubs, spin = sum_graph
    pubs["/b"].publish(_msg(0, 2.0))
    pubs["/a"].publish(_msg(0, 99.0))
    assert spin(lambda: node.counters["skipped"] == 1)
    assert node.computed == []
    pubs["/a"].publish(_msg(0, 1.0))  # tick 0 re-published
    assert spin(lambda: node.computed == [(0, 3.0)]), (node.computed, node.counters)
    assert node.counters["recomputed"] == 1
    pubs["/a"].publish(_msg(0, 1.0))  # again: now re-sent, not computed
    assert spin(lambda: node.counters["republished"] == 1)
    assert node.computed == [(0, 3.0)]
