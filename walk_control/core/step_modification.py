"""Step modification (Sec. 4.3, Satz 4.3.1, eq. 4.7–4.31; Fig. 5.5): the gains and the decision.

For an impulse observer error ``e_T`` (``e_t = 0`` for ``t ≠ T``), shifting the future
reference ZMP by the constant ``m = G_e,t0 e_T`` from sample ``T + t0`` on (4.8–4.10) makes the
ZMP of ``x̂_{T+2}`` equal the undisturbed one (4.7)::

    G_e,t0 = (C B Σ_{j=t0-1..N} G_d,j)⁻¹ C (A - B G_I C - B G_x),   t0 ∈ {2..N+1}   (4.30)

The lower summation bound ``t0 - 1``: at cycle ``T + 1`` the preview term reads
``p̂ref_{T+1+j}``, which is modified iff ``T + 1 + j ≥ T + t0``. The table is computed in
:func:`walk_control.core.preview_control.design` (``design.G_e[t0-2]``); the modification is
applied right after ``x̂_{T+1}`` is computed and before ``û_{T+1}``, i.e. between the
controller's step at ``T`` and its step at ``T + 1`` (:meth:`ZmpIpController.modify_reference`,
or pass :func:`reference_offset` as ``ref_offset``).

Which future step receives the modification (5.4, Fig. 5.5), decided by :class:`StepModifier`.
Every cycle the observer error ``e_T`` (3×2: rows c, ċ, p; columns x, y) may ask for a
modification. For candidate footstep ``i`` (``i = 0`` is the next footstep that has not landed)
the reference starts to depend on it ``t0_i`` samples after ``T`` (its touchdown, the first
sample of the segment it lands in), so ``m_i = G_{e,t0_i} e_T`` per axis (eq. 4.30/4.31).
Fig. 5.5: if ``|s_i + m_i| > p_max_m`` (``s_i`` the modification accumulated for step ``i``)
step ``i`` is not modified further and ``i+1`` is tried; after ``i_max`` candidates we give up
(the controller alone compensates). Otherwise ``s_i += m_i`` and the caller moves step ``i``
and all later ones by ``m_i`` (plan and reference, 4.3).

On top of the dissertation's accumulated bound, every candidate is checked for feasibility
against the foot it is placed from (the previous footstep, i.e. the stance foot of its swing):
no leg crossing (lateral distance towards the own side ``>= min_lateral_distance``), maximal
step length and width. Only the relation to the previous foot changes: later feet move with it.

Steps already in swing (decision): the current swing foot's touchdown *is* modifiable — it is
the dissertation's "next step" — until ``swing_deadline`` seconds before touchdown; after that
it is skipped (it could not reach the new point without hitting the ground early) and the next
footstep is candidate 0. Candidates with ``t0 < 2`` or ``t0 > N + 1`` (outside the table of
eq. 4.31) are skipped as well, and so are those with ``t0 > max_t0``: ``|G_e,t0|`` grows
exponentially with ``t0`` (the preview gains at the end of the window are tiny), so a step whose
reference only changes near the end of the window would need an absurd shift (measured with the
reference design: ×1.1 at t0 = 2, ×19 at 50, ×3245 at 100; a 0.02 mm error then moved the first
step of a start by 7 cm).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from walk_control.core.params import (
    ParameterError,
    all_finite,
    from_mapping,
    require_int_at_least,
    require_nonnegative,
    require_positive,
    walk_section,
)
from walk_control.core.preview_control import PreviewDesign

__all__ = [
    "Candidate",
    "Modification",
    "Rejection",
    "StepModificationParams",
    "StepModifier",
    "gain",
    "gain_row",
    "load_step_modification_params",
    "modification",
    "reference_offset",
]


def _check_t0(design: PreviewDesign, t0: int) -> int:
    if isinstance(t0, bool) or not isinstance(t0, int | np.integer):
        raise ValueError(f"t0 must be an integer in 2..{design.N + 1}, got {t0!r}")
    if not (2 <= t0 <= design.N + 1):
        raise ValueError(f"t0 must be in 2..{design.N + 1}, got {t0}")
    return int(t0)


def gain(design: PreviewDesign, t0: int) -> np.ndarray:
    """``G_e,t0`` (3,) from the precomputed table (4.30)."""
    return design.G_e[_check_t0(design, t0) - 2]


def modification(design: PreviewDesign, e_T: Any, t0: int) -> np.ndarray:
    """``m = G_e,t0 e_T`` (4.31) per axis: ``e_T`` (3,2) → ``m`` (2,) [m].

    ``e_T`` is the observer error of sample ``T`` (:meth:`Observer.error`); ``m`` is to be
    added to the reference ZMP of every sample ``≥ T + t0``.
    """
    g = gain(design, t0)
    e = e_T if type(e_T) is np.ndarray else np.asarray(e_T, dtype=float)
    if e.shape != (3, 2):
        raise ValueError(f"e_T must have shape (3, 2), got {e.shape}")
    with np.errstate(invalid="ignore", over="ignore"):
        m = g @ e
    if not math.isfinite(float(m[0]) + float(m[1])):
        raise ValueError(f"e_T must be finite, got {e.tolist()}")
    return m


def reference_offset(design: PreviewDesign, m: Any, t0: int) -> np.ndarray:
    """Offset (N+1,2) for the window of cycle ``T + 1``: rows ``≥ t0 - 1`` are ``m``.

    Row ``j`` of that window is sample ``T + 1 + j``; sample ``T + t0`` is row ``t0 - 1``
    (4.9–4.10). For later cycles ``T + 1 + i`` shift by ``i`` rows and keep ``m`` at the end
    (the controller's own buffer, :meth:`ZmpIpController.modify_reference`, does that).
    """
    t0 = _check_t0(design, t0)
    mm = np.asarray(m, dtype=float)
    if mm.shape != (2,) or not np.all(np.isfinite(mm)):
        raise ValueError(f"m must be a finite (2,) array, got {m!r}")
    out = np.zeros((design.N + 1, 2))
    out[t0 - 1 :] = mm
    return out


# -- the decision of Fig. 5.5 --------------------------------------------------------------

SECTION = "swing_leg"
PREFIX = "step_modification."


@dataclass(frozen=True)
class StepModificationParams:
    """Fig. 5.5 on/off, its bounds and the feasibility check (world units [m], [s]).

    ``max_reach_x`` bounds the modified foot relative to the foot it is placed from; the
    pattern generator's ``max_step_x`` bounds the *planned* step (a different quantity).
    """

    enabled: bool = field(default=True, metadata={"doc": "Fig. 5.5 step modification on/off"})
    p_max_m: float = field(
        default=0.10, metadata={"doc": "[m] bound on |s_i + m_i| (Euclidean, x and y together)"}
    )
    i_max: int = field(default=3, metadata={"doc": "candidates tried before giving up"})
    swing_deadline: float = field(
        default=0.05,
        metadata={"doc": "[s] current swing target frozen this long before touchdown"},
    )
    min_lateral_distance: float = field(
        default=0.07, metadata={"doc": "[m] sole origins, towards the own side (no crossing)"}
    )
    max_reach_x: float = field(
        default=0.12, metadata={"doc": "[m] |x| of the modified foot in the previous foot's frame"}
    )
    max_lateral_distance: float = field(
        default=0.22, metadata={"doc": "[m] lateral distance to the previous foot"}
    )
    min_norm: float = field(
        default=0.0,
        metadata={
            "doc": "[m] modifications smaller than this are ignored (0: none; 0.01 for e_T = e_k)"
        },
    )
    max_t0: int = field(
        default=50,
        metadata={
            "doc": "candidates whose reference changes later than this many samples are skipped "
            "(0: up to N + 1); |G_e,t0| grows exponentially with t0 (x3000 at t0 = N)",
        },
    )

    def __post_init__(self) -> None:
        require_positive("p_max_m", self.p_max_m)
        require_int_at_least("i_max", self.i_max, 1)
        require_nonnegative("swing_deadline", self.swing_deadline)
        require_nonnegative("min_lateral_distance", self.min_lateral_distance)
        if not isinstance(self.enabled, bool):
            raise ParameterError(f"enabled must be a bool, got {self.enabled!r}")
        require_positive("max_reach_x", self.max_reach_x)
        require_positive("max_lateral_distance", self.max_lateral_distance)
        require_nonnegative("min_norm", self.min_norm)
        if isinstance(self.max_t0, bool) or not isinstance(self.max_t0, int) or self.max_t0 < 0:
            raise ParameterError(f"max_t0 must be an integer >= 0, got {self.max_t0!r}")
        if not (self.max_lateral_distance > self.min_lateral_distance):
            raise ParameterError("max_lateral_distance must be > min_lateral_distance")


@dataclass(frozen=True)
class Candidate:
    """A footstep that may be modified: pose, the foot it is placed from, timing.

    ``side``: +1 left, −1 right. ``accumulated``: ``s_i``. ``t0``: samples from ``T`` to the
    first reference sample depending on it. ``in_swing_remaining``: seconds until touchdown if
    it is the current swing foot, else ``None``.
    """

    step: int  # i, 0 = next
    footstep_index: int
    side: int
    xy: tuple[float, float]
    previous_xy: tuple[float, float]
    previous_yaw: float
    t0: int
    accumulated: tuple[float, float] = (0.0, 0.0)
    in_swing_remaining: float | None = None


@dataclass(frozen=True)
class Modification:
    """Result of the decision: move footstep ``footstep_index`` (step ``i``) by ``offset``."""

    step: int
    footstep_index: int
    offset: tuple[float, float]  # m_i [m], world
    accumulated: tuple[float, float]  # s_i after adding m_i
    t0: int  # samples after T from which the reference shifts (eq. 4.10)


@dataclass(frozen=True)
class Rejection:
    """Why candidate ``step`` was skipped (for logs / tests)."""

    step: int
    reason: str


def gain_row(gain_table: np.ndarray, t0: int, axis: int) -> np.ndarray:
    """Row ``G_{e,t0}`` (3,) for ``axis`` of a table ``(N, 3)`` or per axis ``(2, N, 3)``."""
    g = np.asarray(gain_table, dtype=float)
    if g.ndim == 2:
        return g[t0 - 2]
    return g[axis, t0 - 2]


def _dot3(a: list[float], b: list[float]) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _table_rows(gain_table: np.ndarray) -> int:
    g = np.asarray(gain_table)
    if g.ndim == 2 and g.shape[1] == 3:
        return g.shape[0]
    if g.ndim == 3 and g.shape[0] == 2 and g.shape[2] == 3:
        return g.shape[1]
    raise ValueError(f"gain table must have shape (N, 3) or (2, N, 3), got {g.shape}")


class StepModifier:
    """Fig. 5.5 as a pure decision; state (``s_i``) lives in the plan (``Footstep.mod``)."""

    def __init__(self, params: StepModificationParams | None = None, dt: float = 0.01) -> None:
        self.params = params or StepModificationParams()
        self.dt = dt
        self.last_rejections: list[Rejection] = []
        self._finite_table: np.ndarray | None = None  # a read-only gain table found finite

    def feasible(self, c: Candidate, new_xy: np.ndarray) -> str | None:
        """``None`` if the foot at ``new_xy`` is reachable from its previous foot, else why."""
        p = self.params
        cy, sy = math.cos(c.previous_yaw), math.sin(c.previous_yaw)
        d = np.asarray(new_xy) - np.asarray(c.previous_xy)
        lx, ly = cy * d[0] + sy * d[1], -sy * d[0] + cy * d[1]
        lateral = c.side * ly  # towards the own side
        if not (lateral >= p.min_lateral_distance):
            return f"legs would cross (lateral {lateral:.3f} < {p.min_lateral_distance})"
        if not (lateral <= p.max_lateral_distance):
            return f"too wide (lateral {lateral:.3f} > {p.max_lateral_distance})"
        if not (abs(lx) <= p.max_reach_x):
            return f"too long (|x| {abs(lx):.3f} > {p.max_reach_x})"
        return None

    def decide(
        self, error: np.ndarray, gain_table: np.ndarray, candidates: list[Candidate]
    ) -> Modification | None:
        """Fig. 5.5: the first acceptable candidate among the first ``i_max``, or ``None``.

        ``error``: ``e_T`` (3, 2); ``gain_table``: ``G_e`` rows ``t0 = 2 .. N+1``.
        Non-finite input is rejected (``None``, reason recorded).
        """
        p = self.params
        self.last_rejections = []
        e = np.asarray(error, dtype=float)
        if e.shape != (3, 2):
            raise ValueError(f"error must have shape (3, 2), got {e.shape}")
        n_rows = _table_rows(gain_table)
        if gain_table is not self._finite_table:  # checked once per (read-only) table
            if not np.isfinite(gain_table).all():
                self.last_rejections.append(Rejection(-1, "non-finite error or gain table"))
                return None
            if not getattr(getattr(gain_table, "flags", None), "writeable", True):
                self._finite_table = gain_table
        if not all_finite(e):
            self.last_rejections.append(Rejection(-1, "non-finite error or gain table"))
            return None
        columns = e.T.tolist()  # e_T per axis: (c, ċ, p) of x, then of y
        for c in candidates[: p.i_max]:
            if c.in_swing_remaining is not None and c.in_swing_remaining < p.swing_deadline:
                self.last_rejections.append(Rejection(c.step, "swing foot too close to touchdown"))
                continue
            if not (2 <= c.t0 <= n_rows + 1):
                self.last_rejections.append(Rejection(c.step, f"t0={c.t0} outside 2..N+1"))
                continue
            if p.max_t0 and c.t0 > p.max_t0:
                self.last_rejections.append(Rejection(c.step, f"t0={c.t0} > max_t0={p.max_t0}"))
                continue
            # m_i = G_{e,t0} e_T per axis (eq. 4.30), on floats
            mx, my = (_dot3(gain_row(gain_table, c.t0, a).tolist(), columns[a]) for a in (0, 1))
            if not (math.isfinite(mx) and math.isfinite(my)):
                self.last_rejections.append(Rejection(c.step, "non-finite modification"))
                continue
            if math.hypot(mx, my) <= p.min_norm:
                return None
            s_new = (c.accumulated[0] + mx, c.accumulated[1] + my)
            if math.hypot(*s_new) > p.p_max_m:
                self.last_rejections.append(
                    Rejection(c.step, f"|s_i + m_i| = {math.hypot(*s_new):.3f} > p_max_m")
                )
                continue
            why = self.feasible(c, np.array([c.xy[0] + mx, c.xy[1] + my]))
            if why is not None:
                self.last_rejections.append(Rejection(c.step, why))
                continue
            return Modification(
                step=c.step,
                footstep_index=c.footstep_index,
                offset=(float(mx), float(my)),
                accumulated=(float(s_new[0]), float(s_new[1])),
                t0=c.t0,
            )
        return None


def load_step_modification_params(
    path: str | Path | None = None, controller_path: str | Path | None = None
) -> StepModificationParams:
    """StepModificationParams from ``config/walk.yaml`` (``swing_leg: step_modification.*``)."""
    values = walk_section(path, controller_path, SECTION)
    return from_mapping(
        StepModificationParams, values, source=str(path or "walk.yaml"), prefix=PREFIX
    )
