"""Velocity-command filter: clamping, rejection of non-finite commands, timeout, warnings."""

from __future__ import annotations

import math

import numpy as np
import pytest

from walk_control.core.params import ParameterError
from walk_control.core.velocity_command import (
    VelocityCommandFilter,
    VelocityCommandParams,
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


def test_clamped_per_axis_and_counted() -> None:
    """Values beyond the limits are clamped to ±limit on each axis, counted per axis."""
    f, warnings = make()
    out = f.update(0.0, 0.3, -0.2, 2.0)
    print(out, f.counters.clamped_axes, warnings)
    assert (out.v_x, out.v_y, out.omega) == (P.v_x, -P.v_y, P.omega)
    assert out.clamped
    out = f.update(0.1, -0.5, 0.01, 0.0)
    assert (out.v_x, out.v_y, out.omega) == (-P.v_x, 0.01, 0.0)
    assert f.counters.clamped == 2
    assert f.counters.clamped_axes == {"v_x": 2, "v_y": 1, "omega": 1}
    assert len(warnings) == 1  # second clamp within warn_period is suppressed
    assert f.counters.warnings_suppressed == 1
    out = f.update(0.2, 0.05, 0.0, 0.0)
    assert not out.clamped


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
    f.update(1.0, 0.1, 0.0, 0.1)
    assert f.current(1.5).v_x == 0.1  # exactly at the timeout still valid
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
