"""``LeanNode`` endpoints carry no QoS-event handlers, so it checks its endpoints against the
graph itself: an incompatible QoS or another type on a topic is reported by name."""

from __future__ import annotations

import os

import rclpy
from rclpy.context import Context
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from ros_helpers import spin_until
from std_msgs.msg import Header, String

from walk_control.nodes.lean import LeanNode, ros_type_name

RELIABLE = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
BEST_EFFORT = QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)


def test_type_name() -> None:
    assert ros_type_name(Header) == "std_msgs/msg/Header"


def test_incompatible_qos_and_type_reported_compatible_not(ros) -> None:
    executor, add = ros
    lean = add(LeanNode("lean_checked"))
    lean.create_subscription(Header, "/lean_test/reliable", lambda m: None, RELIABLE)
    lean.create_subscription(Header, "/lean_test/ok", lambda m: None, BEST_EFFORT)
    lean.create_publisher(Header, "/lean_test/typed", RELIABLE)
    peer = add(Node("lean_peer"))
    peer.create_publisher(Header, "/lean_test/reliable", BEST_EFFORT)  # cannot feed RELIABLE
    peer.create_publisher(Header, "/lean_test/ok", RELIABLE)  # reliable -> best effort: fine
    # another type on the same topic: DDS refuses it inside one participant, so another context
    ctx = Context()
    rclpy.init(context=ctx, domain_id=int(os.environ["ROS_DOMAIN_ID"]))
    other = Node("lean_other", context=ctx)
    other.create_subscription(String, "/lean_test/typed", lambda m: None, RELIABLE)

    def found() -> list[str]:
        return [p for p in lean.endpoint_problems() if "/lean_test/" in p]

    assert spin_until(executor, lambda: len(found()) >= 2, 5.0)
    problems = found()
    print("\n".join(problems))
    assert len(problems) == 2
    qos = next(p for p in problems if p.startswith("/lean_test/reliable"))
    assert "publisher of /lean_peer" in qos and "Best effort publisher" in qos
    typed = next(p for p in problems if p.startswith("/lean_test/typed"))
    assert "std_msgs/msg/String" in typed and "std_msgs/msg/Header" in typed
    lean._check_endpoints()  # the periodic check logs each problem once
    assert {p for p in problems} <= lean._endpoint_reported
    other.destroy_node()
    rclpy.try_shutdown(context=ctx)
