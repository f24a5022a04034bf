"""One run of an experiment on the ROS-free loop (the fast path), and how its fall is classified.

A :class:`RunSpec` is plain data (node overrides, speed, duration, seed), so it goes to a
worker process or a Ray task as it is; :func:`run_trial` turns it into a result record (one
line of ``runs.jsonl``) and a short trace for the plots. Everything random comes from the
seed (the simulator's generator), so the same spec gives the same result.
"""

from __future__ import annotations

import hashlib
import json
import math
import time
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from walk_control.experiments.overrides import LoopConfig, Overrides, default_controller

#: tilt reversal [rad] below which a fall still counts as immediate: twice the peak-to-peak
#: torso sway of steady walking at 0.1 m/s (measured 1.0° roll and pitch)
REVERSAL_TOLERANCE = 0.035
#: moving average over this many ticks before looking for a reversal: a foot's touchdown
#: jolts the torso for a tick or two (measured 1.8° raw, 0.8° averaged over 50 ms)
SMOOTH_TICKS = 5
#: trace kept for the plots: this long before / after the push, else the last seconds
TRACE_BEFORE = 1.0
TRACE_AFTER = 4.0
TRACE_TAIL = 8.0
#: summed FSR force above which a foot counts as on the ground (the controller's 5 N)
CONTACT_FORCE = 5.0


@dataclass(frozen=True)
class RunSpec:
    """One run: the arm's and the run's own overrides merged, the command and the seed.

    ``varying`` names what differs between runs of one arm (for ``runs.jsonl``); ``tags``
    carry a search's bookkeeping (e.g. the direction of a push-grid bisection) and are not
    part of the run's identity (:meth:`key`)."""

    experiment: str
    arm: str
    index: int
    seed: int
    overrides: Overrides
    speed: tuple[float, float, float]
    duration: float
    event_time: float | None = None  # the push [s]: immediate-fall classification
    #: [s] measure the achieved velocity (ground truth) from here to the end (speed experiment)
    track_from: float | None = None
    varying: dict[str, Any] = field(default_factory=dict)
    tags: dict[str, Any] = field(default_factory=dict)

    @property
    def controller(self) -> str:
        """The controller the run uses (``zmp_controller.controller``: preview | mpc)."""
        chosen = self.overrides.get("zmp_controller", {}).get("controller")
        return str(chosen) if chosen is not None else default_controller()

    @property
    def arm_key(self) -> str:
        """``controller/arm``: the arm's key in an experiment (:attr:`Arm.key`)."""
        return f"{self.controller}/{self.arm}"

    def identity(self) -> dict[str, Any]:
        """The full parameter set of the run (with the config files' digest: the resume key);
        the controller kind always, also when it is the config's."""
        out = {
            "controller": self.controller,
            "overrides": {n: dict(sorted(p.items())) for n, p in sorted(self.overrides.items())},
            "speed": [float(v) for v in self.speed],
            "duration": float(self.duration),
            "seed": int(self.seed),
            "event_time": self.event_time,
        }
        if self.track_from is not None:  # absent otherwise: older runs keep their keys
            out["track_from"] = float(self.track_from)
        return out

    def key(self, config_digest: str) -> str:
        text = json.dumps({**self.identity(), "config": config_digest}, sort_keys=True)
        return hashlib.sha1(text.encode()).hexdigest()[:20]


