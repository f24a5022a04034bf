"""A fall and ``/sim/reset`` in the running graph (lockstep, every node its own process, as
``ros2 run`` starts them): a push topples the walking robot, the walk nodes stop the walk
(the bridge's epoch says ``fallen``), ``/sim/reset`` re-spawns the robot, every node restarts
and the robot walks again on command — without restarting any process.

What an operator does after a fall; docs/operations.md (Falls) describes the behaviour.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import pytest

from walk_control.driver import DT_NS, CommandFeed, GraphObserver, drive, profile_commands
from walk_control.tools.walk_report import Segment

pytestmark = pytest.mark.slow

WALK = (Segment("stand", 1.0, (0.0, 0.0, 0.0)), Segment("fwd", 30.0, (0.1, 0.0, 0.0)))
PUSH_AT_NS = 2_500_000_000  # [ns sim] mid-walk of the first run
PUSH_NS = 6.0  # [N·s] backwards: far beyond what the walk catches (~2 N·s)
WALK_AGAIN_S = 6.0  # [s sim] of the second run that must walk without a fall


def _domain(offset: int) -> int:
    base = int(os.environ.get("ROS_DOMAIN_ID", "120"))
    return (base + offset) % 200 + 1


class FallResetDriver:
    """Feeds the stamped walk profile per run (a new feed from stamp 0 once the bridge
    announces a new run), pushes once in the first run, resets once after the fall, and
    records the epochs, the ground truth per run and the walk nodes' diagnostics."""

    def __init__(self, context: Any) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import TwistStamped, WrenchStamped
        from nav_msgs.msg import Odometry
        from rclpy.node import Node
        from rclpy.parameter import Parameter
        from rosgraph_msgs.msg import Clock
        from std_msgs.msg import Header, String

        from walk_control.nodes.common import LATCHED_QOS, LOCKSTEP_QOS, RELIABLE_QOS
        from walk_control.nodes.lean import ClockGuard
        from walk_control.nodes.wire.epoch import epoch_from_msg
        from walk_control.nodes.wire.stamps import stamp_to_ns

        self.node = Node(
            "fall_reset_driver",
            parameter_overrides=[Parameter("use_sim_time", value=True)],
            context=context,
        )
        ClockGuard(self.node)
        self._string, self._wrench = String, WrenchStamped
        self._cmd = self.node.create_publisher(TwistStamped, "/cmd_vel", RELIABLE_QOS)
        self._push = self.node.create_publisher(WrenchStamped, "/sim/push", RELIABLE_QOS)
        self._reset = self.node.create_publisher(String, "/sim/reset", RELIABLE_QOS)
        self.epochs: list[Any] = []  # SimEpoch, in arrival order
        self.runs: list[int] = []  # epoch ids of the walking runs, in order
        self.truth: dict[int, dict[int, tuple[float, float]]] = {}  # run -> stamp -> (x, y)
        self.diag: dict[str, dict[str, str]] = {}
        self.fall_ns: list[int] = []  # /sim/fall stamps
        self.now_ns = -1  # newest /clock (any run)
        self.pushed = self.reset_sent = False
        self._feed: CommandFeed | None = None
        sub = self.node.create_subscription

        def on_epoch(msg: Any) -> None:
            e = epoch_from_msg(msg)
            self.epochs.append(e)
            if not e.fallen and (not self.runs or self.runs[-1] != e.epoch):
                self.runs.append(e.epoch)  # a new run: its commands from stamp 0
                self._feed = CommandFeed(
                    profile_commands(WALK, endless=True), lambda _s, tw: self._cmd.publish(tw)
                )
                self._feed.send_until(0)  # the new run waits for its first commands

        def on_clock(msg: Any) -> None:
            self.now_ns = msg.clock.sec * 1_000_000_000 + msg.clock.nanosec
            if self._feed is not None:
                self._feed.send_until(self.now_ns)
            if len(self.runs) == 1 and not self.pushed and self.now_ns >= PUSH_AT_NS:
                w = self._wrench()
                w.wrench.force.x = -PUSH_NS
                self._push.publish(w)
                self.pushed = True

        def on_truth(msg: Any) -> None:
            if self.runs and not self.fallen:
                p = msg.pose.pose.position
                self.truth.setdefault(self.runs[-1], {})[stamp_to_ns(msg.header.stamp)] = (
                    p.x,
                    p.y,
                )

        def on_diag(msg: Any) -> None:
            for st in msg.status:
                self.diag[st.name.split(":")[0].strip().lstrip("/")] = {
                    kv.key: kv.value for kv in st.values
                }

        sub(Header, "/sim/epoch", on_epoch, LATCHED_QOS)
        sub(Header, "/sim/fall", lambda m: self.fall_ns.append(stamp_to_ns(m.stamp)), LATCHED_QOS)
        sub(Clock, "/clock", on_clock, LOCKSTEP_QOS)
        sub(Odometry, "/sim/ground_truth/odom", on_truth, LOCKSTEP_QOS)
        sub(DiagnosticArray, "/diagnostics", on_diag, RELIABLE_QOS)

    @property
    def fallen(self) -> bool:
        return bool(self.epochs) and self.epochs[-1].fallen

    def reset(self) -> None:
        self._feed = None  # the fallen run gets no more commands
        self._reset.publish(self._string(data='{"seed": 2}'))
        self.reset_sent = True

    def counter(self, node: str, key: str) -> float:
        return float(self.diag.get(node, {}).get(key, "nan"))


