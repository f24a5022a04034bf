"""Benchmark: the linear MPC (Sec. 3.1, 6.2) per 10 ms cycle while walking, our QP backend beside
qpOASES and the other dense solvers, on the same QPs in the same run.

A 60 s walk at 0.1 m/s with pushes (the LIPM is the plant: ``walk_control.mpc_loop``), one QP
(and its fallback, when needed) per cycle. Every cycle's QPs are also handed to the comparison
backends (interleaved per cycle, so that they see the same load of this shared machine); their
solutions are not used. Printed per backend: QP solve time (median, p99, max) over all cycles,
the cycles at support changes (±2 samples of a touchdown) and after pushes (10 cycles), and
the per-cycle MPC time (the stage's whole step: references, support schedule, QP assembly,
solve, fallback, stage bookkeeping) — for a comparison backend, our cycle time with our solve
replaced by its solve. Also the CPU time of the cycles (this thread only), which excludes time
lost to other processes. Targets (issue): p99 ≤ 5 ms, max ≤ 10 ms per cycle. Printed, never
asserted.
"""

from __future__ import annotations

import argparse
import json
import time
from typing import Any

import numpy as np

from walk_control.core.mpc import load_mpc_params
from walk_control.core.mpc_qp import available_solvers, make_solver

#: Pushes of the benchmark walk: time [s] → CoM velocity change [m/s] (J = 5.4 kg · Δv); the
#: first is the dissertation's 2 N·s class (6.5), all are recovered by stepping.
DIRECTIONS = ((-0.3, 0.0), (0.0, 0.12), (0.25, 0.0), (0.0, -0.12), (-0.2, 0.08), (0.2, -0.08))


def pushes(duration: float, period: float = 5.0) -> dict[float, tuple[float, float]]:
    """One push every ``period`` s from 5 s on, at a phase that drifts by 70 ms per push."""
    out = {}
    i = 0
    while 5.0 + i * (period + 0.07) < duration - 1.0:
        out[round(5.0 + i * (period + 0.07), 2)] = DIRECTIONS[i % len(DIRECTIONS)]
        i += 1
    return out


def _stats(a: np.ndarray) -> dict[str, float]:
    a = np.asarray(a, dtype=float) * 1e3
    if a.size == 0:
        return {"median_ms": float("nan"), "p99_ms": float("nan"), "max_ms": float("nan")}
    return {
        "median_ms": float(np.median(a)),
        "p99_ms": float(np.percentile(a, 99)),
        "max_ms": float(a.max()),
    }


def _fmt(s: dict[str, float]) -> str:
    return f"median {s['median_ms']:6.2f}  p99 {s['p99_ms']:6.2f}  max {s['max_ms']:7.2f} ms"


def run_once(args: argparse.Namespace) -> dict[str, Any]:
    from walk_control.mpc_loop import run_mpc_model_walk

    overrides: dict[str, Any] = {"solver": args.solver}
    if args.N is not None:
        overrides["horizon_samples"] = args.N
    if args.warm_start is not None:
        overrides["warm_start"] = args.warm_start == "on"
    params = load_mpc_params(overrides=overrides)
    available = set(available_solvers())
    compare = [c for c in args.compare.split(",") if c and c != args.solver and c in available]
    missing = [c for c in args.compare.split(",") if c and c not in available]
    if missing:
        print(f"bench mpc: not installed, skipped: {missing}")
    shadow = {name: make_solver(name, params.feasibility_tol) for name in compare}
    push = pushes(args.duration)
    t0 = time.perf_counter()
    log = run_mpc_model_walk(
        lambda t: (args.vx, 0.0, 0.0), args.duration, push, params, shadow=shadow
    )
    wall = time.perf_counter() - t0
    a = log.arrays()
    n = len(a["t"])
    change = np.zeros(n, dtype=bool)
    for i in np.flatnonzero(a["support_change"]):
        change[max(i - 2, 0) : i + 3] = True
    after_push = np.zeros(n, dtype=bool)
    for i in np.flatnonzero(a["push"]):
        after_push[i : i + 10] = True
    cycle, solve = a["cycle_s"], a["solve_s"]
    assembly = cycle - solve
    cycle_cpu, solve_cpu = a["cycle_cpu_s"], a["solve_cpu_s"]
    assembly_cpu = cycle_cpu - solve_cpu
    result: dict[str, Any] = {
        "benchmark": "MPC per cycle, 0.1 m/s walk with pushes, LIPM plant",
        "warm_start": params.warm_start,
        "N": params.horizon_samples,
        "M": params.footsteps,
        "variables": 2 * (params.horizon_samples + params.footsteps),
        "duration_s": float(a["t"][-1] + params.dt),
        "cycles": n,
        "pushes": len(push),
        "fell": log.fell,
        "modifications": len(log.modifications),
        "diagnostics": log.diagnostics,
        "wall_s": wall,
        "target": "p99 <= 5 ms, max <= 10 ms per cycle",
        "solvers": {},
    }
    its = a["iterations"]
    result["solvers"][args.solver] = {
        "role": "in the loop",
        "solve": _stats(solve),
        "solve_at_support_changes": _stats(solve[change]),
        "solve_after_pushes": _stats(solve[after_push]),
        "cycle": _stats(cycle),
        "cycle_at_support_changes": _stats(cycle[change]),
        "cycle_after_pushes": _stats(cycle[after_push]),
        "solve_cpu": _stats(solve_cpu),
        "cycle_cpu": _stats(cycle_cpu),
        "iterations_median": float(np.median(its)) if its.min() >= 0 else None,
        "iterations_max": int(its.max()) if its.min() >= 0 else None,
        "not_optimal": int(sum(s != "optimal" for s in log.status)),
    }
    for name in compare:
        sh = np.asarray(log.shadow_s[name])
        sh_cpu = np.asarray(log.shadow_cpu_s[name])
        result["solvers"][name] = {
            "role": "same QPs, solution unused",
            "solve": _stats(sh),
            "solve_at_support_changes": _stats(sh[change]),
            "solve_after_pushes": _stats(sh[after_push]),
            "cycle": _stats(assembly + sh),
            "cycle_at_support_changes": _stats((assembly + sh)[change]),
            "cycle_after_pushes": _stats((assembly + sh)[after_push]),
            "solve_cpu": _stats(sh_cpu),
            "solver_internal": _stats(np.asarray(log.shadow_internal_s[name])),
            "cycle_cpu": _stats(assembly_cpu + sh_cpu),
            "not_optimal": int(sum(s != "optimal" for s in log.shadow_status[name])),
        }
    return result


