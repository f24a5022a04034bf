"""Small nodes for testing the bring-up and the node helpers (test-only: not in the package).

- ``talker`` / ``listener``: a String stream and a node that counts what it heard.
- ``ticker`` / ``joiner``: the lockstep pattern of the real graph in miniature. The ticker
  (bridge stand-in) publishes two stamped streams for tick k and advances to k+1 only when a
  command stamped t_k comes back, event-driven, re-publishing tick k after a timeout; the
  joiner (controller stand-in) joins both streams with a :class:`StampSynchronizer` and
  answers with the command for that stamp.
- ``crasher``: fails at start-up after logging a few lines (bring-up error reporting);
  ``late_crasher`` fails in a callback after a while.

Run one with ``python -m toy_graph NAME [--ros-args ...]`` (``test/`` on ``PYTHONPATH``, as
conftest.py puts it for the bring-up's child processes); :func:`toy_nodes` gives their specs.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass, field
from typing import Any

from rclpy.node import Node
from std_msgs.msg import Header, Int64, String

from walk_control.bringup import GraphError, NodeSpec
from walk_control.core.params import ParameterError, require_positive
from walk_control.nodes.common import (
    LOCKSTEP_QOS,
    RELIABLE_QOS,
    StampSynchronizer,
    declare_dataclass_parameters,
    run_node,
)
from walk_control.nodes.wire.stamps import stamp_to_ns

TICK_NS = 10_000_000  # 10 ms, the control period


@dataclass(frozen=True)
class TalkerParams:
    period: float = field(default=0.05, metadata={"range": (0.001, 10.0), "doc": "[s]"})

    def __post_init__(self) -> None:
        require_positive("period", self.period)


class TalkerNode(Node):
    """Publishes ``chatter`` (String ``"hello <n>"``) every ``period`` seconds (wall time)."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("talker", **kwargs)
        self.params = declare_dataclass_parameters(self, TalkerParams).value
        self.pub = self.create_publisher(String, "chatter", RELIABLE_QOS)
        self.count = 0
        self.timer = self.create_timer(self.params.period, self._tick)

    def _tick(self) -> None:
        self.count += 1
        self.pub.publish(String(data=f"hello {self.count}"))

    def destroy_node(self) -> None:
        self.get_logger().info(f"talker: sent {self.count} messages")
        super().destroy_node()


class ListenerNode(Node):
    """Counts ``chatter`` messages and publishes the count on ``heard``."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("listener", **kwargs)
        self.heard = 0
        self.pub = self.create_publisher(Int64, "heard", RELIABLE_QOS)
        self.create_subscription(String, "chatter", self._on, RELIABLE_QOS)

    def _on(self, msg: String) -> None:
        self.heard += 1
        self.pub.publish(Int64(data=self.heard))


@dataclass(frozen=True)
class TickerParams:
    retry: float = field(default=0.2, metadata={"doc": "re-publish tick k after [s] (wall)"})

    def __post_init__(self) -> None:
        require_positive("retry", self.retry)


class TickerNode(Node):
    """Bridge stand-in: ``tick_a``/``tick_b`` for tick k; ``tick_cmd`` stamped t_k → k+1."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("ticker", **kwargs)
        self.params = declare_dataclass_parameters(self, TickerParams).value
        self.k = 0
        self.retries = 0
        self.stale_cmds = 0
        self.pub_a = self.create_publisher(Header, "tick_a", LOCKSTEP_QOS)
        self.pub_b = self.create_publisher(Header, "tick_b", LOCKSTEP_QOS)
        self.create_subscription(Header, "tick_cmd", self._on_cmd, LOCKSTEP_QOS)
        self.timer = self.create_timer(self.params.retry, self._retry)
        self._publish_tick()

    def _stamp(self) -> Header:
        ns = self.k * TICK_NS
        h = Header(frame_id=f"tick {self.k}")
        h.stamp.sec, h.stamp.nanosec = divmod(ns, 1_000_000_000)
        return h

    def _publish_tick(self) -> None:
        h = self._stamp()
        self.pub_a.publish(h)
        self.pub_b.publish(h)

    def _on_cmd(self, msg: Header) -> None:
        if stamp_to_ns(msg.stamp) != self.k * TICK_NS:
            self.stale_cmds += 1
            return
        self.k += 1  # "advance physics", then publish the next tick from this callback
        self.timer.reset()
        self._publish_tick()

    def _retry(self) -> None:
        self.retries += 1
        self._publish_tick()


