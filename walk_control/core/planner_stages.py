"""The planning half of Fig. 5.1 split into the two stages the node graph runs.

:class:`~walk_control.core.walk_planner.WalkPlanner` does 5.1–5.5 in one object; the graph
splits it where the dissertation's data flow crosses a node boundary:

- :class:`PatternStage` (node ``pattern_generator``): velocity command → footsteps (5.1) →
  reference ZMP window (5.2); applies step modifications that come back from the swing leg
  (4.8–4.10: the footstep and all later ones move, so the reference shifts from its touchdown
  sample on). Output per tick: ``zmp_ref`` (N+1, 2) and the :class:`FootTimeline` that goes
  out on ``/walk/footsteps``.
- :class:`SwingLegStage` (node ``swing_leg``): from the timeline only — swing B-spline
  trajectories (5.4, re-targeted when a touchdown moves), the step-modification decision of
  Fig. 5.5 with the ``G_e`` table (eq. 4.30) and the orientation controller (5.5).

Per tick ``k``, in the order of :mod:`walk_control.walk_loop`::

    zmp_ref, timeline = pattern.tick(k, command)              # pattern_generator
    x_next, e_k = controller.step(zmp_ref, ...)                 # zmp_controller
    out = swing.step(k, timeline, e_k, (roll, pitch))           # swing_leg: feet at k+1
    if out.modification: pattern.apply_modification(*out.modification.target)  # before k+1

which reproduces ``WalkPlanner.tick`` / ``WalkPlanner.modify`` (``test_planner_stages.py``:
identical windows, poses and modifications to 1e-12).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from walk_control.core.foot_timeline import FootTimeline, Swing
from walk_control.core.gait import Plan, SegmentKind, Side
from walk_control.core.orientation import OrientationController
from walk_control.core.pattern_generator import PatternGenerator
from walk_control.core.step_adjustment import Candidate, Modification, StepAdjuster
from walk_control.core.swing_leg import SwingShape, SwingTrajectory
from walk_control.core.walk_planner import WalkPlannerParams
from walk_control.core.zmp_reference import ZmpReference

_LOG = logging.getLogger(__name__)

_NO_OFFSET = (0.0, 0.0)  # s_i of a footstep not modified yet

#: ``/walk/support_phase`` values.
PHASE_NAMES = ("double", "single_left", "single_right", "stand")


class ModificationRefusedError(ValueError):
    """A step modification names a footstep that is not in the plan's future."""


@dataclass(frozen=True)
class FootstepModification:
    """A Fig. 5.5 decision as it crosses ``/walk/step_modification``: the footstep of foot
    ``side`` landing at sample ``touchdown_k`` gets the new world target ``xy``.

    ``offset`` is ``m_i`` (= ``xy`` − old target), ``accumulated`` ``s_i`` after it, ``t0`` the
    samples from ``T`` to the first shifted reference sample (eq. 4.10), ``step`` = ``i``.
    """

    side: Side
    touchdown_k: int
    xy: tuple[float, float]
    offset: tuple[float, float]
    accumulated: tuple[float, float]
    step: int
    t0: int

    @property
    def target(self) -> tuple[Side, int, tuple[float, float]]:
        """Arguments of :meth:`PatternStage.apply_modification`."""
        return self.side, self.touchdown_k, self.xy


class SwingLegOutput(NamedTuple):
    """Feet for sample ``k+1`` (world 6-D, after the orientation controller if a tilt was
    given), the CoM height ``c_z`` (lowered, 5.5) and the modification (or ``None``)."""

    left: np.ndarray
    right: np.ndarray
    com_height: float
    modification: FootstepModification | None


