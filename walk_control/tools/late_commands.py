"""The late-command experiment: the lockstep graph walks 0.1 m/s while the bridge's injected
fault (``fault_delay_fraction``, ``fault_delay_ticks``, ``fault_seed``: sim_bridge.late) makes
a share of the joint commands arrive after their deadlines; both arms of the late policy
(``extrapolate`` and the naive ``hold``), both layouts. Prints, per run: fell (and when), the
commands delayed and the policy's counters; ``--json`` writes them.

``python -m walk_control.tools.late_commands --seconds 60 --fraction 0.05 --delay-ticks 1``
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path
from typing import Any

COUNTERS = ("ticks", "injected_late", "late_commands", "late_extrapolated", "late_held")


def run_once(
    *,
    layout: str,
    policy: str,
    seconds: float,
    fraction: float,
    delay_ticks: int,
    fault_seed: int,
    domain_id: int,
    out: Path,
    extrapolate_ticks: int = 5,
) -> dict[str, Any]:
    """One lockstep walk (1 s stand, then 0.1 m/s) with the fault; its outcome."""
    from walk_control.tools.demo_graph import run_profile_on_graph
    from walk_control.tools.walk_report import Segment

    segments = (Segment("stand", 1.0, (0, 0, 0)), Segment("fwd", seconds, (0.1, 0, 0)))
    params = {
        "sim_bridge": {
            "late_policy": policy,
            "late_extrapolate_ticks": int(extrapolate_ticks),
            "fault_delay_fraction": float(fraction),
            "fault_delay_ticks": int(delay_ticks),
            "fault_seed": int(fault_seed),
        }
    }
    t0 = time.monotonic()
    run = run_profile_on_graph(
        segments,
        out,
        mode=layout,
        bag=False,
        domain_id=domain_id,
        params=params,
        progress=False,
        stall_timeout=120.0,
    )
    rep = run.report
    diag = run.collector.diagnostics.get("sim_bridge", {})
    res: dict[str, Any] = {
        "layout": layout,
        "policy": policy,
        "fraction": fraction,
        "delay_ticks": delay_ticks,
        "extrapolate_ticks": extrapolate_ticks,
        "fault_seed": fault_seed,
        "fell": bool(rep["fell"]),
        "duration_s": float(rep["duration_s"]),
        "wall_s": time.monotonic() - t0,
        "load_avg": os.getloadavg()[0],
        **{k: int(diag.get(k, -1)) for k in COUNTERS},
    }
    for key in ("fall_time_s", "distance_m", "mean_speed_x"):
        if key in rep:
            res[key] = rep[key]
    return res


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0, help="walking time [s sim]")
    ap.add_argument("--fraction", type=float, default=0.05)
    ap.add_argument("--delay-ticks", type=int, default=1)
    ap.add_argument("--extrapolate-ticks", type=int, default=5)
    ap.add_argument("--seeds", type=int, nargs="+", default=[1])
    ap.add_argument("--layouts", nargs="+", default=["processes", "composed"])
    ap.add_argument("--policies", nargs="+", default=["extrapolate", "hold"])
    ap.add_argument("--domain-id", type=int, default=int(os.environ.get("ROS_DOMAIN_ID", "71")))
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        for seed in args.seeds:
            for layout in args.layouts:
                for policy in args.policies:
                    r = run_once(
                        layout=layout,
                        policy=policy,
                        seconds=args.seconds,
                        fraction=args.fraction,
                        delay_ticks=args.delay_ticks,
                        fault_seed=seed,
                        domain_id=args.domain_id,
                        out=Path(tmp) / f"{layout}-{policy}-{seed}",
                        extrapolate_ticks=args.extrapolate_ticks,
                    )
                    results.append(r)
                    print(json.dumps(r), flush=True)
    if args.json is not None:
        args.json.write_text(json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