class JoinerNode(Node):
    """Controller stand-in: joins ``tick_a`` and ``tick_b`` by stamp, answers ``tick_cmd``."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("joiner", **kwargs)
        self.pub = self.create_publisher(Header, "tick_cmd", LOCKSTEP_QOS)
        self.sync = StampSynchronizer(["tick_a", "tick_b"], self._on_tick, refire=True)
        for topic in ("tick_a", "tick_b"):
            self.create_subscription(
                Header,
                topic,
                lambda m, t=topic: self.sync.add(stamp_to_ns(m.stamp), t, m),
                LOCKSTEP_QOS,
            )

    def _on_tick(self, stamp: int, msgs: dict[str, Header]) -> None:
        out = Header(frame_id="cmd")
        out.stamp = msgs["tick_a"].stamp
        self.pub.publish(out)


class CrasherNode(Node):
    """Logs a few lines, then fails its start-up with a parameter error."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("crasher", **kwargs)
        log = self.get_logger()
        log.info("loading the model")
        log.warning("model file looks odd")
        print("crasher: about to fail", flush=True)
        raise ParameterError("crasher: simulated start-up failure (bad parameter 'model')")


class LateCrasherNode(Node):
    """Starts fine, then dies after ``delay`` seconds (a fatal error in a timer callback:
    ``SystemExit``; an ordinary exception is caught, counted and survived by run_node)."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("late_crasher", **kwargs)
        delay = self.declare_parameter("delay", 0.5).value
        self.timer = self.create_timer(delay, self._boom)

    #: as its own process (late_crasher_main): run_node survives ordinary exceptions, so
    #: the process ends by SystemExit; composed, the graph's executor reports any exception
    as_process = False

    def _boom(self) -> None:
        print("late_crasher: simulated failure while running", flush=True)
        if LateCrasherNode.as_process:
            raise SystemExit(1)
        raise RuntimeError("late_crasher: simulated failure while running")


class HangingStopNode(Node):
    """Runs fine; its clean-up (``destroy_node``) hangs, as a middleware teardown can."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("hanging_stop", **kwargs)

    def destroy_node(self) -> None:
        print("hanging_stop: clean-up hangs", flush=True)
        time.sleep(30.0)
        super().destroy_node()


NODES: dict[str, type[Node]] = {
    "talker": TalkerNode,
    "listener": ListenerNode,
    "ticker": TickerNode,
    "joiner": JoinerNode,
    "crasher": CrasherNode,
    "late_crasher": LateCrasherNode,
    "hanging_stop": HangingStopNode,
}


def talker_main(args: list[str] | None = None) -> int:
    return run_node(TalkerNode, args, use_sim_time=False)


def listener_main(args: list[str] | None = None) -> int:
    return run_node(ListenerNode, args, use_sim_time=False)


def ticker_main(args: list[str] | None = None) -> int:
    return run_node(TickerNode, args, use_sim_time=False)


def joiner_main(args: list[str] | None = None) -> int:
    return run_node(JoinerNode, args, use_sim_time=False)


def crasher_main(args: list[str] | None = None) -> int:
    return run_node(CrasherNode, args, use_sim_time=False)


def late_crasher_main(args: list[str] | None = None) -> int:
    LateCrasherNode.as_process = True
    return run_node(LateCrasherNode, args, use_sim_time=False)


def hanging_stop_main(args: list[str] | None = None) -> int:
    return run_node(HangingStopNode, args, use_sim_time=False)


def toy_nodes(kind: str = "lockstep") -> list[NodeSpec]:
    """Specs of a two-node toy graph: ``lockstep`` (ticker, joiner) or ``chatter``."""
    pairs = {
        "lockstep": ("ticker", "joiner"),
        "chatter": ("talker", "listener"),
    }
    if kind not in pairs:
        raise GraphError(f"unknown testing graph {kind!r}; known: {sorted(pairs)}")
    return [
        NodeSpec(
            n,
            f"toy_graph:{n}_main",
            node_class=f"toy_graph:{n.capitalize()}Node",
            params_files=(),
            use_sim_time=False,
        )
        for n in pairs[kind]
    ]


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv if argv is None else argv)
    if len(argv) < 2 or argv[1] not in NODES:
        print(f"usage: python -m toy_graph {{{','.join(NODES)}}} [--ros-args]")
        return 2
    return run_node(NODES[argv[1]], [argv[0], *argv[2:]], use_sim_time=False)


if __name__ == "__main__":
    sys.exit(main())
