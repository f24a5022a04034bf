"""Driving the lockstep graph from this process: one driver for the demo, the graph benchmark,
the walk replays and the bag player.

In lockstep the bridge only advances ``/clock`` when the walk answered, so whoever feeds the
graph from outside (``/cmd_vel`` of a scripted profile or of a bag, a bag's sensor ticks)
keys what it sends to the graph's time, never to the wall clock:

- :class:`CommandFeed`: (stamp, message) items in stamp order; ``send_until(t)`` publishes
  every item stamped ≤ t + lead. The pattern generator (``cmd_vel_stamped``) applies a
  command at its stamp, so with the lead (:data:`CMD_LEAD_TICKS`) it has always arrived when
  that tick is planned: the run is the same under any machine load.
- :class:`LockstepDriver`: follows ``/clock`` on a node (a re-published tick is no news) and
  feeds its :class:`CommandFeed` and/or an ``on_tick`` hook on every new tick.
- :class:`GraphObserver`: this process's own nodes beside a started
  :class:`~walk_control.bringup.Graph` (its executor when composed, else an own context).
- :func:`drive`: spin until done; a clock that stops advancing is a :class:`GraphStalledError`.
- :func:`profile_commands`: the ``TwistStamped`` stream of a scripted profile.

rclpy is imported only when a driver or observer is made.
"""

from __future__ import annotations

import itertools
import os
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from typing import Any

from walk_control.nodes.sync import ClockFilter

__all__ = [
    "CMD_LEAD_TICKS",
    "DT_NS",
    "CommandFeed",
    "GraphObserver",
    "GraphStalledError",
    "LockstepDriver",
    "drive",
    "profile_commands",
    "unmatched",
]

DT_NS = 10_000_000  # [ns] one control period (100 Hz)
#: Each stamped command is sent this many ticks before its time, so it has always arrived
#: when the pattern generator plans that tick (``cmd_vel_stamped``: deterministic).
CMD_LEAD_TICKS = 5


class GraphStalledError(RuntimeError):
    """The graph's clock did not advance for ``timeout`` seconds of wall time."""

    def __init__(self, sim_ns: int, timeout: float, where: str = "") -> None:
        self.sim_ns, self.timeout = sim_ns, timeout
        text = f"the graph stalled at sim time {max(sim_ns, 0) * 1e-9:.2f} s for {timeout:.0f} s"
        super().__init__(f"{text} ({where})" if where else text)


class CommandFeed:
    """Publishes ``(stamp_ns, payload)`` items (stamp order, may be endless) ahead of the graph's
    time: :meth:`send_until` ``(t)`` calls ``publish(stamp, payload)`` for every item stamped
    ≤ t + ``lead_ns``. ``start_at_first_tick``: items stamped before the first ``t`` are
    dropped (a live script that starts with the graph), else they go out at once."""

    def __init__(
        self,
        items: Iterable[tuple[int, Any]],
        publish: Callable[[int, Any], None],
        lead_ns: int = CMD_LEAD_TICKS * DT_NS,
        *,
        start_at_first_tick: bool = False,
    ) -> None:
        self._items = iter(items)
        self._next: tuple[int, Any] | None = next(self._items, None)
        self.publish = publish
        self.lead_ns = int(lead_ns)
        self._skip_past = start_at_first_tick
        self.sent = 0

    @property
    def exhausted(self) -> bool:
        return self._next is None

    def send_until(self, now_ns: int) -> int:
        """Publish everything due at graph time ``now_ns``; returns how many were sent."""
        if self._skip_past:
            self._skip_past = False
            while self._next is not None and self._next[0] < now_ns:
                self._next = next(self._items, None)
        n = 0
        due = now_ns + self.lead_ns
        while self._next is not None and self._next[0] <= due:
            self.publish(*self._next)
            self._next = next(self._items, None)
            n += 1
        self.sent += n
        return n


class LockstepDriver:
    """Follows the graph's ``/clock`` on ``node``: on every new tick the ``feed`` sends what is
    due, then ``on_tick(ns)`` runs. :attr:`now_ns` is the newest tick (−1 before the first).

    ``hold``: nothing is sent until :meth:`release` — for a driver whose own subscriptions
    must be matched first. The graph waits at tick 0 for its first commands, so a driver that
    sends before its subscriptions have found their publishers loses the first ticks' messages
    (seen: a collector without the first 186 ticks), and one whose ``/clock`` subscription came
    too late for tick 0 waits for the bridge's re-publish."""

    def __init__(
        self,
        node: Any,
        feed: CommandFeed | None = None,
        *,
        on_tick: Callable[[int], None] | None = None,
        qos: Any = None,
        clock_topic: str = "/clock",
        hold: bool = False,
    ) -> None:
        from rosgraph_msgs.msg import Clock

        from walk_control.nodes.common import LOCKSTEP_QOS

        self.node = node
        self.feed = feed
        self.on_tick = on_tick
        self.now_ns = -1
        self.held = hold
        self.clock_filter = ClockFilter()
        self.subscription = node.create_subscription(
            Clock, clock_topic, self._on_clock, LOCKSTEP_QOS if qos is None else qos
        )

    def _on_clock(self, msg: Any) -> None:
        ns = msg.clock.sec * 1_000_000_000 + msg.clock.nanosec
        if ns == self.now_ns:
            return  # a re-published tick
        if not self.clock_filter.accept(ns):  # a lone jump or a negative time: not the bridge's
            return
        self.now_ns = ns
        if self.held:
            return
        if self.feed is not None:
            self.feed.send_until(ns)
        if self.on_tick is not None:
            self.on_tick(ns)

    def release(self) -> None:
        """End the hold: the feed sends what is due now — from tick 0 if no tick came yet (a
        fresh graph starts there and waits for it) — and ``on_tick`` runs for a tick seen."""
        if not self.held:
            return
        self.held = False
        if self.feed is not None:
            self.feed.send_until(max(self.now_ns, 0))
        if self.on_tick is not None and self.now_ns >= 0:
            self.on_tick(self.now_ns)

    def close(self) -> None:
        self.node.destroy_subscription(self.subscription)


