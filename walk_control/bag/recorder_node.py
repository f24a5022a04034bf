"""``BagRecorder``: record topics of a running graph from any rclpy node, into a ``BagWriter``.

Subscriptions are raw (serialized CDR straight from DDS, no deserialisation). Bag timestamp =
receive time on the node's clock: wall time, or the simulation time (``/clock``) when the node
has ``use_sim_time`` set. Header stamps stay inside the messages. The QoS the publishers
offered is stored in metadata.yaml (``offered_qos_profiles``) for the player.
"""

from __future__ import annotations

import signal
import time
from collections.abc import Iterable
from functools import partial
from pathlib import Path
from typing import Any

from walk_control.bag.common import HIDDEN_TOPICS, BagError, qos_from_rclpy, rclpy_class, typestore
from walk_control.bag.writer import BagWriter

__all__ = ["BagRecorder", "record"]


class BagRecorder:
    """Attach raw subscriptions for the selected topics (default: all discovered) to ``node``.

    Discovery re-runs every ``discovery_period`` seconds (a timer on the node), so topics that
    appear later are recorded from their first discovery on; the node must be spun.
    """

    def __init__(
        self,
        node: Any,
        out: str | Path | BagWriter,
        *,
        topics: Iterable[str] | None = None,
        storage: str = "mcap",
        normalize: str = "trim",
        exclude: Iterable[str] = HIDDEN_TOPICS,
        discovery_period: float = 0.2,
        depth: int = 1000,
    ) -> None:
        self.node = node
        self.writer = (
            out if isinstance(out, BagWriter) else BagWriter(out, storage, normalize=normalize)
        )
        self.topics = None if topics is None else set(topics)
        self.exclude = set(exclude) - (self.topics or set())
        self.depth = depth
        self._subs: dict[str, Any] = {}
        self._ignored: set[str] = set()
        self._clock = node.get_clock()
        self.callback_time_s = 0.0
        self.received = 0
        self._warned_zero = False
        from rclpy.clock import Clock, ClockType

        # steady clock: under use_sim_time a ROS-time timer would not fire before /clock runs
        self._timer = node.create_timer(
            discovery_period, self.discover, clock=Clock(clock_type=ClockType.STEADY_TIME)
        )
        self.discover()

    @property
    def recorded_topics(self) -> dict[str, str]:
        return self.writer.topics

    def discover(self) -> None:
        """Subscribe to every new selected topic that has a publisher."""
        for name, types in self.node.get_topic_names_and_types():
            if name in self._subs or name in self._ignored or name in self.exclude:
                continue
            if self.topics is not None and name not in self.topics:
                continue
            infos = self.node.get_publishers_info_by_topic(name)
            if not infos:
                continue  # wait for a publisher: its QoS decides ours
            if len(types) != 1:
                self._ignore(name, f"several types {types}")
                continue
            msgtype = types[0]
            if msgtype not in typestore().fielddefs:
                self._ignore(name, f"unknown message type {msgtype!r}")
                continue
            try:
                cls = rclpy_class(msgtype)
            except BagError as exc:
                self._ignore(name, str(exc))
                continue
            offered = [qos_from_rclpy(i.qos_profile) for i in infos]
            self.writer.add_topic(name, msgtype, offered)
            self._subs[name] = self.node.create_subscription(
                cls, name, partial(self._on_message, name), self._sub_qos(infos), raw=True
            )

    def _ignore(self, name: str, reason: str) -> None:
        self._ignored.add(name)
        self.node.get_logger().warning(f"bag: not recording {name}: {reason}")

    def _sub_qos(self, infos: list[Any]) -> Any:
        """Reliable / transient-local only if every publisher offers it (as rosbag2 adapts)."""
        from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

        reliable = all(i.qos_profile.reliability == ReliabilityPolicy.RELIABLE for i in infos)
        latched = all(i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for i in infos)
        return QoSProfile(
            history=HistoryPolicy.KEEP_LAST,
            depth=self.depth,
            reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
            durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
        )

    def _on_message(self, topic: str, data: bytes) -> None:
        t0 = time.perf_counter()
        stamp = self._clock.now().nanoseconds
        if stamp == 0 and not self._warned_zero:
            self._warned_zero = True
            self.node.get_logger().warning(
                f"bag: use_sim_time but no /clock yet: {topic} recorded with bag time 0"
            )
        self.writer.write(topic, stamp, data)
        self.received += 1
        self.callback_time_s += time.perf_counter() - t0

    @property
    def overhead_us(self) -> float:
        """Mean time per message spent in the recorder's callback [µs]."""
        return 1e6 * self.callback_time_s / self.received if self.received else 0.0

    def stop(self) -> None:
        """Remove the subscriptions and the timer, finish the bag (metadata.yaml)."""
        self.node.destroy_timer(self._timer)
        for sub in self._subs.values():
            self.node.destroy_subscription(sub)
        self._subs.clear()
        self.writer.close()


def record(
    out: str | Path,
    *,
    topics: Iterable[str] | None = None,
    storage: str = "mcap",
    duration: float | None = None,
    use_sim_time: bool = False,
    normalize: str = "trim",
) -> BagRecorder:
    """``nao-walk bag record``: run a recorder node until ``duration`` [s wall] or Ctrl-C."""
    import rclpy
    import rclpy.signals
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter

    # args=[]: "FROM:=TO"-like words of our own command line are no ROS remaps; our handlers
    # (not rclpy's) catch Ctrl-C so that the bag is closed properly.
    rclpy.init(args=[], signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    stop = {"now": False}

    def _stop(*_: object) -> None:
        stop["now"] = True

    previous = signal.signal(signal.SIGINT, _stop), signal.signal(signal.SIGTERM, _stop)
    try:
        node = rclpy.create_node(
            "nao_walk_bag_recorder",
            parameter_overrides=[Parameter("use_sim_time", value=use_sim_time)],
        )
        recorder = BagRecorder(node, out, topics=topics, storage=storage, normalize=normalize)
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        t_end = None if duration is None else time.monotonic() + duration
        while not stop["now"] and (t_end is None or time.monotonic() < t_end):
            executor.spin_once(timeout_sec=0.05)
        recorder.stop()
        node.destroy_node()
        return recorder
    finally:
        signal.signal(signal.SIGINT, previous[0])
        signal.signal(signal.SIGTERM, previous[1])
        rclpy.try_shutdown()
