"""WALK_TRACE: the chain's hand-over events and ``nao-walk trace``'s split of the latency."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from walk_control.tools.trace_report import CHAIN, chain_breakdown, format_breakdown, load_events

MS = 1_000_000


def _tick(stamp: int, t0: int, gaps_ms: list[float]) -> list[tuple[str, int, int]]:
    """One tick's events along CHAIN with the given segment durations."""
    events = [("sim_bridge.publish", stamp, t0 - MS), ("sim_bridge.sent", stamp, t0)]
    t = t0
    for (_, _, end), gap in zip(CHAIN, gaps_ms, strict=True):
        t += round(gap * MS)
        if end.endswith(".in*"):  # the node's inputs: /imu early, /fsr/raw last
            node = end.removesuffix(".in*")
            events += [(f"{node}.in/imu", stamp, t - 10), (f"{node}.in/fsr/raw", stamp, t)]
        else:
            events.append((end, stamp, t))
    return events


def test_breakdown_of_synthetic_ticks() -> None:
    """Segments telescope to the total; the last input is named; start-up ticks left out."""
    gaps = [0.1, 0.0, 0.4, 0.1, 0.2, 0.0, 0.3, 0.1, 0.2, 0.0, 0.2, 0.1, 0.3]
    assert len(gaps) == len(CHAIN)
    events = []
    for k in range(300):
        g = list(gaps)
        g[2] += 0.001 * k  # the zmp_controller slows down over the run
        events += _tick(k * 10 * MS, 10**12 + k * 10 * MS, g)
    events.append(("ik.in/walk/foot_targets", 0, 1))  # a re-delivery: the first time counts
    rep = chain_breakdown(events, skip_s=1.0)
    print(format_breakdown(rep))
    assert rep["ticks"] == 200  # ticks from 1 s of sim time after the first one on
    seg = rep["segments_ms"]
    assert seg[CHAIN[0][0]]["median"] == pytest.approx(0.1)
    assert CHAIN[2][0] == "zmp_controller compute"
    assert seg[CHAIN[2][0]]["median"] == pytest.approx(0.4 + 0.001 * 199.5, abs=1e-3)
    assert seg["zmp_controller publish"]["median"] == pytest.approx(0.1)
    assert rep["latency_ms"]["median"] == pytest.approx(sum(gaps) + 0.001 * 199.5, abs=1e-3)
    assert rep["bridge_publish_ms"]["median"] == pytest.approx(1.0)
    assert rep["last_input"]["zmp_controller"] == {"/fsr/raw": 200}


def test_incomplete_ticks_are_not_counted() -> None:
    events = _tick(0, 10**9, [0.1] * len(CHAIN))
    events = [e for e in events if e[0] != "ik.out"]
    assert chain_breakdown(events, skip_s=0.0)["ticks"] == 0


def test_missing_trace_is_a_clear_error(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match="WALK_TRACE"):
        load_events(tmp_path)


@pytest.mark.slow
def test_traced_process_graph(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A lockstep walk with WALK_TRACE: every process leaves a trace; the chain is complete for
    the walked ticks and its latency is the bridge's own measurement."""
    from walk_control.tools.demo_graph import run_profile_on_graph
    from walk_control.tools.walk_report import Segment

    trace_dir = tmp_path / "trace"
    monkeypatch.setenv("WALK_TRACE", str(trace_dir))
    base = int(os.environ.get("ROS_DOMAIN_ID", "120"))
    segs = (Segment("stand", 0.5, (0, 0, 0)), Segment("fwd", 2.5, (0.1, 0, 0)))
    run = run_profile_on_graph(
        segs, tmp_path / "run", bag=False, domain_id=(base + 37) % 200 + 1, progress=False
    )
    files = sorted(trace_dir.glob("trace-*.json"))
    assert len(files) == 5, files  # the bridge and the four walk nodes
    pids = {json.loads(f.read_text())["pid"] for f in files}
    assert len(pids) == 5
    rep = chain_breakdown(load_events(trace_dir), skip_s=1.0)
    print(format_breakdown(rep))
    print("bridge's latency", run.report["latency_ms"])
    assert rep["ticks"] >= 150
    for s in rep["segments_ms"].values():
        assert s["n"] == rep["ticks"] and s["median"] >= 0.0
    bridge = run.report["latency_ms"]["median"]
    # both from the sensors' publication to the command's callback in the bridge; the bridge
    # samples from one wall second after the first command, the trace from 1 s of sim time
    assert rep["latency_ms"]["median"] == pytest.approx(bridge, rel=0.35)
