"""The MPC as a controller stage: in place of the ZMP/IP controller
(:class:`~walk_control.core.stages.ControllerStage`) plus the step modification of Fig. 5.5
(5.3/5.4), one call per 10 ms cycle — selected by ``controller: mpc``.

It has the controller stage's interface (:meth:`feet`, :meth:`step_sample` → a
:class:`~walk_control.core.stages.ControllerOutput` whose state rows are ``(c, ċ, p)``), so the
``zmp_controller`` node and the ROS-free loop run either controller the same way. In: the
pattern generator's reference ZMP window ``(≥ N+1, 2)`` for samples ``k ..`` (5.2; it defines
``X_ref``/``Ẋ_ref``, see :func:`~walk_control.core.mpc.com_reference_filter`), the plan's
:class:`~walk_control.core.foot_timeline.FootTimeline` (footsteps, support phases, timing —
the ``/walk/footsteps`` contents) and the sensor readings of tick ``k`` with the planned feet.
Out: ``x̂_{k+1}`` (its CoM is the IK's target, as with the ZMP/IP controller), the observer
error and measurements, and ``footstep``: the new world target of the *next* footstep
(``None``: no change) — the MPC's footstep variables are the step modification. The swing leg
forwards it to the pattern generator like a Fig. 5.5 decision (that footstep and all later
ones move), so that the plan, the swing leg's target and the next reference window contain
it; the stage remembers the accumulated modification of every footstep, whose ``d^F`` box
(3.28/3.29) is centred on its position without it, and forgets a change the plan did not take
(seen in the next timeline).

Only the next footstep is written back (receding horizon: the later ones are decided again
every cycle). Changes below ``min_modification`` are not applied, so the plan is not
re-targeted by sub-millimetre noise; the feet only move when a ZMP constraint is active,
because the references ``X_ref``, ``Ẋ_ref`` follow the plan's own reference ZMP.

State feedback (Sec. 3.1 says nothing about it; 4.2: "the observer could be used for both
controllers ... analogous for MPC"): the observer 4.5 on the MPC's state ``(c, ċ, c̈)`` with
``C_m = [[1, 0, 0], [1, 0, −c_z/g]]`` (measured CoM and ZMP), ``L`` by the same LQ design.
Which sensors, the gain scale and the dead-time compensation (``measurement_delay``) are the
ZMP/IP controller's :class:`~walk_control.core.stages.FeedbackParams`; the sensor
estimates (4.1, 4.2, Fig. 4.2) are ``ControllerStage.measure`` (one home).

What a push does to the real CoM reaches ``x̂`` only through that observer, i.e. scaled by the
gain scale (0.1) and partly with the wrong sign (ZMP pinned on a heel, docs/chapter6.md §5).
The preview arm's step modification therefore reacts to the deviation of the IMU CoM from
the model (:class:`~walk_control.core.tipping.TippingObserver`); the MPC gets the same
estimate (one home, its own instance, ``mpc.deviation_*``): the QP is posed from
``x̂_k + G (c_δ, ċ_δ, 0)`` (``G``: ``deviation_gain`` along and across the stance foot) —
footsteps and jerk planned for the state the IMU shows — while the model is integrated
without it (absorbing it into ``x̂`` moves the joint command by it too, §5.1). The
estimate is the one after cycle ``k−1`` (it needs the model CoM the previous cycle handed
on).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, replace

import numpy as np

from walk_control.core.foot_timeline import FootTimeline
from walk_control.core.gait import Side
from walk_control.core.kinematics import NaoKinematics
from walk_control.core.mpc import (
    MpcController,
    MpcParams,
    MpcStep,
    SupportSchedule,
    com_reference_filter,
    load_mpc_params,
    observer_gain,
    observer_output_matrix,
    support_schedule,
)
from walk_control.core.mpc_qp import QpSolver
from walk_control.core.preview_control import ControllerParams
from walk_control.core.stages import (
    ControllerOutput,
    ControllerStage,
    FeedbackParams,
    FootTargets,
    Measurement,
    SampleFeet,
    load_feedback_params,
)
from walk_control.core.tipping import TippingObserver, TippingParams
from walk_control.core.zmp_reference import ZmpParams

__all__ = ["AdaptedFootstep", "FootModification", "MpcStage", "MpcStageOutput"]


@dataclass(frozen=True)
class AdaptedFootstep:
    """A footstep of the QP: identity ``(side, touchdown sample)``, planned and adapted (2,)."""

    side: int
    k_touchdown: int
    planned: np.ndarray
    adapted: np.ndarray


@dataclass(frozen=True)
class FootModification:
    """Move the footstep landing at ``k_touchdown`` (``side``) and all later ones by ``offset``."""

    side: int
    k_touchdown: int
    offset: np.ndarray  # (2,) world [m]


@dataclass(frozen=True)
class MpcStageOutput:
    """One cycle: ``x̂_{k+1}`` (rows c, ċ, c̈), what was measured, the feet, the QP's status."""

    k: int
    state_next: np.ndarray  # (3, 2)
    zmp_next: np.ndarray  # (2,)
    error: np.ndarray  # (3, 2) e_k
    measured_com: np.ndarray  # (2,) NaN if not measured
    measured_zmp: np.ndarray
    com_imu: np.ndarray
    footsteps: tuple[AdaptedFootstep, ...]  # feet 1 .. M-1 of the QP (future footsteps)
    modification: FootModification | None
    step: MpcStep


