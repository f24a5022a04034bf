"""A walk node killed (SIGKILL) mid-walk and started again joins the running walk: the
restarted ``zmp_controller`` takes over the state the other nodes kept (x̂, integral,
dead-time history, the previous foot targets), so the robot does not notice — no fall, and
its true CoM stays on the unrestarted run's (lockstep is deterministic: same seed, same run).
The other arm (``on_join: blind``, the behaviour before the hand-over: the model starts again
between the feet) falls; it is measured by ``make restart-experiment`` (docs/operations.md)."""

from __future__ import annotations

from pathlib import Path

import pytest

from walk_control.tools.restart_experiment import deviation, phase_at, planned_phases, walk

pytestmark = pytest.mark.slow

SECONDS = 4.2
KILL_AT = 2.84  # [s sim] mid single support (2.69-2.99 s) of the profile (checked below)


def test_controller_killed_mid_walk_takes_over_without_disturbing(tmp_path: Path) -> None:
    # a domain of its own (a reference run once heard another graph on the tool's default)
    ref = walk(SECONDS, 3, tmp_path / "ref", domain_offset=61)
    run = walk(
        SECONDS,
        3,
        tmp_path / "restart",
        "zmp_controller",
        [KILL_AT],
        "take_over",
        domain_offset=61,
    )
    print("reference:", {k: v for k, v in ref.items() if not k.startswith("_")})
    print("restarted:", {k: v for k, v in run.items() if not k.startswith("_")})
    assert ref["fell"] is False
    assert len(run["kills_at_s"]) == 1 and run["kills_at_s"][0] >= KILL_AT
    assert phase_at(planned_phases(SECONDS), run["kills_at_s"][0]).startswith("single")
    assert run["fell"] is False, run
    assert run["sim_reached_s"] >= SECONDS - 0.1  # the walk went on to its end
    assert run["joins_logged"] == 1 and "took over" in run["node_said"][0], run["node_said"]
    dev = deviation(ref, run)
    print("CoM deviation from the unrestarted run [mm]:", dev)
    assert dev["com_dev_max_mm"] < 1.0  # 0.0 when the hand-over is complete
