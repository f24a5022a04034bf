"""``nao-walk bench graph``: the whole walk graph in lockstep — speed, compute, chain latency.

Starts ``sim_bridge`` and the four walk nodes (:class:`walk_control.bringup.Graph`; separate
processes by default, ``--composed``: one process, one SingleThreadedExecutor), drives
``/cmd_vel`` = ``--speed`` forward for ``--seconds`` of simulated time and prints

- the real-time factor (sim time / wall time, measured from the first second of sim time on,
  so start-up does not count),
- per node the compute time per cycle (median, p99 over the last ``CycleTimer`` window; the
  ``compute_*_ms`` keys of ``/diagnostics``),
- the chain latency: sensors of tick k out → ``/joint_commands`` t_k back at the bridge
  (``latency_*_ms`` of ``/sim/diagnostics``, over the whole run),
- the CPU time per tick of the whole graph (all node processes, or the one composed process;
  from the first second on): unlike the wall-clock numbers it hardly depends on how loaded
  the shared machine is,
- with ``--sim``: the simulator alone right before (``nao-walk bench sim``), for reference,
- with ``--realtime`` (``config/overlays/realtime.yaml``: wall-clock 100 Hz, SCHED_FIFO ranks):
  the missed deadlines and the bridge's rate over ``--seconds`` from one second after the
  first command (``test/test_graph_realtime.py`` asserts on the same numbers).

Targets (issue 5, this 2-core machine): RTF >= 1, every node <= 0.5 ms median, chain latency
<= 2 ms p99. Printed, never asserted. For reference the simulator alone: ``nao-walk bench sim``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

WALK_NODES = ("pattern_generator", "zmp_controller", "swing_leg", "ik")


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="nao-walk bench graph", description=__doc__.split("\n")[0])
    p.add_argument("--seconds", type=float, default=20.0, help="simulated walking time [s]")
    p.add_argument("--speed", type=float, default=0.1, help="forward command [m/s]")
    p.add_argument("--composed", action="store_true", help="all nodes in one process")
    p.add_argument("--domain-id", type=int, default=None, help="ROS_DOMAIN_ID (default: env)")
    p.add_argument("--json", type=Path, default=None, help="also write the numbers here")
    p.add_argument("--stall-timeout", type=float, default=30.0, help="[s wall] give up")
    p.add_argument("--sim", action="store_true", help="also the simulator alone, before")
    p.add_argument(
        "--realtime",
        action="store_true",
        help="wall-clock 100 Hz (config/overlays/realtime.yaml): missed deadlines, rate",
    )
    return p


class _Driver:
    """``/cmd_vel`` on every new ``/clock`` (a :class:`LockstepDriver` hook); wall time of each
    tick; last diagnostics."""

    def __init__(self, context: Any, speed: float) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import Twist
        from rclpy.node import Node
        from std_msgs.msg import Header

        from walk_control.driver import LockstepDriver
        from walk_control.nodes.common import LATCHED_QOS, RELIABLE_QOS

        self.node = Node("bench_graph_driver", context=context)
        self.speed = speed
        self.pub = self.node.create_publisher(Twist, "/cmd_vel", RELIABLE_QOS)
        self.ticks: list[tuple[int, float]] = []  # (stamp ns, perf_counter) per new tick
        self.diag: dict[str, dict[str, str]] = {}
        self.fell = False
        self._twist = Twist

        def on_tick(ns: int) -> None:
            self.ticks.append((ns, time.perf_counter()))
            tw = self._twist()
            tw.linear.x = float(self.speed)
            self.pub.publish(tw)

        self.clock = LockstepDriver(self.node, on_tick=on_tick)

        self.sim_diags: list[tuple[float, dict[str, str]]] = []  # (sim time, values)
        self.on: float | None = None  # sim time of the first diagnostics with a command

        def on_diag(msg: DiagnosticArray) -> None:
            for st in msg.status:
                kv = {kv.key: kv.value for kv in st.values}
                self.diag[st.name] = kv
                if st.name == "sim_bridge":
                    t = _f(kv, "time")
                    self.sim_diags.append((t, kv))
                    if self.on is None and _f(kv, "cmd_messages") > 0:
                        self.on = t

        def on_fall(msg: Header) -> None:
            self.fell = True

        self.node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, RELIABLE_QOS)
        self.node.create_subscription(DiagnosticArray, "/sim/diagnostics", on_diag, RELIABLE_QOS)
        self.node.create_subscription(Header, "/sim/fall", on_fall, LATCHED_QOS)


def _rtf(ticks: list[tuple[int, float]], skip_s: float = 1.0) -> tuple[float, float, float]:
    """(RTF, sim seconds, wall seconds) from the first tick at or after ``skip_s``."""
    start = next((i for i, (ns, _) in enumerate(ticks) if ns >= skip_s * 1e9), None)
    if start is None or start >= len(ticks) - 1:
        return float("nan"), 0.0, 0.0
    (ns0, w0), (ns1, w1) = ticks[start], ticks[-1]
    sim, wall = (ns1 - ns0) * 1e-9, w1 - w0
    return (sim / wall if wall > 0 else float("nan")), sim, wall


def _cpu_s(pids: list[int]) -> float:
    """User + system CPU seconds of processes (Linux ``/proc``); NaN if unreadable."""
    tck = os.sysconf("SC_CLK_TCK")
    total = 0.0
    for pid in pids:
        try:
            fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            return float("nan")
        total += (int(fields[11]) + int(fields[12])) / tck  # utime, stime
    return total


def _f(kv: dict[str, str], key: str) -> float:
    try:
        return float(kv[key])
    except (KeyError, ValueError):
        return float("nan")


def run(
    seconds: float,
    speed: float,
    composed: bool,
    domain_id: int | None = None,
    stall_timeout: float = 30.0,
    realtime: bool = False,
) -> dict[str, Any]:
    """Run the graph once; returns the numbers (also printed by :func:`main`).

    ``realtime``: the shipped real-time overlay; ``seconds`` are counted from one second after
    the first command reached the bridge (start-up: every tick before counts as missed), and
    the result has ``realtime`` = missed deadlines, ticks, the bridge's rate."""
    from walk_control.bringup import REALTIME_PARAMS, Graph, default_domain_id
    from walk_control.driver import GraphObserver, drive

    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    domain = int(domain_id if domain_id is not None else default_domain_id())
    mode = "composed" if composed else "processes"
    t_start = time.perf_counter()
    files = [REALTIME_PARAMS] if realtime else []
    graph = Graph(mode=mode, domain_id=domain, spin="manual", params_files=files)
    with graph:
        observer = GraphObserver(graph)
        drv = _Driver(observer.context, speed)
        observer.add(drv.node)
        pids = [p.pid for p in graph._procs.values()] if not composed else []
        cpu0: tuple[int, float] | None = None
        end_ns = round(seconds * 1e9)

        def done() -> bool:
            now = drv.clock.now_ns
            if realtime:
                return drv.fell or (drv.on is not None and now >= (drv.on + 1.0 + seconds) * 1e9)
            return drv.fell or now >= end_ns

        def sample_cpu(_: float) -> None:
            nonlocal cpu0
            if cpu0 is None and drv.clock.now_ns >= 1e9:
                cpu0 = (drv.clock.now_ns, _cpu_s(pids) + time.process_time())

        try:
            drive(
                observer.spin,
                lambda: drv.clock.now_ns,
                done,
                stall_timeout=stall_timeout,
                every=sample_cpu,
            )
            cpu1 = (drv.clock.now_ns, _cpu_s(pids) + time.process_time())
            observer.spin_for(1.5)  # the last diagnostics
        finally:
            observer.close()
    rtf, sim_s, wall_s = _rtf(drv.ticks)
    cpu_ms = float("nan")
    if cpu0 is not None and cpu1[0] > cpu0[0]:
        cpu_ms = 1e3 * (cpu1[1] - cpu0[1]) / ((cpu1[0] - cpu0[0]) / 1e7)
    nodes = {}
    for name in WALK_NODES:
        kv = next((v for k, v in drv.diag.items() if k.split(":")[0].strip("/ ") == name), {})
        nodes[name] = {
            "median_ms": _f(kv, "compute_median_ms"),
            "p99_ms": _f(kv, "compute_p99_ms"),
            "n": int(_f(kv, "compute_n")) if "compute_n" in kv else 0,
        }
    sim_kv = drv.diag.get("sim_bridge", {})
    return {
        "mode": mode,
        "seconds": seconds,
        "speed": speed,
        "fell": drv.fell,
        "rtf": rtf,
        "rtf_sim_s": sim_s,
        "rtf_wall_s": wall_s,
        "total_wall_s": time.perf_counter() - t_start,
        "nodes": nodes,
        "latency_ms": {
            "median": _f(sim_kv, "latency_median_ms"),
            "p99": _f(sim_kv, "latency_p99_ms"),
            "n": int(_f(sim_kv, "latency_n")) if "latency_n" in sim_kv else 0,
        },
        "cpu_ms_per_tick": cpu_ms,
        "bridge_timeouts": int(_f(sim_kv, "timeouts")) if "timeouts" in sim_kv else -1,
        "load_avg": os.getloadavg(),
        "realtime": _realtime_numbers(drv) if realtime else None,
    }


