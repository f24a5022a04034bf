"""``LeanNode``: an rclpy ``Node`` whose publishers and subscriptions carry no QoS-event handlers.

rclpy gives every publisher and subscription two default event handlers (incompatible QoS,
incompatible type: they only log a warning). Each is a waitable that the SingleThreadedExecutor
adds to, and checks in, its wait set on every wait: in the composed walk graph 120 of them per
wait, the largest single cost of a lockstep tick (``nao-walk bench graph``). The walk nodes and
the bridge therefore create their endpoints without them; explicit ``event_callbacks`` are
still honoured. An incompatible QoS or type then shows as a silent non-connection (the graph
stalls and the bridge's watchdog logs re-published ticks) instead of a log line.
"""

from __future__ import annotations

from typing import Any

from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.node import Node


class LeanNode(Node):
    """See the module docstring."""

    def create_publisher(self, *args: Any, **kwargs: Any):  # type: ignore[override]
        if kwargs.get("event_callbacks") is None:
            kwargs["event_callbacks"] = PublisherEventCallbacks(use_default_callbacks=False)
        return super().create_publisher(*args, **kwargs)

    def create_subscription(self, *args: Any, **kwargs: Any):  # type: ignore[override]
        if kwargs.get("event_callbacks") is None:
            kwargs["event_callbacks"] = SubscriptionEventCallbacks(use_default_callbacks=False)
        return super().create_subscription(*args, **kwargs)
