"""Preview control (Sec. 3.2): gains against an independent computation, tracking, preview."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from walk_control.core.preview_control import (
    ControllerParams,
    ZmpIpController,
    design,
    preview_windows,
    track,
)
from walk_control.tools.figures import rms_tracking, walking_reference


def _independent_gains(
    p: ControllerParams, Qx: np.ndarray | None = None
) -> tuple[float, np.ndarray, np.ndarray]:
    """G_I, G_x, G_d by iterating the Riccati recursion and Kajita's preview recursion."""
    dt, w2 = p.dt, p.gravity / p.com_height
    A = np.array([[1, dt, 0], [w2 * dt, 1, -w2 * dt], [0, 0, 1]], dtype=float)
    B = np.array([[0], [0], [dt]], dtype=float)
    C = np.array([[0, 0, 1]], dtype=float)
    Aa = np.block([[np.eye(1), C @ A], [np.zeros((3, 1)), A]])
    Ba = np.vstack([C @ B, B])
    Q = np.zeros((4, 4))
    Q[0, 0] = p.q_e
    if Qx is None:
        Q[3, 3] = p.q_x
    else:
        Q[1:, 1:] = Qx
    P = np.eye(4)
    for _ in range(20000):
        S = p.r + Ba.T @ P @ Ba
        P_new = Q + Aa.T @ P @ Aa - Aa.T @ P @ Ba @ np.linalg.solve(S, Ba.T @ P @ Aa)
        if np.max(np.abs(P_new - P)) <= 1e-12 * np.max(np.abs(P_new)):
            P = P_new
            break
        P = P_new
    else:
        raise AssertionError("Riccati recursion did not converge")
    S = float((p.r + Ba.T @ P @ Ba)[0, 0])
    K = (Ba.T @ P @ Aa) / S
    G_I, G_x = float(K[0, 0]), K[0, 1:]
    Ac = Aa - Ba @ K
    X = -Ac.T @ P @ np.array([[1.0], [0], [0], [0]])
    G_d = [-G_I]
    for _ in range(1, p.preview_samples):
        G_d.append(float((Ba.T @ X)[0, 0]) / S)
        X = Ac.T @ X
    return G_I, G_x, np.array(G_d)


@pytest.mark.parametrize("N", [20, 100])
def test_design_matches_riccati_recursion(N: int) -> None:
    """solve_discrete_are gains equal the iterated Riccati recursion + Kajita's recursion."""
    p = ControllerParams(preview_samples=N)
    d = design(p)
    G_I, G_x, G_d = _independent_gains(p)
    print(f"N={N}: G_I {d.G_I:.6g} vs {G_I:.6g}; G_x {d.G_x} vs {G_x}")
    print(f"  max |ΔG_d| {np.abs(d.G_d - G_d).max():.3g} (max |G_d| {np.abs(G_d).max():.4g})")
    assert d.G_I == pytest.approx(G_I, rel=1e-6)
    np.testing.assert_allclose(d.G_x, G_x, rtol=1e-6)
    np.testing.assert_allclose(d.G_d, G_d, rtol=1e-6, atol=1e-6 * np.abs(G_d).max())


def test_reference_design_properties() -> None:
    """Finite gains, stable closed loop, G_d,1 = -G_I, preview gains decay by j = N."""
    d = design(ControllerParams())
    ratio = abs(d.G_d[-1]) / np.abs(d.G_d).max()
    print(f"G_I {d.G_I:.6g}, G_x {d.G_x}, rho(Ã_c) {d.spectral_radius:.6f}, ")
    print(f"G_d,1 {d.G_d[0]:.6g}, G_d,N {d.G_d[-1]:.4g}, |G_d,N| / max|G_d| {ratio:.4g}")
    for a in (d.G_x, d.G_d, d.L, d.G_e, d.P):
        assert np.all(np.isfinite(a))
        assert not a.flags.writeable
    assert d.spectral_radius < 1.0
    assert d.G_d[0] == pytest.approx(-d.G_I, rel=1e-12)
    assert ratio < 0.01
    tail = np.abs(d.G_d[1:])
    assert np.all(np.diff(tail) <= 0), "preview gains must decay monotonically after j = 2"
    assert d.G_d.shape == (100,) and d.L.shape == (3, 2) and d.G_e.shape == (100, 3)