class PatternStage:
    """Pattern generator (5.1) + reference ZMP (5.2) + application of modifications (4.3)."""

    def __init__(self, params: WalkPlannerParams | None = None) -> None:
        self.params = p = params or WalkPlannerParams()
        self.pattern = PatternGenerator(p.pattern)
        self.zmp = ZmpReference(p.zmp, t_ss=p.pattern.n_ss * p.pattern.dt, dt=p.pattern.dt)
        self.rejected_commands = 0
        self.modifications_applied = 0
        self.modifications_refused = 0
        self.phases: np.ndarray | None = None  # SupportPhase per sample of the last window
        self.timeline: FootTimeline | None = None
        self._timeline_segments: tuple = ()  # the plan segments self.timeline was built from
        self._last_command = np.zeros(3)

    @property
    def plan(self) -> Plan:
        return self.pattern.plan

    def tick(
        self,
        k: int,
        command: np.ndarray | tuple[float, float, float],
        walk: bool | None = None,
    ) -> tuple[np.ndarray, FootTimeline]:
        """Plan sample ``k`` with the filtered command → ``(zmp_ref (N+1, 2), timeline)``.

        A non-finite command is rejected (counted, previous one used), as in ``WalkPlanner``.
        """
        cmd = np.asarray(command, dtype=float).reshape(3)
        if not np.isfinite(cmd).all():
            self.rejected_commands += 1
            _LOG.warning("non-finite command %s rejected, keeping %s", cmd, self._last_command)
            cmd = self._last_command
        self._last_command = cmd.copy()
        plan = self.pattern.update(int(k), cmd, walk)
        ref, self.phases = self.zmp.window(plan, plan.k_now, self.params.preview_samples)
        if self.timeline is not None and plan.segments == self._timeline_segments:
            # most ticks the segments (committed and forecast) are the same: same keyframes
            self.timeline = self.timeline.at(plan.k_now)
        else:
            self.timeline = FootTimeline.from_plan(plan)
            self._timeline_segments = plan.segments
        return ref, self.timeline

    def apply_modification(
        self, side: Side | int, touchdown_k: int, new_xy: tuple[float, float] | np.ndarray
    ) -> np.ndarray:
        """Move the footstep of ``side`` landing at ``touchdown_k`` to ``new_xy`` and every
        later footstep by the same offset (4.8–4.10, Fig. 5.5); returns the offset.

        Raises :class:`ModificationRefusedError` if no such footstep is in the future of the plan
        (landed already, or unknown) or ``new_xy`` is not finite; the plan is then unchanged.
        """
        xy = np.asarray(new_xy, dtype=float).reshape(2)
        if not np.all(np.isfinite(xy)):
            self.modifications_refused += 1
            raise ModificationRefusedError(f"non-finite target {xy}")
        plan = self.plan
        side = Side(int(side))
        for f in plan.footsteps():
            if f.side is side and f.k_land == int(touchdown_k) and f.k_land > plan.k_now:
                offset = xy - f.xy
                self.pattern.apply_modification(f.index, offset)
                self.modifications_applied += 1
                return offset
        self.modifications_refused += 1
        raise ModificationRefusedError(
            f"no future {side.name.lower()} footstep landing at sample {touchdown_k} "
            f"(now {plan.k_now})"
        )

    def phase_name(self, kk: int | None = None) -> str:
        """``/walk/support_phase`` at sample ``kk`` (default: now): ``double``,
        ``single_left``, ``single_right`` or ``stand``."""
        plan = self.plan
        kk = plan.k_now if kk is None else kk
        seg = plan.segment_at(kk)
        if seg.kind is SegmentKind.STAND:
            return PHASE_NAMES[3]
        return PHASE_NAMES[int(seg.phase(kk))]


