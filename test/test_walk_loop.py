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


def test_achieved_velocity_robust_to_the_sway_phase() -> None:
    """Sideways 0.05 m/s with a 2 cm sway every 3 s (the lateral gait's period): whatever the
    phase of the window, the reported velocity stays within 3 % of 0.05, while the endpoint
    difference over the same windows is off by up to 10 %."""
    t = np.arange(0, 12, 0.01)
    slopes, ends = [], []
    for phase in np.linspace(0, 2 * math.pi, 7)[:-1]:
        y = 0.05 * t + 0.02 * np.sin(2 * math.pi * t / 3.0 + phase)
        data = {"t": t, "torso_true": np.column_stack([0 * t, y, 0 * t]), "yaw_true": 0 * t}
        seg = achieved_velocities(data, [Segment("side", 7.3, (0.0, 0.05, 0.0))], 1.0, (1, 1, 1))
        slopes.append(seg[0]["achieved"][1])
        ends.append(seg[0]["achieved_endpoints"][1])
    print("slopes", np.round(slopes, 4), "endpoints", np.round(ends, 4))
    assert np.max(np.abs(np.subtract(slopes, 0.05))) < 0.03 * 0.05
    assert np.max(np.abs(np.subtract(ends, 0.05))) > 0.08 * 0.05  # what the slope is for
