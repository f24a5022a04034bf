"""The MPC (Sec. 3.1) as the controller stage around the simulated Nao, without ROS."""

from __future__ import annotations

import numpy as np
import pytest

from walk_control.walk_loop import run_walk


@pytest.fixture(scope="module")
def mpc_walk():
    return run_walk(lambda t: (0.1, 0.0, 0.0), 8.0, seed=0, controller="mpc")


def test_mpc_walks_forward_with_sensor_feedback(mpc_walk) -> None:
    """Observer on (FSR ZMP, joint CoM, as configured): 8 s at 0.1 m/s, no fall, speed within
    10 %, every QP optimal, the observer really closes the loop."""
    log = mpc_walk
    a = log.arrays()
    m = a["t"] >= 4.0
    v = float(np.polyfit(a["t"][m], a["torso_true"][m, 0], 1)[0])
    d = log.controller_diagnostics
    print(f"fell={log.fell} v={v:.4f} max tilt {a['tilt'].max():.2f} deg", d)
    assert not log.fell
    assert v == pytest.approx(0.1, rel=0.10)
    assert a["tilt"].max() < 5.0
    assert d["cycles"] == len(a["t"]) == d["optimal"]
    assert np.any(np.abs(a["zmp_measured"][100:]) > 0)


def test_mpc_loop_is_deterministic(mpc_walk) -> None:
    """Same seed → bit-identical trajectories (first 2 s)."""
    again = run_walk(lambda t: (0.1, 0.0, 0.0), 2.0, seed=0, controller="mpc")
    a, b = mpc_walk.arrays(), again.arrays()
    n = len(b["t"])
    assert np.max(np.abs(a["com_true"][:n] - b["com_true"])) == 0.0
