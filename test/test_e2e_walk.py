"""End-to-end: the simulated Nao walks through the node graph, commanded only via /cmd_vel.

Lockstep; every node its own process (as ``ros2 run`` starts them); the repeatability test also
runs the graph composed in one process and requires the same streams. Numbers are printed; the
runs take most of this file's time (~2 min sim).
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
import pytest

from walk_control.tools.demo_graph import GraphRun, run_profile_on_graph
from walk_control.tools.walk_report import Segment

pytestmark = pytest.mark.slow


def _domain(offset: int) -> int:
    base = int(os.environ.get("ROS_DOMAIN_ID", "120"))
    return (base + offset) % 200 + 1


def _run(tmp_path: Path, segments, mode: str = "processes", offset: int = 1) -> GraphRun:
    run = run_profile_on_graph(
        segments, tmp_path, mode=mode, bag=False, domain_id=_domain(offset), progress=False
    )
    rep = run.report
    print(
        f"\n[{mode}] fell={rep['fell']} duration {rep['duration_s']:.1f} s "
        f"distance {rep['distance_m']:.2f} m max tilt {rep['max_torso_tilt_deg']:.1f} deg "
        f"wall {rep['wall_time_s']:.0f} s"
    )
    for s in rep["segments"]:
        print(f"   {s['name']:8s} commanded {s['commanded']} achieved {s['achieved']}")
    print("   compute ms", rep["node_compute_ms"], "latency ms", rep["latency_ms"])
    for name, ex in run.exits.items():
        print(f"   {name}: {ex}")
    return run


def _segment(run: GraphRun, name: str) -> dict:
    return next(s for s in run.report["segments"] if s["name"] == name)


def test_walk_60s_forward(tmp_path: Path) -> None:
    """60 s at 0.1 m/s without falling, speed within 15 %."""
    run = _run(tmp_path, (Segment("stand", 1.0, (0, 0, 0)), Segment("fwd", 60.0, (0.1, 0, 0))))
    assert not run.report["fell"]
    assert run.report["duration_s"] >= 60.0
    vx = _segment(run, "fwd")["achieved"][0]
    assert vx == pytest.approx(0.1, rel=0.15)


def test_walk_20s_fast(tmp_path: Path) -> None:
    """20 s at 0.2 m/s without falling."""
    run = _run(
        tmp_path, (Segment("stand", 1.0, (0, 0, 0)), Segment("fast", 20.0, (0.2, 0, 0))), offset=2
    )
    assert not run.report["fell"]
    vx = _segment(run, "fast")["achieved"][0]
    assert vx == pytest.approx(0.2, rel=0.15)


def test_start_stop_restart(tmp_path: Path) -> None:
    """Walk, stop with the feet side by side, walk again."""
    segs = (
        Segment("stand", 1.0, (0, 0, 0)),
        Segment("walk1", 6.0, (0.1, 0, 0)),
        Segment("stop", 6.0, (0, 0, 0)),
        Segment("walk2", 6.0, (0.1, 0, 0)),
    )
    run = _run(tmp_path, segs, offset=3)
    assert not run.report["fell"]
    d = run.data
    # at the end of the stop segment (its effect lags by the commit horizon) the feet are
    # side by side: same x and yaw, nominal lateral distance, both on the ground
    i = int(np.searchsorted(d["t"], 13.0 + 0.9))
    left, right = d["left"][i], d["right"][i]
    print("feet at the end of the stop:", left, right)
    assert abs(left[0] - right[0]) < 1e-3
    assert abs(math.hypot(left[0] - right[0], left[1] - right[1]) - 0.10) < 1e-3
    assert abs(left[2]) < 1e-6 and abs(right[2]) < 1e-6
    # standing still then: the torso moves < 1 cm over the last 3 s of the stop
    m = (d["t"] > 11.0 + 1.5) & (d["t"] < 13.0 + 1.0)
    sway = np.ptp(d["torso_true"][m, 0])
    print(f"torso x range while stopped: {sway * 1000:.1f} mm")
    assert sway < 0.01
    assert _segment(run, "walk1")["achieved"][0] > 0.08
    assert _segment(run, "walk2")["achieved"][0] > 0.08


def test_turn_full_circle_in_place(tmp_path: Path) -> None:
    """ω = 0.3 rad/s for 2π/0.3 s (+ ramp): the torso turns a full circle, staying in place."""
    omega = 0.3
    dur = 2 * math.pi / omega + 1.0
    segs = (
        Segment("stand", 1.0, (0, 0, 0)),
        Segment("turn", dur, (0, 0, omega)),
        Segment("stop", 4.0, (0, 0, 0)),
    )
    run = _run(tmp_path, segs, offset=4)
    assert not run.report["fell"]
    yaw = np.unwrap(run.data["yaw_true"])
    turned = yaw[-1] - yaw[0]
    drift = float(np.hypot(*(run.data["torso_true"][-1, :2] - run.data["torso_true"][0, :2])))
    print(f"turned {math.degrees(turned):.1f} deg, position drift {drift * 100:.1f} cm")
    assert turned > 2 * math.pi * 0.9
    assert drift < 0.10
    w = _segment(run, "turn")["achieved"][2]
    assert w == pytest.approx(omega, rel=0.25)


def test_graph_lockstep_repeatable(tmp_path: Path) -> None:
    """Lockstep runs with the same seed give identical streams: the process graph twice, and
    composed in one process (one executor, other arrival order) against it."""
    segs = (Segment("stand", 0.5, (0, 0, 0)), Segment("fwd", 2.5, (0.1, 0, 0)))
    modes = ("processes", "processes", "composed")
    runs = [
        run_profile_on_graph(
            segs, tmp_path / str(i), mode=m, bag=False, domain_id=_domain(5 + i), progress=False
        )
        for i, m in enumerate(modes)
    ]
    ref = runs[0]
    for mode, run in zip(modes[1:], runs[1:], strict=True):
        a, b = ref.collector.ctrl, run.collector.ctrl
        common = sorted(set(a) & set(b))
        worst = max(
            abs(a[s][n] - b[s][n])
            for s in common
            for n in a[s]
            if math.isfinite(a[s][n]) or math.isfinite(b[s][n])
        )
        ta, tb = ref.collector.truth, run.collector.truth
        truth = max(
            float(np.max(np.abs(np.subtract(ta[s][0], tb[s][0])))) for s in set(ta) & set(tb)
        )
        print(
            f"processes vs {mode}: {len(common)} common ticks; max |controller state diff| "
            f"{worst}, truth {truth}"
        )
        assert len(common) >= 290
        assert worst == 0.0 and truth == 0.0
