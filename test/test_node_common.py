"""Node infrastructure: dataclass parameters, QoS, sim time, rate-limited logs, run_node, sync."""

from __future__ import annotations

import math
import os
import re
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass, field

import pytest

from walk_control.core.params import ParameterError, require_positive
from walk_control.nodes.sync import StampSynchronizer
from walk_control.nodes.wire.stamps import stamp_to_ns

# -- stamp synchronizer (pure Python) --------------------------------------------------------


def _sync(**kw):
    fired: list[tuple[int, dict]] = []
    s = StampSynchronizer(
        ["sensors", "ref"], lambda st, m: fired.append((st, m)), optional=["cmd"], **kw
    )
    return s, fired


def test_sync_fires_when_all_required_present() -> None:
    """The callback runs once per stamp, when the last required topic of that stamp arrives."""
    s, fired = _sync()
    assert not s.add(10, "sensors", "s10")
    assert not s.add(10, "cmd", "c10")
    assert s.add(10, "ref", "r10")
    assert not s.add(20, "ref", "r20")
    assert s.add(20, "sensors", "s20")
    print(fired, s.counters)
    assert fired == [
        (10, {"sensors": "s10", "cmd": "c10", "ref": "r10"}),
        (20, {"ref": "r20", "sensors": "s20"}),
    ]
    assert s.counters.fired == 2 and s.last_fired == 20 and not s.pending


def test_sync_drops_stale_and_late() -> None:
    """A newer complete stamp drops older incomplete ones; messages for old stamps are late."""
    s, fired = _sync()
    s.add(10, "sensors", "s10")  # ref for 10 never comes
    s.add(20, "sensors", "s20")
    s.add(30, "sensors", "s30")
    s.add(20, "ref", "r20")  # completes 20: 10 is stale, 30 stays pending
    print(fired, s.counters, dict(s.pending))
    assert [st for st, _ in fired] == [20]
    assert s.counters.dropped_stale == 1 and list(s.pending) == [30]
    s.add(10, "ref", "r10")  # late
    s.add(20, "ref", "r20bis")  # late too (already fired)
    assert s.counters.dropped_late == 2 and len(fired) == 1
    s.add(30, "ref", "r30")
    assert [st for st, _ in fired] == [20, 30]


def test_sync_duplicates_overflow_unknown() -> None:
    """Same (stamp, topic) twice keeps the newer; pending is bounded; unknown topics counted."""
    s, fired = _sync(max_pending=3)
    s.add(1, "sensors", "a")
    s.add(1, "sensors", "b")
    for st in (2, 3, 4):
        s.add(st, "sensors", st)
    s.add(5, "nope", None)
    print(s.counters, dict(s.pending))
    assert s.counters.duplicates == 1
    assert s.counters.dropped_overflow == 1 and list(s.pending) == [2, 3, 4]
    assert s.counters.unknown_topic == 1
    s.add(1, "ref", "r1")  # stamp 1 was dropped: it restarts as pending, not fired
    assert not fired


def test_sync_refire_last_stamp() -> None:
    """With refire, a re-published message of the last fired stamp runs the callback again."""
    s, fired = _sync(refire=True)
    s.add(7, "sensors", "s")
    s.add(7, "ref", "r")
    s.add(7, "sensors", "s-again")
    s.add(6, "sensors", "old")
    print(fired, s.counters)
    assert fired[-1] == (7, {"sensors": "s-again", "ref": "r"})
    assert s.counters.refired == 1 and s.counters.dropped_late == 1


def test_sync_is_deterministic_under_interleaving() -> None:
    """Any arrival order of a tick's messages gives the same sequence of fired stamps."""
    import random

    rng = random.Random(3)
    results = []
    for _ in range(5):
        msgs = [(k * 10, t, f"{t}{k}") for k in range(20) for t in ("sensors", "ref")]
        # shuffle within each tick only (lockstep: tick k+1 starts after tick k's output)
        ticks = [msgs[i : i + 2] for i in range(0, len(msgs), 2)]
        for tk in ticks:
            rng.shuffle(tk)
        s, fired = _sync()
        for tk in ticks:
            for m in tk:
                s.add(*m)
        results.append([st for st, _ in fired])
    print(results[0])
    assert all(r == list(range(0, 200, 10)) for r in results)


