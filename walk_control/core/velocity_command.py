"""Velocity-command filter in front of the pattern generator (Ch. 5.1 input ``(v_x, v_y, ω)``).

The pattern generator trusts its input; this filter is where bad commands stop:

- values beyond the per-axis limits are clamped (counted),
- NaN / inf in any axis rejects the whole command: the previous valid command is kept (counted),
- no valid command for ``timeout`` seconds gives the zero command, from which the pattern
  generator decelerates and stops with the feet side by side (counted once per timeout).

Every rejection is logged as a rate-limited warning. Time ``t`` is the caller's (sim time in
the graph), so the filter is deterministic and replayable. ROS-free.
"""

from __future__ import annotations

import logging
import math
import numbers
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from walk_control.core.params import (
    ParameterError,
    config_path,
    from_mapping,
    load_section,
    require_nonnegative,
    require_positive,
)

_LOG = logging.getLogger(__name__)

#: Section and key prefix in ``config/walk.yaml`` (``pattern_generator: cmd_limits.v_x`` ...).
SECTION = "pattern_generator"
PREFIX = "cmd_limits."


@dataclass(frozen=True)
class VelocityCommandParams:
    """Per-axis limits of the velocity command and its timeout.

    Limits are symmetric: ``|v_x| <= v_x`` etc. The pattern generator applies its own
    kinematic clamp (``v_x <= l_f / T_ss``, Ch. 5.1) on top; these are the operator limits.
    """

    v_x: float = field(default=0.15, metadata={"range": (0.0, 1.0), "doc": "max |v_x| [m/s]"})
    v_y: float = field(default=0.05, metadata={"range": (0.0, 1.0), "doc": "max |v_y| [m/s]"})
    omega: float = field(
        default=0.5, metadata={"range": (0.0, 5.0), "doc": "max |ω| (yaw rate) [rad/s]"}
    )
    timeout: float = field(
        default=0.5,
        metadata={"range": (0.01, 60.0), "doc": "no valid command for this long → zero [s]"},
    )
    warn_period: float = field(
        default=1.0,
        metadata={"range": (0.0, 3600.0), "doc": "at most one warning per kind per period [s]"},
    )

    def __post_init__(self) -> None:
        require_nonnegative(PREFIX + "v_x", self.v_x)
        require_nonnegative(PREFIX + "v_y", self.v_y)
        require_nonnegative(PREFIX + "omega", self.omega)
        require_positive(PREFIX + "timeout", self.timeout)
        require_nonnegative(PREFIX + "warn_period", self.warn_period)

    @classmethod
    def from_file(cls, path: str | Path | None = None) -> VelocityCommandParams:
        """Load from ``config/walk.yaml`` (section ``pattern_generator``, keys ``cmd_limits.*``).

        A missing shipped file gives the defaults; a named file must exist.
        """
        if path is None:
            try:
                path = config_path("walk.yaml")
            except ParameterError:
                return cls()
        return from_mapping(
            cls, load_section(path, SECTION), source=str(path), prefix=PREFIX, strict=True
        )


@dataclass(frozen=True)
class FilteredCommand:
    """The command the pattern generator gets, with what the filter did to it."""

    v_x: float  # [m/s]
    v_y: float  # [m/s]
    omega: float  # [rad/s]
    clamped: bool  # the latest accepted command was clamped on some axis
    rejected: bool  # the latest update was rejected (non-finite); the previous one is held
    timed_out: bool  # no valid command within the timeout: zero command
    age: float  # time since the last valid command [s] (inf before the first one)

    @property
    def is_zero(self) -> bool:
        return self.v_x == 0.0 and self.v_y == 0.0 and self.omega == 0.0


@dataclass
class VelocityCommandCounters:
    """Everything the filter counts (exposed for diagnostics and tests)."""

    updates: int = 0  # calls to update()
    accepted: int = 0  # finite commands taken (clamped or not)
    clamped: int = 0  # accepted commands with at least one axis clamped
    clamped_axes: dict[str, int] = field(default_factory=lambda: {"v_x": 0, "v_y": 0, "omega": 0})
    rejected: int = 0  # non-finite commands refused
    timeouts: int = 0  # transitions into the timed-out state
    out_of_order: int = 0  # updates with t earlier than the previous one (taken anyway)
    warnings: int = 0  # warnings actually emitted
    warnings_suppressed: int = 0  # warnings swallowed by the rate limit