def _realtime_numbers(drv: _Driver) -> dict[str, Any]:
    """Missed deadlines and the bridge's own rate from 1 s after the first command on."""
    if drv.on is None:
        return {"error": "no command reached the bridge"}
    base = next(((t, kv) for t, kv in drv.sim_diags if t >= drv.on + 1.0), None)
    if base is None:
        return {"error": "no diagnostics after the start-up"}
    (t0, b), (t1, last) = base, drv.sim_diags[-1]

    def since_tick0(kv: dict[str, str]) -> float:
        return _f(kv, "ticks") / _f(kv, "rate_hz")

    ticks = int(_f(last, "ticks") - _f(b, "ticks"))
    wall = since_tick0(last) - since_tick0(b)
    return {
        "from_s": t0,
        "to_s": t1,
        "ticks": ticks,
        "missed": int(_f(last, "overruns") - _f(b, "overruns")),
        "missed_whole_run": int(_f(last, "overruns")),
        "rate_hz": ticks / wall if wall > 0 else float("nan"),
        "lag_skips": int(_f(last, "lag_skips")),
    }


def print_result(r: dict[str, Any]) -> None:
    rt = r.get("realtime")
    print(
        f"graph ({r['mode']}, {'real time' if rt else 'lockstep'}): {r['seconds']:.0f} s at "
        f"{r['speed']} m/s, "
        f"fell={r['fell']}, load avg {r['load_avg'][0]:.2f}"
    )
    print(
        f"  real-time factor {r['rtf']:.2f}x ({r['rtf_sim_s']:.2f} s sim in {r['rtf_wall_s']:.2f}"
        f" s wall, after the first second; total incl. start-up {r['total_wall_s']:.1f} s)"
        "  target >= 1x"
    )
    print(
        f"  CPU per tick (all nodes, bridge and physics, driver): {r['cpu_ms_per_tick']:.2f} ms"
        " (10 ms = one core at 1x real time)"
    )
    print("  compute per cycle [ms]   median      p99        n   (target median <= 0.5)")
    for name, v in r["nodes"].items():
        print(f"    {name:<20} {v['median_ms']:8.3f} {v['p99_ms']:8.3f} {v['n']:8d}")
    lat = r["latency_ms"]
    print(
        f"  chain latency (sensors k -> command t_k at the bridge): median {lat['median']:.3f} ms,"
        f" p99 {lat['p99']:.3f} ms, n {lat['n']}  (target p99 <= 2 ms);"
        f" bridge timeouts {r['bridge_timeouts']}"
    )
    if rt:
        if "error" in rt:
            print(f"  real time: {rt['error']}")
            return
        pct = 100 * rt["missed"] / max(rt["ticks"], 1)
        print(
            f"  real time, {rt['from_s']:.1f}-{rt['to_s']:.1f} s sim: missed deadlines "
            f"{rt['missed']} of {rt['ticks']} ticks ({pct:.2f} %, target 0; whole run incl. "
            f"start-up {rt['missed_whole_run']}), rate "
            f"{rt['rate_hz']:.2f} Hz, lag skips {rt['lag_skips']}"
        )


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv if argv is not None else sys.argv[1:])
    if args.sim:
        from walk_control.tools.bench_sim import _world_rtf

        w = _world_rtf(5.0)
        print(
            f"simulator alone (now): {w['ms_per_tick']:.2f} ms/tick, real-time factor "
            f"{w['rtf']:.2f}x"
        )
    r = run(
        args.seconds,
        args.speed,
        args.composed,
        args.domain_id,
        args.stall_timeout,
        realtime=args.realtime,
    )
    print_result(r)
    if args.json is not None:
        args.json.write_text(json.dumps(r, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