def _print(r: dict[str, Any]) -> None:
    print(
        f"MPC, N = {r['N']}, M = {r['M']} ({r['variables']} variables), {r['cycles']} cycles "
        f"({r['duration_s']:.0f} s at 100 Hz), {r['pushes']} pushes, fell: {r['fell']}, "
        f"footstep modifications: {r['modifications']}, warm start: {r['warm_start']}, "
        f"fallbacks: soft "
        f"{r['diagnostics']['soft']}, shifted {r['diagnostics']['shifted']}"
    )
    for name, s in r["solvers"].items():
        print(f"  {name:12s} ({s['role']}), {s['not_optimal']} QPs not optimal")
        print(f"    QP solve        all       {_fmt(s['solve'])}")
        print(f"                    support   {_fmt(s['solve_at_support_changes'])}")
        print(f"                    pushes    {_fmt(s['solve_after_pushes'])}")
        print(f"    cycle (whole)   all       {_fmt(s['cycle'])}")
        print(f"                    support   {_fmt(s['cycle_at_support_changes'])}")
        print(f"                    pushes    {_fmt(s['cycle_after_pushes'])}")
        print(f"    CPU time        QP solve  {_fmt(s['solve_cpu'])}")
        print(f"                    cycle     {_fmt(s['cycle_cpu'])}")
        own = s.get("solver_internal")
        if own is not None and np.isfinite(own["median_ms"]):
            print(f"    solver's own    (reported) {_fmt(own)}")
        if s.get("iterations_median") is not None:
            print(
                f"    active-set iterations: median {s['iterations_median']:.0f}, "
                f"max {s['iterations_max']}"
            )
    print(f"  target: {r['target']}; wall time of the run {r['wall_s']:.1f} s")


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="nao-walk bench mpc", description=__doc__)
    parser.add_argument("--duration", type=float, default=60.0, help="[s] walk length")
    parser.add_argument("--vx", type=float, default=0.1, help="[m/s] commanded speed")
    parser.add_argument("--N", type=int, default=None, help="horizon (default: config)")
    parser.add_argument(
        "--solver", default=None, help="backend in the loop (default: config/mpc.yaml)"
    )
    parser.add_argument(
        "--compare",
        default="qpoases,daqp",
        help=f"comma-separated backends on the same QPs (available: {available_solvers()})",
    )
    parser.add_argument(
        "--warm-start", choices=("on", "off"), default=None, help="default: config/mpc.yaml"
    )
    parser.add_argument("--repeat", type=int, default=1, help="runs (spread over runs)")
    parser.add_argument(
        "--blas-threads", type=int, default=1, help="BLAS threads (a real-time loop uses one)"
    )
    parser.add_argument("--json", action="store_true", help="print JSON lines only")
    args = parser.parse_args(argv)
    if args.solver is None:
        args.solver = load_mpc_params().solver
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # optional: numbers then depend on OpenBLAS's own threading
        threadpool_limits = None
    runs = []
    for i in range(max(args.repeat, 1)):
        if threadpool_limits is not None:
            with threadpool_limits(limits=args.blas_threads):
                r = run_once(args)
        else:
            r = run_once(args)
        r["blas_threads"] = args.blas_threads if threadpool_limits is not None else None
        runs.append(r)
        if args.json:
            print(json.dumps(r))
        else:
            if args.repeat > 1:
                print(f"-- run {i + 1}/{args.repeat}")
            _print(r)
    if args.repeat > 1 and not args.json:
        print("-- spread over runs (min .. max)")
        for name in runs[0]["solvers"]:
            for key in ("solve", "cycle", "cycle_cpu"):
                vals = {
                    q: [r["solvers"][name][key][q] for r in runs]
                    for q in runs[0]["solvers"][name][key]
                }
                txt = "  ".join(f"{q[:-3]} {min(v):.2f}..{max(v):.2f}" for q, v in vals.items())
                print(f"  {name:12s} {key:6s} {txt} ms")
    return 0
