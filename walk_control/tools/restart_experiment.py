"""Kill -9 and restart walk nodes mid-walk (lockstep, one process per node): does the robot
fall, does the walk go on?

``python -m walk_control.tools.restart_experiment [--node ik] [--restarts 3] [--seconds 20]``
walks forward at 0.1 m/s; at ``--restarts`` random sim times (seeded) the node's process is
killed with SIGKILL and started again with the same command line, as an operator's
``ros2 run`` would. Printed per run: the kill times, whether the robot fell, the sim time
reached and the restarted node's own account (its log lines about joining). The outcomes
are in docs/operations.md (Restarts).
"""

from __future__ import annotations

import argparse
import os
import random
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

NODES = ("pattern_generator", "zmp_controller", "swing_leg", "ik")


def run(node: str, restarts: int, seconds: float, seed: int, out: Path) -> dict[str, Any]:
    from rclpy.node import Node
    from rosgraph_msgs.msg import Clock

    from walk_control.nodes.common import LOCKSTEP_QOS
    from walk_control.tools.demo_graph import run_profile_on_graph
    from walk_control.tools.walk_report import Segment

    rng = random.Random(seed)
    times = sorted(rng.uniform(2.0, seconds - 3.0) for _ in range(restarts))
    kills: list[float] = []

    def extra(context: Any, graph: Any) -> list[Any]:
        probe = Node("restart_probe", context=context)
        pending = list(times)

        def on_clock(msg: Any) -> None:
            t = msg.clock.sec + msg.clock.nanosec * 1e-9
            if not pending or t < pending[0]:
                return
            pending.pop(0)
            proc = graph._procs[node]
            os.kill(proc.pid, signal.SIGKILL)
            proc.wait()
            spec = next(s for s in graph.specs if s.name == node)
            fh = open(graph.logs[node], "a")  # closed by the graph when it stops
            fh.write(f"\n# --- killed (SIGKILL) at t = {t:.2f} s and started again ---\n")
            fh.flush()
            graph._procs[node] = subprocess.Popen(
                graph.command_for(spec),
                stdout=fh,
                stderr=subprocess.STDOUT,
                stdin=subprocess.DEVNULL,
                env=graph.env(),
                start_new_session=True,
            )
            graph._files[node] = fh
            kills.append(t)

        probe.create_subscription(Clock, "/clock", on_clock, LOCKSTEP_QOS)
        return [probe]

    segments = (Segment("stand", 1.0, (0, 0, 0)), Segment("fwd", seconds - 1.0, (0.1, 0, 0)))
    base = int(os.environ.get("ROS_DOMAIN_ID", "120"))
    t_wall = time.perf_counter()
    try:
        rep = run_profile_on_graph(
            segments,
            out,
            mode="processes",
            bag=False,
            domain_id=(base + 13) % 200 + 1,
            progress=False,
            extra_nodes=extra,
            stall_timeout=30.0,
        ).report
        fell, reached, stalled = rep["fell"], rep["duration_s"], False
    except Exception as exc:  # a stall is an outcome here (the walk held)
        fell, reached, stalled = None, None, f"{type(exc).__name__}: {str(exc)[:160]}"
    log = (out / "logs" / f"{node}.log").read_text(errors="replace")
    said = [ln.strip()[:220] for ln in log.splitlines() if "started while the walk" in ln]
    return {
        "node": node,
        "kills_at_s": [round(t, 2) for t in kills],
        "fell": fell,
        "sim_reached_s": reached,
        "stalled": stalled,
        "node_said": said[:1],
        "wall_s": round(time.perf_counter() - t_wall, 1),
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--node", choices=NODES, action="append")
    p.add_argument("--restarts", type=int, default=3)
    p.add_argument("--seconds", type=float, default=20.0)
    p.add_argument("--seed", type=int, default=1)
    args = p.parse_args(argv)
    for node in args.node or NODES:
        with tempfile.TemporaryDirectory() as tmp:
            print(run(node, args.restarts, args.seconds, args.seed, Path(tmp)), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
