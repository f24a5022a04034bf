"""The step-modification error from the IMU CoM (walk_control.core.tipping)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from walk_control.core.params import ParameterError
from walk_control.core.preview_control import design, load_controller_params
from walk_control.core.tipping import TippingObserver, TippingParams, load_tipping_params

DT = 0.01


def _observer(**kw) -> TippingObserver:
    delay = kw.pop("measurement_delay", 0)
    return TippingObserver(TippingParams(**kw), measurement_delay=delay, dt=DT)


def test_walking_inside_the_deadband_gives_no_error() -> None:
    """A ±4 mm sway of the IMU CoM around the model (undisturbed walking) never modifies."""
    tip = _observer(deadband=0.005)
    tip.reset(np.zeros(2))
    total = np.zeros((3, 2))
    for k in range(400):
        sway = 0.004 * math.sin(2 * math.pi * k * DT / 0.38)
        e = tip.update(np.array([sway, -sway]), np.zeros(2))
        total += np.abs(e)
    assert np.all(total == 0.0)


def test_a_deviation_ramp_is_estimated_and_summed_to_the_state() -> None:
    """δ grows at 0.3 m/s (a push): the increments sum to the estimated (c_δ, ċ_δ), which
    converge to the true deviation; Satz 4.3.1's G_e turns that into the capture point."""
    tip = _observer(deadband=0.0, one_sided=False, max_deviation=10.0)  # a long ramp
    tip.reset(np.zeros(2))
    v = -0.3
    total = np.zeros((3, 2))
    for k in range(1, 60):
        total += tip.update(np.array([v * k * DT, 0.0]), np.zeros(2))
    c, cv = tip.deviation
    assert total[0, 0] == pytest.approx(c[0], abs=1e-12)
    assert total[1, 0] == pytest.approx(cv[0], abs=1e-12)
    assert cv[0] == pytest.approx(v, rel=1e-3)
    assert c[0] == pytest.approx(v * 59 * DT, abs=1e-4)
    assert np.all(total[:, 1] == 0.0) and np.all(total[2] == 0.0)
    # G_e,t0 e = (e_c + e_v / ω) G_e,t0[0]: the modification is the capture-point error
    G_e = design(load_controller_params()).G_e
    for t0 in (2, 22, 50):
        g = G_e[t0 - 2]
        assert g[1] / g[0] == pytest.approx(1.0 / tip.omega, rel=2e-3)


def test_one_sided_keeps_a_recovery_from_undoing_the_step() -> None:
    """δ goes out to −20 mm and back to 0: with ``one_sided`` only the way out modifies."""
    path = np.r_[np.linspace(0, -0.02, 20), np.linspace(-0.02, 0.0, 40), np.zeros(40)]
    sums = {}
    for one_sided in (True, False):
        tip = _observer(deadband=0.0, one_sided=one_sided)
        tip.reset(np.zeros(2))
        xi_sum = 0.0
        for d in path:
            e = tip.update(np.array([d, 0.0]), np.zeros(2))
            xi_sum += e[0, 0] + e[1, 0] / tip.omega
        sums[one_sided] = xi_sum
    assert sums[True] < -0.02  # the whole capture-point excursion on the way out
    assert abs(sums[False]) < 2e-3  # without it the recovery cancels it


def test_compares_with_the_model_com_the_sensors_show() -> None:
    """With ``measurement_delay`` d the IMU CoM of tick k is compared with ĉ_{k-d}: a model
    moving at constant speed and a robot following it d ticks late show no deviation."""
    d = 2
    tip = _observer(deadband=0.0, measurement_delay=d, one_sided=False)
    tip.reset(np.zeros(2))
    model = [np.array([0.001 * k, 0.0]) for k in range(200)]  # ĉ_{k+1} handed on at tick k
    for k in range(1, 200):
        shown = model[k - 1 - d] if k - 1 - d >= 0 else np.zeros(2)
        e = tip.update(shown, model[k])
        assert np.all(e == 0.0)


def test_bad_input_is_rejected_and_counted() -> None:
    tip = _observer(deadband=0.0)
    tip.reset(np.zeros(2))
    e = tip.update(np.array([math.nan, 0.0]), np.zeros(2))
    assert np.all(e == 0.0) and tip.rejected == 1
    e = tip.update(np.zeros(2), np.array([math.inf, 0.0]))
    assert np.all(e == 0.0) and tip.rejected == 2
    assert np.all(np.isfinite(tip.deviation[0]))