def test_stamp_to_ns() -> None:
    """builtin_interfaces/Time → integer nanoseconds."""
    from builtin_interfaces.msg import Time

    assert stamp_to_ns(Time(sec=3, nanosec=10_000_000)) == 3_010_000_000


def test_sync_rejects_bad_config() -> None:
    """No required topics, overlaps and a bad bound are refused at construction."""
    for kw in ({"required": []}, {"required": ["a"], "optional": ["a"]}):
        with pytest.raises(ValueError):
            StampSynchronizer(callback=lambda *_: None, **kw)
    with pytest.raises(ValueError, match="max_pending"):
        StampSynchronizer(["a"], lambda *_: None, max_pending=0)


# -- ROS parameters from a dataclass ---------------------------------------------------------


@dataclass(frozen=True)
class DemoParams:
    """Test dataclass: one field per kind of descriptor."""

    x: float = field(default=1.0, metadata={"doc": "a positive gain [1]"})
    limit: float = field(default=0.5, metadata={"range": (0.0, 2.0), "doc": "a limit [m]"})
    count: int = field(default=3, metadata={"range": (1, 10)})
    dt: float = field(default=0.01, metadata={"read_only": True, "doc": "period [s]"})
    weights: tuple[float, ...] = (1.0, 2.0)
    names: tuple[str, ...] = ("a", "b")
    enabled: bool = True

    def __post_init__(self) -> None:
        require_positive("x", self.x)
        require_positive("dt", self.dt)
        if len(self.weights) != len(self.names):
            raise ParameterError("weights and names must have the same length")


@dataclass(frozen=True)
class PlainParams:
    """No metadata at all."""

    a: float = 2.0
    b: int = 1


@pytest.fixture(scope="module")
def ros_context() -> Iterator[object]:
    import rclpy
    from rclpy.context import Context

    ctx = Context()
    rclpy.init(context=ctx, domain_id=int(os.environ["ROS_DOMAIN_ID"]))
    yield ctx
    rclpy.try_shutdown(context=ctx)


def _node(ctx, name: str, **kw):
    from rclpy.node import Node

    return Node(name, context=ctx, **kw)


def test_declare_from_dataclass_and_descriptors(ros_context) -> None:
    """Fields become typed parameters with doc, ranges and read-only from the metadata."""
    from rcl_interfaces.msg import ParameterType

    from walk_control.nodes.common import declare_dataclass_parameters

    node = _node(ros_context, "params_demo")
    try:
        b = declare_dataclass_parameters(node, DemoParams, defaults={"x": 2, "count": 4})
        print(b.value)
        assert b.value == DemoParams(x=2.0, count=4)
        assert set(b.names) == {"x", "limit", "count", "dt", "weights", "names", "enabled"}
        d = {n: node.describe_parameter(n) for n in b.names}
        assert d["x"].type == ParameterType.PARAMETER_DOUBLE and "gain" in d["x"].description
        assert d["limit"].floating_point_range[0].to_value == 2.0
        assert d["count"].integer_range[0].from_value == 1
        assert d["count"].type == ParameterType.PARAMETER_INTEGER
        assert d["dt"].read_only and not d["x"].read_only
        assert d["weights"].type == ParameterType.PARAMETER_DOUBLE_ARRAY
        assert d["names"].type == ParameterType.PARAMETER_STRING_ARRAY
        assert d["enabled"].type == ParameterType.PARAMETER_BOOL
        plain = declare_dataclass_parameters(node, PlainParams, prefix="plain.")
        assert plain.value == PlainParams() and node.get_parameter("plain.b").value == 1
    finally:
        node.destroy_node()


