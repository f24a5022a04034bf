"""The error ``e_T`` that drives step modification (4.3, Fig. 5.5), from the IMU CoM (Fig. 4.2).

The dissertation feeds Fig. 5.5 with the observer error ``e_k`` (4.5) and uses the IMU CoM for
step modification because the joint angles cannot see a robot tipping over a sole edge (4.1,
6.5). On the position-controlled robot that ``e_k`` is unusable for this (measured, see
``docs/design-decisions.md`` §4–§5): the measured CoM follows the command, so a tilt is
re-measured and re-injected every tick instead of once; the ZMP innovation of undisturbed
walking is ±50 mm (swing-leg dynamics, torque limits), and the ZMP pinned on a heel drives
the model velocity the wrong way while the robot tips back. Hence a separate estimate of the
*deviation* of the real CoM from the model:

    δ_k = c_imu,k − ĉ_{k−d}                     (Fig. 4.2 CoM minus the model CoM it shows)

with ``d`` the observer's ``measurement_delay``. A constant-velocity observer with both poles
at ``pole`` estimates ``(c_δ, ċ_δ)``; the increment of that estimate in each cycle is the
error handed to Fig. 5.5, ``e_T = (Δc_δ, Δċ_δ, 0)``, so the modifications of a disturbance sum to
``G_e,t0 (c_δ, ċ_δ, 0)``. That is the capture-point error ``c_δ + ċ_δ/ω`` propagated to the
touchdown (the rows of the table satisfy ``G_e,t0[1] = G_e,t0[0]/ω``, ``G_e,t0[0] ≈ e^{ω t0
dt}``): the dissertation's modification with the real state error instead of ``e_k``.

Two rules keep undisturbed walking free of modifications and stop a recovery from undoing the
step that caused it (both measured, §8 of the design log):

- ``deadband``: ``|δ|`` up to this is walking, not a disturbance (per axis, subtracted);
- ``one_sided``: an axis contributes only while its capture-point deviation grows in
  magnitude; a shrinking deviation (the robot righting itself, caught by the step it took)
  is left to the controller, as the dissertation leaves errors to it that Fig. 5.5 rejects.

The deadband is that of the gait being walked: steps whose single support is one of
``fast_t_ss`` (the faster levels of the speed-dependent gait, ``pattern_generator:
speed_t_ss``) use ``fast_deadband_sagittal`` / ``_lateral``, along and across the stance
foot of that step (the base deadband is the same on both world axes; a catching step's
shortened single support is none of them). At 0.3 m/s forward the
deviation of undisturbed walking is a per-step pattern of ±6 mm sagittal (±2.7 mm lateral),
above the 5 mm set for 0.1 m/s: with one-sided increments every step's rising half moved
the feet back (docs/speed.md). The base gait's steps (0.30 s) keep ``deadband``.

The estimate is *not* added to the controller state: the observer (4.5) keeps its own
damping role, and ``e_T`` only moves footsteps (deviation from 4.3, where ``e_T`` is the
observer's error; reason: absorbing it into ``x̂`` also moves the joint command, doubling the
tilt — measured falls earlier, §5.1).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from walk_control.core.params import (
    ParameterError,
    from_mapping,
    require_int_at_least,
    require_nonnegative,
    require_positive,
    walk_section,
)

SECTION = "swing_leg"
PREFIX = "tipping."

__all__ = ["TippingObserver", "TippingParams", "load_tipping_params"]


@dataclass(frozen=True)
class TippingParams:
    """``swing_leg: tipping.*`` of ``config/walk.yaml``."""

    enabled: bool = field(
        default=True,
        metadata={"doc": "Fig. 5.5 gets e_T from this estimate (false: the observer's e_k)"},
    )
    pole: float = field(
        default=0.7, metadata={"doc": "both poles of the deviation observer, 0 <= pole < 1"}
    )
    deadband: float = field(
        default=0.005, metadata={"doc": "[m] per-axis |δ| of undisturbed walking, subtracted"}
    )
    one_sided: bool = field(
        default=True, metadata={"doc": "only a growing capture-point deviation modifies"}
    )
    fast_t_ss: tuple[float, ...] = field(
        default=(),
        metadata={
            "doc": "[s] steps with one of these single supports (the faster levels of the "
            "speed-dependent gait) use fast_deadband_* (empty: every step uses deadband)"
        },
    )
    fast_deadband_sagittal: float = field(
        default=0.005,
        metadata={"doc": "[m] |δ| along the stance foot of undisturbed walking at the fast gait"},
    )
    fast_deadband_lateral: float = field(
        default=0.005,
        metadata={"doc": "[m] |δ| across the stance foot of undisturbed walking at the fast gait"},
    )
    max_deviation: float = field(
        default=0.1,
        metadata={
            "doc": "[m] a per-axis |c_imu - c_model| beyond this is not a measurement of this "
            "robot (0.1 m is a 21° tilt at c_z 0.26 m): rejected, counted"
        },
    )

    def __post_init__(self) -> None:
        if not isinstance(self.enabled, bool) or not isinstance(self.one_sided, bool):
            raise ParameterError("tipping.enabled and tipping.one_sided must be bools")
        if not (isinstance(self.pole, int | float) and 0.0 <= self.pole < 1.0):
            raise ParameterError(f"tipping.pole must be in [0, 1), got {self.pole!r}")
        require_nonnegative("tipping.deadband", self.deadband)
        for t in self.fast_t_ss:
            require_positive("tipping.fast_t_ss", t)
        require_nonnegative("tipping.fast_deadband_sagittal", self.fast_deadband_sagittal)
        require_nonnegative("tipping.fast_deadband_lateral", self.fast_deadband_lateral)
        require_positive("tipping.max_deviation", self.max_deviation)


def load_tipping_params(
    path: str | Path | None = None, controller_path: str | Path | None = None
) -> TippingParams:
    """TippingParams from ``config/walk.yaml`` (``swing_leg: tipping.*``)."""
    values = walk_section(path, controller_path, SECTION)
    return from_mapping(TippingParams, values, source=str(path or "walk.yaml"), prefix=PREFIX)


class TippingObserver:
    """Deviation ``δ`` of the IMU CoM from the model, as the error ``e_T`` (3, 2) of Fig. 5.5.

    Call :meth:`update` once per cycle after the controller step, with the IMU CoM measured
    at ``k`` and the model CoM ``ĉ_{k+1}`` the controller has just handed on; the observer
    keeps the last ``measurement_delay + 1`` of those to compare with the sample the sensors
    show. Non-finite input gives ``e_T = 0`` and is counted in ``rejected``; no IMU CoM at
    all (``None``: the controller's CoM source is not the IMU) gives ``e_T = 0`` uncounted.
    """

    def __init__(
        self,
        params: TippingParams | None = None,
        measurement_delay: int = 0,
        dt: float = 0.01,
        com_height: float = 0.26,
        gravity: float = 9.8,
    ) -> None:
        self.params = p = params or TippingParams()
        require_int_at_least("measurement_delay", measurement_delay, 0)
        require_positive("dt", dt)
        require_positive("com_height", com_height)
        require_positive("gravity", gravity)
        self.delay = measurement_delay
        self.dt = dt
        self.omega = math.sqrt(gravity / com_height)
        # CV observer with the characteristic polynomial (z - pole)²
        self.l1 = 2.0 - 2.0 * p.pole
        self.l2 = (1.0 - p.pole) ** 2 / dt
        self.rejected = 0
        self.reset()

    def reset(self, com_xy: np.ndarray | None = None) -> None:
        """Forget the deviation; ``com_xy``: the model CoM the controller starts from."""
        self.c = np.zeros(2)
        self.v = np.zeros(2)
        self._model: deque[np.ndarray] = deque()
        if com_xy is not None:
            self._model.append(np.asarray(com_xy, dtype=float).reshape(2).copy())

    @property
    def deviation(self) -> tuple[np.ndarray, np.ndarray]:
        """Estimated ``(c_δ, ċ_δ)`` [m, m/s], world x, y."""
        return self.c.copy(), self.v.copy()

    @property
    def capture_point_error(self) -> np.ndarray:
        """``c_δ + ċ_δ / ω`` [m]: how far the capture point is off the model's."""
        return self.c + self.v / self.omega

    def fast(self, t_ss: float | None) -> bool:
        """Does a step with single support ``t_ss`` [s] walk the fast gait's deadband?"""
        return t_ss is not None and any(abs(t_ss - f) < 1e-9 for f in self.params.fast_t_ss)

    def update(
        self, com_imu: np.ndarray | None, model_com_next: np.ndarray, fast: float | None = None
    ) -> np.ndarray:
        """``e_T`` (3, 2) of this cycle (rows c, ċ, p; columns x, y); ``fast``: ``None`` (the
        base deadband), or the step being walked is the fast gait's (:meth:`fast`) and this
        is the yaw [rad] of its stance foot: the fast deadband applies along and across it."""
        y = np.full(2, np.nan) if com_imu is None else np.asarray(com_imu, dtype=float).reshape(2)
        nxt = np.asarray(model_com_next, dtype=float).reshape(2)
        shown = self._model[0] if self._model else None
        # per axis on floats: the same elementwise arithmetic as on (2,) arrays, without a
        # dozen numpy calls on 2-vectors (measured: this method was ~8 % of the loop's tick)
        (yx, yy), (nx, ny) = y.tolist(), nxt.tolist()
        next_ok = math.isfinite(nx) and math.isfinite(ny)
        if next_ok:
            self._model.append(nxt.copy())
            while len(self._model) > self.delay + 1:
                self._model.popleft()
        if shown is None or com_imu is None:  # nothing to compare with (yet)
            return np.zeros((3, 2))
        if not (math.isfinite(yx) and math.isfinite(yy) and next_ok):
            self.rejected += 1
            return np.zeros((3, 2))
        p = self.params
        sx, sy = shown.tolist()
        dx, dy = yx - sx, yy - sy
        if not (abs(dx) <= p.max_deviation and abs(dy) <= p.max_deviation):
            self.rejected += 1  # a corrupted or foreign message
            return np.zeros((3, 2))
        if fast is not None:  # along / across the stance foot, then back to world axes
            co, si = math.cos(fast), math.sin(fast)
            a, b = co * dx + si * dy, -si * dx + co * dy
            dba, dbb = p.fast_deadband_sagittal, p.fast_deadband_lateral
            a = ((a > 0) - (a < 0)) * max(abs(a) - dba, 0.0)
            b = ((b > 0) - (b < 0)) * max(abs(b) - dbb, 0.0)
            dx, dy = co * a - si * b, si * a + co * b
        elif p.deadband > 0:
            db = p.deadband
            dx = ((dx > 0) - (dx < 0)) * max(abs(dx) - db, 0.0)
            dy = ((dy > 0) - (dy < 0)) * max(abs(dy) - db, 0.0)
        (cx, cy), (vx, vy) = self.c.tolist(), self.v.tolist()
        w, dt, l1, l2 = self.omega, self.dt, self.l1, self.l2
        # predict, correct (the CV observer)
        px, py = cx + dt * vx, cy + dt * vy
        nux, nuy = dx - px, dy - py
        ncx, ncy = px + l1 * nux, py + l1 * nuy
        nvx, nvy = vx + l2 * nux, vy + l2 * nuy
        self.c = np.array([ncx, ncy])
        self.v = np.array([nvx, nvy])
        # the increment of the estimate: summed over a disturbance it is (c_δ, ċ_δ)
        ecx, ecy, evx, evy = ncx - cx, ncy - cy, nvx - vx, nvy - vy
        if p.one_sided:  # only while the capture-point error grows
            gx = abs(ncx + nvx / w) > abs(cx + vx / w)
            gy = abs(ncy + nvy / w) > abs(cy + vy / w)
            ecx, evx, ecy, evy = ecx * gx, evx * gx, ecy * gy, evy * gy
        return np.array([[ecx, ecy], [evx, evy], [0.0, 0.0]])
