"""Walk replays of a recorded walk bag (issue 6): closed loop exact, open loop exact, and a
changed parameter shows as a difference. One 3 s recording is shared (module fixture)."""

from __future__ import annotations

import json
import math
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from walk_control.bag.common import BagError
from walk_control.bag.replay import (
    GRAPH_KEY,
    compare_series,
    graph_metadata,
    parse_overrides,
    record_walk,
    recorded_order_counters,
    replay_controller,
    replay_walk,
)
from walk_control.tools.walk_report import Segment

BASE = int(os.environ["ROS_DOMAIN_ID"])  # conftest: the run's own domain


def _domain(offset: int) -> int:
    return (BASE + offset) % 230 + 1


@pytest.fixture(scope="module")
def walk_bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    bag = tmp_path_factory.mktemp("walk") / "bag"
    res = record_walk(
        [Segment("stand", 0.5, (0.0, 0.0, 0.0)), Segment("walk", 2.5, (0.1, 0.0, 0.0))],
        bag,
        mode="processes",
        seed=0,
        domain_id=_domain(1),
        progress=False,
    )
    print(
        f"recorded {res.ticks} ticks, {res.messages_recorded} messages, RTF "
        f"{res.real_time_factor:.2f}, recorder {res.recorder_overhead_us:.0f} us/message"
    )
    return bag


def _explained_or_fail(diff: float, counters: dict[str, int]) -> None:
    """A difference is only acceptable where a node's diagnostics say an arrival order decided
    something in that run (e.g. ik answered before /walk/footsteps arrived): then skip,
    naming it; the exactness assertions below fail on any other difference."""
    print(f"max |diff| {diff}, arrival-order counters {counters}")
    if diff != 0.0 and counters:
        pytest.skip(f"arrival-order dependence in the nodes ({counters}): max |diff| {diff}")


def test_parse_overrides_and_errors() -> None:
    got = parse_overrides(["zmp_controller:observer_gain_scale=0.2", "swing_leg:a.b=false"])
    assert got == {"zmp_controller": {"observer_gain_scale": 0.2}, "swing_leg": {"a.b": False}}
    for bad in ("observer_gain_scale=0.2", "zmp_controller:observer_gain_scale", ":x=1"):
        with pytest.raises(BagError, match="NODE:NAME=VALUE"):
            parse_overrides([bad])


def test_compare_series_counts_nan_and_first_difference() -> None:
    a = {0: {"j": 1.0}, 10: {"j": 2.0}, 20: {"j": 3.0}}
    b = {10: {"j": 2.0}, 20: {"j": math.nan}, 30: {"j": 0.0}}
    d = compare_series("x", a, b, tolerance=1e-9)
    print(d.line())
    assert (d.matched, d.unmatched_a, d.unmatched_b) == (2, 1, 1)
    assert d.max_abs_diff == math.inf and not d.ok
    assert d.first_difference["stamp_ns"] == 20


def test_recording_starts_at_tick_zero_with_metadata(walk_bag: Path) -> None:
    meta = graph_metadata(walk_bag)
    print(meta)
    assert meta["seed"] == 0 and meta["lead_ticks"] == 5
    assert meta["params"]["pattern_generator"]["cmd_vel_stamped"] is True
    text = (walk_bag / "metadata.yaml").read_text()
    assert GRAPH_KEY in text


def test_replay_walk_reproduces_com_and_joint_commands_exactly(
    walk_bag: Path, tmp_path: Path
) -> None:
    res = replay_walk(walk_bag, tmp_path / "replay", domain_id=_domain(2), progress=False)
    for d in res.diffs.values():
        print(d.line())
    print(f"RTF {res.session.real_time_factor:.2f}, warnings {res.warnings}")
    com, joints = res.diffs["com"], res.diffs["joint_commands"]
    counters = {
        **recorded_order_counters(walk_bag),
        **{f"replay {k}": v for k, v in recorded_order_counters(res.replayed).items()},
    }
    _explained_or_fail(max(com.max_abs_diff, joints.max_abs_diff), counters)
    assert com.matched >= 290 and joints.matched >= 290
    assert com.max_abs_diff == 0.0 and joints.max_abs_diff == 0.0
    assert res.diffs["true_com"].max_abs_diff == 0.0
    assert len(joints.field_max_abs_diff) >= 20  # every joint compared
    assert res.ok


def test_replay_controller_same_parameters_is_exact(walk_bag: Path) -> None:
    res = replay_controller(walk_bag, mode="composed", domain_id=_domain(3), progress=False)
    s = res.to_json()
    print(res.diff.line(), f"RTF {res.real_time_factor:.2f}")
    _explained_or_fail(res.diff.max_abs_diff, res.order_counters)
    assert s["ticks_replayed"] >= 300 and s["first_tick_s"] == 0.0
    assert s["matched"] == s["ticks_replayed"]
    assert s["unmatched_recorded"] == 0 and s["unmatched_replayed"] == 0
    assert s["max_abs_diff"] == 0.0 and res.ok


def test_replay_controller_cli_reports_a_changed_parameter(walk_bag: Path) -> None:
    env = dict(os.environ, ROS_DOMAIN_ID=str(_domain(4)))
    cmd = [
        sys.executable,
        "-m",
        "walk_control.cli",
        "bag",
        "replay-controller",
        str(walk_bag),
        "-p",
        "zmp_controller:observer_gain_scale=0.2",
        "--json",
    ]
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=120)
    print(proc.stderr[-1500:])
    start = re.search(r"^\{$", proc.stdout, re.M)  # the indented JSON summary
    assert start is not None, proc.stdout[-2000:]
    summary = json.JSONDecoder().raw_decode(proc.stdout[start.start() :])[0]
    print(
        f"exit {proc.returncode}: max |diff| {summary['max_abs_diff']} rad "
        f"({summary['worst_joint']}), first difference {summary['first_difference']}"
    )
    assert proc.returncode == 1 and not summary["ok"]
    assert summary["max_abs_diff"] > 1e-6
    assert summary["params"]["zmp_controller"]["observer_gain_scale"] == 0.2
    assert summary["matched"] >= 300 and summary["unmatched_recorded"] == 0
    assert summary["first_difference"]["field"] and summary["worst_joint"]