def test_set_parameters_refused_with_reason_and_accepted(ros_context) -> None:
    """A bad value is refused with a reason naming it; a good one reaches the callback."""
    from rclpy.exceptions import ParameterNotDeclaredException
    from rclpy.parameter import Parameter

    from walk_control.nodes.common import declare_dataclass_parameters

    seen: list[DemoParams] = []
    node = _node(ros_context, "params_set")
    try:
        b = declare_dataclass_parameters(node, DemoParams, on_change=seen.append)
        bad = [
            Parameter("x", value=-1.0),  # dataclass validation
            Parameter("x", value=math.nan),  # NaN must fail
            Parameter("limit", value=5.0),  # descriptor range (ROS)
            Parameter("count", value=0),  # integer range (ROS)
            Parameter("dt", value=0.02),  # read-only
        ]
        for p in bad:
            (res,) = node.set_parameters([p])
            print(p.name, p.value, "->", res.successful, res.reason)
            assert not res.successful and re.search(rf"\b{p.name}\b", res.reason)
        (res,) = node.set_parameters([Parameter("x", value="fast")])  # wrong type (ROS check)
        print("x fast ->", res.reason)
        assert not res.successful and "Wrong parameter type" in res.reason
        # cross-field rule: refused as a whole, values unchanged
        (res,) = node.set_parameters([Parameter("weights", value=[1.0, 2.0, 3.0])])
        print("weights ->", res.reason)
        assert not res.successful and "same length" in res.reason
        assert b.value == DemoParams() and seen == [] and b.refusals == 3
        assert node.get_parameter("x").value == 1.0
        (res,) = node.set_parameters([Parameter("x", value=3.5)])
        assert res.successful
        res = node.set_parameters_atomically(
            [Parameter("weights", value=[1.0, 2.0, 3.0]), Parameter("names", value=["a"] * 3)]
        )
        assert res.successful, res.reason
        print(seen)
        assert [s.x for s in seen] == [3.5, 3.5]
        assert seen[-1].weights == (1.0, 2.0, 3.0) and seen[-1].names == ("a", "a", "a")
        assert b.value is seen[-1] and b.changes == 2
        with pytest.raises(ParameterNotDeclaredException):  # undeclared: not ours
            node.set_parameters([Parameter("other", value=1.0)])
        assert b.changes == 2
    finally:
        node.destroy_node()


def test_params_file_override_and_startup_validation(ros_context, tmp_path) -> None:
    """A --params-file value wins over the default; an invalid one fails start-up loudly."""
    from walk_control.nodes.common import declare_dataclass_parameters

    good = tmp_path / "good.yaml"
    good.write_text("params_file:\n  ros__parameters:\n    x: 4.0\n    names: [p, q]\n")
    node = _node(ros_context, "params_file", cli_args=["--ros-args", "--params-file", str(good)])
    try:
        b = declare_dataclass_parameters(node, DemoParams, defaults={"x": 9.0})
        print(b.value)
        assert b.value.x == 4.0 and b.value.names == ("p", "q")
    finally:
        node.destroy_node()
    bad = tmp_path / "bad.yaml"
    bad.write_text("params_file:\n  ros__parameters:\n    x: -4.0\n")
    node = _node(ros_context, "params_file", cli_args=["--ros-args", "--params-file", str(bad)])
    try:
        with pytest.raises(ParameterError, match="x must be"):
            declare_dataclass_parameters(node, DemoParams)
    finally:
        node.destroy_node()
    wrong = tmp_path / "wrong.yaml"
    wrong.write_text("params_file:\n  ros__parameters:\n    x: 4\n")  # int for a float
    node = _node(ros_context, "params_file", cli_args=["--ros-args", "--params-file", str(wrong)])
    try:
        with pytest.raises(ParameterError, match="decimal point") as err:
            declare_dataclass_parameters(node, DemoParams)
        print(err.value)
    finally:
        node.destroy_node()


def test_config_defaults_with_real_core_dataclass(ros_context) -> None:
    """Shipped config sections feed a real core dataclass: /** (dt, N) plus the node's own."""
    from walk_control.core.preview_control import ControllerParams
    from walk_control.nodes.common import config_defaults, declare_dataclass_parameters

    defaults = config_defaults("zmp_controller", ["controller.yaml"])
    node = _node(ros_context, "zmp_defaults")
    try:
        b = declare_dataclass_parameters(node, ControllerParams, defaults=defaults)
        print(b.value)
        assert b.value.dt == defaults["dt"] and b.value.q_e == defaults["q_e"]
        assert b.value.preview_samples == defaults["preview_samples"]
    finally:
        node.destroy_node()


