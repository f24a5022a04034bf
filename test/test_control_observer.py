"""Observer (Sec. 4.2, eq. 4.3–4.6): gain against an independent design, disturbance response."""

from __future__ import annotations

import numpy as np
import pytest

from walk_control.core.observer import Observer
from walk_control.core.preview_control import ControllerParams, design
from walk_control.tools.figures import run_plant, walking_reference


def test_observer_gain_matches_iterated_filter_riccati() -> None:
    """L = dlqr(Aᵀ, C_mᵀ, I₃, I₂)ᵀ equals the gain of the iterated dual Riccati recursion."""
    d = design(ControllerParams(preview_samples=20))
    A, Cm = np.asarray(d.A), np.array([[1.0, 0, 0], [0, 0, 1.0]])
    P = np.eye(3)
    for _ in range(100000):
        S = np.eye(2) + Cm @ P @ Cm.T
        P_new = np.eye(3) + A @ P @ A.T - A @ P @ Cm.T @ np.linalg.solve(S, Cm @ P @ A.T)
        done = np.max(np.abs(P_new - P)) <= 1e-13 * np.max(np.abs(P_new))
        P = P_new
        if done:
            break
    L = A @ P @ Cm.T @ np.linalg.inv(np.eye(2) + Cm @ P @ Cm.T)
    print("L design\n", d.L, "\nL recursion\n", L, "\nrho(A - L C_m)", d.observer_spectral_radius)
    np.testing.assert_allclose(d.L, L, rtol=1e-7, atol=1e-10)
    assert d.observer_spectral_radius < 1.0


def test_error_formula_and_rejection() -> None:
    """e = L (ŷ - C_m x̂) per axis; bad shapes and NaN raise."""
    d = design(ControllerParams(preview_samples=20))
    obs = Observer(d)
    rng = np.random.default_rng(3)
    x = rng.normal(size=(3, 2))
    com, zmp = rng.normal(size=2), rng.normal(size=2)
    e = obs.error(x, com, zmp)
    expected = np.asarray(d.L) @ np.vstack([com - x[0], zmp - x[2]])
    print("e", e.ravel(), "expected", expected.ravel())
    np.testing.assert_allclose(e, expected, rtol=1e-12, atol=1e-15)
    with pytest.raises(ValueError, match="measured_com"):
        obs.error(x, [np.nan, 0.0], zmp)
    with pytest.raises(ValueError, match="shape"):
        obs.error(x[:2], com, zmp)
    with pytest.raises(ValueError, match="shape"):
        obs.error(x, com[:1], zmp)


def test_perfect_measurements_keep_open_loop_path() -> None:
    """A plant that matches the model gives e = 0: the state stays on its open-loop path."""
    d = design(ControllerParams())
    _, p_ref = walking_reference(0.01, duration=3.0)
    with_obs = run_plant(d, p_ref, k_dist=-1)
    open_loop = run_plant(d, p_ref, k_dist=-1, observer=False)
    dev = np.abs(with_obs.x - open_loop.x).max()
    print(f"max |x̂ (observer) - x (open loop)| = {dev:.3g} m")
    assert dev < 1e-12


def test_com_disturbance_recovers_within_one_second() -> None:
    """Plant CoM displaced 5 mm at 1.8 s: the estimate is back within 1 mm of the path in 1 s."""
    d = design(ControllerParams())
    _, p_ref = walking_reference(0.01)
    kd = 180
    base = run_plant(d, p_ref, kd)
    dist = run_plant(d, p_ref, kd, com_dist=0.005)
    dev = np.abs(dist.x[:, 0, 1] - base.x[:, 0, 1])
    plant_dev = np.abs(dist.plant[:, 0, 1] - base.plant[:, 0, 1])
    outside = np.nonzero(dev > 1e-3)[0]
    t_back = (outside[-1] + 1 - kd) * 0.01 if outside.size else 0.0
    print(
        f"max CoM estimate deviation {dev.max() * 1e3:.2f} mm; back within 1 mm after "
        f"{t_back:.2f} s; deviation 1 s after {dev[kd + 100] * 1e3:.4f} mm, "
        f"plant {plant_dev[kd + 100] * 1e3:.4f} mm"
    )
    assert dev.max() > 3e-3  # the observer does see the disturbance
    assert np.all(dev[kd + 100 :] < 1e-3)
    assert np.all(plant_dev[kd + 100 :] < 1e-3)
    # without the observer the unstable LIPM plant runs away
    blind = run_plant(d, p_ref, kd, com_dist=0.005, observer=False)
    runaway = abs(blind.plant[-1, 0, 1] - base.plant[-1, 0, 1])
    print(f"without observer: plant CoM deviation at the end {runaway:.3g} m")
    assert runaway > 0.05
