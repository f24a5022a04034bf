"""Hand-over of a walk node's state to a successor started while the walk runs.

A walk node killed mid-walk (``kill -9``, a crash) takes its state with it: the model ``x̂``
and integral of the ZMP/IP controller, the pattern generator's committed segments. Its DDS
writers die with it, so not even a latched copy of its last output survives. So the *other*
walk nodes keep the newest messages of the topics that carry each stateful node's state
(:data:`HANDOVER`, raw CDR bytes, :data:`KEEP` per topic) and give them to a successor that
asks:

- the successor publishes ``/walk/takeover_request`` (``std_msgs/String``, JSON
  ``{"node": name, "id": nonce}``, latched) when it starts;
- every keeper answers on ``/walk/takeover`` with one ``std_msgs/String``, JSON ``{"id",
  "node", "keeper", "messages": [{"topic", "stamp_ns", "cdr"}, ...]}`` with every kept
  message's CDR bytes in base64 (one reply, so that the successor never takes over from a
  part of what a keeper had);
- the successor deserializes what is addressed to its id (:attr:`TakeoverClient.received`)
  and, if its first tick is not the run's first, initialises its stage from it
  (:meth:`~walk_control.nodes.lockstep.LockstepNode.take_over`).

Cost in the normal walk: every node gets a raw copy of these topics (a few callbacks per tick
that store bytes); nothing is sent unless a successor asks.
"""

from __future__ import annotations

import base64
import json
import os
from collections import deque
from collections.abc import Callable
from typing import Any

from geometry_msgs.msg import PoseArray
from nav_msgs.msg import Path
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Header, String

from walk_control.nodes.common import LATCHED_QOS, LOCKSTEP_QOS
from walk_control.nodes.wire.cdr import is_little_endian, read_stamp_ns
from walk_control.nodes.wire.pattern_state import PATTERN_STATE_TOPIC

__all__ = ["HANDOVER", "KEEP", "TakeoverClient", "TakeoverKeeper"]

#: node → the topics (and types) whose newest messages carry what its successor takes over:
#: its own state output and the previous-tick inputs / commands it had consumed
HANDOVER: dict[str, tuple[tuple[str, Any], ...]] = {
    "zmp_controller": (
        ("/walk/controller_state", JointState),  # x̂_{k+1}, integral s_k
        ("/walk/foot_targets", PoseArray),  # the swing sole of the next sample
    ),
    "pattern_generator": (
        (PATTERN_STATE_TOPIC, Header),  # the plan (committed segments, modifications)
        ("/walk/step_modification", Path),  # decisions it had not applied yet
        # not /cmd_vel: its type (Twist or TwistStamped) is the pattern generator's parameter,
        # and one process cannot subscribe a topic with two types (composed graphs)
    ),
}
#: messages kept per topic (the controller needs 1 + measurement_delay, the pattern generator
#: the modifications since its last state)
KEEP = 8
REQUEST_TOPIC = "/walk/takeover_request"
REPLY_TOPIC = "/walk/takeover"
#: a reply longer than this is not one (8 pattern states of ~4 KB, 16 small messages)
MAX_REPLY_CHARS = 4_000_000

#: replies stay available to a successor whose subscription matched late
REPLY_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=4 * KEEP,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)


