"""Late or missing joint commands (sim_bridge.late): the policy's targets against the
extrapolation formula, the injected fault's determinism, and the bridge in lockstep with the
fault (kinematic mock world: the joints of tick k+1 are the targets stepped at tick k)."""

from __future__ import annotations

import time
from typing import Any

import pytest
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

from sim_bridge.late import DelayInjector, LateCommandPolicy
from sim_bridge.mock_world import MockWorld
from sim_bridge.node import BridgeParams, SimBridgeNode
from walk_control.core.params import ParameterError
from walk_control.nodes.common import LOCKSTEP_QOS
from walk_control.nodes.wire.stamps import stamp_to_ns

TICK_NS = 10_000_000


def test_policy_extrapolates_linearly_for_at_most_n_ticks_then_holds() -> None:
    p = LateCommandPolicy("extrapolate", 3)
    assert p.target(0) is None  # nothing known: hold
    p.known(4, {"A": 0.10, "B": -0.2})
    assert p.target(5) is None  # one point: no trajectory yet
    p.known(5, {"A": 0.12, "B": -0.2, "C": 1.0})
    for m in (1, 2, 3):  # q = q1 + m (q1 - q0); C has no earlier point: not extrapolated
        q = p.target(5 + m)
        assert q == pytest.approx({"A": 0.12 + 0.02 * m, "B": -0.2})
    assert p.target(9) is None and p.extrapolated == 3 and p.held == 3
    p.known(3, {"A": 9.0})  # older than the newest: ignored
    p.known(8, {"A": 0.20, "B": float("nan")})  # a gap of 3 ticks: the slope per tick
    assert p.target(9) == pytest.approx({"A": 0.20 + (0.20 - 0.12) / 3})
    hold = LateCommandPolicy("hold", 3)
    hold.known(1, {"A": 0.0})
    hold.known(2, {"A": 1.0})
    assert hold.target(3) is None
    with pytest.raises(ValueError):
        LateCommandPolicy("guess", 3)


def test_injector_is_a_function_of_seed_and_tick() -> None:
    a, b, c = (DelayInjector(0.05, 1, s) for s in (7, 7, 8))
    late_a = [k for k in range(20_000) if a.release_tick(k) is not None]
    assert late_a == [k for k in range(20_000) if b.release_tick(k) is not None]
    assert late_a != [k for k in range(20_000) if c.release_tick(k) is not None]
    print(f"fraction late {len(late_a) / 20_000:.4f}")
    assert 0.045 < len(late_a) / 20_000 < 0.055
    assert all(a.release_tick(k) == k + 1 for k in late_a)
    burst = DelayInjector(0.01, 5, 3)  # a start at s delays s .. s+4, released at s+5
    starts = [k for k in range(5000) if burst.starts(k)]
    s = next(k for k in starts if not any(0 < k - j < 10 for j in starts))
    assert [burst.release_tick(k) for k in range(s - 1, s + 6)] == [None] + [s + 5] * 5 + [None]
    assert not DelayInjector(0.0, 1, 0).starts(5)


@pytest.mark.parametrize(
    "bad",
    [
        {"late_policy": "guess"},
        {"late_extrapolate_ticks": -1},
        {"fault_delay_fraction": 1.5},
        {"fault_delay_ticks": 0},
        {"fault_seed": -1},
    ],
)
def test_bridge_params_refuse_bad_late_settings(bad: dict[str, Any]) -> None:
    with pytest.raises(ParameterError):
        BridgeParams(**bad)


class Ramp(Node):
    """Answers tick k of /joint_states with HeadYaw = 0.001 (k + 1), stamped t_k; keeps the
    measured HeadYaw per tick."""

    def __init__(self) -> None:
        super().__init__("ramp_commander")
        self.pub = self.create_publisher(JointState, "/joint_commands", LOCKSTEP_QOS)
        self.create_subscription(JointState, "/joint_states", self._cb, LOCKSTEP_QOS)
        self.seen: dict[int, float] = {}

    @staticmethod
    def yaw(k: int) -> float:
        return 0.001 * (k + 1)

    def _cb(self, msg: JointState) -> None:
        k = stamp_to_ns(msg.header.stamp) // TICK_NS
        self.seen[k] = msg.position[list(msg.name).index("HeadYaw")]
        self.pub.publish(JointState(header=msg.header, name=["HeadYaw"], position=[self.yaw(k)]))


