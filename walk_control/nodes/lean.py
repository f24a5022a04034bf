"""``LeanNode``: an rclpy ``Node`` whose publishers and subscriptions carry no QoS-event handlers.

rclpy gives every publisher and subscription two default event handlers (incompatible QoS,
incompatible type: they only log a warning). Each is a waitable that the SingleThreadedExecutor
adds to, and checks in, its wait set on every wait: in the composed walk graph 120 of them per
wait, the largest single cost of a lockstep tick (``nao-walk bench graph``). The walk nodes and
the bridge therefore create their endpoints without them; explicit ``event_callbacks`` are
still honoured. An incompatible QoS or type would then be a silent non-connection; instead
:meth:`LeanNode.endpoint_problems` compares this node's endpoints with the graph's (local
discovery data, no wait set involved), and every LeanNode runs that check on a slow wall
timer (:data:`ENDPOINT_CHECK_PERIOD`, the first :data:`ENDPOINT_CHECKS` periods after start)
and logs each problem once as a warning naming topic, peer node, and QoS reason or types.
"""

from __future__ import annotations

from typing import Any

from rclpy.clock import Clock, ClockType
from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.node import Node
from rclpy.qos import QoSCompatibility, qos_check_compatible

from walk_control.nodes.sync import ClockFilter

ENDPOINT_CHECK_PERIOD = 2.0  # [s wall]
ENDPOINT_CHECKS = 15  # periods after start-up (30 s: discovery is done by then)


def ros_type_name(msg_type: Any) -> str:
    """``sensor_msgs.msg.JointState`` → ``sensor_msgs/msg/JointState`` (the graph's spelling)."""
    return f"{msg_type.__module__.split('.')[0]}/msg/{msg_type.__name__}"


class ClockGuard:
    """Filters ``/clock`` before rclpy's TimeSource sees it (:class:`ClockFilter`): a
    negative time (``Time.from_msg`` raised inside the executor: the exception ended all
    four walk nodes) and a lone jump (a forged ``/clock`` 100 s ahead restarted the pattern
    generator) are dropped; ``rejected`` counts them."""

    def __init__(self, node: Node) -> None:
        self.filter = ClockFilter()
        ts = getattr(node, "_time_source", None)
        if ts is None or not hasattr(ts, "clock_callback"):
            return
        self._inner = ts.clock_callback
        ts.clock_callback = self  # the subscription is made with this when sim time goes on
        if getattr(ts, "_clock_sub", None) is not None:  # sim time on at construction
            node.destroy_subscription(ts._clock_sub)
            ts._clock_sub = None
            ts._subscribe_to_clock_topic()

    @property
    def rejected(self) -> int:
        return self.filter.rejected

    def __call__(self, msg: Any) -> None:
        sec, nsec = int(msg.clock.sec), int(msg.clock.nanosec)
        ns = sec * 1_000_000_000 + nsec if 0 <= nsec < 1_000_000_000 else -1
        if self.filter.accept(ns):
            self._inner(msg)


class LeanNode(Node):
    """See the module docstring."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.clock_guard = ClockGuard(self)
        self._endpoint_reported: set[str] = set()
        self._endpoint_checks_left = ENDPOINT_CHECKS
        self._endpoint_timer = self.create_timer(
            ENDPOINT_CHECK_PERIOD,
            self._check_endpoints,
            clock=Clock(clock_type=ClockType.STEADY_TIME),
        )

    def endpoint_problems(self) -> list[str]:
        """One line per peer endpoint that cannot connect to one of ours: incompatible QoS
        (``qos_check_compatible`` ERROR) or another message type on the same topic.

        Both sides' QoS come from discovery: a locally created profile says "system default"
        (0) where the discovered one has the real value, which would read as a mismatch."""
        out: list[str] = []
        me = (self.get_namespace(), self.get_name())
        ours = {s.topic_name: ros_type_name(s.msg_type) for s in self.subscriptions}
        ours.update({p.topic_name: ros_type_name(p.msg_type) for p in self.publishers})
        for topic, our_type in ours.items():
            pubs = self.get_publishers_info_by_topic(topic)
            subs = self.get_subscriptions_info_by_topic(topic)

            def mine(info: Any) -> bool:
                return (info.node_namespace, info.node_name) == me

            for peer_kind, peers, partners in (
                ("publisher", pubs, subs),
                ("subscription", subs, pubs),
            ):
                for info in (i for i in peers if not mine(i)):
                    who = f"{peer_kind} of {info.node_namespace.rstrip('/')}/{info.node_name}"
                    own = [e for e in partners if mine(e)]
                    if own and info.topic_type != our_type:
                        out.append(
                            f"{topic}: {who} has type {info.topic_type}, this node {our_type}"
                        )
                        continue
                    for e in own:
                        pub, sub = (info, e) if peer_kind == "publisher" else (e, info)
                        ok, why = qos_check_compatible(pub.qos_profile, sub.qos_profile)
                        if ok == QoSCompatibility.ERROR:
                            reason = why.strip().removeprefix("ERROR: ").rstrip(";")
                            out.append(f"{topic}: {who}: {reason}")
                            break
        return out

    def _check_endpoints(self) -> None:
        self._endpoint_checks_left -= 1
        if self._endpoint_checks_left <= 0:
            self._endpoint_timer.cancel()
        for line in self.endpoint_problems():
            if line not in self._endpoint_reported:
                self._endpoint_reported.add(line)
                self.get_logger().warning(f"will not connect: {line}")

    def create_publisher(self, *args: Any, **kwargs: Any):  # type: ignore[override]
        if kwargs.get("event_callbacks") is None:
            kwargs["event_callbacks"] = PublisherEventCallbacks(use_default_callbacks=False)
        return super().create_publisher(*args, **kwargs)

    def create_subscription(self, *args: Any, **kwargs: Any):  # type: ignore[override]
        if kwargs.get("event_callbacks") is None:
            kwargs["event_callbacks"] = SubscriptionEventCallbacks(use_default_callbacks=False)
        return super().create_subscription(*args, **kwargs)


#: ``WALK_EXECUTOR``: ``events`` (default) or ``single`` (rclpy's SingleThreadedExecutor).
EXECUTORS = ("events", "single")


def executor_kind(kind: str | None = None) -> str:
    """The executor to use: ``kind``, else ``$WALK_EXECUTOR``, else ``events``."""
    import os

    kind = kind or os.environ.get("WALK_EXECUTOR", "") or "events"
    if kind not in EXECUTORS:
        raise ValueError(f"WALK_EXECUTOR must be one of {EXECUTORS}, got {kind!r}")
    return kind


def make_executor(context: Any = None, kind: str | None = None) -> Any:
    """One single-threaded executor for a process (see :func:`executor_kind`).

    ``events``: rclpy's C++ ``EventsExecutor`` (``rclpy.experimental``): it does not rebuild a
    wait set in Python for every wake-up (the SingleThreadedExecutor's largest cost in the
    walk graph): composed graph CPU per lockstep tick 16 → 10 ms. Same single thread, so the
    event-driven lockstep (callbacks never block) is unchanged.
    """
    if executor_kind(kind) == "events":
        from rclpy.experimental import EventsExecutor

        return EventsExecutor(context=context)
    from rclpy.executors import SingleThreadedExecutor

    return SingleThreadedExecutor(context=context)
