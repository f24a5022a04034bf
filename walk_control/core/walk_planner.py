"""Facade over the planning modules of Fig. 5.1, called once per control cycle.

Per cycle ``k`` (``t = k dt``)::

    out = planner.tick(t, command, torso_tilt=(roll, pitch))   # 5.1, 5.2, 5.4, 5.5
    x_next = controller.step(out.zmp_ref)                        # 5.3 (not here)
    mod = planner.modify(error, design.G_e)                      # 5.4 / Fig. 5.5

The modification is part of the plan: the window of ``tick(k+1)`` already contains ``m`` from
sample ``k + t0`` on, so the controller must *not* add it a second time (do not also call
``ZmpIpController.modify_reference`` / ``reference_offset`` for it).

``tick`` returns the reference ZMP for samples ``k .. k+N`` (shape ``(N+1, 2)``, world x, y),
the support phase per sample, and both feet's world poses for sample ``k+1`` (the sample whose
CoM the controller hands on, Ch. 3) as 6-D ``(x, y, z, roll, pitch, yaw)`` arrays (use
:func:`walk_control.core.orientation.pose_to_matrix` for 4×4). ``modify`` must be called after
``tick(k)`` (and after the controller's step for ``k``): its ``t0`` counts from ``k``, and the
shifted reference appears in the window of ``tick(k+1)`` from sample ``k + t0`` on (eq. 4.10).

Start state: standing in DS with the sole origins at ``(0, ±foot_width/2)``, ZMP reference at
``(0, 0)``; a non-zero command starts with the weight shift (START segment), which begins
``commit_samples`` (default N + 1) after the command so that it enters the preview window at its
far end.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from walk_control.core.gait import Footstep, Plan, Segment, SegmentKind, Side, SupportPhase
from walk_control.core.orientation import (
    OrientationController,
    OrientationParams,
    load_orientation_params,
)
from walk_control.core.params import (
    ParameterError,
    require_int_at_least,
    require_positive,
    walk_section,
)
from walk_control.core.pattern_generator import (
    PatternGenerator,
    PatternParams,
    load_pattern_params,
)
from walk_control.core.step_adjustment import (
    Candidate,
    Modification,
    StepAdjuster,
    StepAdjustmentParams,
    load_step_adjustment_params,
)
from walk_control.core.swing_leg import SwingParams, SwingShape, SwingTrajectory, load_swing_params
from walk_control.core.zmp_reference import ZmpParams, ZmpReference, load_zmp_params

_LOG = logging.getLogger(__name__)


@dataclass(frozen=True)
class WalkPlannerParams:
    """All planning parameters; ``preview_samples`` (N) and ``com_height`` come from the
    ``/**`` section of ``config/controller.yaml``."""

    pattern: PatternParams = field(default_factory=PatternParams)
    zmp: ZmpParams = field(default_factory=ZmpParams)
    swing: SwingParams = field(default_factory=SwingParams)
    adjustment: StepAdjustmentParams = field(default_factory=StepAdjustmentParams)
    orientation: OrientationParams = field(default_factory=OrientationParams)
    preview_samples: int = 100
    com_height: float = 0.26

    def __post_init__(self) -> None:
        require_int_at_least("preview_samples", self.preview_samples, 1)
        require_positive("com_height", self.com_height)
        if self.pattern.horizon_samples < self.preview_samples + 1:
            raise ParameterError(
                f"pattern_generator.horizon_samples ({self.pattern.horizon_samples}) must be "
                f">= preview_samples + 1 ({self.preview_samples + 1})"
            )


def load_walk_planner_params(
    path: str | Path | None = None, controller_path: str | Path | None = None
) -> WalkPlannerParams:
    """Everything from ``config/walk.yaml`` + ``/**`` of ``config/controller.yaml``."""
    shared = walk_section(path, controller_path, "pattern_generator")
    n = int(shared.get("preview_samples", 100))  # type: ignore[call-overload]
    pattern = load_pattern_params(path, controller_path)
    if pattern.horizon_samples < n + 1:
        from dataclasses import replace

        pattern = replace(pattern, horizon_samples=n + 1)
    return WalkPlannerParams(
        pattern=pattern,
        zmp=load_zmp_params(path, controller_path),  # type: ignore[arg-type]
        swing=load_swing_params(path, controller_path),
        adjustment=load_step_adjustment_params(path, controller_path),
        orientation=load_orientation_params(path, controller_path),
        preview_samples=n,
        com_height=float(shared.get("com_height", 0.26)),  # type: ignore[arg-type]
    )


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


def _ground_pose(f: Footstep) -> np.ndarray:
    return np.array([f.x, f.y, 0.0, 0.0, 0.0, f.yaw])


class WalkPlanner:
    """Pattern generator → ZMP reference → swing legs → orientation; step modification."""

    def __init__(self, params: WalkPlannerParams | None = None) -> None:
        self.params = p = params or WalkPlannerParams()
        self.pattern = PatternGenerator(p.pattern)
        self.zmp = ZmpReference(p.zmp, t_ss=p.pattern.n_ss * p.pattern.dt, dt=p.pattern.dt)
        self.shape = SwingShape(p.swing)
        self.adjuster = StepAdjuster(p.adjustment, dt=p.pattern.dt)
        self.orientation = OrientationController(p.orientation, com_height=p.com_height)
        self._swings: dict[int, tuple[SwingTrajectory, float]] = {}
        self._k: int | None = None
        self._last_command = np.zeros(3)
        self.rejected_commands = 0

    # -- feet ---------------------------------------------------------------------------
    def _swing_pose(self, seg: Segment, kk: int) -> tuple[np.ndarray, float]:
        assert seg.swing_from is not None and seg.swing_to is not None
        s = (kk - seg.k_ss) / max(seg.k_end - seg.k_ss, 1)
        target = np.array([seg.swing_to.x, seg.swing_to.y, seg.swing_to.yaw])
        idx = seg.swing_to.index
        if idx not in self._swings:
            start = np.array([seg.swing_from.x, seg.swing_from.y, seg.swing_from.yaw])
            self._swings[idx] = (SwingTrajectory(start, target, self.shape), s)
        traj, s_last = self._swings[idx]
        if np.any(np.abs(traj.target - target) > 1e-12):
            traj.retarget(min(s_last, s), target)
        self._swings[idx] = (traj, s)
        return traj.pose(s), s

    def feet_at(self, plan: Plan, kk: int) -> tuple[np.ndarray, np.ndarray, float | None]:
        """Planned world poses (left, right) at sample ``kk`` and the swing phase."""
        seg = plan.segment_at(kk)
        left, right = _ground_pose(seg.left), _ground_pose(seg.right)
        if seg.phase(kk) is SupportPhase.DOUBLE or seg.swing_from is None:
            return left, right, None
        pose, s = self._swing_pose(seg, kk)
        if seg.swing_from.side is Side.LEFT:
            return pose, right, s
        return left, pose, s

    @staticmethod
    def _support_side(seg: Segment, kk: int) -> Side:
        if seg.stance is not None and kk >= seg.k_ss:
            return seg.stance.side
        if seg.kind in (SegmentKind.STEP, SegmentKind.STOP) and seg.landed is not None:
            return seg.landed.side.other  # DS: the foot of the last phase
        if seg.kind is SegmentKind.START and seg.stance is not None:
            return seg.stance.side
        return Side.LEFT  # STAND: both feet on the ground, convention

    # -- the cycle --------------------------------------------------------------------------
    def tick(
        self,
        t: float | int,
        command: np.ndarray | tuple[float, float, float],
        torso_tilt: tuple[float, float] | None = None,
        walk: bool | None = None,
    ) -> PlannerOutput:
        """One cycle at time ``t`` [s] (or sample index ``int``) with the filtered command.

        A non-finite command is rejected (logged, counted in ``rejected_commands``) and the
        previous one is used; non-finite tilts count as zero tilt (orientation controller).
        ``walk``: see :meth:`PatternGenerator.update` (``True``: step in place at zero speed).
        """
        cmd = np.asarray(command, dtype=float).reshape(3)
        if not np.all(np.isfinite(cmd)):
            self.rejected_commands += 1
            _LOG.warning("non-finite command %s rejected, keeping %s", cmd, self._last_command)
            cmd = self._last_command
        self._last_command = cmd.copy()
        plan = self.pattern.update(t, cmd, walk)
        k = plan.k_now
        self._k = k
        n = self.params.preview_samples
        ref, phases = self.zmp.window(plan, k, n)
        kk = k + 1
        seg = plan.segment_at(kk)
        left, right, s = self.feet_at(plan, kk)
        support = self._support_side(seg, kk)
        touchdown = seg.k_start == kk and seg.landed is not None
        roll, pitch = torso_tilt if torso_tilt is not None else (0.0, 0.0)
        ori = self.orientation.update(touchdown=touchdown, roll=roll, pitch=pitch)
        if torso_tilt is not None:
            stance, other = (left, right) if support is Side.LEFT else (right, left)
            air = None if s is None else s * self.params.pattern.t_ss
            w = self.orientation.swing_weight(air)
            st, ot = OrientationController.apply(ori, stance, other, swing_weight=w)
            left_c, right_c = (st, ot) if support is Side.LEFT else (ot, st)
        else:
            left_c, right_c = left, right
        # forget finished swings
        landed = max(seg.left.index, seg.right.index)
        for idx in [i for i in self._swings if i <= landed]:
            del self._swings[idx]
        return PlannerOutput(
            k=k,
            zmp_ref=ref,
            phases=phases,
            phase=seg.phase(kk),
            support_side=support,
            left_foot=left_c,
            right_foot=right_c,
            left_foot_planned=left,
            right_foot_planned=right,
            com_height=ori.com_height,
            swing_phase=s,
            footsteps=tuple(f for f in plan.footsteps() if f.k_land is not None and f.k_land > k),
            plan=plan,
        )

    # -- step modification --------------------------------------------------------------------
    def candidates(self) -> list[Candidate]:
        """Footsteps not yet landed, step 0 first, with their ``t0`` relative to now."""
        plan = self.pattern.plan
        k = plan.k_now
        out: list[Candidate] = []
        for seg in plan.segments:
            f = seg.swing_to
            if f is None or seg.stance is None or f.k_land is None or f.k_land <= k:
                continue
            in_swing = (seg.k_end - k) * plan.dt if seg.k_ss <= k < seg.k_end else None
            s_i = self.pattern.modification_of(f.index)
            out.append(
                Candidate(
                    step=len(out),
                    footstep_index=f.index,
                    side=int(f.side),
                    xy=(f.x, f.y),
                    previous_xy=(seg.stance.x, seg.stance.y),
                    previous_yaw=seg.stance.yaw,
                    t0=f.k_land - k,
                    accumulated=(float(s_i[0]), float(s_i[1])),
                    in_swing_remaining=in_swing,
                )
            )
        return out

    def modify(self, error: np.ndarray, gain_table: np.ndarray) -> Modification | None:
        """Fig. 5.5 with the observer error ``e_T`` (3, 2) and ``G_e`` (N, 3); applies the
        chosen modification to the plan and returns it (``None``: controller compensates)."""
        if self._k is None:
            raise RuntimeError("call tick() first")
        mod = self.adjuster.decide(error, gain_table, self.candidates())
        if mod is not None:
            self.pattern.apply_modification(mod.footstep_index, np.asarray(mod.offset))
        return mod

    def apply_modification(self, step: int, offset_xy: np.ndarray) -> int:
        """Move future step ``step`` (0 = next) and all later ones by ``offset_xy``; returns
        ``t0`` (samples from now to the first shifted reference sample)."""
        cands = self.candidates()
        if not (0 <= step < len(cands)):
            raise ValueError(f"step {step} not in the plan (0..{len(cands) - 1})")
        self.pattern.apply_modification(cands[step].footstep_index, offset_xy)
        return cands[step].t0
