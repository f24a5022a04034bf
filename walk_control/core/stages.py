"""The four stages of Fig. 5.1, one per walk node, called by the nodes and the ROS-free loop.

Each stage is a plain object with one call per 10 ms cycle. Its arguments and results are
exactly what crosses the node's topics, so the graph (``walk_control.nodes``) and the ROS-free
loop (:mod:`walk_control.walk_loop`) run the same code; the nodes only turn messages into these
arguments and back. Per cycle ``k`` (``t = k dt``), in the graph's order::

    zmp_ref, timeline = pattern.tick(k, command)                          # pattern_generator
    feet, _ = controller.feet(k, timeline, targets_prev)                  # zmp_controller
    c = controller.step_sample(zmp_ref, feet, measurement)
    out = swing.step(k, timeline, c.error, tilt)                          # swing_leg
    if out.modification:                                                  # before tick k+1
        pattern.apply_modification(*out.modification.target)
    targets = out.targets(c.state_next[0])                                # ik
    joints = ik.step_targets(targets, measured_q, ik.hip_yaw_side(k, timeline, targets))

- :class:`PatternStage`: velocity command → footsteps (5.1) → reference ZMP window (5.2);
  applies step modifications (4.8–4.10: the footstep and all later ones move, so the reference
  shifts from its touchdown sample on). Output: ``zmp_ref`` (N+1, 2) and the
  :class:`~walk_control.core.foot_timeline.FootTimeline` of ``/walk/footsteps``.
- :class:`ControllerStage`: ZMP/IP controller + observer (5.3): measured CoM/ZMP against the
  model state, ``x̂_{k+1}`` whose CoM the robot gets, and the observer error ``e_k``.
- :class:`SwingLegStage`: swing B-splines (5.4, re-targeted when a touchdown moves), the
  step-modification decision of Fig. 5.5 with the ``G_e`` table (eq. 4.30), the orientation
  controller (5.5). Output: :class:`FootTargets` for sample ``k+1``.
- :class:`IkStage`: eq. 5.1 into robot coordinates, leg IK with the shared HipYawPitch, arm
  swing (5.6).

What crosses a topic in a lossy representation crosses the in-process loop the same way: foot
target orientations as unit quaternions (:meth:`FootTargets.from_poses`), footstep yaws as
quaternions (:meth:`FootTimeline.transported`). So the loop computes what the graph computes.
"""

from __future__ import annotations

import functools
import logging
import math
from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple

import numpy as np

from walk_control.core.catch_step import (
    CatchStepParams,
    Retime,
    decide_catch,
    load_catch_step_params,
)
from walk_control.core.foot_timeline import FootTimeline, Swing
from walk_control.core.gait import Plan, SegmentKind, Side
from walk_control.core.kinematics import NaoKinematics
from walk_control.core.leg_ik import LegIK, LegIKParams
from walk_control.core.observer import Observer
from walk_control.core.orientation import (
    OrientationController,
    OrientationParams,
    compensate_pair,
    load_orientation_params,
)
from walk_control.core.params import (
    ParameterError,
    all_finite,
    config_path,
    from_mapping,
    load_section,
    require_int_at_least,
    require_positive,
    walk_section,
)
from walk_control.core.pattern_generator import (
    PatternGenerator,
    PatternParams,
    load_pattern_params,
    planner_from_snapshot,
    planner_snapshot,
)
from walk_control.core.preview_control import (
    ControllerParams,
    PreviewDesign,
    ZmpIpController,
    design,
    load_controller_params,
)
from walk_control.core.robot_frame import ArmSwingParams, arm_swing, robot_frame
from walk_control.core.robot_model import BODY_JOINTS, HEAD_JOINTS
from walk_control.core.rotations import (
    euler_to_rotation,
    mean_yaw,
    pose_to_matrix,
    quaternion_rotation,
    rotation_to_quaternion,
    yaw_quaternion,
)
from walk_control.core.sensor_estimates import com_from_imu, zmp_from_accelerometer, zmp_from_fsr
from walk_control.core.sole_height import (
    SoleHeightEstimator,
    SoleHeightParams,
    load_sole_height_params,
)
from walk_control.core.sole_pitch import (
    SolePitchEstimator,
    SolePitchParams,
    load_sole_pitch_params,
)
from walk_control.core.step_modification import (
    Candidate,
    Modification,
    StepModificationParams,
    StepModifier,
    load_step_modification_params,
)
from walk_control.core.swing_trajectory import (
    SwingParams,
    SwingShape,
    SwingTrajectory,
    load_swing_params,
)
from walk_control.core.tipping import TippingObserver, TippingParams, load_tipping_params
from walk_control.core.zmp_reference import ZmpParams, ZmpReference, load_zmp_params

_LOG = logging.getLogger(__name__)

__all__ = [
    "ACCELEROMETER_FRAMES",
    "COM_SOURCES",
    "PHASE_NAMES",
    "ZMP_SOURCES",
    "ControllerOutput",
    "ControllerStage",
    "FeedbackParams",
    "FootTargets",
    "FootstepModification",
    "IkOutput",
    "IkStage",
    "Measurement",
    "ModificationRefusedError",
    "PatternStage",
    "Pose7",
    "SampleFeet",
    "SwingLegOutput",
    "SwingLegStage",
    "WalkParams",
    "load_feedback_params",
    "load_walk_params",
    "stance_from_targets",
]


# -- parameters --------------------------------------------------------------------------------


