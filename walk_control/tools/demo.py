"""``nao-walk demo``: the headless simulated walk, driven by a scripted ``/cmd_vel`` profile.

Writes to ``--out`` (default ``out/demo``): ``report.json``, plots (top view as in Fig. 5.3,
ZMP/CoM per axis, foot x as in Fig. 6.3), a bag of the run and a GIF of the walking robot.
``--backend graph`` (default) starts the simulator bridge and the four walk nodes and talks to
them only through topics; ``--backend loop`` runs the same stages in one Python loop without
ROS (fast, for tuning).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from walk_control.tools.walk_report import (
    Segment,
    build_report,
    plot_walk,
    profile_function,
    write_report,
)

DEMO_PROFILE: tuple[Segment, ...] = (
    Segment("stand", 1.0, (0.0, 0.0, 0.0)),
    Segment("forward", 10.0, (0.1, 0.0, 0.0)),
    # the top forward speed the filter takes (cmd_limits fast_v_x, docs/speed.md)
    Segment("fast forward", 8.0, (0.32, 0.0, 0.0)),
    Segment("sideways", 8.0, (0.0, 0.05, 0.0)),
    Segment("turn", 10.0, (0.0, 0.0, 0.3)),
    Segment("diagonal", 8.0, (0.07, 0.035, 0.0)),
    # the speed-dependent gait's fast level at the envelope's backward limit (config/walk.yaml
    # cmd_limits, docs/speed.md)
    Segment("fast backward", 8.0, (-0.18, 0.0, 0.0)),
    Segment("stop", 4.0, (0.0, 0.0, 0.0)),
)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", type=Path, default=Path("out/demo"), help="output directory")
    p.add_argument("--backend", choices=("graph", "loop"), default="graph")
    p.add_argument(
        "--mode", choices=("processes", "composed"), default="processes", help="graph bring-up"
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--no-gif", action="store_true", help="skip the GIF (faster)")
    p.add_argument("--short", action="store_true", help="a 12 s profile (smoke test)")
    p.add_argument(
        "--controller",
        choices=("preview", "mpc"),
        default="preview",
        help="preview control + Fig. 5.5 step modification (3.2), or the MPC with footstep "
        "adaptation (3.1): zmp_controller's controller parameter",
    )


def _progress(k: int, n: int, t0: float, extra: str = "") -> None:
    el = time.perf_counter() - t0
    sim = k * 0.01
    sys.stdout.write(
        f"\r[demo] sim {sim:6.2f}/{n * 0.01:.0f} s  ({100 * k / max(n, 1):5.1f} %)  "
        f"wall {el:6.1f} s  rtf {sim / max(el, 1e-9):4.2f}  {extra}   "
    )
    sys.stdout.flush()


def run_loop_backend(args: argparse.Namespace, segments: tuple[Segment, ...]) -> int:
    from walk_control.walk_loop import run_walk

    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    duration = sum(s.duration for s in segments)
    n = round(duration / 0.01)
    t0 = time.perf_counter()

    def on_tick(k: int, obs: object) -> None:
        if k % 20 == 0:
            _progress(k, n, t0)

    log = run_walk(
        profile_function(segments),
        duration,
        seed=args.seed,
        on_tick=on_tick,
        controller=args.controller,
    )
    print()
    data = log.arrays()
    report = build_report(
        data,
        segments,
        fell=log.fell,
        fall_time=log.fall_time,
        max_acc=_max_acc(),
        **planner_timing(),
        node_compute_s={"loop_total": log.compute_s},
        latency_s=[],
        extra={
            "backend": "loop",
            "controller": args.controller,
            "seed": args.seed,
            "modifications": len(log.modifications),
            **({"mpc": log.controller_diagnostics} if args.controller == "mpc" else {}),
        },
    )
    write_report(report, out / "report.json")
    plot_walk(data, out)
    _print_summary(report, out)
    return 1 if report["fell"] else 0


def planner_timing() -> dict[str, float]:
    """How late a command takes effect: the commit horizon, the start weight shift, one step."""
    from walk_control.core.stages import load_walk_params

    p = load_walk_params().pattern
    return {
        "lag": p.commit_samples * p.dt,
        "start_lag": p.start_ds_duration,
        "step_time": p.t_ss + p.t_ds,
    }


def _max_acc() -> tuple[float, float, float]:
    from walk_control.core.stages import load_walk_params

    p = load_walk_params().pattern
    return (p.max_acc_x, p.max_acc_y, p.max_acc_yaw)


def _print_summary(report: dict, out: Path) -> None:
    print(
        f"[demo] fell: {report['fell']}  duration {report['duration_s']:.1f} s  "
        f"distance {report['distance_m']:.2f} m  max tilt {report['max_torso_tilt_deg']:.1f}°"
    )
    for s in report["segments"]:
        ach = s["achieved"]
        ach_s = "n/a" if ach is None else "[" + ", ".join(f"{v:+.3f}" for v in ach) + "]"
        print(f"[demo]   {s['name']:9s} commanded {s['commanded']} achieved {ach_s}")
    print(f"[demo] wrote {out}/report.json and plots")


def run(args: argparse.Namespace) -> int:
    segments = DEMO_PROFILE
    if args.short:
        segments = (
            Segment("stand", 1.0, (0.0, 0.0, 0.0)),
            Segment("forward", 8.0, (0.1, 0.0, 0.0)),
            Segment("stop", 3.0, (0.0, 0.0, 0.0)),
        )
    if args.backend == "loop":
        return run_loop_backend(args, segments)
    from walk_control.tools.demo_graph import run_graph_backend

    return run_graph_backend(args, segments)
