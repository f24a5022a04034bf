"""``nao-walk bench loop``: the per-stage times of the ROS-free loop are the parts of its tick."""

from __future__ import annotations

import numpy as np

from walk_control.tools import bench_loop
from walk_control.walk_loop import run_walk


def test_stage_times_are_parts_of_the_tick() -> None:
    log = run_walk(lambda t: (0.1, 0.0, 0.0), 0.5)
    stages = np.asarray(log.stage_s)
    total = np.asarray(log.compute_s)
    assert stages.shape == (len(total), 4) and len(total) == 50
    assert (stages >= 0.0).all()
    assert (stages.sum(axis=1) <= total).all()  # nested in the tick's own interval


def test_bench_loop_reports_every_stage(capsys) -> None:
    r = bench_loop.run(0.5, 0.1, skip=0.2)
    assert r["ticks"] == 30 and not r["fell"]
    assert set(r["stages"]) == set(bench_loop.STAGES)
    for v in (r["total"], *r["stages"].values()):
        assert 0.0 < v["median_ms"] <= v["p99_ms"] <= v["max_ms"]
    bench_loop.print_result(r)
    out = capsys.readouterr().out
    assert "all four stages" in out and all(name in out for name in bench_loop.STAGES)


def test_bench_loop_cpu_time(capsys) -> None:
    """``--cpu``: the stages timed with ``time.process_time``; the walk is the same."""
    wall, cpu = bench_loop.run(0.3, 0.1, skip=0.1), bench_loop.run(0.3, 0.1, skip=0.1, cpu=True)
    assert wall["clock"] == "wall" and cpu["clock"] == "cpu"
    assert cpu["ticks"] == wall["ticks"] and not cpu["fell"]
    assert all(v["median_ms"] >= 0.0 for v in cpu["stages"].values())
    assert bench_loop.main(["--seconds", "0.3", "--skip", "0.1", "--cpu"]) == 0
    assert "cpu time" in capsys.readouterr().out
