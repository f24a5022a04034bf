"""Kill -9 and restart walk nodes mid-walk (lockstep, one process per node): does the robot
fall, how far does its CoM leave the unrestarted run's?

``python -m walk_control.tools.restart_experiment --node zmp_controller --arm take_over
--restarts 5 --seconds 20`` (or ``make restart-experiment``) walks forward at 0.1 m/s with a
turn (one stand second first); at ``--restarts`` seeded random sim times the node's process is
killed with SIGKILL and started again with the same command line, as an operator's ``ros2
run`` would (:meth:`walk_control.bringup.Graph.restart_node`). ``--arm``: the restarted
node's ``on_join`` (``take_over``: it continues from the state the other nodes kept;
``blind``: it starts from scratch, the behaviour before the hand-over; ``refuse``: it computes
nothing until ``/sim/reset``). A first run without restarts (same seed) is the reference.

Printed per run (and written as JSON with ``--json``): the kill times with the support phase
of the reference run at that time, whether the robot fell (and when), the sim time reached,
the largest distance of the true CoM from the reference run's at the same stamp
(``com_dev_max_mm``) and at the end (``com_dev_end_mm``), and the restarted node's own
account (its log line about joining). Outcomes: docs/operations.md (Restarts).
"""

from __future__ import annotations

import argparse
import json
import os
import random
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

NODES = ("pattern_generator", "zmp_controller", "swing_leg", "ik")
ARMS = ("take_over", "blind", "refuse")
JOIN_NODES = ("pattern_generator", "zmp_controller")  # the nodes with on_join


def profile(seconds: float) -> list[Any]:
    from walk_control.tools.walk_report import Segment

    return [
        Segment("stand", 1.0, (0.0, 0.0, 0.0)),
        Segment("fwd_turn", seconds - 1.0, (0.1, 0.0, 0.15)),
    ]


def walk(
    seconds: float,
    seed: int,
    out: Path,
    node: str | None = None,
    kill_times: list[float] | None = None,
    arm: str = "take_over",
    stall_timeout: float = 40.0,
    controller: str = "preview",
    domain_offset: int = 13,
) -> dict[str, Any]:
    """One lockstep run (processes); ``node`` killed and restarted at ``kill_times`` [s sim]."""
    from rclpy.node import Node
    from rosgraph_msgs.msg import Clock

    from walk_control.driver import GraphStalledError
    from walk_control.nodes.common import LOCKSTEP_QOS
    from walk_control.tools.demo_graph import run_profile_on_graph

    pending = sorted(kill_times or [])
    kills: list[float] = []

    def extra(context: Any, graph: Any) -> list[Any]:
        probe = Node("restart_probe", context=context)

        def on_clock(msg: Any) -> None:
            t = msg.clock.sec + msg.clock.nanosec * 1e-9
            if pending and t >= pending[0]:
                pending.pop(0)
                graph.restart_node(node)
                kills.append(round(t, 2))

        probe.create_subscription(Clock, "/clock", on_clock, LOCKSTEP_QOS)
        return [probe]

    params: dict[str, dict[str, Any]] = {"zmp_controller": {"controller": controller}}
    if node in JOIN_NODES:
        params.setdefault(node, {})["on_join"] = arm
    base = int(os.environ.get("ROS_DOMAIN_ID", "120"))
    t_wall = time.perf_counter()
    result: dict[str, Any] = {
        "node": node,
        "arm": arm if node in JOIN_NODES else "-",
        "controller": controller,
    }
    try:
        run = run_profile_on_graph(
            profile(seconds),
            out,
            mode="processes",
            seed=seed,
            bag=False,
            domain_id=(base + domain_offset) % 200 + 1,
            params=params,
            progress=False,
            extra_nodes=extra if node else None,
            stall_timeout=stall_timeout,
        )
        rep = run.report
        result.update(fell=bool(rep["fell"]), fall_time_s=rep.get("fall_time"))
        result["sim_reached_s"] = round(float(run.data["t"][-1]), 2)
        result["_t"], result["_com"] = run.data["t"], run.data["com_true"][:, :2]
        result["_feet_z"] = (run.data["left"], run.data["right"])
    except GraphStalledError as exc:  # the walk held (refuse): an outcome here
        result.update(fell=None, stalled=str(exc)[:120])
    result["kills_at_s"] = kills
    result["wall_s"] = round(time.perf_counter() - t_wall, 1)
    if node:
        log = (out / "logs" / f"{node}.log").read_text(errors="replace")
        said = [
            ln.split("]: ", 1)[-1].strip()[:200]
            for ln in log.splitlines()
            if "joined the running walk" in ln
            or "started while the walk" in ln
            or "joins the running walk" in ln
        ]
        result["node_said"] = said[:2]
        result["joins_logged"] = len(said)
    return result