class VelocityCommandFilter:
    """Clamp, reject and time out velocity commands; see the module docstring."""

    def __init__(
        self,
        params: VelocityCommandParams | None = None,
        *,
        warn: Callable[[str], None] | None = None,
    ) -> None:
        self.params = params or VelocityCommandParams()
        self.counters = VelocityCommandCounters()
        self._warn = warn or _LOG.warning
        self._last_warn: dict[str, float] = {}
        self._cmd = (0.0, 0.0, 0.0)
        self._t_valid = -math.inf
        self._t_last = -math.inf
        self._clamped = False
        self._rejected = False
        self._timed_out = True  # until the first valid command: stand still
        self._timeout_counted = True  # the start is not a timeout event

    # -- input -------------------------------------------------------------------------
    def update(self, t: float, v_x: float, v_y: float, omega: float) -> FilteredCommand:
        """Take a new command received at time ``t`` [s]; returns ``current(t)``."""
        c = self.counters
        c.updates += 1
        if not math.isfinite(t):
            c.rejected += 1
            self._rejected = True
            self._warn_limited("time", t, f"velocity command with non-finite time t={t!r}")
            return self.current(self._t_last if math.isfinite(self._t_last) else 0.0)
        if t < self._t_last:
            c.out_of_order += 1
        self._t_last = max(self._t_last, t)
        raw = (v_x, v_y, omega)
        if not all(_is_finite_number(v) for v in raw):
            c.rejected += 1
            self._rejected = True
            self._warn_limited(
                "nonfinite",
                t,
                f"velocity command rejected (non-finite): v_x={v_x!r} v_y={v_y!r} "
                f"omega={omega!r}; keeping ({self._cmd[0]:.3f}, {self._cmd[1]:.3f}, "
                f"{self._cmd[2]:.3f}) [{c.rejected} rejected so far]",
            )
            return self.current(t)
        p = self.params
        out = []
        clamped_names = []
        for name, value, lim in zip(
            ("v_x", "v_y", "omega"), raw, (p.v_x, p.v_y, p.omega), strict=True
        ):
            value = float(value)
            if value > lim or value < -lim:
                clamped_names.append(name)
                c.clamped_axes[name] += 1
                value = min(max(value, -lim), lim)
            out.append(value + 0.0)  # + 0.0 turns -0.0 into 0.0
        c.accepted += 1
        self._rejected = False
        self._clamped = bool(clamped_names)
        if clamped_names:
            c.clamped += 1
            self._warn_limited(
                "clamp",
                t,
                f"velocity command clamped on {', '.join(clamped_names)}: "
                f"({v_x:.3f}, {v_y:.3f}, {omega:.3f}) -> ({out[0]:.3f}, {out[1]:.3f}, "
                f"{out[2]:.3f}) [{c.clamped} clamped so far]",
            )
        self._cmd = (out[0], out[1], out[2])
        self._t_valid = t
        self._timed_out = False
        self._timeout_counted = False
        return self.current(t)

    # -- output ------------------------------------------------------------------------
    def current(self, t: float) -> FilteredCommand:
        """The filtered command at time ``t``: the last valid one, or zero after the timeout."""
        age = t - self._t_valid
        if not self._timed_out and age > self.params.timeout:
            self._timed_out = True
        if self._timed_out and not self._timeout_counted:
            self._timeout_counted = True
            self.counters.timeouts += 1
            self._warn_limited(
                "timeout",
                t,
                f"no valid velocity command for {age:.3f} s (> {self.params.timeout} s): "
                "stopping (zero command)",
            )
        if self._timed_out:
            return FilteredCommand(0.0, 0.0, 0.0, False, self._rejected, True, age)
        v_x, v_y, omega = self._cmd
        return FilteredCommand(v_x, v_y, omega, self._clamped, self._rejected, False, age)

    def reset(self) -> None:
        """Back to the stand-still state (counters are kept)."""
        self._cmd = (0.0, 0.0, 0.0)
        self._t_valid = -math.inf
        self._clamped = self._rejected = False
        self._timed_out = self._timeout_counted = True

    # -- helpers -----------------------------------------------------------------------
    def _warn_limited(self, key: str, t: float, text: str) -> None:
        """At most one warning per ``key`` per ``warn_period`` of command time."""
        last = self._last_warn.get(key)
        if last is not None and math.isfinite(t) and t - last < self.params.warn_period:
            self.counters.warnings_suppressed += 1
            return
        self._last_warn[key] = t if math.isfinite(t) else (last or 0.0)
        self.counters.warnings += 1
        self._warn(text)


def _is_finite_number(v: object) -> bool:
    """A real number (numpy scalars included, bools and strings not) that is finite."""
    return isinstance(v, numbers.Real) and not isinstance(v, bool) and math.isfinite(v)
