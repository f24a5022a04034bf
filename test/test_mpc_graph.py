"""The MPC (3.1) in the node graph: ``zmp_controller`` with ``controller: mpc`` walks in
lockstep through the process layout exactly as the ROS-free loop does, and a QP made
infeasible on purpose takes the fallback while the robot gets finite commands."""

from __future__ import annotations

import math

import numpy as np
import pytest
from rclpy.node import Node
from rclpy.parameter import Parameter
from ros_helpers import spin_until
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from walk_control.nodes.common import LOCKSTEP_QOS, RELIABLE_QOS
from walk_control.nodes.wire.stamps import stamp_to_ns
from walk_control.tools.walk_report import Segment, profile_function

TICK_NS = 10_000_000


@pytest.mark.slow
def test_mpc_graph_walks_as_the_loop(tmp_path) -> None:
    """Five processes, lockstep, ``controller: mpc``: 4 s at 0.1 m/s without a fall, and the
    model CoM of every tick equals ``run_walk(controller="mpc")``'s bit for bit."""
    from walk_control.tools.demo_graph import run_profile_on_graph
    from walk_control.walk_loop import run_walk

    segs = (Segment("stand", 0.5, (0.0, 0.0, 0.0)), Segment("forward", 4.0, (0.1, 0.0, 0.0)))
    run = run_profile_on_graph(
        segs,
        tmp_path / "run",
        bag=False,
        params={"zmp_controller": {"controller": "mpc"}},
        progress=False,
    )
    log = run_walk(profile_function(segs), 4.5, controller="mpc")
    graph = {round(t * 100): c for t, c in zip(run.data["t"], run.data["com_model"], strict=True)}
    loop = log.arrays()["com_model"]
    common = [k for k in range(len(loop)) if k in graph]
    diff = max(float(np.abs(graph[k] - loop[k]).max()) for k in common)
    fwd = next(s for s in run.report["segments"] if s["name"] == "forward")
    print(
        f"graph fell {run.report['fell']}, forward {fwd['achieved']}, {len(common)} ticks, "
        f"max |graph - loop| {diff}"
    )
    assert not run.report["fell"] and not log.fell
    assert len(common) >= 400 and diff == 0.0
    assert fwd["achieved"][0] == pytest.approx(0.1, rel=0.15)


class _Tampering:
    """Makes every hard QP of ticks ``ticks`` infeasible (lo > hi in one ZMP row)."""

    def __init__(self, inner, ticks: range, controller) -> None:
        self.inner, self.ticks, self.controller = inner, ticks, controller
        self.name = inner.name
        self.tampered = 0

    def solve(self, problem, warm=None):
        from walk_control.core.mpc_qp import LdpProblem

        hard = problem.n == 2 * self.controller.N + 2 * self.controller.M
        if hard and self.controller.sample in self.ticks:
            lo = problem.lo.copy()
            lo[3] = problem.hi[3] + 0.01
            problem = LdpProblem(problem.f, problem.A, lo, problem.hi, problem.lb, problem.ub)
            self.tampered += 1
        return self.inner.solve(problem, warm)


def test_infeasible_qp_in_the_graph_takes_the_fallback(ros) -> None:
    """Composed graph, MPC, the hard QPs of ticks 120..139 infeasible on purpose: the soft
    fallback is counted in the node's diagnostics with its cause, and every joint command
    stays finite and within the limits (the bridge counts nothing non-finite or clamped)."""
    from geometry_msgs.msg import Twist

    from sim_bridge.node import SimBridgeNode
    from sim_bridge.world import NaoWorld
    from walk_control.nodes.ik import IkNode
    from walk_control.nodes.pattern_generator import PatternGeneratorNode
    from walk_control.nodes.swing_leg import SwingLegNode
    from walk_control.nodes.zmp_controller import ZmpControllerNode

    class Driver(Node):
        def __init__(self) -> None:
            super().__init__("test_mpc_driver")
            self.pub = self.create_publisher(Twist, "/cmd_vel", RELIABLE_QOS)
            self.create_subscription(Clock, "/clock", self._on_clock, LOCKSTEP_QOS)
            self.create_subscription(JointState, "/joint_commands", self._on_cmd, LOCKSTEP_QOS)
            self.commands: dict[int, list[float]] = {}

        def _on_clock(self, msg: Clock) -> None:
            tw = Twist()
            tw.linear.x = 0.1
            self.pub.publish(tw)

        def _on_cmd(self, msg: JointState) -> None:
            self.commands[stamp_to_ns(msg.header.stamp)] = list(msg.position)

    executor, add = ros
    drv = add(Driver())
    zmp = ZmpControllerNode(parameter_overrides=[Parameter("controller", value="mpc")])
    ctrl = zmp.stage.controller
    ctrl.solver = tamper = _Tampering(ctrl.solver, range(120, 140), ctrl)
    for node in (PatternGeneratorNode(), zmp, SwingLegNode(), IkNode()):
        add(node)
    bridge = add(SimBridgeNode(NaoWorld))
    assert spin_until(executor, lambda: len(drv.commands) >= 200, 180.0)
    d = zmp.diagnostics()
    counts = bridge.counters()
    values = np.array(list(drv.commands.values()))
    print(
        f"tampered {tamper.tampered}; mpc diagnostics",
        {k: v for k, v in d.items() if k.startswith("mpc_")},
    )
    print("bridge", counts)
    assert tamper.tampered == 20
    assert d["mpc_soft"] >= 20 and "infeasible" in d["mpc_last_cause"]
    assert np.all(np.isfinite(values))
    assert counts["cmd_non_finite"] == 0 and counts["cmd_clamped"] == 0
    assert all(math.isfinite(v) for v in zmp.last_output.state_next.ravel())
