"""Lockstep determinism under a descheduled driver: the demo graph (1 s stand, then a speed
step) twice with the same seed, the second time with the driver's process (the one feeding
``/cmd_vel``) stalled for ``--stall`` wall seconds at each tick from ``--from-tick`` to
``--to-tick`` — what a loaded machine does to it. Prints the largest difference of the true
torso position between the runs at the same stamp, and each run's wait counters
(docs/operations.md, Lockstep determinism under load).

``python -m walk_control.tools.stall_determinism --stall 1.3 --from-tick 90 --to-tick 100``
"""

from __future__ import annotations

import argparse
import json
import os
import re
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

#: counters of the nodes' final log line that say a wait ended without its input, or lasted
COUNTERS = (
    "command_timeouts",
    "command_late",
    "modification_timeouts",
    "modification_late",
    "targets_timeouts",
    "targets_late",
    "cmd_late",
    "recomputed",
)


def run_once(
    out: Path, *, stall: float, ticks: tuple[int, int], speed: float, domain_id: int
) -> dict[str, Any]:
    """One run; ``stall`` [s wall] 0: undisturbed."""
    from walk_control.tools.demo_graph import run_profile_on_graph
    from walk_control.tools.walk_report import Segment

    segments = (Segment("stand", 1.0, (0, 0, 0)), Segment("walk", 3.0, (speed, 0, 0)))

    def stall_node(context: Any, graph: Any) -> list[Any]:
        from rclpy.node import Node
        from rosgraph_msgs.msg import Clock

        from walk_control.nodes.common import LOCKSTEP_QOS

        node = Node("stall", context=context)
        done: set[int] = set()

        def on_clock(m: Any) -> None:
            k = round((m.clock.sec * 1_000_000_000 + m.clock.nanosec) / 10_000_000)
            if ticks[0] <= k <= ticks[1] and k not in done and stall > 0:
                done.add(k)
                time.sleep(stall)  # the driver's executor is this process's: it stalls too

        node.create_subscription(Clock, "/clock", on_clock, LOCKSTEP_QOS)
        return [node]

    run = run_profile_on_graph(
        segments, out, bag=False, progress=False, domain_id=domain_id, extra_nodes=stall_node
    )
    counts: dict[str, int] = {}
    for log in sorted((out / "logs").glob("*.log")):
        text = log.read_text(errors="replace")
        for key in COUNTERS:
            found = re.findall(rf"'{key}': (\d+)", text)
            if found and int(found[-1]):
                counts[f"{log.stem}.{key}"] = int(found[-1])
    return {
        "fell": bool(run.report["fell"]),
        "t": run.data["t"],
        "torso": run.data["torso_true"],
        "counters": counts,
    }


def compare(a: dict[str, Any], b: dict[str, Any]) -> dict[str, Any]:
    """Largest |torso_a - torso_b| [m] over the common stamps, and where it starts."""
    common = np.intersect1d(a["t"], b["t"])
    ia, ib = np.searchsorted(a["t"], common), np.searchsorted(b["t"], common)
    d = np.abs(a["torso"][ia] - b["torso"][ib]).max(axis=1)
    first = float(common[np.argmax(d > 0)]) if (d > 0).any() else None
    return {"ticks": len(common), "max_diff_m": float(d.max()), "first_diff_t": first}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--stall", type=float, default=1.3, help="[s wall] per stalled tick")
    p.add_argument("--from-tick", type=int, default=90)
    p.add_argument("--to-tick", type=int, default=100)
    p.add_argument("--speed", type=float, default=0.2, help="[m/s] after the 1 s stand")
    p.add_argument("--domain-id", type=int, default=int(os.environ.get("ROS_DOMAIN_ID", "61")))
    p.add_argument("--out", type=Path, default=None)
    p.add_argument("--json", type=Path, default=None)
    args = p.parse_args(argv)
    out = args.out or Path(tempfile.mkdtemp(prefix="stall-determinism-"))
    runs = {}
    for arm, stall in (("undisturbed", 0.0), ("stalled", args.stall)):
        runs[arm] = run_once(
            out / arm,
            stall=stall,
            ticks=(args.from_tick, args.to_tick),
            speed=args.speed,
            domain_id=args.domain_id,
        )
        print(f"{arm}: fell {runs[arm]['fell']}, counters {runs[arm]['counters']}", flush=True)
    result = {
        **compare(runs["undisturbed"], runs["stalled"]),
        **{f"{arm}_counters": r["counters"] for arm, r in runs.items()},
        **{f"{arm}_fell": r["fell"] for arm, r in runs.items()},
    }
    print(json.dumps(result))
    if args.json:
        args.json.write_text(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
