"""The real-time cycle: ``config/overlays/realtime.yaml`` (``nao-walk up --realtime``: bridge on
the wall clock at 100 Hz, pipelined behind the one-cycle DCM delay; ``SCHED_FIFO`` ranks per
process) with the four walk nodes as separate processes — or composed in one process, without
priorities — walking 0.1 m/s for 60 s.

Missed deadline (the bridge's ``overruns``): the bridge sent tick k+1 and applied its newest
command before the ``/joint_commands`` computed from tick k's sensors had arrived. Counted over
``GRAPH_REALTIME_SECONDS`` from one second after the first command reached the bridge (before
that the nodes are still discovering each other while the bridge already runs: every tick
counts as missed). Printed with the rate (the bridge's own wall clock) and the chain latency.
Asserted only what does not depend on the host: no fall, it walked, the rate is 100 Hz ± 1 %.
The missed deadlines are printed, not asserted: on a shared 2-core machine other jobs take
both cores for several ms at a time, and the count measures the machine as much as this code
(the quiet-machine figures are in docs/performance.md).

Late commands (docs/operations.md): ``GRAPH_REALTIME_FAULT=<fraction>`` injects the bridge's
seeded fault (``fault_delay_fraction``; ``GRAPH_REALTIME_FAULT_TICKS`` its ``fault_delay_ticks``,
default 1) and ``GRAPH_REALTIME_LATE_POLICY`` chooses the arm (``extrapolate``, the default, or
the naive ``hold``); the injected commands count as the bridge's missed deadlines and are
printed apart from the others (with the policy's counters).

A late chain (docs/operations.md, Start-up in real time): ``GRAPH_REALTIME_LATE_IK=<s>``
starts the ``ik`` that many wall seconds after the rest (processes layout only; the driver
commands from its first ``/clock``), ``GRAPH_REALTIME_START_READY=<ticks>`` overrides the
overlay's ``start_ready_ticks`` (``0``: the arm without the start gate).

Opt-in (``GRAPH_REALTIME=1``): whether a wall-clock 100 Hz cycle holds depends on the machine's
load, not only on this code; a timing test that is red for everyone whenever the machine is
busy hides real failures. Set ``GRAPH_REALTIME_SECONDS`` to shorten or lengthen the walk
(default 60).
"""

from __future__ import annotations

import math
import os
import time
from pathlib import Path

import pytest

WALK_SECONDS = float(os.environ.get("GRAPH_REALTIME_SECONDS", "60"))
WARMUP_S = 1.0
SPEED = 0.1
FAULT = float(os.environ.get("GRAPH_REALTIME_FAULT", "0") or 0)
FAULT_TICKS = int(os.environ.get("GRAPH_REALTIME_FAULT_TICKS", "1") or 1)
LATE_POLICY = os.environ.get("GRAPH_REALTIME_LATE_POLICY", "extrapolate")
LATE_IK = float(os.environ.get("GRAPH_REALTIME_LATE_IK", "0") or 0)
START_READY = os.environ.get("GRAPH_REALTIME_START_READY", "")


