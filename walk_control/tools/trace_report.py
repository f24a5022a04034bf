"""``nao-walk trace DIR``: where the sensor-to-command latency goes, hop by hop.

Reads the ``trace-<pid>.json`` files a run with ``WALK_TRACE=DIR`` left (see
:mod:`walk_control.trace`) and splits the chain latency of every tick — from the bridge's
sensors of tick k out to the ``/joint_commands`` stamped t_k in — into its hand-overs:
transport (publish in one process to the callback in the next), waiting for the node's other
inputs, compute and publish. Medians and p99 per segment; ``--json`` for the numbers.
"""

from __future__ import annotations

import argparse
import json
import math
from collections import Counter, defaultdict
from pathlib import Path
from typing import Any

import numpy as np

#: (label, start event, end event); "X.in*" = the last of X's inputs of that tick to arrive
CHAIN: tuple[tuple[str, str, str], ...] = (
    ("bridge -> zmp_controller (sensors, transport)", "sim_bridge.sent", "zmp_controller.in*"),
    ("zmp_controller waits for other inputs", "zmp_controller.in*", "zmp_controller.fire"),
    ("zmp_controller compute", "zmp_controller.fire", "zmp_controller.computed"),
    ("zmp_controller publish", "zmp_controller.computed", "zmp_controller.out"),
    (
        "zmp_controller -> swing_leg (transport)",
        "zmp_controller.out",
        "swing_leg.in/walk/controller_state",
    ),
    ("swing_leg waits for other inputs", "swing_leg.in/walk/controller_state", "swing_leg.fire"),
    ("swing_leg compute", "swing_leg.fire", "swing_leg.computed"),
    ("swing_leg publish", "swing_leg.computed", "swing_leg.out"),
    ("swing_leg -> ik (transport)", "swing_leg.out", "ik.in/walk/foot_targets"),
    ("ik waits for other inputs", "ik.in/walk/foot_targets", "ik.fire"),
    ("ik compute", "ik.fire", "ik.computed"),
    ("ik publish", "ik.computed", "ik.out"),
    ("ik -> bridge (transport + bridge busy)", "ik.out", "sim_bridge.cmd"),
)


def load_events(trace_dir: str | Path) -> list[tuple[str, int, int]]:
    """Every event of every process, ``(event, stamp_ns, monotonic_ns)``."""
    files = sorted(Path(trace_dir).glob("trace-*.json"))
    if not files:
        raise FileNotFoundError(f"{trace_dir}: no trace-*.json (run with WALK_TRACE={trace_dir})")
    out: list[tuple[str, int, int]] = []
    for f in files:
        out.extend((str(e), int(s), int(t)) for e, s, t in json.loads(f.read_text())["events"])
    return out


def per_tick(events: list[tuple[str, int, int]]) -> dict[int, dict[str, int]]:
    """``{stamp: {event: first time}}``; ``X.in*`` is the latest first arrival of X's inputs."""
    ticks: dict[int, dict[str, int]] = defaultdict(dict)
    for name, stamp, t in events:
        first = ticks[stamp].get(name)
        if first is None or t < first:
            ticks[stamp][name] = t
    for ev in ticks.values():
        ins: dict[str, list[int]] = defaultdict(list)
        for name, t in ev.items():
            node, _, rest = name.partition(".")
            if rest.startswith("in/"):
                ins[node].append(t)
        for node, ts in ins.items():
            ev[node + ".in*"] = max(ts)
    return dict(ticks)


def _stats(v: list[float]) -> dict[str, float | int]:
    if not v:
        return {"median": math.nan, "p99": math.nan, "n": 0}
    a = np.asarray(v)
    return {
        "median": round(float(np.median(a)), 4),
        "p99": round(float(np.percentile(a, 99)), 4),
        "n": len(v),
    }


def chain_breakdown(events: list[tuple[str, int, int]], skip_s: float = 1.0) -> dict[str, Any]:
    """Per-segment statistics [ms] over the ticks with a complete chain, the first ``skip_s``
    of sim time after the first complete tick left out (start-up)."""
    ticks = per_tick(events)
    names = [e for _, a, b in CHAIN for e in (a, b)]
    complete = sorted(s for s, ev in ticks.items() if all(n in ev for n in names))
    if complete:
        start = complete[0] + round(skip_s * 1e9)
        complete = [s for s in complete if s >= start]
    segments = {
        label: _stats([(ticks[s][b] - ticks[s][a]) * 1e-6 for s in complete])
        for label, a, b in CHAIN
    }
    total = _stats(
        [(ticks[s]["sim_bridge.cmd"] - ticks[s]["sim_bridge.sent"]) * 1e-6 for s in complete]
    )
    triggers: dict[str, dict[str, int]] = {}
    for node in ("zmp_controller", "swing_leg", "ik"):
        c: Counter[str] = Counter()
        for s in complete:
            ev = ticks[s]
            ins = {k: t for k, t in ev.items() if k.startswith(node + ".in/")}
            if ins:
                c[max(ins, key=ins.__getitem__).removeprefix(node + ".in")] += 1
        triggers[node] = dict(c.most_common())
    publish = _stats(
        [
            (ticks[s]["sim_bridge.sent"] - ticks[s]["sim_bridge.publish"]) * 1e-6
            for s in complete
            if "sim_bridge.publish" in ticks[s]
        ]
    )
    return {
        "ticks": len(complete),
        "latency_ms": total,
        "bridge_publish_ms": publish,
        "segments_ms": segments,
        "last_input": triggers,
    }


def format_breakdown(rep: dict[str, Any]) -> str:
    lines = [f"{rep['ticks']} ticks with a complete chain", f"{'segment':52s} median    p99 [ms]"]
    for label, s in rep["segments_ms"].items():
        lines.append(f"{label:52s} {s['median']:6.3f} {s['p99']:6.3f}")
    t = rep["latency_ms"]
    lines.append(
        f"{'chain latency (sensors out -> command in)':52s} {t['median']:6.3f} {t['p99']:6.3f}"
    )
    b = rep["bridge_publish_ms"]
    lines.append(
        f"{'(before: bridge publishing the sensors)':52s} {b['median']:6.3f} {b['p99']:6.3f}"
    )
    for node, c in rep["last_input"].items():
        lines.append(f"last input of {node}: " + ", ".join(f"{k} {n}" for k, n in c.items()))
    return "\n".join(lines)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("trace_dir", help="the WALK_TRACE directory of a run")
    p.add_argument("--skip", type=float, default=1.0, help="sim seconds left out at the start")
    p.add_argument("--json", type=Path, help="write the numbers here too")


def run(args: argparse.Namespace) -> int:
    try:
        events = load_events(args.trace_dir)
    except (FileNotFoundError, ValueError, KeyError) as exc:
        print(f"nao-walk trace: {exc}")
        return 1
    rep = chain_breakdown(events, args.skip)
    print(format_breakdown(rep))
    if args.json:
        args.json.write_text(json.dumps(rep, indent=2))
    return 0
