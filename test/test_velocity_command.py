"""Velocity-command filter: clamping, rejection of non-finite commands, timeout, warnings."""

from __future__ import annotations

import math

import numpy as np
import pytest

from walk_control.core.params import ParameterError
from walk_control.core.velocity_command import (
    VelocityCommandFilter,
    VelocityCommandParams,
    envelope_clamp,
)

P = VelocityCommandParams(v_x=0.1, v_y=0.05, omega=0.4, timeout=0.5, warn_period=1.0)


def make() -> tuple[VelocityCommandFilter, list[str]]:
    warnings: list[str] = []
    return VelocityCommandFilter(P, warn=warnings.append), warnings


def test_valid_command_passes_unchanged() -> None:
    """A command within the limits comes out unchanged and unflagged."""
    f, warnings = make()
    out = f.update(0.0, 0.08, -0.02, 0.1)
    print(out, f.counters)
    assert (out.v_x, out.v_y, out.omega) == (0.08, -0.02, 0.1)
    assert not (out.clamped or out.rejected or out.timed_out)
    assert f.counters.accepted == 1 and f.counters.clamped == 0 and warnings == []


def _norm(p: VelocityCommandParams, v: tuple[float, float, float]) -> float:
    lim_x = p.v_x if v[0] >= 0 else p.v_x_backward
    return math.sqrt((v[0] / lim_x) ** 2 + (v[1] / p.v_y) ** 2 + (v[2] / p.omega) ** 2)


def test_clamp_keeps_direction_onto_the_envelope() -> None:
    """A command outside the ellipsoid through the limits is scaled by one factor onto it
    (its direction kept, not each axis saturated at its corner); counted per axis."""
    f, warnings = make()
    out = f.update(0.0, 0.3, -0.2, 2.0)
    got = (out.v_x, out.v_y, out.omega)
    print(out, f.counters.clamped_axes, warnings)
    assert _norm(P, got) == pytest.approx(1.0, abs=1e-12)
    assert np.allclose(np.cross(got, (0.3, -0.2, 2.0)), 0.0, atol=1e-15)  # same direction
    assert got[0] > 0 and got[1] < 0 and got[2] > 0 and out.clamped
    out = f.update(0.1, -0.5, 0.01, 0.0)  # backward: v_x_backward is the limit
    assert _norm(P, (out.v_x, out.v_y, out.omega)) == pytest.approx(1.0, abs=1e-12)
    assert out.v_y / out.v_x == pytest.approx(0.01 / -0.5) and out.omega == 0.0
    assert f.counters.clamped == 2
    assert f.counters.clamped_axes == {"v_x": 2, "v_y": 2, "omega": 1}
    assert len(warnings) == 1  # second clamp within warn_period is suppressed
    assert f.counters.warnings_suppressed == 1
    out = f.update(0.2, 0.05, 0.0, 0.0)  # inside: unchanged
    assert not out.clamped and out.v_x == 0.05
    # 1e308 does not overflow the norm: the limit along that axis
    out = f.update(0.3, 1e308, 0.0, 0.0)
    assert (out.v_x, out.v_y, out.omega) == (P.v_x, 0.0, 0.0)


def test_shipped_envelope_scales_the_corner_that_toppled_the_robot() -> None:
    """0.25 m/s with -0.5 rad/s (fell at 3.4 s, tools/envelope.py) is scaled to the point of
    the shipped envelope in that direction ((0.156, -0.312) walked; docs/operations.md);
    the demo's commands are inside and pass unchanged."""
    p = VelocityCommandParams.from_file()
    f = VelocityCommandFilter(p)
    out = f.update(0.0, 0.25, 0.0, -0.5)
    print(p, out)
    assert out.omega / out.v_x == pytest.approx(-2.0)
    e = p.exponent  # on the shipped surface, inside the ellipsoid's (0.156, -0.312)
    assert (out.v_x / p.v_x) ** e + (-out.omega / p.omega) ** e == pytest.approx(1.0)
    assert out.v_x <= 0.156 + 1e-3 and out.clamped
    for cmd in ((0.1, 0.0, 0.0), (0.0, 0.05, 0.0), (0.0, 0.0, 0.3), (0.07, 0.035, 0.0)):
        out = f.update(1.0, *cmd)
        assert (out.v_x, out.v_y, out.omega) == cmd and not out.clamped


