"""What the viewer shows at one time ``t``, from a
:class:`~walk_control.viewer.recording.Recording`.

ROS-free and browser-free (the scene and the tests read the same :class:`WalkFrame`):

- the robot's bodies: the simulator's primitives posed by FK of ``/joint_states`` on the torso
  pose — ground truth (``/sim/ground_truth/odom``) if recorded, else the walk's estimate
  ``/odom`` (eq. 5.1), else the planned stance sole laid flat on its footstep;
- the footsteps: planned (the touchdowns still to come in ``/walk/footsteps`` at ``t``) and
  taken (every touchdown up to ``t`` as planned when it landed, and where the sole really was
  at that sample, by FK on the torso pose);
- the reference ZMP over the preview window (5.2), the model ZMP and CoM ``x̂_{k+1}`` (5.3),
  the measured ZMP and CoM (eq. 4.2, 4.1) and the true CoM;
- the support polygon: the convex hull of the soles in contact (FSR force above
  ``contact_force``; without FSRs the planned support phase);
- the step modifications of Fig. 5.5 (eq. 4.30): which footstep moved, from where to where;
- the fall (``/sim/fall``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from walk_control.core.foot_timeline import FootTimeline, KeyKind
from walk_control.core.gait import Side, SupportPhase
from walk_control.core.rotations import yaw_of
from walk_control.viewer.bodies import RobotBodies, footprint
from walk_control.viewer.recording import Recording

__all__ = [
    "Footstep",
    "Landed",
    "Modification",
    "WalkFrame",
    "WalkLog",
    "frame_at",
    "support_polygon",
]

_PHASE_NAMES = {
    SupportPhase.DOUBLE: "double support",
    SupportPhase.LEFT: "single support, left foot",
    SupportPhase.RIGHT: "single support, right foot",
}


@dataclass(frozen=True)
class Footstep:
    """A planned foot placement: side, touchdown sample, ground pose ``(x, y, yaw)``."""

    side: Side
    k: int
    x: float
    y: float
    yaw: float


@dataclass(frozen=True)
class Landed:
    """A touchdown that happened: as planned when it landed and, where the joints and a torso
    pose were recorded, the sole's real world pose ``(x, y, z, yaw)`` at that sample."""

    planned: Footstep
    actual: tuple[float, float, float, float] | None


@dataclass(frozen=True)
class Modification:
    """One step modification (Fig. 5.5): decided at ``stamp``, moves the ``side`` footstep of
    touchdown sample ``k_touchdown`` from ``old_xy`` (as planned before) to ``new_xy``."""

    stamp: int
    side: Side
    k_touchdown: int
    old_xy: tuple[float, float] | None
    new_xy: tuple[float, float]

    @property
    def shift(self) -> float:
        """Length of the move [m] (NaN if the old position is unknown)."""
        if self.old_xy is None:
            return math.nan
        return math.hypot(self.new_xy[0] - self.old_xy[0], self.new_xy[1] - self.old_xy[1])


class WalkLog:
    """The run's history that a single message does not hold: footsteps taken and step
    modifications. Updated incrementally from the recording (:meth:`update`); rebuilt when
    the recording restarts."""

    def __init__(self, recording: Recording, bodies: RobotBodies | None = None) -> None:
        self.recording = recording
        self.bodies = bodies
        self._reset()

    def _reset(self) -> None:
        self.generation = self.recording.generation
        self._fs_done = 0
        self._mod_done = 0
        self._body: bytes | None = None
        self._keys: list[Footstep] = []
        self.landed: dict[tuple[Side, int], Footstep] = {}
        self._actual: dict[tuple[Side, int], tuple[float, float, float, float] | None] = {}
        self.modifications: list[Modification] = []

    def update(self) -> None:
        rec = self.recording
        with rec.lock:
            if rec.generation != self.generation:
                self._reset()
            self._update_footsteps()
            self._update_modifications()

    def _update_footsteps(self) -> None:
        ch = self.recording["/walk/footsteps"]
        for i in range(self._fs_done, len(ch)):
            body = ch.raw[i][12:]  # everything after the header stamp
            if body != self._body:
                timeline = ch.value(i)
                if timeline is None:
                    continue  # rejected (counted by the channel)
                self._body = body
                self._keys = _foot_keys(timeline)
            s = round(ch.stamps[i] / _dt_ns(self.recording.dt))
            for key in self._keys:
                if key.k <= s:
                    self.landed.setdefault((key.side, key.k), key)
        self._fs_done = len(ch)

    def _update_modifications(self) -> None:
        ch = self.recording["/walk/step_modification"]
        steps = self.recording["/walk/footsteps"]
        for i in range(self._mod_done, len(ch)):
            mods = ch.value(i)
            if not mods:
                continue
            stamp = ch.stamps[i]
            timeline = steps.exact(stamp)
            for side, k_td, new_xy in mods:
                old = _planned_xy(timeline, side, k_td) if timeline is not None else None
                self.modifications.append(Modification(stamp, side, k_td, old, new_xy))
        self._mod_done = len(ch)

    def landed_until(self, k: int) -> list[Landed]:
        """Touchdowns at or before sample ``k``, with the real sole pose where known."""
        out = []
        for key, step in sorted(self.landed.items(), key=lambda kv: kv[0][1]):
            if step.k > k:
                continue
            if key not in self._actual:
                self._actual[key] = self._sole_at(step)
            out.append(Landed(step, self._actual[key]))
        return out

    def _sole_at(self, step: Footstep) -> tuple[float, float, float, float] | None:
        if self.bodies is None:
            return None
        rec = self.recording
        stamp = step.k * _dt_ns(rec.dt)
        q = rec["/joint_states"].exact(stamp)
        torso, _ = torso_pose(rec, stamp, max_age_ns=0)
        if q is None or torso is None:
            return None  # an actual pose on /odom would only repeat the plan (eq. 5.1)
        _, soles = self.bodies.poses(q, torso)
        T = soles[step.side]
        return (float(T[0, 3]), float(T[1, 3]), float(T[2, 3]), yaw_of(T))