def test_walks_again_after_a_fall_and_reset(tmp_path: Path) -> None:
    from walk_control.bringup import Graph

    params = {"pattern_generator": {"cmd_vel_stamped": True, "wait_for_commands": True}}
    graph = Graph(
        mode="processes", domain_id=_domain(7), out_dir=tmp_path, params=params, spin="manual"
    )
    with graph:
        observer = GraphObserver(graph)
        d = FallResetDriver(observer.context)
        observer.add(d.node)
        walking_nodes = ("pattern_generator", "zmp_controller", "swing_leg", "ik")
        try:
            # run 1: walk, push, fall; the nodes stop the walk
            drive(observer.spin, lambda: d.now_ns, lambda: d.fallen, stall_timeout=60.0)
            drive(
                observer.spin,
                lambda: d.now_ns,
                lambda: (
                    d.now_ns >= PUSH_AT_NS + 2_000_000_000
                    and all(d.counter(n, "falls") == 1 for n in walking_nodes)
                ),
                stall_timeout=60.0,
            )
            after_fall = {n: dict(d.diag[n]) for n in walking_nodes}
            # run 2: reset, stand, walk
            d.reset()
            end_ns = round((1.0 + WALK_AGAIN_S) * 1e9)
            drive(
                observer.spin,
                lambda: d.now_ns,
                lambda: len(d.runs) == 2 and (d.fallen or d.now_ns >= end_ns),
                stall_timeout=60.0,
            )
            observer.spin_for(1.5)  # the last diagnostics
        finally:
            observer.close()
    run1, run2 = d.runs
    print(f"runs {d.runs}, falls stamped {[t * 1e-9 for t in d.fall_ns]} s, epochs {d.epochs}")
    for n in walking_nodes:
        keys = ("falls", "restarts", "fallen_ticks", "cmd_dropped_on_restart")
        print(
            f"  {n}: after fall {[after_fall[n].get(k) for k in keys]}, "
            f"end {[d.diag[n].get(k) for k in keys]}"
        )
    assert d.pushed and len(d.fall_ns) == 1 and PUSH_AT_NS < d.fall_ns[0] < PUSH_AT_NS + 2e9
    assert after_fall["ik"].get("fallen_ticks") is not None
    assert float(after_fall["ik"]["fallen_ticks"]) > 50  # it sent the pose, not the IK
    assert not d.fallen, "fell again after the reset"
    truth = d.truth[run2]
    stamps = sorted(truth)
    assert stamps[-1] >= end_ns - 2 * DT_NS  # run 2 went on to its end
    x0 = truth[min(stamps, key=lambda s: abs(s - 1_000_000_000))][0]
    dx = truth[stamps[-1]][0] - x0
    print(f"run 2 walked {dx:.3f} m in {WALK_AGAIN_S:.0f} s (commanded 0.1 m/s)")
    assert dx > 0.7 * 0.1 * WALK_AGAIN_S
    for n in walking_nodes:
        assert d.counter(n, "falls") == 1 and d.counter(n, "restarts") >= 1, (n, d.diag[n])
    # the old run's commands still queued at the reset (sent ahead) do not leak into the new
    assert d.counter("pattern_generator", "cmd_dropped_on_restart") >= 1
    ik_log = (tmp_path / "ik.log").read_text(errors="replace")
    assert ik_log.count("not reachable") < 10, "ik kept solving for the fallen robot"
    assert run2 != run1