class MpcStage:
    """MPC + observer for the walk (module docstring)."""

    def __init__(
        self,
        params: MpcParams | None = None,
        feedback: FeedbackParams | None = None,
        support: ZmpParams | None = None,
        kinematics: NaoKinematics | None = None,
        solver: QpSolver | None = None,
    ) -> None:
        self.params = p = params or load_mpc_params()
        self.controller = MpcController(p, support=support, solver=solver)
        self.L = observer_gain(p)
        self.C_m = observer_output_matrix(p)
        self.K_X, self.K_V = com_reference_filter(p)
        # sensor estimates of 4.1/4.2 and the planned feet: the ZMP/IP stage's (its own
        # controller is not used)
        self._sensors = ControllerStage(
            ControllerParams(dt=p.dt, com_height=p.com_height, gravity=p.gravity),
            feedback or load_feedback_params(),
            kinematics,
        )
        self.kin = self._sensors.kin
        self.tipping = TippingObserver(
            TippingParams(pole=p.deviation_pole, deadband=p.deviation_deadband, one_sided=False),
            self._sensors.feedback.measurement_delay,
            p.dt,
            p.com_height,
            p.gravity,
        )
        self.started = False
        self._pending: tuple[FootModification, np.ndarray] | None = None  # (mod, expected xy)
        self._dl = round(p.swing_deadline / p.dt)
        self.k = 0
        self._mods: dict[tuple[int, int], np.ndarray] = {}
        self._future: list[tuple[int, int]] = []  # (side, touchdown) the last QP planned with
        self._ext = np.zeros((p.horizon_samples + 2 * p.reference_tail, 2))
        self._n_past = 0  # valid past references at the start of _ext
        self._history: deque[np.ndarray] = deque()
        self.modifications_applied = 0

    @property
    def feedback(self) -> FeedbackParams:
        return self._sensors.feedback

    @feedback.setter
    def feedback(self, value: FeedbackParams) -> None:
        self._sensors.feedback = value
        self.tipping.delay = value.measurement_delay

    def reset(self, com_xy: np.ndarray | None = None) -> None:
        """Start the model at rest at ``com_xy``; without it: forget the walk (the next
        :meth:`step_sample` starts between the feet)."""
        self.k = 0
        self._mods.clear()
        self._future = []
        self._n_past = 0
        self._history.clear()
        self._pending = None
        self.started = com_xy is not None
        self.tipping.reset(com_xy)
        if com_xy is not None:
            self.controller.reset(com_xy)

    def feet(
        self, k: int, timeline: FootTimeline, previous_targets: FootTargets | None
    ) -> tuple[SampleFeet, bool]:
        """The planned feet of sample ``k`` (:meth:`ControllerStage.feet`)."""
        return self._sensors.feet(k, timeline, previous_targets)

    def step_sample(
        self,
        zmp_ref: np.ndarray,
        feet: SampleFeet,
        measurement: Measurement | None,
        timeline: FootTimeline | None = None,
    ) -> ControllerOutput:
        """One cycle with the planned feet of its sample, as :meth:`ControllerStage.step_sample`;
        the model starts at rest between the feet at the first cycle after a reset."""
        if timeline is None:
            raise ValueError("the MPC needs the foot timeline (its support schedule)")
        if not self.started:
            self.reset(0.5 * (feet.left[:2, 3] + feet.right[:2, 3]))
        self._follow_retiming(timeline)
        self._reconcile(timeline)
        out = self.step(zmp_ref, timeline, measurement, feet.stance, feet.left, feet.right)
        footstep = None
        if out.modification is not None:
            mod = out.modification
            planned = next(f.planned for f in out.footsteps if f.k_touchdown == mod.k_touchdown)
            xy = planned + mod.offset  # the plan's position (with earlier changes) moved by it
            footstep = (Side(mod.side), mod.k_touchdown, (float(xy[0]), float(xy[1])))
            self._pending = (mod, xy)
        x = out.state_next
        state = np.array([x[0], x[1], out.zmp_next])  # rows c, ċ, p as the ZMP/IP controller's
        return ControllerOutput(
            out.k,
            state,
            out.error,
            out.measured_com,
            out.measured_zmp,
            out.com_imu,
            footstep=footstep,
            adapts_footsteps=True,
        )

    def _follow_retiming(self, timeline: FootTimeline) -> None:
        """A catching step (:mod:`~walk_control.core.catch_step`) re-timed a footstep since
        the last cycle: it and every later footstep land at other samples. Their accumulated
        modifications (the ``d^F`` boxes' centres) and the pending change follow them; the
        footsteps are matched in order (a re-timing changes no footstep and no order)."""
        k1 = self.k + 1
        before = [f for f in self._future if f[1] > k1]  # the ones not landed at k+1
        now = [(int(td.side), td.k) for _lo, td, _st in timeline.future_keyframes(k1)]
        moved: dict[tuple[int, int], tuple[int, int]] = {}
        for old, new in zip(before, now, strict=False):
            if old[0] != new[0]:
                break
            if old != new:
                moved[old] = new
        if not moved:
            return
        self._mods = {moved.get(key, key): v for key, v in self._mods.items()}
        if self._pending is not None:
            mod, xy = self._pending
            key = (mod.side, mod.k_touchdown)
            if key in moved:
                self._pending = (replace(mod, k_touchdown=moved[key][1]), xy)

    def _reconcile(self, timeline: FootTimeline) -> None:
        """The footstep change of the last cycle is in the plan, or forgotten."""
        if self._pending is None:
            return
        mod, xy = self._pending
        self._pending = None
        for kf in timeline.keyframes(Side(mod.side)):
            if kf.k == mod.k_touchdown:
                if abs(kf.x - xy[0]) <= 1e-9 and abs(kf.y - xy[1]) <= 1e-9:
                    return
                break
        self.not_applied(mod)

    def not_applied(self, mod: FootModification) -> None:
        """The caller could not apply ``mod`` to the plan: forget it (its ``d^F`` box stays
        centred on the plan as it is)."""
        key = (mod.side, mod.k_touchdown)
        if key in self._mods:
            self._mods[key] = self._mods[key] - mod.offset
        self.modifications_applied -= 1

    @property
    def diagnostics(self) -> dict:
        return {**self.controller.diagnostics, "modifications": self.modifications_applied}

    # -- references -------------------------------------------------------------------------
    def com_references(self, zmp_ref: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``X_ref``, ``Ẋ_ref`` (N, 2) of samples ``k+1 .. k+N`` from the window ``zmp_ref``
        (rows = samples ``k ..``) and the references of the past samples (kept here)."""
        p = self.params
        N, T = p.horizon_samples, p.reference_tail
        w = np.asarray(zmp_ref, dtype=float)
        if w.ndim != 2 or w.shape[1] != 2 or w.shape[0] < 1 or not np.all(np.isfinite(w)):
            raise ValueError(f"zmp_ref must be a finite (K, 2) window, got shape {w.shape}")
        ext = self._ext  # samples k+1-T .. k+N+T; rows 0 .. T-2 hold the past references
        n_past = T - 1
        if self._n_past < n_past:  # fewer past samples than the tail: repeat the oldest
            first = w[0] if self._n_past == 0 else ext[n_past - self._n_past]
            ext[: n_past - self._n_past] = first
        if T >= 1:
            ext[T - 1] = w[0]
        fut = w[1 : N + T + 1]  # samples k+1 ..
        ext[T : T + len(fut)] = fut
        ext[T + len(fut) :] = w[-1]
        return self.K_X @ ext, self.K_V @ ext

    # -- the cycle --------------------------------------------------------------------------
    def observer_error(
        self,
        measurement: Measurement | None,
        stance: str,
        left_world: np.ndarray,
        right_world: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``e_k = scale · L (ŷ_k − C_m x̂_{k−d})`` (4.5) and the measured CoM, ZMP, IMU CoM."""
        fb = self.feedback
        x = self.controller.state
        self._history.append(x)
        while len(self._history) > fb.measurement_delay + 1:
            self._history.popleft()
        x_meas = self._history[0]
        nan2 = np.full(2, np.nan)
        if measurement is None:
            return np.zeros((3, 2)), nan2, nan2, nan2
        com, zmp, com_imu = self._sensors.measure(measurement, stance, left_world, right_world)
        if not fb.observer_on:
            return np.zeros((3, 2)), com, zmp, com_imu
        y_model = self.C_m @ x_meas  # (2, 2): rows CoM, ZMP
        if fb.com_source == "imu":
            y_com = com_imu
        elif fb.com_source == "joints":
            y_com = com
        else:
            y_com = nan2
        y_com = np.where(np.isfinite(y_com), y_com, y_model[0])
        y_zmp = np.where(np.isfinite(zmp), zmp, y_model[1])
        e = fb.observer_gain_scale * (self.L @ (np.array([y_com, y_zmp]) - y_model))
        return e, com, zmp, com_imu

    def state_offset(self, yaw: float = 0.0) -> np.ndarray | None:
        """``G (c_δ, ċ_δ, 0)`` of the tipping observer, ``G = R diag(deviation_gain) Rᵀ`` with
        ``R`` the stance foot's yaw (``None``: both gains 0)."""
        g = self.params.deviation_gain
        if not any(g):
            return None
        c, s = math.cos(yaw), math.sin(yaw)
        R = np.array([[c, -s], [s, c]])
        G = R @ np.diag(g) @ R.T
        dc, dv = self.tipping.deviation
        return np.array([G @ dc, G @ dv, np.zeros(2)])

    def foot_offset(self, sch: SupportSchedule) -> np.ndarray | None:
        """``gain · ξ_δ · exp(ω τ)`` (``mpc.capture_step_gain``): the tipping observer's
        capture-point deviation as it grows, with the ZMP where planned, until the next free
        footstep lands ``τ`` from now (``ξ̇ = ω (ξ − p)``) — the shift of the footstep
        reference that would put that foot under the deviated capture point (``None``: off,
        or no free footstep)."""
        p = self.params
        if not p.capture_step_gain > 0:
            return None
        j = next((j for j in range(1, sch.M) if sch.foot_free[j]), None)
        if j is None or sch.foot_id[j] is None:
            return None
        tau = max(sch.foot_id[j][1] - self.k, 0) * p.dt
        omega = math.sqrt(p.gravity / p.com_height)
        return p.capture_step_gain * math.exp(omega * tau) * self.tipping.capture_point_error

    def plan_step(
        self, zmp_ref: np.ndarray, timeline: FootTimeline, error: np.ndarray | None = None
    ) -> tuple[MpcStep, tuple[AdaptedFootstep, ...], FootModification | None]:
        """The controller part of :meth:`step` for a given observer error (no sensors)."""
        p = self.params
        c = self.controller
        X_ref, V_ref = self.com_references(zmp_ref)
        sch = support_schedule(
            timeline,
            self.k,
            p.horizon_samples,
            p.footsteps,
            swing_deadline_samples=self._dl,
            modifications=self._mods,
        )
        offset = self.state_offset(float(sch.foot_yaw[0]))
        res = c.step(sch, X_ref, V_ref, error, offset, self.foot_offset(sch))
        # the reference of sample k becomes the newest past one (rows shift by one)
        n_past = p.reference_tail - 1
        if n_past > 0:
            ext = self._ext
            ext[: n_past - 1] = ext[1:n_past]
            ext[n_past - 1] = zmp_ref[0]
            self._n_past = min(self._n_past + 1, n_past)
        feet: list[AdaptedFootstep] = []
        for j in range(1, sch.M):
            fid = sch.foot_id[j]
            if fid is None:
                continue
            feet.append(AdaptedFootstep(fid[0], fid[1], sch.foot_ref[j].copy(), res.feet[j]))
        mod = None
        if feet and sch.foot_free[1]:
            d = feet[0].adapted - feet[0].planned
            if math.hypot(*d) >= max(p.min_modification, 1e-12):
                key = (feet[0].side, feet[0].k_touchdown)
                self._mods[key] = self._mods.get(key, np.zeros(2)) + d
                mod = FootModification(key[0], key[1], d)
                self.modifications_applied += 1
        # forget footsteps that have landed
        for key in [key for key in self._mods if key[1] <= self.k]:
            del self._mods[key]
        self._future = [(int(f[0]), int(f[1])) for f in sch.foot_id[1:] if f is not None]
        self.k += 1
        return res, tuple(feet), mod

    def step(
        self,
        zmp_ref: np.ndarray,
        timeline: FootTimeline,
        measurement: Measurement | None,
        stance: str,
        left_world: np.ndarray,
        right_world: np.ndarray,
    ) -> MpcStageOutput:
        """One cycle: measure, ``e_k`` (4.5), QP, ``x̂_{k+1}``; see the module docstring.

        A malformed reference window raises ``ValueError`` before anything changes (the node
        counts it and re-publishes its last output).
        """
        k = self.k
        w = np.asarray(zmp_ref, dtype=float)
        if w.ndim != 2 or w.shape[1] != 2 or w.shape[0] < 1 or not np.all(np.isfinite(w)):
            raise ValueError(f"zmp_ref must be a finite (K, 2) window, got shape {w.shape}")
        e, com, zmp, com_imu = self.observer_error(measurement, stance, left_world, right_world)
        res, feet, mod = self.plan_step(zmp_ref, timeline, e)
        self.tipping.update(com_imu, res.state_next[0])
        return MpcStageOutput(
            k=k,
            state_next=res.state_next,
            zmp_next=res.zmp_next,
            error=e,
            measured_com=com,
            measured_zmp=zmp,
            com_imu=com_imu,
            footsteps=feet,
            modification=mod,
            step=res,
        )