class GraphObserver:
    """This process's own nodes beside a started graph: composed, on the graph's context and
    executor; processes, on an own context in the graph's domain with one
    SingleThreadedExecutor. ``also_check``: further graphs whose nodes must stay alive."""

    def __init__(self, graph: Any, *, also_check: Sequence[Any] = ()) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        self.graph = graph
        self._others = list(also_check)
        self._nodes: list[Any] = []
        self._own = None
        self._executor = None
        if graph.mode == "composed":
            self.context = graph.context
        else:
            os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"  # this process's DDS too
            self._own = self.context = rclpy.Context()
            rclpy.init(context=self._own, domain_id=graph.domain_id)
            self._executor = SingleThreadedExecutor(context=self._own)

    def add(self, node: Any) -> Any:
        """Spin ``node`` (made with ``context=observer.context``) with the graph; returns it."""
        if self._executor is None:
            self.graph.add_node(node)
        else:
            self._executor.add_node(node)
        self._nodes.append(node)
        return node

    def spin(self, timeout: float = 0.01) -> None:
        """One executor iteration; raises if a node of the graph(s) died."""
        if self._executor is None:
            self.graph.spin_once(timeout)
        else:
            self._executor.spin_once(timeout_sec=timeout)
            self.graph.check()
        for g in self._others:
            g.check()

    def spin_for(self, seconds: float) -> None:
        """Spin for ``seconds`` of wall time (in-flight messages reach this process)."""
        t_end = time.perf_counter() + seconds
        while time.perf_counter() < t_end:
            self.spin()

    def close(self) -> None:
        """Destroy this process's nodes (and its own context)."""
        import rclpy

        if self._executor is not None:
            self._executor.shutdown()
        for node in self._nodes:
            if self._executor is None and self.graph.executor is not None:
                self.graph.executor.remove_node(node)
            node.destroy_node()
        self._nodes.clear()
        if self._own is not None:
            rclpy.try_shutdown(context=self._own)
            self._own = None


def unmatched(publishers: Iterable[Any], subscriptions: Iterable[Any]) -> list[str]:
    """Topics whose endpoint has not found its peer yet: a publisher without a subscriber, a
    subscription without a publisher (DDS discovery is per pair of endpoints)."""
    missing = [p.topic_name for p in publishers if p.get_subscription_count() == 0]
    return missing + [s.topic_name for s in subscriptions if s.get_publisher_count() == 0]


def drive(
    spin: Callable[[], None],
    now_ns: Callable[[], int],
    done: Callable[[], bool],
    *,
    stall_timeout: float,
    where: str = "",
    every: Callable[[float], None] | None = None,
) -> None:
    """``spin()`` until ``done()``; :class:`GraphStalledError` if ``now_ns()`` (the graph's clock)
    stays put for ``stall_timeout`` [s wall]. ``every(perf_counter)`` runs after each spin."""
    stalled_since, last = time.perf_counter(), now_ns()
    while not done():
        spin()
        now = time.perf_counter()
        t = now_ns()
        if t != last:
            last, stalled_since = t, now
        elif now - stalled_since > stall_timeout:
            raise GraphStalledError(last, stall_timeout, where)
        if every is not None:
            every(now)


def profile_commands(
    segments: Sequence[Any], *, endless: bool = False
) -> Iterator[tuple[int, Any]]:
    """``(stamp, TwistStamped)`` of every tick from 0 of a ``walk_report.Segment`` profile (its
    command at the stamp): up to the profile's end plus the lead, or (``endless``, a live
    driver) on and on with the last segment's command."""
    from geometry_msgs.msg import TwistStamped

    from walk_control.tools.walk_report import profile_function

    profile = profile_function(segments)
    duration_ns = round(sum(s.duration for s in segments) * 1e9)
    ticks = itertools.count() if endless else range(duration_ns // DT_NS + CMD_LEAD_TICKS + 1)
    for k in ticks:
        ns = k * DT_NS
        tw = TwistStamped()
        tw.header.stamp.sec, tw.header.stamp.nanosec = divmod(ns, 1_000_000_000)
        tw.twist.linear.x, tw.twist.linear.y, tw.twist.angular.z = (
            float(x) for x in profile(ns * 1e-9)
        )
        yield ns, tw