def test_fast_forward_region_is_a_second_ellipsoid() -> None:
    """With ``fast_v_x`` the envelope is the union of the two ellipsoids: fast forward alone
    passes, a fast command with turning is scaled by the larger factor of the two (onto the
    turning ellipsoid when that keeps more), direction kept; backward is unaffected."""
    p = VelocityCommandParams(
        v_x=0.2, v_x_backward=0.18, v_y=0.12, omega=0.5, fast_v_x=0.32, fast_v_y=0.02,
        fast_omega=0.1,
    )  # fmt: skip
    f = VelocityCommandFilter(p, warn=lambda _t: None)

    def cmd(*v: float) -> tuple[float, float, float]:
        o = f.update(0.0, *v)
        return (o.v_x, o.v_y, o.omega)

    assert cmd(0.3, 0.0, 0.0) == (0.3, 0.0, 0.0)  # inside the fast region only
    assert cmd(0.25, 0.005, 0.03) == (0.25, 0.005, 0.03)
    assert cmd(0.5, 0.0, 0.0) == pytest.approx((0.32, 0.0, 0.0))
    assert cmd(1e308, 0.0, 0.0) == pytest.approx((0.32, 0.0, 0.0))  # no overflow
    # forward with strong turning: the turning ellipsoid keeps more of it
    got = cmd(0.32, 0.0, 0.5)
    assert _norm(p, got) == pytest.approx(1.0) and got[2] / got[0] == pytest.approx(0.5 / 0.32)
    # a little turning at speed: the fast ellipsoid keeps more
    got = cmd(0.32, 0.0, 0.1)
    fast = math.hypot(got[0] / 0.32, got[2] / 0.1)
    assert fast == pytest.approx(1.0) and got[0] > 0.2 and f.current(0.0).clamped
    assert cmd(-0.3, 0.0, 0.0) == pytest.approx((-0.18, 0.0, 0.0))  # backward: as before
    # a fast region inside the ellipsoid is redundant, not an error (an opened filter, or
    # v_x raised at run time past it, must still be valid)
    wide = VelocityCommandParams(v_x=1.0, fast_v_x=0.32, fast_v_y=0.03, fast_omega=0.15)
    assert envelope_clamp(wide, 0.9, 0.0, 0.0) == ((0.9, 0.0, 0.0), [])
    with pytest.raises(ParameterError, match="fast_v_x"):
        VelocityCommandParams(fast_v_x=-0.1)


@pytest.mark.parametrize(
    "bad",
    [(math.nan, 0.0, 0.0), (0.0, math.inf, 0.0), (0.0, 0.0, -math.inf), (0.0, 0.0, "0.1")],
)
def test_nonfinite_rejected_previous_kept(bad: tuple) -> None:
    """NaN/inf (or a non-number) in any axis rejects the whole command; the last is held."""
    f, warnings = make()
    f.update(0.0, 0.05, 0.01, 0.2)
    out = f.update(0.1, *bad)
    print(bad, out, f.counters, warnings)
    assert (out.v_x, out.v_y, out.omega) == (0.05, 0.01, 0.2)
    assert out.rejected and not out.timed_out
    assert f.counters.rejected == 1 and f.counters.accepted == 1
    assert len(warnings) == 1 and "rejected" in warnings[0]
    # The rejected command does not refresh the timeout: 0.5 s after the last valid one, stop.
    assert f.current(0.49).v_x == 0.05
    assert f.current(0.51).is_zero


def test_rejection_warnings_rate_limited() -> None:
    """A stream of NaN commands warns once per warn_period but counts every one."""
    f, warnings = make()
    f.update(0.0, 0.05, 0.0, 0.0)
    for i in range(1, 31):  # 30 NaN commands at 10 Hz over 3 s, with valid ones in between
        f.update(i * 0.1, math.nan, 0.0, 0.0)
        f.update(i * 0.1 + 0.01, 0.05, 0.0, 0.0)
    print(f.counters, len(warnings))
    assert f.counters.rejected == 30
    assert len(warnings) == 3  # t = 0.1, 1.1, 2.1
    assert f.counters.warnings_suppressed == 27


def test_timeout_gives_zero_and_resumes() -> None:
    """No valid command for > timeout: zero command, counted once; a new command resumes."""
    f, warnings = make()
    out = f.current(0.0)
    assert out.is_zero and out.timed_out  # nothing received yet: stand still
    f.update(1.0, 0.05, 0.0, 0.1)
    assert f.current(1.5).v_x == 0.05  # exactly at the timeout still valid
    out = f.current(1.5001)
    print(out, f.counters, warnings)
    assert out.is_zero and out.timed_out
    for t in (1.6, 2.0, 3.0):
        assert f.current(t).is_zero
    assert f.counters.timeouts == 1
    assert sum("stopping" in w for w in warnings) == 1
    out = f.update(3.1, 0.02, 0.0, 0.0)
    assert out.v_x == 0.02 and not out.timed_out
    assert f.current(3.7).timed_out and f.counters.timeouts == 2