@dataclass(frozen=True)
class WalkParams:
    """All planning parameters (5.1–5.5); ``preview_samples`` (N), ``com_height``, ``gravity``
    and ``measurement_delay`` come from the ``/**`` section of ``config/controller.yaml``
    (the delay is the sensors' lag the tipping observer shares with the controller's
    observer)."""

    pattern: PatternParams = field(default_factory=PatternParams)
    zmp: ZmpParams = field(default_factory=ZmpParams)
    swing: SwingParams = field(default_factory=SwingParams)
    modification: StepModificationParams = field(default_factory=StepModificationParams)
    orientation: OrientationParams = field(default_factory=OrientationParams)
    tipping: TippingParams = field(default_factory=TippingParams)
    catch: CatchStepParams = field(default_factory=CatchStepParams)
    sole_height: SoleHeightParams = field(default_factory=SoleHeightParams)
    sole_pitch: SolePitchParams = field(default_factory=SolePitchParams)
    preview_samples: int = 100
    com_height: float = 0.26
    gravity: float = 9.8
    measurement_delay: int = 0

    def __post_init__(self) -> None:
        require_int_at_least("preview_samples", self.preview_samples, 1)
        require_positive("com_height", self.com_height)
        require_positive("gravity", self.gravity)
        require_int_at_least("measurement_delay", self.measurement_delay, 0)
        if any(abs(f - self.pattern.t_ss) < 1e-9 for f in self.tipping.fast_t_ss):
            raise ParameterError(
                f"swing_leg tipping.fast_t_ss ({self.tipping.fast_t_ss}) must not contain the "
                f"base gait's t_ss ({self.pattern.t_ss}): the base gait keeps its deadband"
            )
        if self.pattern.horizon_samples < self.preview_samples + 1:
            raise ParameterError(
                f"pattern_generator.horizon_samples ({self.pattern.horizon_samples}) must be "
                f">= preview_samples + 1 ({self.preview_samples + 1})"
            )


def load_walk_params(
    path: str | Path | None = None, controller_path: str | Path | None = None
) -> WalkParams:
    """Everything from ``config/walk.yaml`` + ``/**`` of ``config/controller.yaml``."""
    shared = walk_section(path, controller_path, "pattern_generator")
    n = int(shared.get("preview_samples", 100))  # type: ignore[call-overload]
    pattern = load_pattern_params(path, controller_path)
    if pattern.horizon_samples < n + 1:
        from dataclasses import replace

        pattern = replace(pattern, horizon_samples=n + 1)
    return WalkParams(
        pattern=pattern,
        zmp=load_zmp_params(path, controller_path),  # type: ignore[arg-type]
        swing=load_swing_params(path, controller_path),
        modification=load_step_modification_params(path, controller_path),
        orientation=load_orientation_params(path, controller_path),
        tipping=load_tipping_params(path, controller_path),
        catch=load_catch_step_params(path, controller_path),
        sole_height=load_sole_height_params(path, controller_path),
        sole_pitch=load_sole_pitch_params(path, controller_path),
        preview_samples=n,
        com_height=float(shared.get("com_height", 0.26)),  # type: ignore[arg-type]
        gravity=float(shared.get("gravity", 9.8)),  # type: ignore[arg-type]
        measurement_delay=int(shared.get("measurement_delay", 0)),  # type: ignore[call-overload]
    )


ZMP_SOURCES = ("fsr", "accelerometer", "none")
COM_SOURCES = ("joints", "imu", "none")
ACCELEROMETER_FRAMES = ("imu", "kinematic")


@dataclass(frozen=True)
class FeedbackParams:
    """Which sensors close the loop (Ch. 4); section ``zmp_controller`` of controller.yaml.

    ``zmp_source``: ``fsr`` (eq. 4.2), ``accelerometer`` (eq. 2.1 with the IMU) or ``none``;
    ``com_source``: ``joints`` (eq. 4.1), ``imu`` (Fig. 4.2) or ``none``. With both ``none``
    the observer is off and the controller runs open loop (the "without sensors" arm of 6.4).
    ``min_fsr_force``: below this summed force the FSR ZMP is undefined and the model's own
    ZMP is used as the measurement (no correction on that axis).
    """

    zmp_source: str = field(
        default="fsr", metadata={"doc": "ZMP measurement: fsr (eq. 4.2), accelerometer, none"}
    )
    com_source: str = field(
        default="joints", metadata={"doc": "CoM measurement: joints (eq. 4.1), imu, none"}
    )
    min_fsr_force: float = field(
        default=5.0, metadata={"doc": "[N] summed FSR force below which no FSR ZMP"}
    )
    observer_gain_scale: float = field(
        default=1.0, metadata={"doc": "scales e_k (4.5); 0 = observer off", "range": (0, 10)}
    )
    measurement_delay: int = field(
        default=0,
        metadata={
            "doc": "[ticks] the sensors of tick k show the model state of tick k - d (servo lag)",
            "range": (0, 20),
        },
    )
    accelerometer_frame: str = field(
        default="imu",
        metadata={
            "doc": "orientation that rotates the accelerometer (eq. 2.1): imu (measured) or "
            "kinematic (joint angles on the planned stance sole, 4.1)"
        },
    )

    def __post_init__(self) -> None:
        if self.accelerometer_frame not in ACCELEROMETER_FRAMES:
            raise ParameterError(
                f"accelerometer_frame must be one of {ACCELEROMETER_FRAMES}, "
                f"got {self.accelerometer_frame!r}"
            )
        if self.zmp_source not in ZMP_SOURCES:
            raise ParameterError(
                f"zmp_source must be one of {ZMP_SOURCES}, got {self.zmp_source!r}"
            )
        if self.com_source not in COM_SOURCES:
            raise ParameterError(
                f"com_source must be one of {COM_SOURCES}, got {self.com_source!r}"
            )
        if not (self.min_fsr_force >= 0.0) or not math.isfinite(self.min_fsr_force):
            raise ParameterError(f"min_fsr_force must be finite >= 0, got {self.min_fsr_force}")
        if (
            isinstance(self.measurement_delay, bool)
            or not isinstance(self.measurement_delay, int)
            or not (0 <= self.measurement_delay <= 20)
        ):
            raise ParameterError(
                f"measurement_delay must be an integer in 0..20, got {self.measurement_delay!r}"
            )
        if not (0.0 <= self.observer_gain_scale <= 10.0):
            raise ParameterError(
                f"observer_gain_scale must be in [0, 10], got {self.observer_gain_scale}"
            )

    @property
    def observer_on(self) -> bool:
        return self.observer_gain_scale > 0 and (
            self.zmp_source != "none" or self.com_source != "none"
        )