def classify_fall(
    t: np.ndarray,
    roll: np.ndarray,
    pitch: np.ndarray,
    t_event: float | None,
    fall_time: float,
    tolerance: float = REVERSAL_TOLERANCE,
) -> tuple[bool | None, float]:
    """Immediate fall (6.5, footnote 2): the torso rotation about x or y that started with the
    disturbance ends on the ground without first changing direction.

    The tilt (roll, pitch) relative to the moment of the push, averaged over
    :data:`SMOOTH_TICKS`, is projected on the direction it has when the robot falls; the fall
    is immediate if that angle never fell back by more than ``tolerance`` [rad] below its
    running maximum. Returns (immediate, largest reversal [rad]); ``None`` when there is no
    push or the robot fell before it.
    """
    if not math.isfinite(fall_time) or t_event is None or fall_time < t_event:
        return None, math.nan
    sel = (t >= t_event - 1e-9) & (t <= fall_time + 1e-9)
    if sel.sum() < 2:
        return True, 0.0  # fell within a tick of the push
    v = np.column_stack([roll[sel], pitch[sel]])
    v = v - v[0]
    if len(v) > SMOOTH_TICKS:
        kernel = np.ones(SMOOTH_TICKS) / SMOOTH_TICKS
        v = np.column_stack([np.convolve(v[:, i], kernel, "valid") for i in range(2)])
    end = v[-1]
    norm = float(np.hypot(*end))
    if norm < 1e-9:
        return None, math.nan
    s = v @ (end / norm)
    reversal = float(np.max(np.maximum.accumulate(s) - s))
    return reversal <= tolerance, reversal


class _Recorder:
    """Per-tick ground truth and FSR readings the plots and the classification need."""

    def __init__(self) -> None:
        self.rows: list[tuple[float, ...]] = []

    def __call__(self, k: int, obs: Any) -> None:
        from walk_control.core.rotations import quaternion_roll_pitch

        tr = obs.truth
        rp = quaternion_roll_pitch(*tr.torso_orientation.tolist()) or (math.nan, math.nan)
        qx, qy, qz, qw = tr.torso_orientation.tolist()
        yaw = math.atan2(2 * (qw * qz + qx * qy), 1 - 2 * (qy * qy + qz * qz))
        c, s = math.cos(yaw), math.sin(yaw)
        f = obs.fsr_total
        sole = tr.sole_positions
        # measured CoP: the FSR CoP of each foot placed at its true sole position (turned by
        # the torso's yaw: the experiments walk straight), force-weighted
        cop = [math.nan, math.nan]
        total = float(f[0] + f[1])
        if total > CONTACT_FORCE:
            acc = np.zeros(2)
            for i in range(2):
                cx, cy = obs.fsr_cop[i]
                acc += f[i] * (sole[i, :2] + np.array([c * cx - s * cy, s * cx + c * cy]))
            cop = (acc / total).tolist()
        self.rows.append(
            (
                obs.time,
                float(sole[0, 0]),
                float(sole[1, 0]),
                float(f[0]),
                float(f[1]),
                cop[0],
                cop[1],
                rp[0],
                rp[1],
                float(tr.com[0]),
                float(tr.com[1]),
            )
        )

    COLUMNS = (
        "t",
        "left_x",
        "right_x",
        "left_force",
        "right_force",
        "cop_x",
        "cop_y",
        "roll",
        "pitch",
        "com_x",
        "com_y",
    )

    def arrays(self) -> dict[str, np.ndarray]:
        data = np.asarray(self.rows, dtype=float).reshape(-1, len(self.COLUMNS))
        return {name: data[:, i] for i, name in enumerate(self.COLUMNS)}


def _window(trace: dict[str, np.ndarray], spec: RunSpec, end: float) -> dict[str, np.ndarray]:
    t = trace["t"]
    if spec.event_time is not None:
        lo, hi = spec.event_time - TRACE_BEFORE, spec.event_time + TRACE_AFTER
    else:
        lo, hi = end - TRACE_TAIL, end
    sel = (t >= lo - 1e-9) & (t <= hi + 1e-9)
    return {k: v[sel] for k, v in trace.items()}