def test_no_imu_com_is_no_deviation_and_not_a_rejection() -> None:
    """A controller whose CoM source is not the IMU hands on ``None``: no e_T, nothing counted,
    and the model history still follows (the first IMU CoM after it compares with the right
    sample)."""
    tip = _observer(deadband=0.0, measurement_delay=1)
    tip.reset(np.zeros(2))
    for k in range(5):
        assert not np.any(tip.update(None, np.array([0.01 * k, 0.0])))
    assert tip.rejected == 0
    e = tip.update(np.array([0.03, 0.0]), np.array([0.05, 0.0]))  # shows model[3] = 0.03
    assert tip.rejected == 0 and not np.any(e)


@pytest.mark.parametrize(
    "kw",
    [{"pole": 1.0}, {"pole": -0.1}, {"deadband": -0.001}, {"deadband": math.nan}, {"enabled": 1}],
)
def test_params_are_validated(kw) -> None:
    with pytest.raises(ParameterError):
        TippingParams(**kw)


def test_shipped_params_load() -> None:
    p = load_tipping_params()
    assert p.enabled and 0.0 <= p.pole < 1.0 and p.deadband > 0


def test_implausible_deviation_is_rejected_not_used() -> None:
    """An IMU CoM a metre from the model (a corrupted message) gives no e_T and is counted."""
    obs = _observer(measurement_delay=1)
    com = np.zeros(2)
    obs.reset(com)
    for _ in range(3):
        assert not np.any(obs.update(com, com))
    e = obs.update(np.array([1.0, 0.0]), com)
    assert obs.rejected == 1 and not np.any(e)
    with pytest.raises(ParameterError):
        TippingParams(max_deviation=0.0)


def test_the_fast_gait_has_its_own_deadband() -> None:
    """A ±8 mm sagittal sway (the fast forward gait's steady pattern) modifies with the base
    deadband and not with the fast one; the base deadband is unchanged for other steps."""
    p = TippingParams(deadband=0.005, fast_t_ss=(0.26,), fast_deadband_sagittal=0.012)
    totals = {}
    # walking along world x, then along world y (stance foot yaw pi/2): the fast deadband is
    # along the foot, whichever way it points
    for name, fast, axis in [("base", None, 0), ("fast", 0.0, 0), ("fast90", math.pi / 2, 1)]:
        tip = TippingObserver(p, dt=DT)
        tip.reset(np.zeros(2))
        total = np.zeros((3, 2))
        for k in range(400):
            sway = np.zeros(2)
            sway[axis] = 0.008 * math.sin(2 * math.pi * k * DT / 0.28)
            total += np.abs(tip.update(sway, np.zeros(2), fast))
        totals[name] = total
    assert totals["base"][0, 0] > 0
    assert np.all(totals["fast"] == 0.0) and np.all(totals["fast90"] == 0.0)
    # across the foot the lateral deadband (5 mm) applies: the same sway modifies
    tip = TippingObserver(p, dt=DT)
    tip.reset(np.zeros(2))
    across = sum(
        np.abs(tip.update(np.array([0.008 * math.sin(k / 4.5), 0.0]), np.zeros(2), math.pi / 2))
        for k in range(400)
    )
    assert across[0, 0] > 0
    tip = TippingObserver(p, dt=DT)
    assert tip.fast(0.26) and not tip.fast(0.30) and not tip.fast(0.24) and not tip.fast(None)
    assert not TippingObserver(TippingParams(), dt=DT).fast(0.26)  # 0: off


@pytest.mark.parametrize(
    "kw",
    [
        {"fast_t_ss": (-0.1,)},
        {"fast_t_ss": (0.0,)},
        {"fast_deadband_sagittal": -0.001},
        {"fast_deadband_lateral": math.nan},
    ],
)
def test_fast_deadband_params_are_validated(kw) -> None:
    with pytest.raises(ParameterError):
        TippingParams(**kw)


def test_fast_deadband_never_applies_to_the_base_gait() -> None:
    from dataclasses import replace

    from walk_control.core.stages import WalkParams, load_walk_params

    p = load_walk_params()
    assert set(p.tipping.fast_t_ss) <= set(p.pattern.speed_t_ss)  # the shipped faster levels
    with pytest.raises(ParameterError, match="base gait"):
        WalkParams(tipping=replace(p.tipping, fast_t_ss=(0.26, p.pattern.t_ss)))