class TakeoverKeeper:
    """Keeps the newest :data:`KEEP` messages of the other stateful nodes' topics and answers
    their successors' requests (one per node, attached by the lockstep base)."""

    def __init__(self, node: Any, name: str) -> None:
        self.node, self.name = node, name
        self.kept: dict[str, deque[tuple[int, bytes]]] = {}
        self.answered = 0
        self._pub = node.create_publisher(String, REPLY_TOPIC, REPLY_QOS)
        topics = {t: typ for owner, spec in HANDOVER.items() if owner != name for t, typ in spec}
        for topic, typ in topics.items():
            self.kept[topic] = deque(maxlen=KEEP)
            node.create_subscription(
                typ, topic, lambda data, t=topic: self._keep(t, data), LOCKSTEP_QOS, raw=True
            )
        node.create_subscription(String, REQUEST_TOPIC, self._on_request, LATCHED_QOS)

    def _bad(self) -> None:
        self.node.counters["bad_takeover_msgs"] = (
            self.node.counters.get("bad_takeover_msgs", 0) + 1
        )

    def _keep(self, topic: str, data: bytes) -> None:
        if len(data) < 12 or not is_little_endian(data):
            self._bad()  # nothing a successor could use (and no stamp to order it by)
            return
        store = self.kept[topic]
        ns = read_stamp_ns(data)
        if store and ns < store[-1][0]:
            store.clear()  # time went back (a new run): the old run's messages are void
        store.append((ns, bytes(data)))

    def _on_request(self, msg: String) -> None:
        try:
            req = json.loads(str(msg.data)[:1000])
            node, rid = str(req["node"]), str(req["id"])
        except (ValueError, TypeError, KeyError, RecursionError):
            self._bad()  # not a request
            return
        if node == self.name or node not in HANDOVER:
            if node != self.name:
                self._bad()
            return
        if not self.kept.get(HANDOVER[node][0][0]):
            return  # none of its state kept (e.g. the graph's start): nothing to take over
        kept = [
            {"topic": topic, "stamp_ns": ns, "cdr": base64.b64encode(data).decode("ascii")}
            for topic, _ in HANDOVER[node]
            for ns, data in self.kept.get(topic, ())
        ]
        reply = {"id": rid, "node": node, "keeper": self.name, "messages": kept}
        self._pub.publish(String(data=json.dumps(reply)))
        self.answered += 1
        self.node.get_logger().info(
            f"{self.name}: handed {len(kept)} kept messages over to the new {node}"
        )


class TakeoverClient:
    """The successor's side: asks once at start-up (:meth:`request`), collects the replies
    addressed to it in :attr:`received` (topic → stamp [ns] → message) and who sent them."""

    def __init__(self, node: Any, name: str, on_reply: Callable[[], None] | None = None) -> None:
        from rclpy.serialization import deserialize_message

        self._on_new = on_reply
        self._deserialize = deserialize_message
        self.node, self.name = node, name
        self.id = os.urandom(8).hex()
        self.types = dict(HANDOVER[name])
        self.received: dict[str, dict[int, Any]] = {t: {} for t in self.types}
        self.keepers: set[str] = set()
        self.bad_replies = 0
        self._pub = node.create_publisher(String, REQUEST_TOPIC, LATCHED_QOS)
        node.create_subscription(String, REPLY_TOPIC, self._on_reply, REPLY_QOS)

    def request(self) -> None:
        self._pub.publish(String(data=json.dumps({"node": self.name, "id": self.id})))

    def _on_reply(self, msg: String) -> None:
        text = str(msg.data)
        if self.id not in text[:200] or len(text) > MAX_REPLY_CHARS:
            return  # for another successor (or an old request)
        try:
            r = json.loads(text)
            if r["id"] != self.id or r["node"] != self.name:
                return
            got = []
            for e in r["messages"]:
                topic, ns = str(e["topic"]), int(e["stamp_ns"])
                data = base64.b64decode(e["cdr"], validate=True)
                got.append((topic, ns, self._deserialize(data, self.types[topic])))
        except Exception:  # malformed JSON, base64 or CDR (rclpy raises its own errors too)
            self.bad_replies += 1
            c = self.node.counters
            c["bad_takeover_msgs"] = c.get("bad_takeover_msgs", 0) + 1
            return
        for topic, ns, m in got:  # all of one keeper's at once
            self.received[topic][ns] = m
        self.keepers.add(str(r.get("keeper", "?")))
        if self._on_new is not None:
            self._on_new()

    def messages(self, topic: str, lo: int, hi: int) -> list[tuple[int, Any]]:
        """Received messages of ``topic`` stamped in ``[lo, hi]``, oldest first."""
        got = [(ns, m) for ns, m in self.received[topic].items() if lo <= ns <= hi]
        return sorted(got, key=lambda e: e[0])

    def newest(self, lo: int, hi: int) -> int:
        """The newest stamp of a received message in ``[lo, hi]`` (``-1``: none)."""
        return max(
            (ns for store in self.received.values() for ns in store if lo <= ns <= hi),
            default=-1,
        )

    def any_since(self, lo: int) -> bool:
        """Whether any kept message of this node's state stamped ``>= lo`` came."""
        return any(ns >= lo for store in self.received.values() for ns in store)
