"""Swing-leg trajectories (dissertation 5.4): B-spline foot motion from lift-off to touchdown.

The swing foot moves along the straight line from its lift-off footprint to its touchdown
footprint (x, y and yaw together) with a *progress* profile ``u(s)``, and up and down with a
*height* profile ``h(s)``, ``s = τ / T_ss ∈ [0, 1]``. Both are clamped B-splines (degree and
control points configurable, 5.4: "Grad und Anzahl der Kontrollpunkte wählbar"; positions of the
control points along the line and their heights freely adjustable). The height profile is
scaled so that its maximum is exactly ``step_height``. The default control points finish the
horizontal motion before the descent ends, so the foot is lowered with almost no forward motion
("für den Fall, dass er zu früh den Boden berührt", Fig. 5.4).

Clamped splines interpolate their end control points, so the trajectory starts at the lift-off
pose and ends at the touchdown pose exactly; repeated end points give zero velocity there.

Moving target (step modification during the swing, 4.3 / 5.4): the change ``Δ`` of the target
at phase ``s_c`` is blended in with the remaining progress,
``w(s) = (u(s) − u(s_c)) / (1 − u(s_c))``: position-continuous, done when the foot lands, and
keeps "no horizontal motion at the end". If the horizontal motion is already (almost) done,
a smoothstep in time over the remaining swing is used instead.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.interpolate import BSpline

from walk_control.core.params import (
    ParameterError,
    from_mapping,
    require_finite,
    require_int_at_least,
    require_nonnegative,
    walk_section,
)

SECTION = "swing_leg"


@dataclass(frozen=True)
class SwingParams:
    """Swing-foot B-spline shape (5.4). ``control_progress`` ∈ [0, 1] along the step line,
    ``control_height`` relative heights (scaled to ``step_height``); same length."""

    # ranges: the Nao's leg lifts a sole a few cm at walking height (Aldebaran's walk allows
    # 0.005..0.04 m); 1e5 grid points scale the profile to 1e-9 of the peak
    step_height: float = field(
        default=0.02,
        metadata={"doc": "[m] peak height of the sole above the ground", "range": (0.0, 0.04)},
    )
    degree: int = field(default=3, metadata={"doc": "B-spline degree (5.4)", "range": (1, 9)})
    control_progress: tuple[float, ...] = field(
        default=(0.0, 0.0, 0.0, 0.15, 0.6, 1.0, 1.0, 1.0, 1.0, 1.0),
        metadata={"doc": "control points along the step line, 0 = lift-off, 1 = touchdown"},
    )
    control_height: tuple[float, ...] = field(
        default=(0.0, 0.0, 0.6, 1.0, 1.0, 1.0, 0.7, 0.3, 0.0, 0.0),
        metadata={"doc": "relative control-point heights, scaled so the peak is step_height"},
    )
    samples_for_peak: int = field(
        default=2001,
        metadata={"doc": "grid used to scale the height profile", "range": (11, 100_000)},
    )

    def __post_init__(self) -> None:
        require_nonnegative("step_height", self.step_height)
        require_int_at_least("degree", self.degree, 1)
        n = len(self.control_progress)
        if len(self.control_height) != n:
            raise ParameterError(
                f"control_height must have as many entries as control_progress ({n}), "
                f"got {len(self.control_height)}"
            )
        if n < self.degree + 1:
            raise ParameterError(f"need at least degree+1 = {self.degree + 1} control points")
        require_finite("control_progress", self.control_progress)
        require_finite("control_height", self.control_height)
        cp = self.control_progress
        if cp[0] != 0.0 or cp[-1] != 1.0:
            raise ParameterError("control_progress must start at 0 and end at 1")
        if any(b < a for a, b in itertools.pairwise(cp)):
            raise ParameterError("control_progress must be non-decreasing (no backward motion)")
        ch = self.control_height
        if ch[0] != 0.0 or ch[-1] != 0.0:
            raise ParameterError("control_height must start and end at 0 (on the ground)")
        if min(ch) < 0 or not (max(ch) > 0):
            raise ParameterError("control_height must be >= 0 with a positive maximum")
        require_int_at_least("samples_for_peak", self.samples_for_peak, 11)
        if n > 100:
            raise ParameterError(f"at most 100 control points, got {n}")


#: Phases memoised per :class:`SwingShape` (a few steps' worth of distinct ``s``).
_MEMO_SIZE = 4096


def _clamped(ctrl: tuple[float, ...], degree: int) -> BSpline:
    n = len(ctrl)
    inner = np.linspace(0.0, 1.0, n - degree + 1)[1:-1]
    t = np.concatenate([np.zeros(degree + 1), inner, np.ones(degree + 1)])
    return BSpline(t, np.asarray(ctrl, dtype=float), degree, extrapolate=False)


class SwingShape:
    """Progress ``u(s)`` and normalised height ``h(s)`` (max 1) of :class:`SwingParams`."""

    def __init__(self, params: SwingParams | None = None) -> None:
        self.params = p = params or SwingParams()
        self._u = _clamped(p.control_progress, p.degree)
        self._h = _clamped(p.control_height, p.degree)
        grid = np.linspace(0.0, 1.0, p.samples_for_peak)
        self._h_max = float(np.max(self._h(grid)))
        # refine the peak (golden-section free: dense local grid)
        i = int(np.argmax(self._h(grid)))
        fine = np.linspace(grid[max(i - 1, 0)], grid[min(i + 1, len(grid) - 1)], 201)
        self._h_max = max(self._h_max, float(np.max(self._h(fine))))
        self._memo: dict[float, tuple[float, float]] = {}

    def at(self, s: float) -> tuple[float, float]:
        """``(u(s), h(s))`` of one phase as floats. Memoised: a swing samples the phases
        ``s = i / n_ss``, the same for every step, and a B-spline evaluation costs ~20 µs."""
        hit = self._memo.get(s)
        if hit is None:
            hit = (float(self.u(s)), float(self.h(s)))
            if len(self._memo) < _MEMO_SIZE:
                self._memo[s] = hit
        return hit

    def u(self, s: np.ndarray | float) -> np.ndarray:
        s = np.clip(np.asarray(s, dtype=float), 0.0, 1.0)
        return np.clip(self._u(s), 0.0, 1.0)

    def h(self, s: np.ndarray | float) -> np.ndarray:
        s = np.clip(np.asarray(s, dtype=float), 0.0, 1.0)
        return np.maximum(self._h(s), 0.0) / self._h_max


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


class SwingTrajectory:
    """One swing from ``start`` to ``target`` (both ``(x, y, yaw)`` world footprints, z = 0).

    :meth:`pose` returns the 6-D pose ``(x, y, z, roll, pitch, yaw)`` at phase ``s``
    (``s = τ / T_ss``; ``s <= 0`` lift-off pose, ``s >= 1`` touchdown pose). Roll and pitch
    are 0 here (the orientation controller, 5.5, adds its offsets).
    """

    def __init__(
        self,
        start: np.ndarray,
        target: np.ndarray,
        shape: SwingShape | None = None,
        step_height: float | None = None,
    ) -> None:
        self.shape = shape or SwingShape()
        self.step_height = self.shape.params.step_height if step_height is None else step_height
        self.start = np.asarray(start, dtype=float).reshape(3).copy()
        self.target = np.asarray(target, dtype=float).reshape(3).copy()
        self._nominal_target = self.target.copy()
        self._blends: list[tuple[float, float, np.ndarray]] = []  # (s_c, u_c, Δ)

    def _delta(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        d = b - a
        d[2] = _wrap(float(d[2]))
        return d

    def pose(self, s: float) -> np.ndarray:
        s = float(min(max(s, 0.0), 1.0))
        u, h = self.shape.at(s)
        xyz = self.start + u * self._delta(self.start, self._nominal_target)
        for s_c, u_c, d in self._blends:
            if s <= s_c:
                continue
            if 1.0 - u_c > 1e-3:
                w = (u - u_c) / (1.0 - u_c)
            else:
                r = (s - s_c) / (1.0 - s_c) if s_c < 1.0 else 1.0
                w = r * r * (3 - 2 * r)
            xyz = xyz + min(max(w, 0.0), 1.0) * d
        x, y, yaw = xyz.tolist()
        return np.array([x, y, self.step_height * h, 0.0, 0.0, _wrap(yaw)])

    def retarget(self, s_now: float, new_target: np.ndarray) -> None:
        """Move the touchdown footprint at phase ``s_now`` keeping the pose continuous."""
        new_target = np.asarray(new_target, dtype=float).reshape(3)
        if not np.all(np.isfinite(new_target)):
            raise ValueError(f"target must be finite, got {new_target}")
        d = self._delta(self.target, new_target)
        if not np.any(d):
            return
        s_now = float(min(max(s_now, 0.0), 1.0))
        self._blends.append((s_now, float(self.shape.u(s_now)), d))
        self.target = self.target + d


def load_swing_params(
    path: str | Path | None = None, controller_path: str | Path | None = None
) -> SwingParams:
    """SwingParams from ``config/walk.yaml`` (section ``swing_leg``)."""
    values = walk_section(path, controller_path, SECTION)
    return from_mapping(SwingParams, values, source=str(path or "walk.yaml"))