def test_default_use_sim_time(ros_context) -> None:
    """Sim time unless the command line chose; the QoS profiles are what the README says."""
    from rclpy.qos import DurabilityPolicy, ReliabilityPolicy

    from walk_control.nodes import common

    n1 = _node(ros_context, "sim_default")
    n2 = _node(ros_context, "sim_off", cli_args=["--ros-args", "-p", "use_sim_time:=false"])
    try:
        assert common.default_use_sim_time(n1) is True
        assert common.default_use_sim_time(n2) is False
    finally:
        n1.destroy_node()
        n2.destroy_node()
    assert common.LATCHED_QOS.durability == DurabilityPolicy.TRANSIENT_LOCAL
    assert common.LATCHED_QOS.depth == 1
    assert common.LOCKSTEP_QOS.reliability == ReliabilityPolicy.RELIABLE
    assert common.LOCKSTEP_QOS.depth == 10
    assert common.SENSOR_QOS.reliability == ReliabilityPolicy.BEST_EFFORT


# -- rate-limited logger --------------------------------------------------------------------


class _Rec:
    def __init__(self) -> None:
        self.lines: list[tuple[str, str]] = []

    def warning(self, t: str) -> None:
        self.lines.append(("warning", t))

    def info(self, t: str) -> None:
        self.lines.append(("info", t))

    def error(self, t: str) -> None:
        self.lines.append(("error", t))


def test_rate_limited_logger() -> None:
    """One message per key per period; counts every call; reports what it suppressed."""
    from walk_control.nodes.common import RateLimitedLogger

    now = [0.0]
    rec = _Rec()
    log = RateLimitedLogger(rec, period=1.0, clock=lambda: now[0])
    for i in range(25):  # 10 Hz for 2.5 s
        now[0] = i * 0.1
        log.warning("stale", "sensors stale")
        if i % 5 == 0:
            log.error("other", "other thing")
    print(rec.lines, log.counts)
    stale = [t for lvl, t in rec.lines if lvl == "warning"]
    assert len(stale) == 3  # at calls 0, 10, 20 (t = 0, 1.0, 2.0)
    assert "11 in total, 9 suppressed" in stale[1] and "21 in total" in stale[2]
    assert log.counts == {"stale": 25, "other": 5}
    assert sum(lvl == "error" for lvl, _ in rec.lines) == 3


# -- run_node: signals -----------------------------------------------------------------------


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_run_node_clean_shutdown_on_signal(sig: signal.Signals, tmp_path) -> None:
    """A node under run_node exits 0 on SIGINT/SIGTERM without a traceback."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "toy_graph", "talker"],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env=dict(os.environ),
    )
    ready = ""
    t0 = time.monotonic()
    while "ready" not in ready and time.monotonic() - t0 < 20:
        line = proc.stdout.readline()
        if not line:
            break
        ready += line
    assert "ready" in ready, ready
    proc.send_signal(sig)
    try:
        out, _ = proc.communicate(timeout=10)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, _ = proc.communicate()
    print(sig.name, proc.returncode, repr((ready + out)[-400:]))
    assert proc.returncode == 0
    assert "Traceback" not in out
    # destroy_node ran with a valid context: its final log line made it, rosout was fine
    assert "talker: sent" in out and "Failed to publish" not in out


def test_start_gate_opens_after_a_run_of_command_stamps() -> None:
    """StartGate (the pattern generator's start_ready_ticks): open after ``ready`` ticks of
    /joint_commands stamps in a row; a gap of more than ``max_gap`` ticks or a stamp going
    back (a new run) starts the count again; open stays open until reset; 0: open at once."""
    from walk_control.nodes.sync import StartGate

    dt = 10_000_000
    assert StartGate(0, dt).open
    gate = StartGate(5, dt, max_gap=2)
    assert not any(gate.observe(k * dt) for k in (0, 1, 2))  # 3 ticks
    assert not gate.observe(6 * dt)  # a gap of 4 ticks: counting again from tick 6
    assert not any(gate.observe(k * dt) for k in (7, 8, 9))
    assert not gate.observe(2 * dt)  # back in time: a new run from tick 2
    assert not any(gate.observe(k * dt) for k in (3, 5))  # a gap of 2 is still the run
    assert gate.observe(6 * dt) and gate.opened_at == 6 * dt  # ticks 2..6
    assert gate.observe(100 * dt)  # stays open
    gate.reset()
    assert not gate.open and gate.opened_at is None
    gate.open_at(7 * dt)  # a node that took a running walk over
    assert gate.open and gate.opened_at == 7 * dt and gate.observe(0)
    with pytest.raises(ValueError):
        StartGate(-1, dt)