def run_trial(spec: RunSpec, cfg: LoopConfig, full_trace: bool = False) -> dict[str, Any]:
    """Run ``spec`` on the ROS-free loop; returns ``{"record": ..., "trace": ...}``.

    The trace covers the push (or the last seconds), every tick with ``full_trace``. An
    exception inside the run becomes a record with ``error`` set (and ``fell`` None): a
    batch never dies of one bad run."""
    from walk_control.walk_loop import run_walk

    tic = time.perf_counter()
    base: dict[str, Any] = {
        "experiment": spec.experiment,
        "arm": spec.arm,
        "controller": cfg.controller_kind,
        "index": spec.index,
        "seed": spec.seed,
        **{k: v for k, v in spec.varying.items()},
    }
    rec = _Recorder()

    def profile(t: float) -> tuple[float, float, float]:
        return spec.speed  # through the pattern generator's command filter (command_limits)

    try:
        log = run_walk(
            profile,
            spec.duration,
            sim_params=cfg.sim,
            feedback=cfg.feedback,
            modification=cfg.modification,
            seed=spec.seed,
            on_tick=rec,
            stop_on_fall=True,
            planner_params=cfg.planner,
            use_imu_tilt=cfg.use_imu_tilt,
            command_limits=cfg.command,
            controller=cfg.controller_kind,
            controller_params=cfg.controller,
            mpc_params=cfg.mpc,
            ik_params=cfg.leg_ik,
            arm_params=cfg.arm_swing,
            step_in_place=cfg.step_in_place,
        )
    except Exception as exc:  # recorded, counted by the runner, never fatal for the batch
        return {
            "record": {
                **base,
                "fell": None,
                "error": f"{type(exc).__name__}: {exc}",
                "wall_s": time.perf_counter() - tic,
            },
            "trace": {},
        }
    trace = rec.arrays()
    fall_time = float(log.fall_time) if log.fell else math.nan
    immediate, reversal = classify_fall(
        trace["t"], trace["roll"], trace["pitch"], spec.event_time, fall_time
    )
    mods = np.asarray(log.modifications, dtype=float).reshape(-1, 4)
    norms = np.hypot(mods[:, 2], mods[:, 3]) if len(mods) else np.zeros(0)
    after = mods[:, 0] >= spec.event_time if spec.event_time is not None else None
    torso = np.asarray(log.torso_true)
    walked = len(log.t) * cfg.sim.dt
    record = {
        **base,
        "fell": bool(log.fell),
        "fall_time": None if not log.fell else round(fall_time, 4),
        "immediate": immediate,
        "tilt_reversal_deg": None if math.isnan(reversal) else round(math.degrees(reversal), 3),
        "n_modifications": len(mods),
        "max_modification_m": round(float(norms.max()), 5) if len(norms) else 0.0,
        "sum_modification_m": round(float(norms.sum()), 5),
        "n_modifications_after_push": None if after is None else int(after.sum()),
        "n_catching_steps": len(log.retimes),  # re-timed steps (core/catch_step.py)
        "max_tilt_deg": round(float(np.max(log.tilt)), 3) if log.tilt else None,
        "distance_m": round(float(np.hypot(*(torso[-1, :2] - torso[0, :2]))), 4)
        if len(torso)
        else 0.0,
        "walked_s": round(walked, 3),
        "unreachable_ticks": int(log.unreachable),
        "wall_s": round(time.perf_counter() - tic, 3),
        "error": None,
    }
    if spec.track_from is not None:
        record.update(_tracking(log, spec))
    window = trace if full_trace else _window(trace, spec, walked)
    window["modifications"] = mods
    return {"record": record, "trace": window}


def _tracking(log: Any, spec: RunSpec) -> dict[str, Any]:
    """Achieved robot-frame velocity over ``[track_from, end]`` from the ground truth: the
    least-squares slope of :func:`walk_control.tools.walk_report.achieved_velocities` (a fall
    leaves the window short or empty: ``achieved`` None)."""
    from walk_control.tools.walk_report import Segment, achieved_velocities

    assert spec.track_from is not None
    segs = [
        Segment("settle", spec.track_from, spec.speed),
        Segment("hold", spec.duration - spec.track_from, spec.speed),
    ]
    # no lag, ramp or step time: the window is exactly the hold segment
    hold = achieved_velocities(log.arrays(), segs, 0.0, (math.inf,) * 3)[1]
    ach = hold.get("achieved")
    t_end = float(log.t[-1]) if log.t else 0.0
    return {
        "achieved": None if ach is None else [round(v, 5) for v in ach],
        "tracked_s": round(max(0.0, t_end - spec.track_from), 3),
    }


def spec_to_json(spec: RunSpec) -> dict[str, Any]:
    return asdict(spec)
