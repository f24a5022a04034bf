"""``nao-walk bench loop``: per-tick compute of the four stages in the ROS-free loop.

Runs :func:`walk_control.walk_loop.run_walk` (the same stage objects as the node graph, one
call each per 10 ms tick, the simulated Nao in lockstep) for ``--seconds`` at ``--speed`` and
prints the compute time per tick (median, p99, max) of the whole walk and of each stage
(pattern generator, ZMP/IP controller with observer, swing leg with step modification and
orientation control, IK) — the simulator's step is not counted. ``--repeat`` runs it again
(the spread of the medians shows the machine's noise); ``--cpu`` times the stages in CPU
time (``time.process_time``), less noisy than the wall clock on a shared machine. Target (issue
16): the whole walk ≤ 0.5 ms median per tick. Printed, never asserted.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

STAGES = ("pattern_generator", "zmp_controller", "swing_leg", "ik")


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="nao-walk bench loop", description=__doc__.split("\n")[0])
    p.add_argument("--seconds", type=float, default=10.0, help="simulated walking time [s]")
    p.add_argument("--speed", type=float, default=0.1, help="forward command [m/s]")
    p.add_argument("--repeat", type=int, default=1, help="runs (each printed)")
    p.add_argument("--skip", type=float, default=1.0, help="[s] start-up not counted")
    p.add_argument("--json", type=Path, default=None, help="also write the numbers here")
    p.add_argument(
        "--cpu",
        action="store_true",
        help="CPU time (time.process_time) instead of wall time: less noisy under load",
    )
    return p


def _stats_ms(values: np.ndarray) -> dict[str, float]:
    ms = 1e3 * np.asarray(values, dtype=float)
    if ms.size == 0:
        return {"median_ms": float("nan"), "p99_ms": float("nan"), "max_ms": float("nan")}
    return {
        "median_ms": float(np.median(ms)),
        "p99_ms": float(np.percentile(ms, 99)),
        "max_ms": float(ms.max()),
    }


def run(seconds: float, speed: float, skip: float = 1.0, cpu: bool = False) -> dict[str, Any]:
    """One walk; the per-tick figures from ``skip`` seconds on (``cpu``: CPU time)."""
    import time

    from walk_control.walk_loop import run_walk

    timer = time.process_time if cpu else time.perf_counter
    log = run_walk(lambda t: (speed, 0.0, 0.0), seconds, timer=timer)
    first = min(round(skip / 0.01), max(len(log.compute_s) - 1, 0))
    stages = np.asarray(log.stage_s, dtype=float).reshape(-1, len(STAGES))[first:]
    return {
        "seconds": seconds,
        "speed": speed,
        "clock": "cpu" if cpu else "wall",
        "ticks": len(log.compute_s) - first,
        "fell": log.fell,
        "total": _stats_ms(np.asarray(log.compute_s)[first:]),
        "stages": {name: _stats_ms(stages[:, i]) for i, name in enumerate(STAGES)},
    }


def print_result(r: dict[str, Any]) -> None:
    print(
        f"loop (ROS-free): {r['seconds']:.0f} s at {r['speed']} m/s, {r['ticks']} ticks, "
        f"fell={r['fell']}, {r.get('clock', 'wall')} time"
    )
    print("  compute per tick [ms]    median      p99      max   (target: all <= 0.5 median)")
    for name, v in (("all four stages", r["total"]), *r["stages"].items()):
        print(f"    {name:<20} {v['median_ms']:8.3f} {v['p99_ms']:8.3f} {v['max_ms']:8.3f}")


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv if argv is not None else sys.argv[1:])
    results = []
    for _ in range(max(args.repeat, 1)):
        r = run(args.seconds, args.speed, args.skip, args.cpu)
        print_result(r)
        results.append(r)
    if len(results) > 1:
        med = [r["total"]["median_ms"] for r in results]
        print(f"  median per tick over {len(med)} runs: {min(med):.3f}-{max(med):.3f} ms")
    if args.json is not None:
        args.json.write_text(json.dumps(results, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