def load_feedback_params(path: str | Path | None = None) -> FeedbackParams:
    path = config_path("controller.yaml") if path is None else Path(path)
    values = load_section(path, "zmp_controller")
    return from_mapping(FeedbackParams, values, source=str(path))


# -- what crosses the topics --------------------------------------------------------------------


@dataclass(frozen=True)
class Measurement:
    """The sensor readings of one tick, as the controller needs them."""

    q: Mapping[str, float]  # measured joint angles [rad]
    imu_orientation: np.ndarray  # (4,) x, y, z, w, torso in the world
    imu_acc: np.ndarray  # (3,) specific force, torso frame [m/s²]
    fsr: np.ndarray  # (8,) [N], robot_model.FSR_FRAMES order


#: A pose as a message carries it: position and unit quaternion ``(x, y, z, qx, qy, qz, qw)``.
Pose7 = tuple[float, float, float, float, float, float, float]


def pose6_to_pose7(pose6: np.ndarray) -> Pose7:
    """6-D ``(x, y, z, roll, pitch, yaw)`` → position and unit quaternion (Shepperd)."""
    x, y, z, roll, pitch, yaw = np.asarray(pose6, dtype=float).tolist()
    return (x, y, z, *rotation_to_quaternion(euler_to_rotation(roll, pitch, yaw)))


def pose7_to_matrix(p: Pose7) -> np.ndarray:
    """4×4 from a position and a unit quaternion (the receiving side of a Pose)."""
    r = quaternion_rotation(p[3], p[4], p[5], p[6])
    return np.array([*r[0:3], p[0], *r[3:6], p[1], *r[6:9], p[2], 0.0, 0.0, 0.0, 1.0]).reshape(
        4, 4
    )


@dataclass(frozen=True)
class FootTargets:
    """``/walk/foot_targets``: world soles, CoM target with the torso orientation (sample k+1).

    Held as the message holds them, positions and unit quaternions (:data:`Pose7`), so that
    the sender, the receivers and the ROS-free loop compute with the same numbers; the
    matrices (4×4 soles, CoM (3,), torso rotation 3×3) are derived from them.
    """

    left_pose: Pose7
    right_pose: Pose7
    com_pose: Pose7

    @classmethod
    def from_poses(
        cls, left: np.ndarray, right: np.ndarray, com: tuple[float, float, float]
    ) -> FootTargets:
        """From the swing leg's 6-D soles and the CoM target; the torso upright with the
        circular mean of the feet's yaws."""
        cq = yaw_quaternion(mean_yaw(float(left[5]), float(right[5])))
        c = (float(com[0]), float(com[1]), float(com[2]))
        return cls(pose6_to_pose7(left), pose6_to_pose7(right), (*c, *cq))

    @classmethod
    def from_matrices(
        cls,
        left: np.ndarray,
        right: np.ndarray,
        com: np.ndarray,
        torso_rotation: np.ndarray | None = None,
    ) -> FootTargets:
        """From 4×4 soles, the CoM (3,) and the torso rotation (default upright, yaw 0)."""

        def pose(R: np.ndarray, t: np.ndarray) -> Pose7:
            x, y, z = np.asarray(t, dtype=float).tolist()
            return (x, y, z, *rotation_to_quaternion(R))

        R = np.eye(3) if torso_rotation is None else np.asarray(torso_rotation, dtype=float)
        L, Rt = np.asarray(left, dtype=float), np.asarray(right, dtype=float)
        return cls(pose(L[:3, :3], L[:3, 3]), pose(Rt[:3, :3], Rt[:3, 3]), pose(R, com))

    @functools.cached_property
    def left(self) -> np.ndarray:
        return pose7_to_matrix(self.left_pose)

    @functools.cached_property
    def right(self) -> np.ndarray:
        return pose7_to_matrix(self.right_pose)

    @functools.cached_property
    def _com_matrix(self) -> np.ndarray:
        return pose7_to_matrix(self.com_pose)

    @property
    def com(self) -> np.ndarray:
        return self._com_matrix[:3, 3].copy()

    @property
    def torso_rotation(self) -> np.ndarray:
        return self._com_matrix[:3, :3].copy()


class SampleFeet(NamedTuple):
    """Stance side, planned world soles (4×4) and the swinging foot (or None) of a sample."""

    stance: str
    left: np.ndarray
    right: np.ndarray
    swinging: str | None


#: ground sole poses by (x, y, yaw): a foot stays where it landed for many ticks
_GROUND_SOLES: dict[tuple[float, float, float, float], np.ndarray] = {}


def _ground_sole(x: float, y: float, yaw: float) -> np.ndarray:
    """The 4×4 of a sole on the ground (read-only, shared: built once per footprint). The
    key tells -0.0 from 0.0 (the matrix keeps the sign); a zero x or y is not cached."""
    if x == 0.0 or y == 0.0:
        T = pose_to_matrix((x, y, 0.0, 0.0, 0.0, yaw))
        T.setflags(write=False)
        return T
    key = (x, y, yaw, math.copysign(1.0, yaw))
    T = _GROUND_SOLES.get(key)
    if T is None:
        if len(_GROUND_SOLES) >= 64:
            _GROUND_SOLES.clear()
        T = pose_to_matrix((x, y, 0.0, 0.0, 0.0, yaw))
        T.setflags(write=False)
        _GROUND_SOLES[key] = T
    return T


def feet_of_sample(timeline: FootTimeline, k: int) -> SampleFeet:
    """Stance side (``"left"``/``"right"``) and planned world soles (4×4) of sample ``k``:
    :meth:`FootTimeline.support_side` (in DS the foot of the last single support) and the
    ground poses (a swinging foot: its lift-off pose)."""
    stance = "left" if timeline.support_side(k) is Side.LEFT else "right"
    soles = []
    for side in (Side.LEFT, Side.RIGHT):
        kf = timeline.ground_keyframe(side, k)
        soles.append(_ground_sole(kf.x, kf.y, kf.yaw))
    swinging = None
    if timeline.swing(Side.LEFT, k) is not None:
        swinging = "left"
    elif timeline.swing(Side.RIGHT, k) is not None:
        swinging = "right"
    return SampleFeet(stance, soles[0], soles[1], swinging)