def _dt_ns(dt: float) -> int:
    return round(dt * 1e9)


def _foot_keys(timeline: FootTimeline) -> list[Footstep]:
    """Every support and touchdown keyframe of the timeline (lift-offs repeat a pose)."""
    out = []
    for side in Side:
        for kf in timeline.keyframes(side):
            if kf.kind is not KeyKind.LIFTOFF:
                out.append(Footstep(side, kf.k, kf.x, kf.y, kf.yaw))
    return out


def _planned_xy(timeline: FootTimeline, side: Side, k: int) -> tuple[float, float] | None:
    for kf in timeline.keyframes(side):
        if kf.k == k and kf.kind is KeyKind.TOUCHDOWN:
            return (kf.x, kf.y)
    return None


@dataclass
class WalkFrame:
    """Everything drawn at one time (``None``: not recorded / not available at ``t``)."""

    stamp: int  # [ns]
    torso: np.ndarray | None = None  # 4×4 world
    torso_source: str | None = None  # "ground truth", "/odom", "planned stance sole"
    shapes: list[np.ndarray] | None = None  # world poses, RobotBodies.shapes order
    soles: dict[Side, np.ndarray] | None = None  # world sole poses (FK)
    planned: list[Footstep] = field(default_factory=list)  # touchdowns still to come
    support_keys: list[Footstep] = field(default_factory=list)  # planned ground feet now
    landed: list[Landed] = field(default_factory=list)
    phase: str | None = None
    zmp_ref: np.ndarray | None = None  # (N+1, 2)
    zmp_model: np.ndarray | None = None  # (2,)
    com_model: np.ndarray | None = None  # (2,)
    zmp_measured: np.ndarray | None = None
    com_measured: np.ndarray | None = None
    com_true: np.ndarray | None = None  # (3,)
    support: np.ndarray | None = None  # (M, 2) polygon, counter-clockwise
    support_feet: tuple[Side, ...] = ()
    support_source: str | None = None  # "FSR" or "plan"
    modifications: list[Modification] = field(default_factory=list)  # recent, ≤ t
    modification_count: int = 0  # all up to t
    fall_stamp: int | None = None  # [ns]
    fallen: bool = False

    @property
    def t(self) -> float:
        return self.stamp * 1e-9


def torso_pose(
    rec: Recording, stamp: int, max_age_ns: int
) -> tuple[np.ndarray | None, str | None]:
    """The torso pose at ``stamp``: ground truth, else ``/odom``; no older than the age."""
    for topic, source in (("/sim/ground_truth/odom", "ground truth"), ("/odom", "/odom")):
        s = rec[topic].latest(stamp)
        if s is not None and stamp - s.stamp <= max_age_ns:
            return s.value, source
    return None, None


def support_polygon(soles: dict[Side, np.ndarray], feet: tuple[Side, ...]) -> np.ndarray | None:
    """Convex hull (counter-clockwise, (M, 2)) of the sole outlines of ``feet`` projected on
    the ground; ``soles`` are 4×4 world poses of the sole frames."""
    from scipy.spatial import ConvexHull

    pts = []
    for side in feet:
        T = soles[side]
        corners = footprint(side)
        local = np.column_stack([corners, np.zeros(len(corners)), np.ones(len(corners))])
        pts.append((T @ local.T).T[:, :2])
    if not pts:
        return None
    allp = np.vstack(pts)
    hull = ConvexHull(allp)
    return allp[hull.vertices]


