"""``nao-walk experiment NAME``: the Chapter 6 experiments (6.3-6.5) with both arms.

NAME: model-error, obstacle, push, push-grid, pendulum, or all; ``speed`` (not in ``all``):
the largest command sustained per direction (:mod:`walk_control.experiments.speed`).
Runs go to a process pool (``--jobs``) or a Ray cluster (``--executor ray [--address ADDR]``)
on the ROS-free loop; one run per experiment is repeated through the node graph
(``--no-graph-check`` to skip).
Output in ``--out/NAME/``: ``runs.jsonl`` (resumable), ``report.json``, ``table.md``, plots.
Any parameter of any node: ``--set NODE.PARAM=VALUE`` (as in the ROS parameter files).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import shutil
import sys
import time
from pathlib import Path
from typing import Any

from walk_control.core.params import ParameterError

ALL = ("model-error", "obstacle", "push", "push-grid", "pendulum")
#: ``all`` runs model-error for the dissertation's 60 s (Table 6.2: "> 60 s") instead of 300 s:
#: 40 runs x 300 s alone would take ~45 min on 2 cores if the sensor arms never fall
ALL_MODEL_ERROR_DURATION = 60.0


def _vec3(text: str) -> tuple[float, float, float]:
    parts = [p for p in text.replace(",", " ").split() if p]
    if len(parts) != 3:
        raise argparse.ArgumentTypeError(f"expected three numbers 'X,Y,Z', got {text!r}")
    try:
        return (float(parts[0]), float(parts[1]), float(parts[2]))
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"not numbers: {text!r}") from exc


def _name_list(text: str, known: Any) -> tuple[str, ...]:
    """A comma-separated list of names out of ``known`` (duplicates dropped, order kept)."""
    names = tuple(dict.fromkeys(n.strip() for n in text.split(",") if n.strip()))
    bad = [n for n in names if n not in known]
    if not names or bad:
        raise argparse.ArgumentTypeError(
            f"expected a comma-separated list of {', '.join(known)}, got {text!r}"
        )
    return names


def _controllers(text: str) -> tuple[str, ...]:
    from walk_control.core.controllers import CONTROLLERS

    return _name_list(text, CONTROLLERS)


def _speed_directions(text: str) -> tuple[str, ...]:
    from walk_control.experiments.speed import DIRECTIONS

    return _name_list(text, DIRECTIONS)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("name", choices=(*ALL, "speed", "all"), help="which experiment")
    p.add_argument("--out", type=Path, default=Path("out/experiments"), help="output root")
    p.add_argument("--quick", action="store_true", help="a few short runs per arm (CI)")
    p.add_argument("--runs", type=int, help="runs per arm (push-grid: push times per cycle)")
    p.add_argument("--duration", type=float, help="[s] length of every run")
    p.add_argument("--speed", type=float, help="[m/s] forward speed (walking arms)")
    p.add_argument("--seed", type=int, default=0, help="seed of the first run")
    p.add_argument(
        "--controllers",
        type=_controllers,
        metavar="preview,mpc",
        help="run every arm once per controller (zmp_controller.controller; the MPC's "
        "'without' arm: footstep adaptation off); default: preview",
    )
    g = p.add_argument_group("push")
    g.add_argument("--impulse", type=float, help="[N·s] (pendulum: skip the search)")
    g.add_argument("--push-direction", type=_vec3, help="world direction 'X,Y,Z'")
    g.add_argument("--push-time", type=float, help="[s] centre of the push times")
    g.add_argument("--push-point", type=_vec3, help="torso-frame point 'X,Y,Z' [m]")
    g.add_argument("--after", type=float, help="[s] observed after the last push time")
    g.add_argument("--directions", type=int, help="push-grid: number of directions")
    g.add_argument("--max-impulse", type=float, help="[N·s] upper bound of the searches")
    g.add_argument("--resolution", type=float, help="[N·s] resolution of the searches")
    g.add_argument(
        "--speed-directions",
        type=_speed_directions,
        metavar="forward,right,...",
        help="speed: only these directions (default: all; --quick: forward)",
    )
    g = p.add_argument_group("obstacle / model error")
    g.add_argument("--obstacle-kind", choices=("step", "bar"))
    g.add_argument("--obstacle-height", type=float, help="[m]")
    g.add_argument("--obstacle-x", type=float, help="[m] nominal edge position")
    g.add_argument("--obstacle-spread", type=float, help="[m] ± random edge position")
    g.add_argument("--sole", choices=("left", "right"), default="left", help="model error side")
    g.add_argument("--sole-extra", type=float, help="[m] extra sole thickness (model error)")
    g.add_argument("--gait", choices=("walk", "in-place", "both"), default="both")
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="NODE.PARAM=VALUE",
        help="parameter override for every arm, e.g. zmp_controller.observer_gain_scale=0.3",
    )
    from walk_control.experiments.runner import RAY_START_TIMEOUT

    g = p.add_argument_group("execution")
    g.add_argument("--jobs", type=int, default=os.cpu_count() or 1, help="worker processes")
    g.add_argument("--executor", choices=("processes", "ray"), default="processes")
    g.add_argument("--address", help="Ray cluster address (default: a local instance)")
    g.add_argument(
        "--ray-start-timeout",
        type=float,
        default=RAY_START_TIMEOUT,
        metavar="S",
        help="[s] keep trying to start or reach Ray this long (default %(default)s)",
    )
    g.add_argument(
        "--graph-check",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="repeat one run per experiment through the node graph (default: on, off with "
        "--quick)",
    )
    g.add_argument("--graph-horizon", type=float, default=20.0, help="[s] graph run cap")
    g.add_argument("--fresh", action="store_true", help="discard earlier runs (no resume)")
    g.add_argument("--no-progress", action="store_true", help="no progress bar")


def _options(args: argparse.Namespace, overrides: dict[str, Any]) -> Any:
    from walk_control.experiments.setups import Options

    return Options(
        runs=args.runs,
        duration=args.duration,
        speed=args.speed,
        impulse=args.impulse,
        push_direction=args.push_direction,
        push_time=args.push_time,
        push_point=args.push_point,
        after=args.after,
        obstacle_kind=args.obstacle_kind,
        obstacle_height=args.obstacle_height,
        obstacle_x=args.obstacle_x,
        obstacle_spread=args.obstacle_spread,
        sole=args.sole,
        sole_extra=args.sole_extra,
        gait=args.gait,
        directions=args.directions,
        max_impulse=args.max_impulse,
        resolution=args.resolution,
        speed_directions=args.speed_directions,
        seed=args.seed,
        overrides=overrides,
        quick=args.quick,
        controllers=args.controllers,
    )


def run_experiment(
    name: str,
    options: Any,
    out_root: Path,
    executor: Any,
    *,
    graph_check: bool = True,
    graph_horizon: float = 20.0,
    progress: bool = True,
    fresh: bool = False,
) -> dict[str, Any]:
    """Build, run, graph-check and report one experiment; returns its report."""
    from walk_control.experiments.report import build_report, write_outputs
    from walk_control.experiments.runner import RunStore, run_tasks
    from walk_control.experiments.setups import build

    out = out_root / name
    if fresh and out.exists():
        shutil.rmtree(out)
    t0 = time.perf_counter()
    exp = build(name, options)
    store = RunStore(out)
    run = run_tasks(exp.tasks, store, executor, name=name, progress=progress)
    graph: dict[str, dict[str, Any]] | None = None
    if graph_check:
        graph = {}
        order = {a.key: i for i, a in enumerate(exp.arms)}
        for controller in exp.controllers:  # one run per controller through the graph
            specs = [
                s
                for s in run["specs"].values()
                if s.arm_key in order and s.controller == controller
            ]
            specs.sort(
                key=lambda s: (order[s.arm_key], s.index, json.dumps(s.varying, sort_keys=True))
            )
            graph[controller] = _graph_check(
                name, specs, run, out / "graph" / controller, graph_horizon
            )
    report = build_report(exp, run, graph)
    report["wall_s"] = round(time.perf_counter() - t0, 1)
    write_outputs(exp, report, store, out, run["results"])
    (out / "report.json").write_text(json.dumps(report, indent=2, default=str) + "\n")
    return report


def _graph_check(
    name: str, specs: list[Any], run: dict[str, Any], out: Path, horizon: float
) -> dict[str, Any]:
    """The chosen run of ``specs`` (one controller's) again on the loop and on the graph."""
    from walk_control.experiments.graph_check import choose_run, run_on_graph
    from walk_control.experiments.overrides import build_loop_config
    from walk_control.experiments.trial import run_trial

    spec = choose_run(specs, run["results"], run["digest"])
    rec = run["results"][spec.key(run["digest"])]
    print(
        f"[{name}] graph check: {spec.controller} {spec.arm} #{spec.index} through the node "
        "graph ..."
    )
    try:
        # the loop once more, every tick kept: the same seed must give the same record,
        # and the graph's CoM path is compared with this one
        again = run_trial(spec, build_loop_config(spec.overrides), full_trace=True)
        graph = run_on_graph(spec, rec, out, horizon_cap=horizon, loop_trace=again["trace"])
        graph["key"] = spec.key(run["digest"])
        graph["loop_repeat_same"] = all(
            again["record"].get(k) == rec.get(k) for k in ("fell", "fall_time", "max_tilt_deg")
        )
    except Exception as exc:  # reported, not fatal: the loop's results stand
        graph = {"run": f"{spec.arm} #{spec.index}", "error": f"{type(exc).__name__}: {exc}"}
    return graph


def _print_summary(report: dict[str, Any]) -> None:
    name = report["experiment"]
    for controller, arms in report["arms"].items():
        for arm in arms.values():
            print(
                f"[{name}] {controller:7s} {arm['label']:40s} falls {arm['falls']}/{arm['runs']} "
                f"(immediate {arm['immediate_falls']}, later {arm['later_falls']}, "
                f"errors {arm['errors']})"
            )
    for controller, arms in report.get("grid", {}).items():
        for arm, dirs in arms.items():
            vals = ", ".join(
                f"{d}°: {'≥' if s['at_least'] else ''}{s['max_impulse']:.1f}"
                for d, s in dirs.items()
            )
            print(f"[{name}] {controller} {arm}: {vals} N·s")
    for controller, arms in report.get("speed", {}).items():
        for arm, dirs in arms.items():
            vals = ", ".join(
                f"{d}: {'≥' if s['at_least'] else ''}{s['max_speed']:g}" for d, s in dirs.items()
            )
            print(f"[{name}] {controller} {arm}: {vals} (m/s, turning rad/s)")
    if "search" in report:
        print(f"[{name}] impulse: {report['search']['impulse']} N·s")
    for controller, g in (report.get("graph_check") or {}).items():
        print(
            f"[{name}] graph check ({controller}): {'agree' if g.get('agree') else 'DISAGREE'} {g}"
        )
    print(f"[{name}] {report['wall_s']} s wall")


def run(args: argparse.Namespace) -> int:
    from walk_control.experiments.overrides import parse_set, validate
    from walk_control.experiments.runner import ExecutorStartError, make_executor

    try:
        overrides = validate(parse_set(args.set))
        options = _options(args, overrides)
        names = list(ALL) if args.name == "all" else [args.name]
        if args.jobs < 1:
            raise ParameterError(f"--jobs must be >= 1, got {args.jobs}")
        if not (math.isfinite(args.ray_start_timeout) and args.ray_start_timeout > 0):
            raise ParameterError(f"--ray-start-timeout must be > 0, got {args.ray_start_timeout}")
    except (ParameterError, ValueError) as exc:
        print(f"nao-walk experiment: {exc}", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    try:
        executor = make_executor(args.executor, args.jobs, args.address, args.ray_start_timeout)
    except ExecutorStartError as exc:
        print(f"nao-walk experiment: {exc}", file=sys.stderr)
        return 1
    reports = {}
    try:
        for name in names:
            opts = options
            if args.name == "all" and name == "model-error" and not args.quick:
                if args.duration is None:
                    opts = dataclasses.replace(options, duration=ALL_MODEL_ERROR_DURATION)
                    print(
                        f"[all] model-error runs last {ALL_MODEL_ERROR_DURATION:.0f} s (the "
                        "dissertation's); `nao-walk experiment model-error` runs 300 s"
                    )
            try:
                reports[name] = run_experiment(
                    name,
                    opts,
                    args.out,
                    executor,
                    graph_check=not args.quick if args.graph_check is None else args.graph_check,
                    graph_horizon=args.graph_horizon,
                    progress=not args.no_progress,
                    fresh=args.fresh,
                )
            except (ParameterError, ValueError) as exc:
                print(f"nao-walk experiment {name}: {exc}", file=sys.stderr)
                return 2
            _print_summary(reports[name])
    except KeyboardInterrupt:
        print("\ninterrupted: finished runs are in runs.jsonl; start again to resume")
        return 130
    finally:
        executor.close()
    total = round(time.perf_counter() - t0, 1)
    if len(names) > 1:
        summary = {
            "total_wall_s": total,
            "executor": args.executor,
            "jobs": args.jobs,
            "quick": args.quick,
            "experiments": {n: r["wall_s"] for n, r in reports.items()},
        }
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
        print(f"[all] {total} s wall: {summary['experiments']}")
    return 0
