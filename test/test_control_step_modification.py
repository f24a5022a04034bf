"""Step modification (Sec. 4.3): Satz 4.3.1 by brute-force simulation, Example 4.3.2 (Fig. 4.6)."""

from __future__ import annotations

import numpy as np
import pytest

from walk_control.core.preview_control import (
    ControllerParams,
    ZmpIpController,
    design,
    preview_windows,
)
from walk_control.core.step_modification import gain, modification, reference_offset
from walk_control.tools.figures import example_4_3_2, walking_reference


@pytest.fixture(scope="module")
def setup():
    d = design(ControllerParams())
    _, p_ref = walking_reference(0.01, duration=2.5)
    return d, preview_windows(p_ref, d.N)


def _zmp_T2(d, W, T, e_T=None, m=None, t0=None, start=None, via_offset=False):
    """ZMP of x̂_{T+2}: impulse error at T, modification from sample ``start`` (default T+t0)."""
    c = ZmpIpController(d)
    for k in range(T + 2):
        e = e_T if k == T else None
        off = None
        if via_offset and k == T + 1 and m is not None:
            off = reference_offset(d, m, t0)
        x = c.step(W[k], e, off)
        if k == T and m is not None and not via_offset:
            c.modify_reference(m, (start or T + t0) - T)
    return x[2]


def test_satz_4_3_1_every_t0(setup) -> None:
    """For every t0 in 2..N+1, m = G_e,t0 e_T from T+t0 on restores C x̂_{T+2} exactly."""
    d, W = setup
    T = 150
    rng = np.random.default_rng(7)
    e_T = rng.normal(scale=[[3e-3], [2e-2], [1e-3]], size=(3, 2))
    p_undisturbed = _zmp_T2(d, W, T)
    p_plain = _zmp_T2(d, W, T, e_T)
    worst, worst_wrong = 0.0, np.inf
    for t0 in range(2, d.N + 2):
        m = modification(d, e_T, t0)
        p_mod = _zmp_T2(d, W, T, e_T, m, t0)
        worst = max(worst, float(np.abs(p_mod - p_undisturbed).max()))
        if t0 <= d.N:  # the same m started one sample late must not satisfy (4.7)
            p_late = _zmp_T2(d, W, T, e_T, m, t0, start=T + t0 + 1)
            worst_wrong = min(worst_wrong, float(np.abs(p_late - p_undisturbed).max()))
    print(f"ZMP error at T+2 without modification {np.abs(p_plain - p_undisturbed).max():.3g} m")
    print(f"max over t0 = 2..{d.N + 1}: |ZMP(T+2) mod - undisturbed| = {worst:.3g} m")
    print(f"min over t0 of the error when starting one sample late: {worst_wrong:.3g} m")
    assert np.abs(p_plain - p_undisturbed).max() > 1e-4
    assert worst < 1e-9
    assert worst_wrong > 1e-6


def test_reference_offset_helper_equals_buffer(setup) -> None:
    """Passing reference_offset(m, t0) as ref_offset at T+1 gives the same ZMP at T+2."""
    d, W = setup
    T, t0 = 150, 25
    e_T = np.array([[-3e-3, 1e-3], [-5e-3, 2e-3], [1e-6, 0.0]])
    m = modification(d, e_T, t0)
    a = _zmp_T2(d, W, T, e_T, m, t0)
    b = _zmp_T2(d, W, T, e_T, m, t0, via_offset=True)
    print("ZMP(T+2) buffer", a, "ref_offset", b)
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(d.modification(e_T, t0), m)
    off = reference_offset(d, m, t0)
    assert np.all(off[: t0 - 1] == 0) and np.all(off[t0 - 1 :] == m)


def test_buffer_reproduces_explicit_offsets(setup) -> None:
    """The controller's closed-form modification buffer equals explicit shifted offset windows."""
    d, W = setup
    a, b = ZmpIpController(d), ZmpIpController(d)
    events = {
        100: (np.array([0.01, -0.02]), 30),
        105: (np.array([-0.005, 0.003]), 2),
        110: (np.array([0.002, 0.001]), d.N + 1),
    }
    offset = np.zeros((W.shape[0] + d.N + 2, 2))  # absolute-sample offsets
    for k in range(200):
        xa = a.step(W[k])
        xb = b.step(W[k], None, offset[k : k + d.N + 1])
        if k in events:
            m, t0 = events[k]
            a.modify_reference(m, t0)
            offset[k + t0 :] += m
            np.testing.assert_allclose(a.reference_offset, offset[k + 1 : k + d.N + 2], atol=1e-15)
    print("max |x_buffer - x_explicit|", np.abs(xa - xb).max())
    np.testing.assert_allclose(xa, xb, rtol=0, atol=1e-12)


def test_example_4_3_2_fig_4_6() -> None:
    """Example 4.3.2: exact at T+2, tiny at T+1 (dissertation ≈ −0.0012 mm), larger at T+3."""
    ex = example_4_3_2(design(ControllerParams()))
    print(
        f"Fig. 4.6: ZMP(modified) - ZMP(undisturbed) at T+1 {ex['diff_T1'] * 1e3:+.5f} mm, "
        f"T+2 {ex['diff_T2'] * 1e3:+.2e} mm, T+3 {ex['diff_T3'] * 1e3:+.4f} mm "
        "(dissertation: T+1 about -0.0012 mm, T+2 zero)"
    )
    print("modifications (T, t0, m):", ex["mod"].m)
    assert abs(ex["diff_T2"]) < 1e-9
    assert 1e-7 < abs(ex["diff_T1"]) < 1e-5
    assert abs(ex["diff_T3"]) > 10 * abs(ex["diff_T1"])
    assert [(T, t0) for T, t0, _ in ex["mod"].m] == [(170, 25), (200, 30), (205, 25)]
    # with modification the estimated ZMP stays closer to the (modified) reference
    plain, mod = ex["plain"], ex["mod"]
    dev_plain = np.abs(plain.x[:-1, 2, 1] - plain.p_ref[:, 1]).max()
    dev_mod = np.abs(mod.x[:-1, 2, 1] - mod.p_ref[:, 1]).max()
    print(
        f"max |p̂ - p̂_ref|: without modification {dev_plain * 1e3:.1f} mm, "
        f"with {dev_mod * 1e3:.1f} mm"
    )
    assert dev_mod < dev_plain / 2


def test_gain_table_formula_and_bounds() -> None:
    """G_e rows follow 4.30 with the suffix sum from t0-1; t0 outside 2..N+1 is rejected."""
    d = design(ControllerParams(preview_samples=30))
    A, B, C = np.asarray(d.A), np.asarray(d.B), np.asarray(d.C)
    row = C @ (A - B * d.G_I @ C - B @ d.G_x[None, :])
    for t0 in (2, 17, 31):
        g = row[0] / (float((C @ B)[0, 0]) * d.G_d[t0 - 2 :].sum())
        np.testing.assert_allclose(gain(d, t0), g, rtol=1e-12)
    for bad in (1, 32, 2.5):
        with pytest.raises(ValueError, match="t0"):
            gain(d, bad)
    with pytest.raises(ValueError, match="finite"):
        modification(d, np.full((3, 2), np.inf), 5)