def _pose_matrix(x: float, y: float, yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0, x], [s, c, 0.0, y], [0.0, 0.0, 1.0, 0.0], [0, 0, 0, 1.0]])


def frame_at(
    rec: Recording,
    log: WalkLog,
    bodies: RobotBodies | None,
    stamp: int,
    *,
    max_age_s: float = 1.0,
    contact_force: float = 5.0,
    modification_memory_s: float = 2.0,
) -> WalkFrame:
    """The :class:`WalkFrame` at ``stamp`` [ns]: each topic's newest message at or before it,
    if not older than ``max_age_s`` (a topic that stopped is not shown as current)."""
    age = round(max_age_s * 1e9)
    dt_ns = _dt_ns(rec.dt)
    k = stamp // dt_ns
    f = WalkFrame(stamp=stamp)

    def latest(topic: str):
        s = rec[topic].latest(stamp)
        return None if s is None or stamp - s.stamp > age else s.value

    with rec.lock:
        log.update()
        timeline: FootTimeline | None = latest("/walk/footsteps")
        q = latest("/joint_states")
        f.torso, f.torso_source = torso_pose(rec, stamp, age)
        if timeline is not None:
            phase = timeline.phase(k)
            f.phase = _PHASE_NAMES[phase]
            f.planned = [
                Footstep(st.side, st.k_touchdown, *map(float, st.pose))
                for st in timeline.future_steps(k)
            ]
            f.support_keys = [
                Footstep(side, k, *map(float, timeline.ground_pose(side, k))) for side in Side
            ]
            if f.torso is None and q is not None and bodies is not None:
                side = timeline.support_side(k)
                x, y, yaw = timeline.ground_pose(side, k)
                f.torso = bodies.kin.torso_in_world_flat_sole(
                    _finite_angles(q),
                    "left" if side is Side.LEFT else "right",
                    _pose_matrix(x, y, yaw),
                )
                f.torso_source = "planned stance sole"
        if q is not None and f.torso is not None and bodies is not None:
            f.shapes, f.soles = bodies.poses(q, f.torso)
        f.landed = log.landed_until(k)
        ref = latest("/walk/zmp_reference")
        f.zmp_ref = ref
        cs = latest("/walk/controller_state")
        if cs is not None:
            f.zmp_model = np.array([cs["zmp_x"], cs["zmp_y"]])
            f.com_model = np.array([cs["com_x"], cs["com_y"]])
            f.zmp_measured = _xy(cs, "meas_zmp_x", "meas_zmp_y")
            f.com_measured = _xy(cs, "meas_com_x", "meas_com_y")
        f.com_true = latest("/sim/ground_truth/com")
        forces = {Side.LEFT: latest("/fsr/left"), Side.RIGHT: latest("/fsr/right")}
        if all(v is not None for v in forces.values()):
            f.support_feet = tuple(s for s in Side if forces[s] > contact_force)
            f.support_source = "FSR"
        elif timeline is not None:
            phase = timeline.phase(k)
            f.support_feet = (
                (Side.LEFT, Side.RIGHT)
                if phase is SupportPhase.DOUBLE
                else ((Side.LEFT,) if phase is SupportPhase.LEFT else (Side.RIGHT,))
            )
            f.support_source = "plan"
        soles = f.soles
        if soles is None and f.support_keys:
            soles = {st.side: _pose_matrix(st.x, st.y, st.yaw) for st in f.support_keys}
        if soles is not None and f.support_feet:
            f.support = support_polygon(soles, f.support_feet)
        memory = round(modification_memory_s * 1e9)
        mods = [m for m in log.modifications if m.stamp <= stamp]
        f.modification_count = len(mods)
        f.modifications = [m for m in mods if stamp - m.stamp <= memory]
        fall = (
            rec["/sim/fall"].latest(rec["/sim/fall"].stamps[-1]) if len(rec["/sim/fall"]) else None
        )
        if fall is not None:
            f.fall_stamp = int(fall.value)
            f.fallen = stamp >= f.fall_stamp
    return f


def _finite_angles(q: np.ndarray) -> dict[str, float]:
    from walk_control.core.robot_model import BODY_JOINTS

    return {n: float(v) for n, v in zip(BODY_JOINTS, q, strict=True) if math.isfinite(v)}


def _xy(values: dict[str, float], kx: str, ky: str) -> np.ndarray | None:
    x, y = values.get(kx, math.nan), values.get(ky, math.nan)
    return np.array([x, y]) if math.isfinite(x) and math.isfinite(y) else None