# -- pattern generator (5.1, 5.2) ---------------------------------------------------------------

#: ``/walk/support_phase`` values.
PHASE_NAMES = ("double", "single_left", "single_right", "stand")


class ModificationRefusedError(ValueError):
    """A step modification names a footstep that is not in the plan's future."""


class PatternStage:
    """Pattern generator (5.1) + reference ZMP (5.2) + application of modifications (4.3)."""

    def __init__(self, params: WalkParams | None = None) -> None:
        self.params = p = params or WalkParams()
        self.pattern = PatternGenerator(p.pattern)
        self.zmp = ZmpReference(p.zmp, t_ss=p.pattern.n_ss * p.pattern.dt, dt=p.pattern.dt)
        self.rejected_commands = 0
        self.modifications_applied = 0
        self.modifications_refused = 0
        self.retimes_applied = 0
        self.retimes_refused = 0
        self.phases: np.ndarray | None = None  # SupportPhase per sample of the last window
        self.timeline: FootTimeline | None = None
        self._timeline_segments: tuple = ()  # the plan segments self.timeline was built from
        self._last_command = np.zeros(3)

    @property
    def plan(self) -> Plan:
        return self.pattern.plan

    def snapshot(self) -> dict:
        """The stage's state after its last :meth:`tick` as JSON values (the planner's,
        :func:`planner_snapshot`, and the last command): what a restarted pattern generator
        takes over (:meth:`take_over`)."""
        return {
            "planner": planner_snapshot(self.pattern),
            "last_command": [float(v) for v in self._last_command],
        }

    def take_over(self, snap: Mapping) -> None:
        """Continue the walk of the stage whose :meth:`snapshot` this is (``ValueError`` if
        malformed; the stage is then unchanged)."""
        try:
            pattern = planner_from_snapshot(self.params.pattern, snap["planner"])
            cmd = np.array([float(v) for v in snap["last_command"]]).reshape(3)
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"not a pattern stage snapshot ({exc})") from None
        if not np.isfinite(cmd).all():
            raise ValueError("pattern stage snapshot: non-finite command")
        self.pattern = pattern
        self._last_command = cmd
        self.timeline = None
        self._timeline_segments = ()
        self.phases = None

    def tick(
        self,
        k: int,
        command: np.ndarray | tuple[float, float, float],
        walk: bool | None = None,
    ) -> tuple[np.ndarray, FootTimeline]:
        """Plan sample ``k`` with the filtered command → ``(zmp_ref (N+1, 2), timeline)``.

        A non-finite command is rejected (counted, logged) and the previous one is used.
        ``walk``: see :meth:`PatternGenerator.update` (``True``: step in place at zero speed).
        """
        cmd = np.asarray(command, dtype=float).reshape(3)
        if not all_finite(cmd):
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
                # Fig. 5.5 keeps |s_i + m_i| <= p_max_m; a step moved by more than twice that
                # is not the swing leg's (a forged 0.3 m step toppled the robot)
                total = float(np.hypot(*(np.asarray(f.mod) + offset)))
                bound = 2.0 * self.params.modification.p_max_m
                if not total <= bound:
                    self.modifications_refused += 1
                    raise ModificationRefusedError(
                        f"step modified by {total:.3f} m in total (at most {bound:.3f} m)"
                    )
                self.pattern.apply_modification(f.index, offset)
                self.modifications_applied += 1
                return offset
        self.modifications_refused += 1
        raise ModificationRefusedError(
            f"no future {side.name.lower()} footstep landing at sample {touchdown_k} "
            f"(now {plan.k_now})"
        )

    def retime(
        self, side: Side | int, touchdown_k: int, liftoff_k: int, new_touchdown_k: int
    ) -> None:
        """Re-time the footstep of ``side`` landing at ``touchdown_k`` (a catching step,
        :mod:`walk_control.core.catch_step`): lift-off at ``liftoff_k``, touchdown at
        ``new_touchdown_k`` (:meth:`PatternGenerator.retime`). Raises
        :class:`ModificationRefusedError` (plan unchanged) if that footstep is not in the
        plan's future or the timing is not possible."""
        plan = self.plan
        side = Side(int(side))
        for f in plan.footsteps():
            if f.side is side and f.k_land == int(touchdown_k) and f.k_land > plan.k_now:
                try:
                    self.pattern.retime(f.index, int(liftoff_k), int(new_touchdown_k))
                except ValueError as exc:
                    self.retimes_refused += 1
                    raise ModificationRefusedError(str(exc)) from None
                self.retimes_applied += 1
                return
        self.retimes_refused += 1
        raise ModificationRefusedError(
            f"no future {side.name.lower()} footstep landing at sample {touchdown_k} "
            f"(now {plan.k_now}) to re-time"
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


# -- ZMP/IP controller with observer (5.3) -------------------------------------------------------


@dataclass(frozen=True)
class ControllerOutput:
    """``x̂_{k+1}`` (3,2: rows c, ċ, p) whose CoM the robot gets, ``e_k`` and what was measured
    at ``k``. A controller with footstep variables (the MPC, ``adapts_footsteps``) also gives
    the new world target of the next footstep, ``footstep = (side, touchdown sample, (x, y))``
    (``None``: no change); the swing leg then forwards that instead of deciding Fig. 5.5."""

    k: int
    state_next: np.ndarray
    error: np.ndarray
    measured_com: np.ndarray  # (2,) world, NaN if not measured
    measured_zmp: np.ndarray  # (2,) world, NaN if not measured
    com_imu: np.ndarray  # (2,) CoM from the IMU (Fig. 4.2), NaN if unavailable
    footstep: tuple[Side, int, tuple[float, float]] | None = None
    adapts_footsteps: bool = False
    #: the integral ``s_k`` after this step (preview control; ``None`` from the MPC): with
    #: ``state_next`` what a restarted controller takes over (:meth:`ControllerStage.take_over`)
    integral: np.ndarray | None = None


class ControllerStage:
    """ZMP/IP controller + observer (5.3): owns the model state, adds the observer error.

    The sensors are interpreted with the planned foot poses of their sample (4.1, 4.2): the
    stance foot and the soles on the ground from the timeline, a swinging sole where the
    previous tick's foot targets put it (:meth:`feet`).
    """

    def __init__(
        self,
        params: ControllerParams | None = None,
        feedback: FeedbackParams | None = None,
        kinematics: NaoKinematics | None = None,
    ) -> None:
        self.params = params or load_controller_params()
        self.feedback = feedback or FeedbackParams()
        self.design: PreviewDesign = design(self.params)
        self.controller = ZmpIpController(self.design)
        self.observer = Observer(self.design)
        self.kin = kinematics or NaoKinematics()
        self.k = 0
        self.started = False
        self._history: deque[np.ndarray] = deque()

    def reset(self, com_xy: np.ndarray | None = None, zmp_xy: np.ndarray | None = None) -> None:
        """Start the model at rest at ``com_xy`` with the integral for ``zmp_xy``; without
        ``com_xy``: forget the walk (the next :meth:`step_sample` starts between the feet)."""
        self.k = 0
        self._history.clear()
        self.started = com_xy is not None
        if com_xy is not None:
            self.controller.reset(com_xy, zmp_xy)

    def take_over(self, k: int, states: Sequence[np.ndarray], integral: np.ndarray) -> None:
        """Join a running walk at sample ``k`` with another instance's published state:
        ``states`` = its ``x̂`` of the newest ticks, oldest first, the last one ``x̂_k`` (the
        ``state_next`` of tick ``k-1``), ``integral`` its ``s_{k-1}``. The dead-time history
        (``measurement_delay``) is refilled from the older states, so the next
        :meth:`step_sample` is the step the other instance would have made."""
        if not states:
            raise ValueError("take_over needs at least the state x̂_k")
        self.controller.take_over(states[-1], integral, k)
        self._history.clear()
        for x in states[:-1]:
            self._history.append(np.asarray(x, dtype=float).reshape(3, 2).copy())
        self.k = int(k)
        self.started = True

    def feet(
        self, k: int, timeline: FootTimeline, previous_targets: FootTargets | None
    ) -> tuple[SampleFeet, bool]:
        """The planned feet of sample ``k`` (the swinging sole from ``previous_targets``, the
        foot targets of tick ``k-1``), and whether the swing pose had to come from the plan."""
        feet = feet_of_sample(timeline, k)
        if feet.swinging is None:
            return feet, False
        if previous_targets is None:
            return feet, True
        if feet.swinging == "left":
            return SampleFeet(feet.stance, previous_targets.left, feet.right, "left"), False
        return SampleFeet(feet.stance, feet.left, previous_targets.right, "right"), False

    def measure(
        self,
        m: Measurement,
        stance: str,
        left_world: np.ndarray,
        right_world: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Measured CoM (4.1), ZMP (4.2 or 2.1) and CoM from the IMU (Fig. 4.2), world (2,).

        Foot poses are the *planned* ones of this sample (4×4); ``stance`` is the support
        foot ("left"/"right"; in DS the foot of the last single support).
        """
        nan2 = np.full(2, np.nan)
        planned = left_world if stance == "left" else right_world
        try:  # non-finite or unknown joints: no CoM measurement (and no IMU CoM) this tick
            st = self.kin.state(m.q)
        except ValueError:
            st = None
        if st is None:
            com_world = np.full(3, np.nan)
            c_imu = None
        else:
            c_sole = st.com_in_sole(stance)
            com_world = planned[:3, :3] @ c_sole + planned[:3, 3]
            c_imu = com_from_imu(
                c_sole,
                st.sole_in_torso[stance],
                m.imu_orientation,
                planned,
                self.params.com_height,
            )
        com = com_world[:2].copy()
        com_imu = nan2 if c_imu is None else c_imu[:2]
        fb = self.feedback
        zmp = None
        if fb.zmp_source == "fsr":
            zmp = zmp_from_fsr(m.fsr, left_world, right_world, min_total_force=fb.min_fsr_force)
        elif fb.zmp_source == "accelerometer":
            orientation = m.imu_orientation
            if fb.accelerometer_frame == "kinematic":
                # the torso as the joints put it on the flat planned stance sole (4.1): a tilt
                # of the whole robot then stays in the specific force as g sin(tilt), the ZMP
                # shift c_z sin(tilt) of a robot that leans (the kinematic CoM does not
                # show it), to first order the fZMP of the IMU CoM (Fig. 4.2)
                orientation = (
                    np.full((3, 3), np.nan)
                    if st is None
                    else planned[:3, :3] @ st.sole_in_torso[stance][:3, :3].T
                )
            zmp = zmp_from_accelerometer(
                m.imu_acc,
                orientation,
                com_world,
                self.params.com_height,
                self.params.gravity,
            )
        return com, (nan2 if zmp is None else zmp), com_imu

    def step_sample(
        self,
        zmp_ref: np.ndarray,
        feet: SampleFeet,
        measurement: Measurement | None,
        timeline: FootTimeline | None = None,
    ) -> ControllerOutput:
        """One cycle with the planned feet of its sample (:meth:`feet`); the model starts at
        rest between the feet at the first cycle after construction or :meth:`reset`.
        (``timeline``: the controller interface's; preview control needs only the window.)"""
        if not self.started:
            self.reset(0.5 * (feet.left[:2, 3] + feet.right[:2, 3]), zmp_ref[0])
        return self.step(zmp_ref, measurement, feet.stance, feet.left, feet.right)

    def step(
        self,
        zmp_ref: np.ndarray,
        measurement: Measurement | None,
        stance: str,
        left_world: np.ndarray,
        right_world: np.ndarray,
    ) -> ControllerOutput:
        """Measure, ``e_k = L(ŷ_k − C_m x̂_{k−d})`` (4.5), ``x̂_{k+1}`` (3.38/4.6).

        ``d`` = ``measurement_delay``: the joints reach a target about one tick after it is
        sent, so the sensors of tick k show the model state of tick k − d; comparing them with
        ``x̂_k`` would read the tracking lag as a disturbance (with d = 0 the observer keeps
        "correcting" the lag, and step modification walks against the commanded motion).
        ``ValueError`` (state unchanged) for a bad reference window.
        """
        x = self.controller.state
        fb = self.feedback
        # dead-time compensation: compare the measurement with the model state it shows
        self._history.append(x)
        d = fb.measurement_delay
        while len(self._history) > d + 1:
            self._history.popleft()
        x_meas = self._history[0]
        error = None
        if measurement is None:
            com = zmp = com_imu = np.full(2, np.nan)
        else:
            com, zmp, com_imu = self.measure(measurement, stance, left_world, right_world)
            if fb.observer_on:
                if fb.com_source == "imu":
                    y_com = com_imu
                elif fb.com_source == "joints":
                    y_com = com
                else:
                    y_com = np.full(2, np.nan)
                # an unavailable measurement gives no correction: use the model's own value
                # (per value, on floats: two numpy calls each cost more)
                (m0x, m0y), _, (m2x, m2y) = x_meas.tolist()
                cx, cy = y_com.tolist()
                zx, zy = zmp.tolist()
                isf = math.isfinite
                y_com = np.array([cx if isf(cx) else m0x, cy if isf(cy) else m0y])
                y_zmp = np.array([zx if isf(zx) else m2x, zy if isf(zy) else m2y])
                error = self.observer.error(x_meas, y_com, y_zmp)
                if fb.observer_gain_scale != 1.0:
                    error = fb.observer_gain_scale * error
        if error is None:  # observer off or nothing measured: e_k = 0
            error = np.zeros((3, 2))
        state_next = self.controller.step(zmp_ref, error)
        out = ControllerOutput(
            self.k, state_next, error, com, zmp, com_imu, integral=self.controller.integral
        )
        self.k += 1
        return out


# -- swing leg (5.4), step modification (Fig. 5.5), orientation (5.5) -----------------------------

_NO_OFFSET = (0.0, 0.0)  # s_i of a footstep not modified yet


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
    #: a catching step (:mod:`walk_control.core.catch_step`), applied after ``modification``
    retime: Retime | None = None

    def targets(self, com_xy: np.ndarray) -> FootTargets:
        """The foot targets with the CoM of ``x̂_{k+1}`` at ``c_z`` (``/walk/foot_targets``)."""
        return FootTargets.from_poses(
            self.left, self.right, (float(com_xy[0]), float(com_xy[1]), self.com_height)
        )


class SwingLegStage:
    """Swing trajectories (5.4), step modification (Fig. 5.5), orientation controller (5.5).

    State: the swing trajectories in flight (keyed by foot and touchdown sample), the
    accumulated modification ``s_i`` of each future footstep it modified, and the orientation
    controller's stored tilt, the tipping observer's deviation estimate. ``gain_table``:
    ``G_e`` (N, 3), rows ``t0 = 2 .. N+1`` (``preview_control.design(params).G_e``); ``None``
    or ``params.modification.enabled`` false turns step modification off. ``e_T`` of Fig. 5.5
    is the :class:`~walk_control.core.tipping.TippingObserver`'s (IMU CoM against the model,
    ``params.tipping.enabled``) or the observer error ``e_k`` handed to :meth:`step`.
    """

    def __init__(self, params: WalkParams | None = None, gain_table: np.ndarray | None = None):
        self.params = p = params or WalkParams()
        self.dt = p.pattern.dt
        self.shape = SwingShape(p.swing)
        self.modifier = StepModifier(p.modification, dt=self.dt)
        self.orientation = OrientationController(p.orientation, com_height=p.com_height)
        self.tipping = TippingObserver(
            p.tipping, p.measurement_delay, self.dt, p.com_height, p.gravity
        )
        self.sole_height = SoleHeightEstimator(p.sole_height)
        self.sole_pitch = SolePitchEstimator(p.sole_pitch)
        self.gain_table = None if gain_table is None else np.array(gain_table, dtype=float)
        if self.gain_table is not None:
            self.gain_table.setflags(write=False)  # constant: its finiteness checked once
        self._swings: dict[tuple[Side, int], tuple[SwingTrajectory, float]] = {}
        self._accumulated: dict[tuple[Side, int], np.ndarray] = {}
        self._catching: set[tuple[Side, int]] = set()  # (foot, touchdown) of catching steps
        self._last_catch_k: int | None = None  # tick of the last catching step's trigger
        self._last_rejection_k: int | None = None  # last modification or catching step
        # last step's details (for the nodes and tests)
        self.support_side: Side = Side.LEFT
        self.swing_phase: float | None = None
        self.left_planned = np.zeros(6)
        self.right_planned = np.zeros(6)
        self.modifications = 0
        self.retimes = 0

    @property
    def step_modification(self) -> bool:
        return self.gain_table is not None and self.modifier.params.enabled

    def _swing_pose(self, sw: Swing, kk: int) -> np.ndarray:
        """Create at first sight, re-target when the touchdown moved."""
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
        """Fig. 5.5 candidates at ``k``: footsteps not landed, step 0 first, the first
        ``limit`` if given. ``footstep_index`` is the touchdown sample."""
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

    def feet(
        self,
        k: int,
        timeline: FootTimeline,
        torso_tilt: tuple[float, float] | None,
        imu_roll: float | None = None,
        imu_pitch: float | None = None,
    ) -> tuple[np.ndarray, np.ndarray, float]:
        """Feet (world 6-D) and CoM height ``c_z`` for sample ``k+1``; ``imu_roll`` [rad]
        (the torso roll at ``k``) feeds the sole-height estimate (:mod:`.sole_height`),
        ``imu_pitch`` (the torso pitch at ``k``) the ground-pitch estimate
        (:mod:`.sole_pitch`)."""
        kk = k + 1
        left, right, sw = timeline.feet(kk)
        since = None if self._last_rejection_k is None else (k - self._last_rejection_k) * self.dt
        self.sole_height.update(imu_roll, left, right, since)
        self.sole_pitch.update(imu_pitch)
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
            if sw is not None and (sw.side, sw.touchdown.k) in self._catching:
                w = 0.0  # the catching foot lands early and unlevelled (catch_step)
            st, ot = OrientationController.apply(ori, stance, other, swing_weight=w)
            left, right = (st, ot) if support is Side.LEFT else (ot, st)
        if self.sole_pitch.pitch != 0.0:
            stance, other = (left, right) if support is Side.LEFT else (right, left)
            air = None if sw is None else s * (sw.touchdown.k - sw.liftoff.k) * self.dt
            ts, to = self.sole_pitch.tilts(self.orientation.swing_weight(air))
            st, ot = compensate_pair(stance, other, ts, to)
            left, right = (st, ot) if support is Side.LEFT else (ot, st)
        left, right = self.sole_height.apply(left, right)
        for key in [key for key in self._swings if key[1] <= kk]:
            del self._swings[key]
        for key in [key for key in self._accumulated if key[1] <= k]:
            del self._accumulated[key]
        self._catching = {key for key in self._catching if key[1] >= kk}
        self.support_side, self.swing_phase = support, s
        return left, right, float(ori.com_height)

    def step(
        self,
        k: int,
        timeline: FootTimeline,
        controller_error: np.ndarray | None,
        torso_tilt: tuple[float, float] | None,
        footstep: tuple[Side, int, tuple[float, float]] | None = None,
        controller_adapts: bool = False,
        imu_com: np.ndarray | None = None,
        model_com: np.ndarray | None = None,
        imu_roll: float | None = None,
        imu_pitch: float | None = None,
    ) -> SwingLegOutput:
        """Feet and CoM height for sample ``k+1``, then the modification: decided by Fig. 5.5
        from ``e_T`` (``None`` ``controller_error``: no decision this tick), or — for a
        controller with footstep variables (``controller_adapts``, the MPC) — its ``footstep``
        forwarded; the catching step (:meth:`catch`, with ``tipping.enabled``; for the MPC
        only with ``catch_step.for_mpc``); none of them with ``step_modification.enabled``
        false. ``e_T`` is the tipping
        observer's increment from ``imu_com`` (Fig. 4.2, at ``k``) and ``model_com`` (the CoM
        of ``x̂_{k+1}``) when ``params.tipping.enabled``, else ``controller_error`` (``e_k``,
        4.5). Both CoMs are fed every tick they come. ``imu_roll``: the torso roll at ``k``
        for the sole-height estimate, ``imu_pitch`` the torso pitch for the ground-pitch
        estimate (``None``: none)."""
        left, right, com_height = self.feet(k, timeline, torso_tilt, imu_roll, imu_pitch)
        e_T = None if controller_error is None else np.asarray(controller_error, dtype=float)
        if model_com is not None:
            e_tip = self.tipping.update(imu_com, model_com, self._fast_step(k, timeline))
            if self.tipping.params.enabled and e_T is not None:
                e_T = e_tip
        elif self.tipping.params.enabled:
            e_T = None  # no model CoM: no deviation, no decision
        mod = None
        retime = None
        if controller_adapts:
            # the controller's footsteps are the modification: off with it (the MPC's arm
            # "without footstep adaptation"; the graph forwarded them anyway while the loop
            # dropped them, docs/experiments.md)
            if footstep is not None and self.modifier.params.enabled:
                mod = self.forward(k, timeline, footstep)
            p = self.params
            if self.modifier.params.enabled and p.tipping.enabled and p.catch.for_mpc:
                retime = self.catch(k, timeline)  # its footstep variables move, not time
        elif self.step_modification and e_T is not None:
            mod = self.decide(k, timeline, e_T)
            if self.params.tipping.enabled:
                retime = self.catch(k, timeline)
        if mod is not None or retime is not None:
            self._last_rejection_k = k  # the sole-height estimate holds (sole_height.hold_time)
        return SwingLegOutput(left, right, com_height, mod, retime)

    def catch(self, k: int, timeline: FootTimeline) -> Retime | None:
        """The catching step of tick ``k`` (:func:`~walk_control.core.catch_step.decide_catch`
        from the tipping observer's capture-point deviation); its footstep's ``s_i`` and its
        orientation rule move to the new touchdown."""
        r = decide_catch(
            self.params.catch,
            k,
            timeline,
            self.tipping.capture_point_error,
            self.dt,
            self._last_catch_k,
        )
        if r is None:
            return None
        self._last_catch_k = k
        old, new = (r.side, r.touchdown_k), (r.side, r.new_touchdown_k)
        if old in self._accumulated:
            self._accumulated[new] = self._accumulated.pop(old)
        if self.params.catch.orientation_yields:
            self._catching.add(new)
        self.retimes += 1
        return r

    def _fast_step(self, k: int, timeline: FootTimeline) -> float | None:
        """If the next footstep (in the air or about to lift off) is the fast gait's (its
        single support is one of ``tipping.fast_t_ss``, the tipping deadband's rule): the
        yaw of the foot it is placed from; else ``None``."""
        if not self.tipping.params.fast_t_ss:
            return None
        nxt = timeline.future_keyframes(k, 1)
        if not nxt:
            return None
        lo, td, stance = nxt[0]
        return float(stance.yaw) if self.tipping.fast((td.k - lo.k) * self.dt) else None

    def forward(
        self, k: int, timeline: FootTimeline, footstep: tuple[Side, int, tuple[float, float]]
    ) -> FootstepModification | None:
        """The controller's new target of a future footstep as a modification (``None`` if
        that footstep is not in the plan's future any more)."""
        side, k_td, xy = footstep
        for c in self.candidates(k, timeline):
            if c.side == int(side) and c.footstep_index == k_td:
                offset = (xy[0] - c.xy[0], xy[1] - c.xy[1])
                acc = (c.accumulated[0] + offset[0], c.accumulated[1] + offset[1])
                self._accumulated[(Side(c.side), k_td)] = np.asarray(acc)
                self.modifications += 1
                return FootstepModification(
                    Side(c.side), k_td, (float(xy[0]), float(xy[1])), offset, acc, c.step, c.t0
                )
        return None

    def decide(
        self, k: int, timeline: FootTimeline, error: np.ndarray
    ) -> FootstepModification | None:
        """Fig. 5.5 via :class:`StepModifier`; records ``s_i`` of the chosen footstep."""
        assert self.gain_table is not None
        cands = self.candidates(k, timeline, limit=self.modifier.params.i_max)  # all it tries
        m: Modification | None = self.modifier.decide(error, self.gain_table, cands)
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


# -- coordinates and IK (5.6) ---------------------------------------------------------------------

HIP_YAW_MODES = ("stance", "mean", "left", "right")
STANCE_Z_MARGIN = 1e-4  # [m] the stance sole is lower than the swing sole by more than this


def stance_from_targets(left_z: float, right_z: float, previous: str) -> str:
    """The lower sole is the stance sole; equal heights (double support) keep ``previous``."""
    if left_z < right_z - STANCE_Z_MARGIN:
        return "left"
    if right_z < left_z - STANCE_Z_MARGIN:
        return "right"
    return previous


@dataclass(frozen=True)
class IkOutput:
    """Joint targets; ``reachable`` ignores ``yaw_coupling`` (reported in ``yaw_coupling``).

    The shared HipYawPitch cannot give both feet their yaw (11 DoF); with ``hip_yaw_from`` =
    the stance side the stance leg is exact and the swing foot carries the residual, which is
    a soft warning, not an unreachable target. ``torso_world`` is the eq. 5.1 torso pose
    (4×4, world) the feet were transformed with (``None`` if the target was rejected).
    """

    angles: dict[str, float]  # every BODY_JOINT
    reachable: bool
    reasons: tuple[str, ...]
    yaw_coupling: bool = False
    torso_world: np.ndarray | None = None


class IkStage:
    """Eq. 5.1 into robot coordinates, leg IK with the shared HipYawPitch, arm swing (5.6)."""

    def __init__(
        self,
        kinematics: NaoKinematics | None = None,
        arms: ArmSwingParams | None = None,
        ik_params: LegIKParams | None = None,
    ) -> None:
        self.kin = kinematics or NaoKinematics()
        self.ik = LegIK(self.kin, ik_params)
        self.arms = arms or ArmSwingParams.from_file()
        self._last: dict[str, float] | None = None
        self.stance = "left"  # the last stance side used for the shared hip joint

    def reset(self) -> None:
        self.stance = "left"

    def hip_yaw_side(self, k: int, timeline: FootTimeline | None, targets: FootTargets) -> str:
        """Stance of sample ``k+1`` (the targets' sample) for the shared HipYawPitch: from the
        timeline (as the plan's), else the lower sole of the targets (kept in DS).
        ``ValueError`` if the timeline does not cover ``k+1``."""
        if timeline is not None:
            side = timeline.support_side(k + 1)
            self.stance = "left" if side is Side.LEFT else "right"
            return self.stance
        lz, rz = float(targets.left[2, 3]), float(targets.right[2, 3])
        self.stance = stance_from_targets(lz, rz, self.stance)
        return self.stance

    def step(
        self,
        com_target_world: np.ndarray,
        left_world: np.ndarray,
        right_world: np.ndarray,
        measured_q: Mapping[str, float],
        torso_rotation_world: np.ndarray | None = None,
        hip_yaw_from: str = "mean",
    ) -> IkOutput:
        """Joint targets for the CoM target (3,) and sole poses (6-D or 4×4, world).

        ``hip_yaw_from``: ``"mean"``, ``"left"`` or ``"right"`` (pass the stance side, see
        :class:`IkOutput`). Non-finite input (target or measured joints) → the previous
        solution again with reason ``bad_target: ...``; raises only before any solution.
        """
        try:
            TL = _as_matrix(left_world)
            TR = _as_matrix(right_world)
            c = np.asarray(com_target_world, float)
            c_b = self.kin.com_in_torso(measured_q)  # eq. 5.1: previous cycle's measured q
            torso, left_r, right_r = robot_frame(
                c, TL, TR, c_b, torso_rotation_world=torso_rotation_world
            )
        except ValueError as exc:
            if self._last is None:
                raise
            return IkOutput(dict(self._last), False, (f"bad_target: {exc}",))
        res = self.ik.solve(left_r, right_r, hip_yaw_from=hip_yaw_from)
        angles = dict.fromkeys(BODY_JOINTS, 0.0)
        angles.update(arm_swing(left_r, right_r, self.arms))
        for name in HEAD_JOINTS:
            angles[name] = 0.0
        angles.update(res.angles)
        self._last = angles
        hard = tuple(r for r in res.reasons if r != "yaw_coupling")
        return IkOutput(
            angles,
            not hard,
            tuple(res.reasons),
            yaw_coupling="yaw_coupling" in res.reasons,
            torso_world=torso,
        )

    def step_targets(
        self, targets: FootTargets, measured_q: Mapping[str, float], side: str
    ) -> IkOutput:
        """:meth:`step` for the foot targets of ``/walk/foot_targets``."""
        return self.step(
            targets.com, targets.left, targets.right, measured_q, targets.torso_rotation, side
        )


def _as_matrix(pose: np.ndarray) -> np.ndarray:
    arr = np.asarray(pose, dtype=float)
    if arr.shape == (4, 4):
        return arr
    if arr.shape == (6,):
        return pose_to_matrix(arr)
    raise ValueError(f"pose must be 6-D (x, y, z, roll, pitch, yaw) or 4x4, got {arr.shape}")