@pytest.mark.slow
@pytest.mark.skipif(
    os.environ.get("GRAPH_REALTIME") != "1",
    reason="opt-in: GRAPH_REALTIME=1 (needs a machine that is not overloaded, ~2.5 min)",
)
@pytest.mark.parametrize("layout", ["processes", "walk_composed"])
def test_realtime_walk_60s(tmp_path: Path, layout: str) -> None:
    """``processes``: five processes. ``walk_composed``: the four walk nodes in one process
    (one executor, as in a component container), the bridge — the robot — in its own."""
    import contextlib

    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import Twist
    from nav_msgs.msg import Odometry
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rosgraph_msgs.msg import Clock
    from std_msgs.msg import Header

    from walk_control.bringup import REALTIME_PARAMS, Graph, default_nodes
    from walk_control.nodes.common import LATCHED_QOS, LOCKSTEP_QOS, RELIABLE_QOS

    if LATE_IK and layout != "processes":
        pytest.skip("GRAPH_REALTIME_LATE_IK: the processes layout only")
    domain = int(os.environ.get("ROS_DOMAIN_ID", "53"))
    # the bridge last: it starts stepping as soon as someone listens
    specs = default_nodes()
    specs = [s for s in specs if s.name != "sim_bridge"] + [
        s for s in specs if s.name == "sim_bridge"
    ]
    state: dict = {"clock": [], "diag": [], "fell": False, "x": [], "last_ns": -1, "on": None}

    # the shipped overlay (``nao-walk up --realtime``): the bridge on the wall clock, the
    # pattern generator not waiting for a late modification, SCHED_FIFO ranks (processes only)
    rt_yaml = REALTIME_PARAMS
    walk = [s for s in specs if s.name != "sim_bridge"]
    bridge_only = [s for s in specs if s.name == "sim_bridge"]
    fault = {
        "sim_bridge": {
            "late_policy": LATE_POLICY,
            "fault_delay_fraction": FAULT,
            "fault_delay_ticks": FAULT_TICKS,
        }
    }
    if START_READY:
        fault["pattern_generator"] = {"start_ready_ticks": int(START_READY)}
    late = [s for s in specs if LATE_IK and s.name == "ik"]
    specs = [s for s in specs if s not in late]
    stack = contextlib.ExitStack()
    if layout == "walk_composed":
        stack.enter_context(
            Graph(
                walk,
                mode="composed",
                domain_id=domain,
                params_files=[rt_yaml],
                spin="thread",
                params={k: v for k, v in fault.items() if k != "sim_bridge"},
            )
        )
        specs = bridge_only
    graph = Graph(
        specs,
        mode="processes",
        domain_id=domain,
        params_files=[rt_yaml],
        out_dir=tmp_path,
        params=fault,
    )
    ctx = rclpy.Context()
    with stack, graph:
        rclpy.init(context=ctx, domain_id=domain)
        node = Node("realtime_driver", context=ctx)
        pub = node.create_publisher(Twist, "/cmd_vel", RELIABLE_QOS)

        def on_clock(msg: Clock) -> None:
            ns = msg.clock.sec * 1_000_000_000 + msg.clock.nanosec
            if ns == state["last_ns"]:
                return
            state["last_ns"] = ns
            state["clock"].append((ns, time.monotonic()))
            tw = Twist()
            tw.linear.x = SPEED
            pub.publish(tw)

        def on_diag(msg: DiagnosticArray) -> None:
            for st in msg.status:
                if st.name == "sim_bridge":
                    kv = {v.key: v.value for v in st.values}
                    t = float(kv.get("time", "nan"))
                    state["diag"].append((t, kv))
                    if state["on"] is None and int(kv.get("cmd_messages", 0)) > 0:
                        state["on"] = t  # commands arrive: the chain is up (within 1 s)

        def on_fall(msg: Header) -> None:
            state["fell"] = True

        def on_truth(msg: Odometry) -> None:
            state["x"].append(msg.pose.pose.position.x)

        node.create_subscription(Clock, "/clock", on_clock, LOCKSTEP_QOS)
        node.create_subscription(DiagnosticArray, "/sim/diagnostics", on_diag, RELIABLE_QOS)
        node.create_subscription(Header, "/sim/fall", on_fall, LATCHED_QOS)
        node.create_subscription(Odometry, "/sim/ground_truth/odom", on_truth, LOCKSTEP_QOS)
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(node)
        try:
            if late:  # the rest runs (and the driver commands) while the ik is not there
                t_late = time.monotonic() + LATE_IK
                while time.monotonic() < t_late:
                    ex.spin_once(timeout_sec=0.05)
                    graph.check()
                stack.enter_context(
                    Graph(
                        late,
                        mode="processes",
                        domain_id=domain,
                        params_files=[rt_yaml],
                        out_dir=tmp_path / "late",
                    )
                )
            deadline = time.monotonic() + WALK_SECONDS + 40.0 + (30.0 if late else 0.0)
            while not state["fell"] and (
                state["on"] is None
                or state["last_ns"] < round((state["on"] + WARMUP_S + WALK_SECONDS) * 1e9)
            ):
                ex.spin_once(timeout_sec=0.05)
                graph.check()
                assert time.monotonic() < deadline, "the real-time graph did not advance"
            t_end = time.monotonic() + 1.5  # the next diagnostics
            while time.monotonic() < t_end:
                ex.spin_once(timeout_sec=0.05)
        finally:
            ex.shutdown()
            node.destroy_node()
            rclpy.try_shutdown(context=ctx)

    diag = state["diag"]
    assert diag, "no /sim/diagnostics received"
    assert state["on"] is not None, "no /joint_commands reached the bridge"
    t_base, base = next(((t, kv) for t, kv in diag if t >= state["on"] + WARMUP_S), diag[-1])
    t_last, last = diag[-1]
    ticks = int(last["ticks"]) - int(base["ticks"])
    if ticks <= 0:  # it fell (or ended) before the measured window began
        print(
            f"real time, {layout}: commands from {state['on']:.1f} s on; fell={state['fell']} "
            f"at {state['last_ns'] * 1e-9:.2f} s, before the measured window; late ik "
            f"{LATE_IK} s, start_ready_ticks {START_READY or 'overlay'}; load avg "
            f"{os.getloadavg()[0]:.2f}"
        )
        assert not state["fell"]
        pytest.fail("no diagnostics after the warm-up")
    missed = int(last["overruns"]) - int(base["overruns"])
    injected = int(last.get("injected_late", 0)) - int(base.get("injected_late", 0))

    # the bridge's own wall clock: rate_hz = ticks / wall seconds since tick 0
    def since_tick0(kv: dict) -> float:
        return int(kv["ticks"]) / float(kv["rate_hz"])

    wall = since_tick0(last) - since_tick0(base)
    rate = ticks / wall
    late = missed - injected
    walked = state["x"][-1] - state["x"][0] if state["x"] else math.nan
    print(
        f"real time, {layout}: commands from {state['on']:.1f} s on; measured from "
        f"{t_base:.1f} to {t_last:.1f} s sim in {wall:.1f} s wall: rate {rate:.2f} Hz; missed "
        f"deadlines {late} of {ticks} ticks ({100 * late / ticks:.2f} %"
        f" + {injected} injected; whole run {last['overruns']}, "
        f"lag skips {last.get('lag_skips')}); chain latency median {last['latency_median_ms']} ms,"
        f" p99 {last['latency_p99_ms']} ms, n {last['latency_n']}; walked {walked:.2f} m; "
        f"fell={state['fell']}; load avg {os.getloadavg()[0]:.2f}; late policy {LATE_POLICY}, "
        f"injected late {injected} (fraction {FAULT}, {FAULT_TICKS} ticks), "
        f"late ik {LATE_IK} s, start_ready_ticks {START_READY or 'overlay'}, extrapolated "
        f"{last.get('late_extrapolated')}, held {last.get('late_held')}"
    )
    assert not state["fell"]
    assert abs(rate - 100.0) <= 1.0
    assert walked > 0.5 * SPEED * WALK_SECONDS  # it walked (START and stops take time)