class SwingLegStage:
    """Swing trajectories (5.4), step modification (Fig. 5.5), orientation controller (5.5).

    State: the swing trajectories in flight (keyed by foot and touchdown sample), the
    accumulated modification ``s_i`` of each future footstep it modified, and the orientation
    controller's stored tilt. ``gain_table``: ``G_e`` (N, 3), rows ``t0 = 2 .. N+1``
    (``preview_control.design(params).G_e``); ``None`` turns step modification off.
    """

    def __init__(
        self,
        params: WalkPlannerParams | None = None,
        gain_table: np.ndarray | None = None,
        step_modification: bool = True,
    ) -> None:
        self.params = p = params or WalkPlannerParams()
        self.dt = p.pattern.dt
        self.shape = SwingShape(p.swing)
        self.adjuster = StepAdjuster(p.adjustment, dt=self.dt)
        self.orientation = OrientationController(p.orientation, com_height=p.com_height)
        self.gain_table = None if gain_table is None else np.asarray(gain_table, dtype=float)
        self.step_modification = bool(step_modification)
        self._swings: dict[tuple[Side, int], tuple[SwingTrajectory, float]] = {}
        self._accumulated: dict[tuple[Side, int], np.ndarray] = {}
        # last step's details (for the nodes and tests)
        self.support_side: Side = Side.LEFT
        self.swing_phase: float | None = None
        self.left_planned = np.zeros(6)
        self.right_planned = np.zeros(6)
        self.modifications = 0

    def _swing_pose(self, sw: Swing, kk: int) -> np.ndarray:
        """As ``WalkPlanner._swing_pose``: create at first sight, re-target when it moved."""
        key = (sw.side, sw.touchdown.k)
        target = sw.touchdown.pose
        if key not in self._swings:
            self._swings[key] = (SwingTrajectory(sw.liftoff.pose, target, self.shape), sw.s)
        traj, s_last = self._swings[key]
        if (
            max(abs(a - b) for a, b in zip(traj.target.tolist(), target.tolist(), strict=True))
            > 1e-12
        ):
            traj.retarget(min(s_last, sw.s), target)
        self._swings[key] = (traj, sw.s)
        return traj.pose(sw.s)

    def candidates(
        self, k: int, timeline: FootTimeline, limit: int | None = None
    ) -> list[Candidate]:
        """Fig. 5.5 candidates at ``k``: footsteps not landed, step 0 first (as
        ``WalkPlanner.candidates``), the first ``limit`` if given. ``footstep_index`` is the
        touchdown sample."""
        out: list[Candidate] = []
        for lo, td, stance in timeline.future_keyframes(k, limit):
            in_swing = (td.k - k) * self.dt if lo.k <= k < td.k else None
            s_i = self._accumulated.get((td.side, td.k), _NO_OFFSET)
            out.append(
                Candidate(
                    step=len(out),
                    footstep_index=td.k,
                    side=int(td.side),
                    xy=(float(td.x), float(td.y)),
                    previous_xy=(float(stance.x), float(stance.y)),
                    previous_yaw=float(stance.yaw),
                    t0=td.k - k,
                    accumulated=(float(s_i[0]), float(s_i[1])),
                    in_swing_remaining=in_swing,
                )
            )
        return out

    def step(
        self,
        k: int,
        timeline: FootTimeline,
        controller_error: np.ndarray | None,
        torso_tilt: tuple[float, float] | None,
    ) -> SwingLegOutput:
        """Feet and CoM height for sample ``k+1``, then the modification decided from
        ``e_k`` (3, 2) (``None``: no decision this tick)."""
        kk = k + 1
        left, right, sw = timeline.feet(kk)
        self.left_planned, self.right_planned = left.copy(), right.copy()
        s = None
        if sw is not None:
            pose = self._swing_pose(sw, kk)
            s = sw.s
            if sw.side is Side.LEFT:
                left = self.left_planned = pose
            else:
                right = self.right_planned = pose
        support = timeline.support_side(kk)
        roll, pitch = torso_tilt if torso_tilt is not None else (0.0, 0.0)
        ori = self.orientation.update(touchdown=timeline.touchdown_at(kk), roll=roll, pitch=pitch)
        if torso_tilt is not None:
            stance, other = (left, right) if support is Side.LEFT else (right, left)
            air = None
            if sw is not None:
                air = s * (sw.touchdown.k - sw.liftoff.k) * self.dt
            w = self.orientation.swing_weight(air)
            st, ot = OrientationController.apply(ori, stance, other, swing_weight=w)
            left, right = (st, ot) if support is Side.LEFT else (ot, st)
        for key in [key for key in self._swings if key[1] <= kk]:
            del self._swings[key]
        for key in [key for key in self._accumulated if key[1] <= k]:
            del self._accumulated[key]
        self.support_side, self.swing_phase = support, s
        mod = None
        if self.step_modification and self.gain_table is not None and controller_error is not None:
            mod = self.decide(k, timeline, np.asarray(controller_error, dtype=float))
        return SwingLegOutput(left, right, float(ori.com_height), mod)

    def decide(
        self, k: int, timeline: FootTimeline, error: np.ndarray
    ) -> FootstepModification | None:
        """Fig. 5.5 via :class:`StepAdjuster`; records ``s_i`` of the chosen footstep."""
        assert self.gain_table is not None
        cands = self.candidates(k, timeline, limit=self.adjuster.params.i_max)  # all it tries
        m: Modification | None = self.adjuster.decide(error, self.gain_table, cands)
        if m is None:
            return None
        c = cands[m.step]
        key = (Side(c.side), c.footstep_index)
        self._accumulated[key] = np.asarray(m.accumulated, dtype=float)
        self.modifications += 1
        xy = (c.xy[0] + m.offset[0], c.xy[1] + m.offset[1])
        return FootstepModification(
            side=Side(c.side),
            touchdown_k=c.footstep_index,
            xy=xy,
            offset=m.offset,
            accumulated=m.accumulated,
            step=m.step,
            t0=m.t0,
        )


__all__ = [
    "PHASE_NAMES",
    "FootstepModification",
    "ModificationRefusedError",
    "PatternStage",
    "SwingLegOutput",
    "SwingLegStage",
]