def test_full_qx_extension_equals_scalar_form() -> None:
    """A full Q_x = Cᵀ q_x C reproduces the scalar design; a different Q_x changes it."""
    d = design(ControllerParams(preview_samples=30))
    full = (0.0,) * 8 + (1e-10,)
    d2 = design(ControllerParams(preview_samples=30, q_x_full=full))
    np.testing.assert_allclose(d2.G_x, d.G_x, rtol=1e-9)
    np.testing.assert_allclose(d2.G_d, d.G_d, rtol=1e-9)
    full3 = (10.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1e-10)
    p3 = ControllerParams(preview_samples=30, q_x_full=full3)
    d3 = design(p3)
    _, G_x, G_d = _independent_gains(p3, np.diag([10.0, 1.0, 1e-10]))
    print("G_x scalar Q_x", d.G_x, "full diag(10, 1, 1e-10)", d3.G_x, "recursion", G_x)
    np.testing.assert_allclose(d3.G_x, G_x, rtol=1e-6)
    np.testing.assert_allclose(d3.G_d, G_d, rtol=1e-6, atol=1e-6 * np.abs(G_d).max())
    assert np.abs(d3.G_x - d.G_x).max() > 1e-6 * np.abs(d.G_x).max()


def test_tracking_improves_with_preview_horizon() -> None:
    """RMS ZMP error of a walking-like reference falls from N = 20 to 100; N = 60 < N = 20 / 4."""
    _, p_ref = walking_reference(0.01)
    rms = {
        N: rms_tracking(design(ControllerParams(preview_samples=N)), p_ref)
        for N in (20, 40, 60, 100)
    }
    print("RMS ZMP error [mm]:", {N: round(v * 1e3, 4) for N, v in rms.items()})
    values = [rms[N] for N in (20, 40, 60, 100)]
    assert all(b < a for a, b in itertools.pairwise(values))
    assert rms[60] < rms[20] / 4


def test_com_moves_before_step_only_with_preview() -> None:
    """With preview the CoM leaves before a 50 mm ZMP step at 1.5 s; without, it waits."""
    d = design(ControllerParams())
    p = np.zeros((500, 2))
    p[150:, 0] = 0.05
    with_pv = track(d, p)
    without = track(d, p, preview=False)
    print(
        f"CoM at the step with preview {with_pv[150, 0, 0] * 1e3:.2f} mm, 0.3 s before "
        f"{with_pv[120, 0, 0] * 1e3:.2f} mm; without preview {without[150, 0, 0] * 1e3:.3g} mm"
    )
    assert with_pv[120, 0, 0] > 1e-3
    assert np.all(without[:151, 0, 0] == 0.0)
    assert abs(with_pv[-1, 0, 0] - 0.05) < 1e-6 and abs(without[-1, 0, 0] - 0.05) < 1e-6


def test_window_row0_is_current_sample() -> None:
    """A ZMP step at sample s is tracked so that C x_s = p_ref_s (row j = sample k + j)."""
    d = design(ControllerParams())
    p = np.zeros((250, 2))
    p[150:, 1] = -0.05
    x = track(d, p)
    err = np.abs(x[:-1, 2, 1] - p[:, 1])
    print(f"|C x_k - p_ref_k| around the step (samples 148..152): {err[148:153]}")
    assert err[150] < 1e-4 and err[149] < 1e-4
    # a window shifted by one sample puts the jump one sample early: large error at 99
    x_shift = track(d, np.vstack([p[1:], p[-1:]]))
    assert abs(x_shift[149, 2, 1] - p[149, 1]) > 0.04


def test_rest_is_equilibrium_and_bad_inputs_rejected() -> None:
    """Reset at an offset is an equilibrium; NaN, inf and bad shapes raise and leave the state."""
    d = design(ControllerParams(preview_samples=50))
    c = ZmpIpController(d)
    c.reset((0.03, -0.02))
    w = np.tile([0.03, -0.02], (51, 1))
    for _ in range(200):
        x = c.step(w)
    print("state after 2 s at rest:", x.ravel())
    np.testing.assert_allclose(x, [[0.03, -0.02], [0, 0], [0.03, -0.02]], atol=1e-12)
    before = c.state
    bad = w.copy()
    bad[7, 1] = np.nan
    for kwargs in (
        {"p_ref_window": bad},
        {"p_ref_window": w * np.inf},
        {"p_ref_window": w[:-1]},
        {"p_ref_window": w, "observer_error": np.full((3, 2), np.nan)},
        {"p_ref_window": w, "observer_error": np.zeros((2, 3))},
        {"p_ref_window": w, "ref_offset": bad},
    ):
        with pytest.raises(ValueError) as info:
            c.step(**kwargs)
        print("rejected:", info.value)
    np.testing.assert_array_equal(c.state, before)
    with pytest.raises(ValueError, match="com_xy"):
        c.reset((np.nan, 0.0))
    with pytest.raises(ValueError, match="t0"):
        c.modify_reference((0.0, 0.0), 1)
    assert preview_windows(np.zeros((5, 2)), 3).shape == (5, 4, 2)
