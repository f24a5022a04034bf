"""Lockstep determinism under the bridge's re-publications: a run whose bridge re-publishes
nearly every tick (``timeout`` 3 ms wall: the walk's per-tick latency is longer) is the run
without them, bit for bit — a re-published tick is re-sent by every node, never computed
again, and the bridge steps only on the first command of a tick (docs/contracts.md,
Determinism)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.slow


def _walk(tmp: Path, timeout: float, domain: int) -> tuple[dict[int, np.ndarray], dict]:
    from walk_control.tools.demo_graph import run_profile_on_graph
    from walk_control.tools.walk_report import Segment

    segments = (Segment("stand", 0.5, (0, 0, 0)), Segment("fwd", 1.5, (0.1, 0, 0)))
    run = run_profile_on_graph(
        segments,
        tmp,
        mode="processes",
        bag=False,
        domain_id=domain,
        progress=False,
        params={"sim_bridge": {"timeout": timeout}},
        stall_timeout=120.0,
    )
    truth = {k: np.asarray(v[0], dtype=float) for k, v in run.collector.truth.items()}
    return truth, run.collector.diagnostics


def test_republished_ticks_do_not_change_the_run(tmp_path: Path) -> None:
    base = int(os.environ.get("ROS_DOMAIN_ID", "120"))
    domain = (base + 97) % 200 + 1
    calm, d_calm = _walk(tmp_path / "calm", 0.5, domain)
    busy, d_busy = _walk(tmp_path / "busy", 0.003, domain)
    repub = {n: int(d_busy.get(n, {}).get("republished", 0)) for n in ("zmp_controller", "ik")}
    timeouts = (int(d_calm["sim_bridge"]["timeouts"]), int(d_busy["sim_bridge"]["timeouts"]))
    ticks = sorted(set(calm) & set(busy))
    diff = max(float(np.max(np.abs(calm[k] - busy[k]))) for k in ticks)
    print(
        f"bridge re-publications {timeouts[0]} vs {timeouts[1]}, nodes re-sent {repub}; "
        f"{len(ticks)} ticks compared, largest torso difference {diff:.3e} m"
    )
    assert timeouts[1] >= 100 and timeouts[1] > 10 * max(timeouts[0], 1)
    # the walk has 200 ticks; the test process's collector misses some ground-truth messages
    # under load (142 and 143 in two suites side by side at load 10, 169-231 alone): a bound
    # on having compared enough, not on the machine's speed
    assert len(ticks) >= 100
    assert diff == 0.0
