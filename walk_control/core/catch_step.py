"""The catching step: a late push answered by *when* the next foot lands, not only where.

Fig. 5.5 moves footsteps (4.3); it cannot move a foot that lands within ``swing_deadline``,
and the step after it lands a whole single support later (0.39 s with the shipped gait). A 2
N·s push 0.08–0.19 s before a touchdown tilts the robot 30° in that time (docs/chapter6.md
§13: no footstep *position* saved these pushes). The catching step shortens the timing of
the next step instead:

- trigger: while walking (with ``only_in_swing`` only while a foot swings) the tipping
  observer's capture-point deviation ``|c_δ + ċ_δ/ω|``
  (:attr:`TippingObserver.capture_point_error`) exceeds the threshold of the gait being
  walked (:func:`trigger_threshold`: ``threshold`` up to a forward step of ``step_knee``,
  rising by ``step_slope`` per metre of forward step above it, as undisturbed walking's own
  deviation does: docs/chapter6.md §23), and its direction in
  the robot frame lies within ``sector`` of straight back — unless the last catching step
  was triggered at most ``follow_up`` ago (a catch sequence follows the deviation wherever it
  turns). Shipped: ``sector`` 2.1 (120°): it raises the forward pushes' grid values; with
  the 3 cm threshold at every speed it made the undisturbed 0.2 m/s walk fall, with the
  step-following threshold undisturbed walking triggers none (docs/chapter6.md §21, §23);
- the step re-timed is the first footstep that has not lifted off (after a swinging foot,
  the next one): its double support ends ``double_support`` after the other foot's
  touchdown (at most as planned), its single support lasts ``single_support`` instead of
  ``T_ss``; the pattern generator re-derives everything after it
  (:meth:`PatternGenerator.retime`), the swing trajectory is sampled over the shorter time;
- ``orientation_yields``: the orientation controller's phase 1 (5.5) does not hold the
  catching foot up by the measured tilt (so that it lands level): it lands early and
  unlevelled, as the plan puts it relative to the torso.

Part of step modification: off with ``step_modification.enabled: false``. Decided by the swing
leg after Fig. 5.5 with preview control; with ``for_mpc`` also after forwarding the MPC's
footstep (whose next QP sees the shorter step in its support schedule; off: it cost the MPC
1.5 N·s sideways, docs/chapter6.md §19).
Our addition, not the dissertation's (its Fig. 5.5 has fixed timing).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple

import numpy as np

from walk_control.core.foot_timeline import FootTimeline
from walk_control.core.gait import Side, SupportPhase
from walk_control.core.params import (
    ParameterError,
    from_mapping,
    require_nonnegative,
    require_positive,
    walk_section,
)

SECTION = "swing_leg"
PREFIX = "catch_step."

__all__ = [
    "CatchStepParams",
    "Retime",
    "decide_catch",
    "load_catch_step_params",
    "planned_forward_step",
    "trigger_threshold",
]


@dataclass(frozen=True)
class CatchStepParams:
    """``swing_leg: catch_step.*`` of ``config/walk.yaml``."""

    enabled: bool = field(
        default=True, metadata={"doc": "re-time the next step after a late push"}
    )
    threshold: float = field(
        default=0.03,
        metadata={
            "doc": "[m] capture-point deviation |c_δ + ċ_δ/ω| that triggers it (forward steps"
            " up to step_knee)"
        },
    )
    step_knee: float = field(
        default=0.04,
        metadata={"doc": "[m] planned forward step up to which threshold holds"},
    )
    step_slope: float = field(
        default=0.0,
        metadata={
            "doc": "[m/m] threshold added per metre of planned forward step above step_knee"
            " (0: the same threshold at every speed)"
        },
    )
    single_support: float = field(
        default=0.16, metadata={"doc": "[s] single support of the catching step"}
    )
    double_support: float = field(
        default=0.08,
        metadata={"doc": "[s] at most this double support before it (after the touchdown)"},
    )
    only_in_swing: bool = field(
        default=False,
        metadata={"doc": "trigger only while a foot swings (else also in double support)"},
    )
    orientation_yields: bool = field(
        default=False,
        metadata={"doc": "no phase-1 tilt compensation (5.5) of the catching foot"},
    )
    sector: float = field(
        default=math.pi,
        metadata={
            "doc": "[rad] a first trigger needs a deviation within this angle of backward"
            " (robot frame; pi: any direction)"
        },
    )
    follow_up: float = field(
        default=0.3,
        metadata={"doc": "[s] this long after a catching step's trigger any direction triggers"},
    )
    for_mpc: bool = field(
        default=False,
        metadata={"doc": "also with the MPC (off: it cost 1.5 N·s sideways, chapter6.md §19)"},
    )

    def __post_init__(self) -> None:
        for name in ("enabled", "only_in_swing", "orientation_yields", "for_mpc"):
            if not isinstance(getattr(self, name), bool):
                raise ParameterError(f"catch_step.{name} must be a bool")
        for name in (
            "threshold",
            "single_support",
            "double_support",
            "follow_up",
            "step_knee",
            "step_slope",
        ):
            v = getattr(self, name)
            if not isinstance(v, int | float) or isinstance(v, bool) or not math.isfinite(v):
                raise ParameterError(f"catch_step.{name} must be a finite number, got {v!r}")
            if name == "step_slope":
                require_nonnegative(f"catch_step.{name}", v)
            else:
                require_positive(f"catch_step.{name}", v)
        if not (
            isinstance(self.sector, int | float) and 0.0 < self.sector <= math.pi
        ) or isinstance(self.sector, bool):
            raise ParameterError(f"catch_step.sector must be in (0, pi], got {self.sector!r}")
        if not self.single_support >= 0.02:
            raise ParameterError(
                f"catch_step.single_support must be >= 0.02 s, got {self.single_support}"
            )


def load_catch_step_params(
    path: str | Path | None = None, controller_path: str | Path | None = None
) -> CatchStepParams:
    """CatchStepParams from ``config/walk.yaml`` (``swing_leg: catch_step.*``)."""
    values = walk_section(path, controller_path, SECTION)
    return from_mapping(CatchStepParams, values, source=str(path or "walk.yaml"), prefix=PREFIX)


class Retime(NamedTuple):
    """The re-timing of the footstep of ``side`` landing at ``touchdown_k``: lift-off at
    ``liftoff_k``, touchdown at ``new_touchdown_k`` (:meth:`PatternStage.retime`)."""

    side: Side
    touchdown_k: int
    liftoff_k: int
    new_touchdown_k: int


def decide_catch(
    params: CatchStepParams,
    k: int,
    timeline: FootTimeline,
    capture_point_error: np.ndarray,
    dt: float,
    last_trigger_k: int | None = None,
) -> Retime | None:
    """The catching step of tick ``k`` (see the module), ``None`` if none is due.

    A step already as short as ``single_support`` is not re-timed again, so a disturbance
    re-times each step at most once. The deviation's direction must be within ``sector`` of
    the robot's backward direction unless the last catching step was triggered (tick
    ``last_trigger_k``) at most ``follow_up`` ago: the sector picks the disturbances that
    start a catch, the catch then follows the deviation wherever it turns."""
    if not params.enabled:
        return None
    cp = np.asarray(capture_point_error, dtype=float).reshape(2)
    kk = k + 1  # the sample whose feet this tick commands
    if not (math.hypot(float(cp[0]), float(cp[1])) > trigger_threshold(params, timeline, kk)):
        return None
    follows = last_trigger_k is not None and (k - last_trigger_k) * dt <= params.follow_up + 1e-9
    if not follows and params.sector < math.pi:
        if not _within_sector(params.sector, timeline, kk, cp):
            return None
    if params.only_in_swing and timeline.phase(kk) is SupportPhase.DOUBLE:
        return None
    if timeline.is_standing(kk):
        return None
    for lo, td, _ in timeline.future_keyframes(kk):
        if lo.k <= kk + 1:  # in the air, or lifting off before the plan can change
            continue
        n_ss = max(round(params.single_support / dt), 2)
        n_ds = max(round(params.double_support / dt), 1)
        landed = timeline.ground_keyframe(td.side.other, lo.k).k  # the other foot's touchdown
        liftoff = min(lo.k, max(landed + n_ds, kk + 2))
        touchdown = liftoff + n_ss
        if touchdown >= td.k:
            return None
        return Retime(td.side, td.k, liftoff, touchdown)
    return None


def planned_forward_step(timeline: FootTimeline, kk: int) -> float:
    """[m] The forward step of the plan's last footstep at ``kk``: its touchdown along the
    foot it is placed from (that foot's yaw), ``0.0`` if none is planned.

    The last footstep of the horizon (1.2 s ahead) is the command's step: Fig. 5.5 moves a
    footstep and every later one by the same offset (4.3), a catching step re-times it, so
    neither changes the distance between the two last footsteps."""
    future = timeline.future_keyframes(kk)
    if not future:
        return 0.0
    _, td, stance = future[-1]
    c, s = math.cos(stance.yaw), math.sin(stance.yaw)
    return c * (td.x - stance.x) + s * (td.y - stance.y)


def trigger_threshold(params: CatchStepParams, timeline: FootTimeline, kk: int) -> float:
    """[m] The capture-point deviation above which a catching step triggers at ``kk``:
    ``threshold + step_slope · max(0, step - step_knee)`` with ``step`` the plan's forward
    step (:func:`planned_forward_step`). Undisturbed walking deviates more with longer
    forward steps (docs/chapter6.md §23: at most 0 mm at 0.1 m/s, 62 mm at 0.2 m/s)."""
    if params.step_slope == 0.0:
        return params.threshold
    excess = planned_forward_step(timeline, kk) - params.step_knee
    return params.threshold + params.step_slope * max(excess, 0.0)


def _within_sector(sector: float, timeline: FootTimeline, kk: int, cp: np.ndarray) -> bool:
    """The deviation ``cp`` (world) points within ``sector`` of the robot's backward
    direction (the heading: the circular mean of the two feet's planned yaws at ``kk``)."""
    a = timeline.ground_keyframe(Side.LEFT, kk).yaw
    b = timeline.ground_keyframe(Side.RIGHT, kk).yaw
    heading = math.atan2(math.sin(a) + math.sin(b), math.cos(a) + math.cos(b))
    c, s = math.cos(heading), math.sin(heading)
    x, y = c * float(cp[0]) + s * float(cp[1]), -s * float(cp[0]) + c * float(cp[1])
    off_backward = math.pi - abs(math.atan2(y, x))  # 0: straight back, pi: straight ahead
    return off_backward <= sector