def planned_phases(seconds: float) -> list[str]:
    """The support phase per tick of :func:`profile` as the pattern generator plans it
    (``double``, ``single_left``, ``single_right``, ``stand``; step modifications move
    footsteps, not phase times)."""
    from walk_control.core.stages import PatternStage, load_walk_params

    stage = PatternStage(load_walk_params())
    dt = stage.params.pattern.dt
    segs = profile(seconds)
    out = []
    for k in range(round(seconds / dt) + 1):
        t, cmd = k * dt, (0.0, 0.0, 0.0)
        for seg in segs:
            if t < seg.duration:
                cmd = seg.command
                break
            t -= seg.duration
        stage.tick(k, cmd)
        out.append(stage.phase_name(k))
    return out


def phase_at(phases: list[str], t: float) -> str:
    """The planned phase at ``t`` [s] (10 ms ticks)."""
    return phases[min(round(t / 0.01), len(phases) - 1)]


def deviation(ref: dict[str, Any], run: dict[str, Any]) -> dict[str, float]:
    """Largest and final distance [mm] of the true CoM from the reference's at equal stamps."""
    if "_t" not in run:
        return {}
    _, ia, ib = np.intersect1d(np.round(ref["_t"], 3), np.round(run["_t"], 3), return_indices=True)
    d = np.linalg.norm(ref["_com"][ia] - run["_com"][ib], axis=1) * 1e3
    return {"com_dev_max_mm": round(float(d.max()), 2), "com_dev_end_mm": round(float(d[-1]), 2)}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--node", choices=NODES, action="append", help="default: all four")
    p.add_argument("--arm", choices=ARMS, action="append", help="default: take_over, blind")
    p.add_argument("--restarts", type=int, default=5, help="kills per run")
    p.add_argument("--seconds", type=float, default=20.0, help="walk duration [s sim]")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--controller", choices=("preview", "mpc"), default="preview")
    p.add_argument("--kill-times", type=float, nargs="+", help="instead of random times [s]")
    p.add_argument("--json", type=Path, help="write all results here")
    p.add_argument("--out", type=Path, help="keep the runs' node logs here (default: temporary)")
    args = p.parse_args(argv)
    rng = random.Random(args.seed)
    results = []
    with tempfile.TemporaryDirectory() as scratch:
        tmp = args.out or Path(scratch)
        phases = planned_phases(args.seconds)
        ref = walk(args.seconds, args.seed, tmp / "ref", controller=args.controller)
        print(
            f"reference: fell={ref.get('fell')} reached {ref.get('sim_reached_s')} s", flush=True
        )
        for node in args.node or NODES:
            arms = args.arm or ["take_over", "blind"]
            times = sorted(
                round(rng.uniform(2.0, args.seconds - 2.0), 2) for _ in range(args.restarts)
            )
            if args.kill_times:
                times = sorted(args.kill_times)
            for arm in arms if node in JOIN_NODES else arms[:1]:
                out = tmp / f"{node}_{arm}"
                r = walk(
                    args.seconds, args.seed, out, node, times, arm, controller=args.controller
                )
                r["planned_kills_s"] = times
                r["phases"] = [phase_at(phases, t) for t in r["kills_at_s"]]
                r.update(deviation(ref, r))
                row = {k: v for k, v in r.items() if not k.startswith("_")}
                results.append(row)
                print(json.dumps(row), flush=True)
    if args.json:
        args.json.write_text(json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
