"""Velocity-command filter in front of the pattern generator (Ch. 5.1 input ``(v_x, v_y, ω)``).

The pattern generator trusts its input; this filter is where bad commands stop:

- a command outside the sustainable envelope is scaled back onto it along its own direction
  (counted): the envelope is the ellipsoid ``(v_x/V_x)² + (v_y/V_y)² + (ω/Ω)² <= 1``
  (``V_x`` forward or backward by the sign of ``v_x``), measured with
  :mod:`walk_control.tools.envelope` (docs/operations.md): forward and turning share the
  swing foot's reach, so their corner (0.25 m/s with −0.5 rad/s) toppled the robot;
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
from collections.abc import Callable, Sequence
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
    """The sustainable envelope of the velocity command (see the module docstring) and its
    timeout: each limit is what the gait reaches on that axis alone, and a combination is
    scaled back along its direction onto the ellipsoid through the three limits. The limits are the
    achieved speeds, not only the commanded ones: the pattern generator's step limits
    (``max_step_x`` per half cycle) bound what is reached.
    """

    v_x: float = field(
        default=0.15, metadata={"range": (0.0, 1.0), "doc": "max forward v_x [m/s]"}
    )
    v_x_backward: float = field(
        default=0.10, metadata={"range": (0.0, 1.0), "doc": "max backward |v_x| [m/s]"}
    )
    v_y: float = field(default=0.05, metadata={"range": (0.0, 1.0), "doc": "max |v_y| [m/s]"})
    omega: float = field(
        default=0.5, metadata={"range": (0.0, 5.0), "doc": "max |ω| (yaw rate) [rad/s]"}
    )
    exponent: float = field(
        default=2.0,
        metadata={
            "range": (1.0, 2.0),
            "doc": "e of the envelope (|v_x/V_x|^e + |v_y/V_y|^e + |ω/Ω|^e <= 1): 2 is the "
            "ellipsoid, below 2 the combinations shrink and the axis limits stay",
        },
    )
    fast_v_x: float = field(
        default=0.0,
        metadata={
            "range": (0.0, 1.0),
            "doc": "forward limit of the fast-forward region [m/s]: a second, narrow "
            "ellipsoid through (fast_v_x, fast_v_y, fast_omega); a command inside either is "
            "accepted (0: no such region)",
        },
    )
    fast_v_y: float = field(
        default=0.0, metadata={"range": (0.0, 1.0), "doc": "|v_y| limit of the fast region"}
    )
    fast_omega: float = field(
        default=0.0, metadata={"range": (0.0, 5.0), "doc": "|ω| limit of the fast region"}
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
        require_nonnegative(PREFIX + "v_x_backward", self.v_x_backward)
        require_nonnegative(PREFIX + "v_y", self.v_y)
        require_nonnegative(PREFIX + "omega", self.omega)
        if not 1.0 <= self.exponent <= 2.0:
            raise ParameterError(f"{PREFIX}exponent must be in [1, 2], got {self.exponent!r}")
        require_nonnegative(PREFIX + "fast_v_x", self.fast_v_x)
        require_nonnegative(PREFIX + "fast_v_y", self.fast_v_y)
        require_nonnegative(PREFIX + "fast_omega", self.fast_omega)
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
    clamped: bool  # the latest accepted command was scaled back onto the envelope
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
            kept = self.current(t)  # what the walk gets now (zero once timed out)
            self._warn_limited(
                "nonfinite",
                t,
                f"velocity command rejected (non-finite): v_x={v_x!r} v_y={v_y!r} "
                f"omega={omega!r}; keeping ({kept.v_x:.3f}, {kept.v_y:.3f}, "
                f"{kept.omega:.3f}){' (timed out)' if kept.timed_out else ''} "
                f"[{c.rejected} rejected so far]",
            )
            return kept
        out, clamped_names = envelope_clamp(self.params, float(v_x), float(v_y), float(omega))
        for name in clamped_names:
            c.clamped_axes[name] += 1
        c.accepted += 1
        self._rejected = False
        self._clamped = bool(clamped_names)
        if clamped_names:
            c.clamped += 1
            self._warn_limited(
                "clamp",
                t,
                f"velocity command scaled onto the envelope (beyond on "
                f"{', '.join(clamped_names)}): "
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
        self._t_last = -math.inf  # a reset restarts time: no out-of-order count
        self._last_warn.clear()
        self._clamped = self._rejected = False
        self._timed_out = self._timeout_counted = True

    # -- helpers -----------------------------------------------------------------------
    def _warn_limited(self, key: str, t: float, text: str) -> None:
        """At most one warning per ``key`` per ``warn_period`` of command time."""
        last = self._last_warn.get(key)
        # time going back (a simulation reset) starts the period again: never silent for good
        if last is not None and math.isfinite(t) and 0.0 <= t - last < self.params.warn_period:
            self.counters.warnings_suppressed += 1
            return
        self._last_warn[key] = t if math.isfinite(t) else (last or 0.0)
        self.counters.warnings += 1
        self._warn(text)


def envelope_clamp(
    p: VelocityCommandParams, v_x: float, v_y: float, omega: float
) -> tuple[tuple[float, float, float], list[str]]:
    """``(v_x, v_y, ω)`` scaled by one factor onto the envelope if outside (direction kept),
    and the non-zero axes of a scaled command. An axis with limit 0 is dropped first.

    With a fast-forward region (``fast_v_x`` > 0) the envelope is the union of the two
    ellipsoids: forward alone sustains more than forward with turning or sideways (one
    ellipsoid through the fast forward limit accepts corners that fall), so a forward
    command is scaled by the larger of the two factors."""
    out, names = _ellipsoid_clamp(p, v_x, v_y, omega)
    if not names or p.fast_v_x <= 0.0 or not v_x > 0.0:
        return out, names
    lims = (p.fast_v_x, p.fast_v_y, p.fast_omega)
    vals = (v_x, v_y, omega)
    if any(v != 0.0 and lim <= 0.0 for v, lim in zip(vals, lims, strict=True)):
        return out, names  # an axis the fast region does not allow
    big, unit, m = _ray_norm(vals, lims, 2.0)
    if big * m <= 1.0:
        return (v_x + 0.0, v_y + 0.0, omega + 0.0), []
    fast = (unit[0] / m + 0.0, unit[1] / m + 0.0, unit[2] / m + 0.0)  # on the fast surface
    return (fast, names) if fast[0] > out[0] else (out, names)


def _ellipsoid_clamp(
    p: VelocityCommandParams, v_x: float, v_y: float, omega: float
) -> tuple[tuple[float, float, float], list[str]]:
    """The clamp onto the ellipsoid through ``v_x``/``v_x_backward``, ``v_y``, ``omega``."""
    lim_x = p.v_x if v_x >= 0 else p.v_x_backward
    vals = [v_x, v_y, omega]
    lims = (lim_x, p.v_y, p.omega)
    names = [n for n, v in zip(("v_x", "v_y", "omega"), vals, strict=True) if v != 0.0]
    dropped = False
    for i, lim in enumerate(lims):
        if lim <= 0.0 and vals[i] != 0.0:
            vals[i], dropped = 0.0, True
    if max(abs(v) for v in vals) == 0.0:
        return (0.0, 0.0, 0.0), names
    big, unit, n = _ray_norm(vals, lims, p.exponent)
    if big * n <= 1.0 and not dropped:
        return (v_x + 0.0, v_y + 0.0, omega + 0.0), []  # + 0.0 turns -0.0 into 0.0
    if big * n <= 1.0:  # only an axis with limit 0 was dropped
        return (vals[0] + 0.0, vals[1] + 0.0, vals[2] + 0.0), names
    return (unit[0] / n + 0.0, unit[1] / n + 0.0, unit[2] / n + 0.0), names


def _ray_norm(
    vals: Sequence[float], lims: Sequence[float], e: float
) -> tuple[float, list[float], float]:
    """``(big, unit, n)``: the command ``vals`` = ``big · unit`` with ``max |unit| = 1``
    (normalised first: 1e308 must not overflow the norm), and the envelope norm of ``unit``,
    ``(Σ |u/lim|^e)^(1/e)`` over its non-zero axes; the command is inside if ``big · n ≤ 1``
    and ``unit / n`` is its point on the surface."""
    big = max(abs(v) for v in vals)
    unit = [v / big for v in vals]
    s = sum(abs(u / lim) ** e for u, lim in zip(unit, lims, strict=True) if u != 0.0)
    return big, unit, (math.sqrt(s) if e == 2.0 else s ** (1.0 / e))


def _is_finite_number(v: object) -> bool:
    """A real number (numpy scalars included, bools and strings not) that is finite."""
    if type(v) is float:  # the usual case, without the ABC check
        return math.isfinite(v)
    return isinstance(v, numbers.Real) and not isinstance(v, bool) and math.isfinite(v)