def test_numpy_scalars_accepted_and_negative_zero_normalised() -> None:
    """Numpy scalars are numbers; -0.0 comes out as 0.0."""
    f, _ = make()
    out = f.update(0.0, np.float32(0.05), np.float64(-0.0), -0.0)
    print(out)
    assert out.v_x == pytest.approx(0.05) and math.copysign(1.0, out.v_y) == 1.0
    assert not out.rejected


def test_nonfinite_time_rejected() -> None:
    """A command with a NaN time is rejected without touching the held command."""
    f, warnings = make()
    f.update(0.0, 0.05, 0.0, 0.0)
    out = f.update(math.nan, 0.1, 0.0, 0.0)
    print(out, warnings)
    assert out.v_x == 0.05 and out.rejected and f.counters.rejected == 1


@pytest.mark.parametrize(
    "kwargs", [{"v_x": -0.1}, {"omega": math.nan}, {"timeout": 0.0}, {"v_y": math.inf}]
)
def test_params_validation(kwargs: dict) -> None:
    """Bad limits raise ParameterError naming the cmd_limits key."""
    with pytest.raises(ParameterError) as err:
        VelocityCommandParams(**kwargs)
    print(err.value)
    assert f"cmd_limits.{next(iter(kwargs))}" in str(err.value)


def test_params_from_file(tmp_path) -> None:
    """cmd_limits.* under pattern_generator (merged with /**) load; unknown keys fail loudly."""
    path = tmp_path / "walk.yaml"
    path.write_text(
        "/**:\n  ros__parameters:\n    dt: 0.01\n"
        "pattern_generator:\n  ros__parameters:\n"
        "    cmd_limits:\n      v_x: 0.2\n      omega: 1\n"
    )
    p = VelocityCommandParams.from_file(path)
    print(p)
    assert p.v_x == 0.2 and p.omega == 1.0 and p.v_y == VelocityCommandParams().v_y
    path.write_text("pattern_generator:\n  ros__parameters:\n    cmd_limits:\n      v_z: 0.2\n")
    with pytest.raises(ParameterError, match="v_z"):
        VelocityCommandParams.from_file(path)


def test_params_from_shipped_config() -> None:
    """The shipped config/walk.yaml (or the defaults, if it has no cmd_limits) validates."""
    p = VelocityCommandParams.from_file()
    print(p)
    assert p.timeout > 0 and p.v_x >= 0 and p.v_y >= 0 and p.omega >= 0


def test_warnings_after_time_goes_back_and_kept_command_after_timeout() -> None:
    """After a simulation reset (time back to 0) the filter warns again (it used to stay
    silent until sim time caught up); a NaN after a timeout names the zero it keeps."""
    f, warnings = make()
    f.update(5.0, 0.05, 0.0, 0.0)
    f.update(5.1, math.nan, 0.0, 0.0)  # warned
    f.update(5.2, math.nan, 0.0, 0.0)  # suppressed (within warn_period)
    assert sum("non-finite" in w for w in warnings) == 1
    f.update(0.0, math.nan, 0.0, 0.0)  # time went back without reset(): warns again
    assert sum("non-finite" in w for w in warnings) == 2
    f.reset()
    f.update(0.1, math.nan, 0.0, 0.0)
    assert sum("non-finite" in w for w in warnings) == 3
    f.update(1.0, 0.05, 0.0, 0.0)
    f.current(2.0)  # timed out
    f.update(3.5, math.nan, 0.0, 0.0)
    print(warnings[-1])
    assert "keeping (0.000, 0.000, 0.000) (timed out)" in warnings[-1]


def test_envelope_surface_points_and_tracking_rule() -> None:
    """The envelope tool's surface: 26 cube directions on the shipped envelope (each passes
    the filter unchanged, and 1 % more along it is clamped), plus the fast region's own
    forward points; the tracking rule is per axis with the speed experiment's tolerance."""
    from walk_control.tools.envelope import surface_commands, tracks

    p = VelocityCommandParams.from_file()
    pts = surface_commands(p)
    assert len(pts) == len(set(pts)) >= 26 and (p.fast_v_x, 0.0, 0.0) in pts
    for c in pts:
        assert envelope_clamp(p, *c)[0] == pytest.approx(c, abs=1e-4)
        assert envelope_clamp(p, *(1.01 * v for v in c))[1], c  # just outside: clamped
    assert tracks((0.2, 0.0, 0.5), (0.185, 0.009, 0.54))
    assert not tracks((0.2, 0.0, 0.5), (0.17, 0.0, 0.5))  # 15 % short
    assert not tracks((0.2, 0.0, 0.0), (0.2, 0.02, 0.0))  # drifts sideways
    assert not tracks((0.2, 0.0, 0.0), (math.nan, 0.0, 0.0))
