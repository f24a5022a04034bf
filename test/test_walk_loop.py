"""The four stages closed around the simulated Nao, without ROS (Fig. 5.1)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from walk_control.tools.walk_report import Segment, achieved_velocities
from walk_control.walk_loop import run_walk


def _mean_velocity(log, t0: float) -> float:
    a = log.arrays()
    m = a["t"] >= t0
    return float(np.polyfit(a["t"][m], a["torso_true"][m, 0], 1)[0])


@pytest.fixture(scope="module")
def forward_walk():
    return run_walk(lambda t: (0.1, 0.0, 0.0), 8.0, seed=0)


def test_walks_forward_closed_loop(forward_walk) -> None:
    """Observer and step modification on: 8 s at 0.1 m/s, no fall, speed within 10 %."""
    log = forward_walk
    v = _mean_velocity(log, 4.0)
    a = log.arrays()
    print(
        f"fell={log.fell} v={v:.4f} m/s max tilt {a['tilt'].max():.2f} deg "
        f"modifications {len(log.modifications)} unreachable {log.unreachable}"
    )
    assert not log.fell
    assert v == pytest.approx(0.1, rel=0.10)
    assert a["tilt"].max() < 5.0
    # the observer really closes the loop: its error is not identically zero
    assert np.any(np.abs(a["zmp_measured"][100:]) > 0)


def test_lockstep_loop_is_deterministic(forward_walk) -> None:
    """Same seed → bit-identical trajectories (first 3 s)."""
    again = run_walk(lambda t: (0.1, 0.0, 0.0), 3.0, seed=0)
    a, b = forward_walk.arrays(), again.arrays()
    n = len(b["t"])
    diff = np.max(np.abs(a["com_true"][:n] - b["com_true"]))
    print("max |Δ true CoM| between runs:", diff)
    assert diff == 0.0


def test_achieved_velocity_in_robot_frame() -> None:
    """A robot walking at 0.1 m/s along its heading of 60°: v_x = 0.1, v_y = 0 in its frame."""
    t = np.arange(0, 10, 0.01)
    yaw = np.full_like(t, math.radians(60))
    pos = np.column_stack([0.1 * t * np.cos(yaw), 0.1 * t * np.sin(yaw), np.zeros_like(t)])
    data = {"t": t, "torso_true": pos, "yaw_true": yaw}
    seg = achieved_velocities(data, [Segment("fwd", 10.0, (0.1, 0.0, 0.0))], 1.0, (1, 1, 1))
    print(seg)
    assert seg[0]["achieved"] == pytest.approx([0.1, 0.0, 0.0], abs=1e-9)
