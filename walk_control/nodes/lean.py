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