def _run(ros: Any, policy: str, ticks: int) -> tuple[SimBridgeNode, Ramp]:
    executor, add = ros
    over = {"late_policy": policy, "fault_delay_fraction": 0.05, "fault_seed": 11}
    bridge = add(
        SimBridgeNode(
            MockWorld,
            node_name=f"bridge_{policy}",
            parameter_overrides=[Parameter(k, value=v) for k, v in over.items()],
        )
    )
    ramp = add(Ramp())
    t0 = time.monotonic()
    while bridge.obs.tick < ticks and time.monotonic() - t0 < 60.0:
        executor.spin_once(timeout_sec=0.05)
    t0 = time.monotonic()
    while ticks not in ramp.seen and time.monotonic() - t0 < 5.0:
        executor.spin_once(timeout_sec=0.05)
    executor.remove_node(bridge)
    executor.remove_node(ramp)
    bridge.destroy_node()
    ramp.destroy_node()
    return bridge, ramp


def test_bridge_lockstep_late_commands_extrapolated_or_held(ros) -> None:
    """5 % of the commands injected late (seeded): with ``extrapolate`` the joints of every
    tick k+1 follow the ramp's command of tick k (a linear trajectory is extrapolated
    exactly); with ``hold`` the joints of k+1 keep the command of k-1 at each injected tick.
    Both step without a timeout (the lockstep does not stall), and the late ticks are those
    the seed chose."""
    n = 400
    inj = DelayInjector(0.05, 1, 11)
    late = {k for k in range(2, n) if inj.release_tick(k) is not None}
    for policy in ("extrapolate", "hold"):
        bridge, ramp = _run(ros, policy, n)
        c = bridge.counts
        print(policy, {k: c[k] for k in ("ticks", "timeouts", "injected_late", "late_commands")})
        assert c["timeouts"] == 0 and bridge.obs.tick >= n
        stepped = {k for k in range(bridge.obs.tick) if inj.release_tick(k) is not None}
        assert c["injected_late"] == c["late_commands"] == len(stepped) >= 10
        for k in range(2, n - 1):
            want = ramp.yaw(k)
            if policy == "hold" and k in late:
                want = ramp.yaw(k - 1)
            assert ramp.seen[k + 1] == pytest.approx(want, abs=1e-12), (policy, k, k in late)
        if policy == "extrapolate":
            assert c["late_extrapolated"] >= len(late) and c["late_held"] <= 2
        else:
            assert c["late_held"] >= len(late) and c["late_extrapolated"] == 0


def test_bridge_realtime_injected_late_commands(ros) -> None:
    """Real time (kinematic mock world, not pipelined): an injected command is held back past
    its deadline, the step counts as a missed deadline and takes the late policy's targets.
    At an injected tick k the joints of k+1 are, with ``hold``, always an older command of the
    ramp (never tick k's); with ``extrapolate`` tick k's value (the ramp continued from the two
    newest commands, exact for a ramp) unless more than ``late_extrapolate_ticks`` passed
    without any command (the machine's load: then an older one, held)."""
    executor, add = ros
    inj = DelayInjector(0.05, 1, 5)
    exact: dict[str, int] = {}
    for policy in ("extrapolate", "hold"):
        over = {"mode": "realtime", "late_policy": policy, "fault_delay_fraction": 0.05}
        over["fault_seed"] = 5
        bridge = add(
            SimBridgeNode(
                MockWorld,
                node_name=f"rt_bridge_{policy}",
                parameter_overrides=[Parameter(k, value=v) for k, v in over.items()],
            )
        )
        ramp = add(Ramp())
        t0 = time.monotonic()
        while bridge.obs.tick < 600 and time.monotonic() - t0 < 30.0:
            executor.spin_once(timeout_sec=0.005)
        c = dict(bridge.counts)
        executor.remove_node(bridge)
        executor.remove_node(ramp)
        bridge.destroy_node()
        ramp.destroy_node()
        late = [
            k for k in range(10, 590) if inj.release_tick(k) is not None and k + 1 in ramp.seen
        ]
        got = {k: ramp.seen[k + 1] for k in late}
        exact[policy] = sum(abs(got[k] - ramp.yaw(k)) <= 1e-12 for k in late)
        older = sum(got[k] < ramp.yaw(k) - 1e-12 for k in late)
        print(policy, {k: c[k] for k in ("ticks", "overruns", "injected_late")}, exact, older)
        assert len(late) >= 15 and c["injected_late"] >= 1 and c["overruns"] >= 1
        assert exact[policy] + older == len(late)  # never ahead of the ramp, never NaN
    assert exact["hold"] == 0 and exact["extrapolate"] >= 1
