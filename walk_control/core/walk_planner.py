"""The planning half of Fig. 5.1 in one object: :class:`PatternStage` + :class:`SwingLegStage`.

A thin composition for ROS-free use (tests, scripts) of the two stages the graph runs in the
``pattern_generator`` and ``swing_leg`` nodes. Per cycle ``k`` (``t = k dt``)::

    out = planner.tick(t, command, torso_tilt=(roll, pitch))   # 5.1, 5.2, 5.4, 5.5
    x_next = controller.step(out.zmp_ref)                        # 5.3 (not here)
    mod = planner.modify(error, design.G_e)                      # Fig. 5.5

The modification is part of the plan: the window of ``tick(k+1)`` already contains ``m`` from
sample ``k + t0`` on, so the controller must *not* add it a second time. ``tick`` returns the
reference ZMP for samples ``k .. k+N``, the support phase per sample, and both feet's world
poses for sample ``k+1`` (the sample whose CoM the controller hands on, Ch. 3) as 6-D
``(x, y, z, roll, pitch, yaw)`` arrays.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from walk_control.core.foot_timeline import FootTimeline
from walk_control.core.gait import Footstep, Plan, Side, SupportPhase
from walk_control.core.stages import PatternStage, SwingLegStage, WalkParams
from walk_control.core.step_modification import Modification

__all__ = ["PlannerOutput", "WalkPlanner"]


@dataclass(frozen=True)
class PlannerOutput:
    """One cycle's plan. Poses are world ``(x, y, z, roll, pitch, yaw)`` for sample ``k+1``."""

    k: int
    zmp_ref: np.ndarray  # (N+1, 2) samples k .. k+N
    phases: np.ndarray  # (N+1,) SupportPhase values for the same samples
    phase: SupportPhase  # at sample k+1 (the poses' sample)
    support_side: Side  # stance foot at k+1; in DS the foot of the last SS (5.2)
    left_foot: np.ndarray  # (6,) after the orientation controller (if a tilt was given)
    right_foot: np.ndarray
    left_foot_planned: np.ndarray  # (6,) before it
    right_foot_planned: np.ndarray
    com_height: float  # c_z, lowered by the orientation controller (5.5)
    swing_phase: float | None  # s = τ/T_ss of the swing foot at k+1, None in DS
    footsteps: tuple[Footstep, ...]  # future touchdowns (step 0 first)
    plan: Plan


class WalkPlanner:
    """Pattern generator → ZMP reference → swing legs → orientation; step modification."""

    def __init__(self, params: WalkParams | None = None) -> None:
        self.params = params or WalkParams()
        self.stage = PatternStage(self.params)
        self.swing = SwingLegStage(self.params)
        self._k: int | None = None
        self._timeline: FootTimeline | None = None

    @property
    def pattern(self):  # the PatternGenerator (plan, modification_of)
        return self.stage.pattern

    @property
    def rejected_commands(self) -> int:
        return self.stage.rejected_commands

    def tick(
        self,
        t: float | int,
        command: np.ndarray | tuple[float, float, float],
        torso_tilt: tuple[float, float] | None = None,
        walk: bool | None = None,
    ) -> PlannerOutput:
        """One cycle at time ``t`` [s] (or sample index ``int``) with the filtered command."""
        k = self.stage.pattern._to_sample(t)
        ref, timeline = self.stage.tick(k, command, walk)
        self._k, self._timeline = k, timeline
        left, right, com_height = self.swing.feet(k, timeline, torso_tilt)
        plan = self.stage.plan
        assert self.stage.phases is not None
        return PlannerOutput(
            k=k,
            zmp_ref=ref,
            phases=self.stage.phases,
            phase=timeline.phase(k + 1),
            support_side=self.swing.support_side,
            left_foot=left,
            right_foot=right,
            left_foot_planned=self.swing.left_planned,
            right_foot_planned=self.swing.right_planned,
            com_height=com_height,
            swing_phase=self.swing.swing_phase,
            footsteps=tuple(f for f in plan.footsteps() if f.k_land is not None and f.k_land > k),
            plan=plan,
        )

    def modify(self, error: np.ndarray, gain_table: np.ndarray) -> Modification | None:
        """Fig. 5.5 with the observer error ``e_T`` (3, 2) and ``G_e`` (N, 3); applies the
        chosen modification to the plan and returns it (``None``: controller compensates).
        ``footstep_index`` is the plan's footstep index."""
        if self._k is None or self._timeline is None:
            raise RuntimeError("call tick() first")
        self.swing.gain_table = np.asarray(gain_table, dtype=float)
        mod = self.swing.decide(self._k, self._timeline, np.asarray(error, dtype=float))
        if mod is None:
            return None
        index = self._footstep_index(mod.side, mod.touchdown_k)
        self.stage.apply_modification(*mod.target)
        return Modification(mod.step, index, mod.offset, mod.accumulated, mod.t0)

    def apply_modification(self, step: int, offset_xy: np.ndarray) -> int:
        """Move future step ``step`` (0 = next) and all later ones by ``offset_xy``; returns
        ``t0`` (samples from now to the first shifted reference sample)."""
        if self._k is None or self._timeline is None:
            raise RuntimeError("call tick() first")
        cands = self.swing.candidates(self._k, self._timeline)
        if not (0 <= step < len(cands)):
            raise ValueError(f"step {step} not in the plan (0..{len(cands) - 1})")
        c = cands[step]
        xy = np.asarray(c.xy) + np.asarray(offset_xy, dtype=float)
        self.stage.apply_modification(c.side, c.footstep_index, xy)
        return c.t0

    def _footstep_index(self, side: Side, touchdown_k: int) -> int:
        for f in self.stage.plan.footsteps():
            if f.side is side and f.k_land == touchdown_k:
                return f.index
        raise ValueError(f"no footstep of {side.name} landing at {touchdown_k}")
