"""The Chapter 6 experiments: setups and arms as in the dissertation (6.3-6.5, SPEC.md §5).

Every arm is a set of parameter overrides (:mod:`walk_control.experiments.overrides`) on top
of the shipped config, so whatever the config says about the closed loop flows into every
arm; the arm only says what it switches (sensors, observer, step modification). Layers, later
winning: the experiment's setup (e.g. CoM from the IMU for the push), the user's ``--set``,
the arm's own overrides (they define the arm), the run's own values (push time, impulse,
obstacle position). Within one experiment every arm gets the same disturbance, speed and
sensors and the same seeds (paired runs).

What varies between the runs of one arm (the seed decides it):

- model-error: the start pose, uniform within ±5 mm in x and y and ±0.01 rad in yaw
  (``sim_bridge.init_offset_*``); the dissertation gives no source of its run-to-run
  scatter. A translation alone barely changes the outcome (measured: no-sensor falls at
  7.82-7.97 s for four seeds with ±2 mm), a 0.6° yaw does (4.2-6.5 s).
- obstacle: the step's edge position, uniform within ±2 cm ("random start positions make the
  foot meet the edge at different places"; moving the step is moving the start).
- push: the push time, spread evenly over one gait cycle around 6.5 s.
- push-grid: per direction the push times (evenly over one cycle) and, by bisection, the
  impulse.
- pendulum: the push time, uniform over one gait cycle (the pendulum hits the robot in a
  different phase each time); the impulse is searched so that about a third of the runs
  without modification fall.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from walk_control.experiments.overrides import (
    Overrides,
    build_loop_config,
    merge,
    validate,
)
from walk_control.experiments.search import (
    FallQuantileSearch,
    FixedRuns,
    ImpulseBisection,
    Task,
)
from walk_control.experiments.trial import RunSpec

NAMES = ("model-error", "obstacle", "push", "push-grid", "pendulum")

#: the dissertation's results (Tables 6.1, 6.2, Sec. 6.5) next to ours in the report
REFERENCE: dict[str, dict[str, Any]] = {
    "model-error": {
        "source": "Table 6.2 (simulation, left sole +1 cm, 10 runs per arm)",
        "without sensors": "10/10 fell: 6.98, 6.96, 7.16, 10.34, 8.26, 9.32, 8.36, 6.98, 8.34, "
        "6.98 s",
        "with sensors": "0/10 fell in 60 s",
    },
    "obstacle": {
        "source": "Table 6.1 (simulation, 1 cm step, 20 mm/s, accelerometer ZMP, 50 runs)",
        "without observer": "48/50 fell",
        "with observer": "10/50 fell",
    },
    "push": {
        "source": "Sec. 6.5 / Fig. 6.8 (simulation, 2 N·s backward at ≈ 6.5 s, 10 cm/s)",
        "without modification": "falls immediately",
        "with modification": "balanced by modifying the next five steps",
    },
    "push-grid": {"source": "not in the dissertation (our extension of 6.5)"},
    "pendulum": {
        "source": "Sec. 6.5 / Fig. 6.10 (real robot, 1.13 N·s, walking in place, 30 runs)",
        "without modification": "11/30 fell immediately",
        "with modification": "0/30 fell immediately, 5/30 fell later",
    },
}


@dataclass(frozen=True)
class Arm:
    """One arm: a name, a table label, its overrides; ``group`` (the gait of model-error)
    pairs arms for the tables; ``role``: "with" / "without" the feature under test;
    ``controller``: the zmp_controller's ``controller`` the arm runs (:func:`for_controllers`)."""

    name: str
    label: str
    overrides: Overrides
    role: str
    group: str = ""
    speed: tuple[float, float, float] = (0.0, 0.0, 0.0)
    controller: str = "preview"

    @property
    def key(self) -> str:
        """Unique within an experiment: ``controller/name``."""
        return f"{self.controller}/{self.name}"


#: the MPC's own name for the feature of the push arms: its footstep variables are the
#: modification (3.1), switched by the same ``swing_leg.step_modification.enabled``
MPC_LABELS = {
    "modification": "with footstep adaptation",
    "no-modification": "without footstep adaptation",
}


def for_controllers(arms: Sequence[Arm], controllers: Sequence[str]) -> list[Arm]:
    """Every arm once per controller (controller-major order), the controller set explicitly
    (``zmp_controller.controller``), so it is part of every run's parameters and resume key."""
    from walk_control.core.controllers import CONTROLLERS

    if not controllers:
        raise ValueError("at least one controller is needed")
    out = []
    for c in controllers:
        if c not in CONTROLLERS:
            raise ValueError(f"controller must be one of {CONTROLLERS}, got {c!r}")
        for a in arms:
            label = MPC_LABELS.get(a.name, a.label) if c == "mpc" else a.label
            ov = merge(a.overrides, {"zmp_controller": {"controller": c}})
            out.append(dataclasses.replace(a, label=label, overrides=ov, controller=c))
    return out


@dataclass(frozen=True)
class Options:
    """Command-line choices; ``None`` = the experiment's (dissertation's) default."""

    runs: int | None = None
    duration: float | None = None
    speed: float | None = None
    impulse: float | None = None
    push_direction: tuple[float, float, float] | None = None
    push_time: float | None = None
    push_point: tuple[float, float, float] | None = None
    after: float | None = None
    obstacle_kind: str | None = None
    obstacle_height: float | None = None
    obstacle_x: float | None = None
    obstacle_spread: float | None = None
    sole: str = "left"
    sole_extra: float | None = None
    gait: str = "both"
    directions: int | None = None
    max_impulse: float | None = None
    resolution: float | None = None
    #: speed: the directions to search (``None``: all, or forward with ``quick``)
    speed_directions: tuple[str, ...] | None = None
    seed: int = 0
    overrides: Overrides = field(default_factory=dict)
    quick: bool = False
    #: ``None``: the ``zmp_controller.controller`` of ``overrides`` if set, else preview
    controllers: tuple[str, ...] | None = None


@dataclass
class Experiment:
    """What the runner runs and the report describes."""

    name: str
    title: str
    kind: str  # table61 | table62 | grid | pendulum
    arms: list[Arm]
    tasks: list[Task]
    setup: dict[str, Any]
    reference: dict[str, Any]

    def arm(self, key: str) -> Arm:
        """The arm ``controller/name``."""
        return next(a for a in self.arms if a.key == key)

    @property
    def controllers(self) -> list[str]:
        return list(dict.fromkeys(a.controller for a in self.arms))


def _pick(value: Any, default: Any, quick: Any, is_quick: bool) -> Any:
    if value is not None:
        return value
    return quick if is_quick else default


def _gait_cycle(overrides: Overrides) -> float:
    """2 (T_ss + T_ds) of the configured gait [s] (5.1)."""
    p = build_loop_config(overrides).planner.pattern
    return 2.0 * (p.t_ss + p.t_ds)


def _push(time: float, impulse: float, direction: Sequence[float], point: Any) -> Overrides:
    push: dict[str, Any] = {
        "push.time": round(float(time), 4),
        "push.impulse": round(float(impulse), 6),
        "push.direction": [round(float(v), 9) for v in direction],
    }
    if point is not None:
        push["push.point"] = [float(v) for v in point]
    return {"sim_bridge": push}


def _spread(center: float, cycle: float, n: int) -> list[float]:
    """``n`` times evenly over one gait cycle centred at ``center``, on the 10 ms grid."""
    return [round(center - cycle / 2 + (i + 0.5) * cycle / n, 2) for i in range(n)]


def _direction_deg(direction: Sequence[float]) -> float:
    return round(math.degrees(math.atan2(direction[1], direction[0])) % 360.0, 3)


SENSORS_OFF = {"zmp_controller": {"zmp_source": "none", "com_source": "none"}}
#: 6.3: the ZMP from the accelerometer only, rotated by the joints' torso orientation on the
#: planned sole (4.1; a lean on a pitched foot stays in it), the CoM assumed to follow the model
OBSTACLE_SENSORS = {
    "zmp_source": "accelerometer",
    "com_source": "none",
    "accelerometer_frame": "kinematic",
}
#: 6.5: CoM from the IMU (the robot turns about a sole edge), ZMP from the FSRs, λ1/λ2
PUSH_SENSORS = {
    "zmp_controller": {"zmp_source": "fsr", "com_source": "imu"},
    "swing_leg": {"orientation.lambda1": 0.7, "orientation.lambda2": 0.1},
}
WITH_MODIFICATION = {"swing_leg": {"step_modification.enabled": True}}
WITHOUT_MODIFICATION = {"swing_leg": {"step_modification.enabled": False}}
IN_PLACE = {"pattern_generator": {"step_in_place": True}}
#: 6.4 compares the walk with and without sensor feedback. Both arms without the IMU's
#: orientation controller (5.5) and step modification (4.3): with them the thicker sole's lean
#: in every left single support is read as tipping and both make the walk fall earlier
#: (measured, docs/chapter6.md §6, §12). "With sensors": the observer as shipped (joint-angle
#: CoM and FSR ZMP, eq. 4.1-4.2, gain scale 0.1) and the soles' height difference estimated
#: from the IMU roll over the gait cycle (core/sole_height.py, docs/chapter6.md §20-21: the
#: observer alone, in any tried configuration, falls within 60 s; it even destabilises the
#: walk on level ground with the FSR-only gains that last longest with the model error).
MODEL_ERROR_SETUP = {"swing_leg": {"use_imu_tilt": False, "step_modification.enabled": False}}
MODEL_ERROR_SENSORS: dict[str, dict[str, object]] = {}  # the shipped config (sole height on)
MODEL_ERROR_NO_IMU = {"swing_leg": {"sole_height.enabled": False}}  # "ohne Sensoren": none


def model_error(o: Options) -> Experiment:
    """6.4: one sole thicker in the simulated robot only; with vs without sensor feedback,
    walking at 0.1 m/s and walking in place (Table 6.2)."""
    runs = _pick(o.runs, 10, 2, o.quick)
    duration = _pick(o.duration, 300.0, 8.0, o.quick)
    extra = _pick(o.sole_extra, 0.01, 0.01, o.quick)
    if o.sole not in ("left", "right"):
        raise ValueError(f"--sole must be left or right, got {o.sole!r}")
    v = _pick(o.speed, 0.1, 0.1, o.quick)
    setup = merge(
        {
            "sim_bridge": {
                f"{o.sole}_sole_extra": extra,
                "init_offset_xy": 0.005,
                "init_offset_yaw": 0.01,
            }
        },
        MODEL_ERROR_SETUP,
    )
    gaits = {
        "walk": ("walking", (v, 0.0, 0.0), {}),
        "in-place": ("in place", (0.0,) * 3, IN_PLACE),
    }
    chosen = list(gaits) if o.gait == "both" else [o.gait]
    if any(g not in gaits for g in chosen):
        raise ValueError(f"--gait must be walk, in-place or both, got {o.gait!r}")
    arms = []
    for g in chosen:
        label, speed, ov = gaits[g]
        arms.append(
            Arm(
                f"{g}-sensors",
                f"{label}, with sensors",
                merge(ov, MODEL_ERROR_SENSORS),
                "with",
                g,
                speed,
            )
        )
        arms.append(
            Arm(
                f"{g}-no-sensors",
                f"{label}, without sensors",
                merge(ov, SENSORS_OFF, MODEL_ERROR_NO_IMU),
                "without",
                g,
                speed,
            )
        )
    arms = for_controllers(arms, o.controllers or ("preview",))
    tasks = []
    for arm in arms:
        ov = validate(merge(setup, o.overrides, arm.overrides))
        specs = [
            RunSpec(
                "model-error",
                arm.name,
                i + 1,
                o.seed + i,
                ov,
                arm.speed,
                duration,
                varying={"seed": o.seed + i},
            )
            for i in range(runs)
        ]
        tasks.append(FixedRuns(arm.key, specs))
    return Experiment(
        "model-error",
        f"Model error (6.4): {o.sole} sole +{extra * 100:.1f} cm in the simulated robot only",
        "table62",
        arms,
        tasks,
        {
            "runs_per_arm": runs,
            "duration_s": duration,
            "speed_m_s": v,
            "model_error": {f"sim_bridge.{o.sole}_sole_extra": extra},
            "varies": "seed: start pose within ±5 mm (x, y) and ±0.01 rad (yaw)",
            "overrides": setup,
        },
        REFERENCE["model-error"],
    )


def obstacle(o: Options) -> Experiment:
    """6.3 (simulation): a 1 cm step at 20 mm/s, accelerometer ZMP, CoM assumed to follow the
    model, no step modification; observer on vs off (Table 6.1). Both arms estimate the
    ground's pitch under the feet (``sole_pitch``) with the orientation controller off."""
    runs = _pick(o.runs, 50, 2, o.quick)
    duration = _pick(o.duration, 18.0, 10.0, o.quick)
    v = _pick(o.speed, 0.02, 0.02, o.quick)
    kind = o.obstacle_kind or "step"
    height = _pick(o.obstacle_height, 0.01, 0.01, o.quick)
    # the toe (sole x range ends at +0.105 m) meets the edge after a few steps
    x0 = _pick(o.obstacle_x, 0.135, 0.12, o.quick)
    spread = _pick(o.obstacle_spread, 0.02, 0.01, o.quick)
    # both arms: the ground's pitch under the feet from the IMU (a foot on the edge stands
    # toe-up), the orientation controller off (its phase 2 turns the feet the other way;
    # 6.5 sets its λ for the push only); docs/chapter6.md §25
    setup = {
        "sim_bridge": {"obstacle.kind": kind, "obstacle.height": height},
        "swing_leg": {
            "step_modification.enabled": False,
            "use_imu_tilt": False,
            "sole_pitch.enabled": True,
        },
    }
    arms = [
        Arm(
            "observer",
            "with observer (accelerometer ZMP)",
            {"zmp_controller": OBSTACLE_SENSORS},
            "with",
            speed=(v, 0.0, 0.0),
        ),
        Arm("no-observer", "without observer", SENSORS_OFF, "without", speed=(v, 0.0, 0.0)),
    ]
    arms = for_controllers(arms, o.controllers or ("preview",))
    tasks = []
    for arm in arms:
        specs = []
        for i in range(runs):
            seed = o.seed + i
            x = round(float(x0 + np.random.default_rng(seed).uniform(-spread, spread)), 5)
            ov = validate(
                merge(setup, o.overrides, arm.overrides, {"sim_bridge": {"obstacle.x": x}})
            )
            specs.append(
                RunSpec(
                    "obstacle",
                    arm.name,
                    i + 1,
                    seed,
                    ov,
                    arm.speed,
                    duration,
                    varying={"seed": seed, "obstacle.x": x},
                )
            )
        tasks.append(FixedRuns(arm.key, specs))
    return Experiment(
        "obstacle",
        f"Obstacle (6.3): {height * 100:.1f} cm {kind}, {v * 1000:.0f} mm/s",
        "table61",
        arms,
        tasks,
        {
            "runs_per_arm": runs,
            "duration_s": duration,
            "speed_m_s": v,
            "obstacle": {"kind": kind, "height": height, "x": x0, "spread": spread},
            "varies": f"seed: edge position x = {x0} ± {spread} m (uniform)",
            "overrides": setup,
        },
        REFERENCE["obstacle"],
    )


def push(o: Options) -> Experiment:
    """6.5 (simulation, Fig. 6.8): 2 N·s backward at ≈ 6.5 s while walking 10 cm/s, IMU CoM,
    FSR ZMP; with vs without step modification, the push time spread over one gait cycle."""
    runs = _pick(o.runs, 20, 2, o.quick)
    v = _pick(o.speed, 0.1, 0.1, o.quick)
    impulse = _pick(o.impulse, 2.0, 2.0, o.quick)
    direction = o.push_direction or (-1.0, 0.0, 0.0)
    center = _pick(o.push_time, 6.5, 3.0, o.quick)
    after = _pick(o.after, 5.0, 1.5, o.quick)
    base = merge(PUSH_SENSORS, o.overrides)
    cycle = _gait_cycle(validate(base))
    times = _spread(center, cycle, runs)
    duration = o.duration if o.duration is not None else round(max(times) + after, 2)
    arms = [
        Arm("modification", "with step modification", WITH_MODIFICATION, "with", speed=(v, 0, 0)),
        Arm(
            "no-modification",
            "without step modification",
            WITHOUT_MODIFICATION,
            "without",
            speed=(v, 0, 0),
        ),
    ]
    arms = for_controllers(arms, o.controllers or ("preview",))
    tasks = []
    for arm in arms:
        specs = []
        for i, t in enumerate(times):
            ov = validate(merge(base, arm.overrides, _push(t, impulse, direction, o.push_point)))
            specs.append(
                RunSpec(
                    "push",
                    arm.name,
                    i + 1,
                    o.seed + i,
                    ov,
                    arm.speed,
                    duration,
                    event_time=t,
                    varying={"seed": o.seed + i, "push.time": t},
                )
            )
        tasks.append(FixedRuns(arm.key, specs))
    return Experiment(
        "push",
        f"Push (6.5): {impulse} N·s towards {_direction_deg(direction):.0f}° at ≈ {center} s, "
        f"{v * 100:.0f} cm/s",
        "table61",
        arms,
        tasks,
        {
            "runs_per_arm": runs,
            "duration_s": duration,
            "speed_m_s": v,
            "push": {
                "impulse": impulse,
                "direction": list(direction),
                "direction_deg": _direction_deg(direction),
                "point": list(o.push_point) if o.push_point else "config",
                "times": times,
                "gait_cycle_s": round(cycle, 4),
            },
            "varies": "push time, evenly over one gait cycle",
            "overrides": PUSH_SENSORS,
        },
        REFERENCE["push"],
    )


def push_grid(o: Options) -> Experiment:
    """The largest impulse survived in each of 8 horizontal directions, with and without step
    modification (bisection to 0.1 N·s; every push time over one gait cycle must survive)."""
    n_dir = _pick(o.directions, 8, 2, o.quick)
    n_t = _pick(o.runs, 8, 1, o.quick)
    v = _pick(o.speed, 0.1, 0.1, o.quick)
    center = _pick(o.push_time, 4.0, 2.5, o.quick)
    after = _pick(o.after, 3.0, 1.5, o.quick)
    hi = _pick(o.max_impulse, 3.2, 3.2, o.quick)
    res = _pick(o.resolution, 0.1, 0.8, o.quick)
    base = merge(PUSH_SENSORS, o.overrides)
    cycle = _gait_cycle(validate(base))
    times = _spread(center, cycle, n_t)
    duration = o.duration if o.duration is not None else round(max(times) + after, 2)
    angles = [round(360.0 * k / n_dir, 3) for k in range(n_dir)]
    arms = [
        Arm("modification", "with step modification", WITH_MODIFICATION, "with", speed=(v, 0, 0)),
        Arm(
            "no-modification",
            "without step modification",
            WITHOUT_MODIFICATION,
            "without",
            speed=(v, 0, 0),
        ),
    ]
    arms = for_controllers(arms, o.controllers or ("preview",))
    for arm in arms:  # fail early on a bad override
        validate(merge(base, arm.overrides, _push(times[0], hi, (1.0, 0.0, 0.0), o.push_point)))
    tasks: list[Task] = []
    for arm in arms:
        for ang in angles:
            d = (round(math.cos(math.radians(ang)), 9), round(math.sin(math.radians(ang)), 9), 0.0)

            def make(
                impulse: float, j: int, arm: Arm = arm, d: tuple = d, ang: float = ang
            ) -> RunSpec:
                t = times[j]
                return RunSpec(
                    "push-grid",
                    arm.name,
                    j + 1,
                    o.seed + j,
                    merge(base, arm.overrides, _push(t, impulse, d, o.push_point)),
                    arm.speed,
                    duration,
                    event_time=t,
                    varying={
                        "seed": o.seed + j,
                        "push.time": t,
                        "push.impulse": impulse,
                        "push.direction_deg": ang,
                    },
                    tags={"direction_deg": ang},
                )

            tasks.append(ImpulseBisection(f"{arm.key}/{ang:g}", make, n_t, hi, res))
    return Experiment(
        "push-grid",
        f"Push grid: largest impulse survived per direction ({n_dir} directions, "
        f"{n_t} push times per gait cycle, {v * 100:.0f} cm/s)",
        "grid",
        arms,
        tasks,
        {
            "directions_deg": angles,
            "push_times": times,
            "gait_cycle_s": round(cycle, 4),
            "max_impulse": hi,
            "resolution": res,
            "duration_s": duration,
            "speed_m_s": v,
            "varies": "direction; per bisection probe every push time",
            "overrides": PUSH_SENSORS,
        },
        REFERENCE["push-grid"],
    )


def pendulum(o: Options) -> Experiment:
    """6.5 (real robot, Figs. 6.9-6.10), simulated: walking in place, a backward push at a
    random phase; the impulse where about a third of the runs without modification fall,
    then both arms there (30 runs each)."""
    runs = _pick(o.runs, 30, 3, o.quick)
    t0 = _pick(o.push_time, 4.0, 2.5, o.quick)
    after = _pick(o.after, 5.0, 1.5, o.quick)
    res = _pick(o.resolution, 0.05, 0.4, o.quick)
    direction = o.push_direction or (-1.0, 0.0, 0.0)
    base = merge(PUSH_SENSORS, IN_PLACE, o.overrides)
    cycle = _gait_cycle(validate(base))
    arms = [
        Arm("modification", "with step modification", WITH_MODIFICATION, "with"),
        Arm("no-modification", "without step modification", WITHOUT_MODIFICATION, "without"),
    ]
    arms = for_controllers(arms, o.controllers or ("preview",))
    by_key = {a.key: a for a in arms}
    times = [
        round(t0 + float(np.random.default_rng(o.seed + i).uniform(0.0, cycle)), 2)
        for i in range(runs)
    ]
    duration = o.duration if o.duration is not None else round(max(times) + after, 2)
    for arm in arms:
        validate(merge(base, arm.overrides, _push(times[0], 1.0, direction, o.push_point)))

    def make(arm_key: str, impulse: float, i: int) -> RunSpec:
        arm = by_key[arm_key]
        return RunSpec(
            "pendulum",
            arm.name,
            i + 1,
            o.seed + i,
            merge(base, arm.overrides, _push(times[i], impulse, direction, o.push_point)),
            arm.speed,
            duration,
            event_time=times[i],
            varying={"seed": o.seed + i, "push.time": times[i], "push.impulse": impulse},
        )

    target = math.ceil(runs / 3)
    task = FallQuantileSearch(
        "pendulum",
        make,
        [a.key for a in arms],
        f"{arms[0].controller}/no-modification",  # one impulse for every controller
        runs,
        target,
        start=1.13,
        resolution=res,
        max_impulse=_pick(o.max_impulse, 4.0, 4.0, o.quick),
        fixed=o.impulse,
    )
    return Experiment(
        "pendulum",
        f"Pendulum (6.5), simulated: walking in place, push towards "
        f"{_direction_deg(direction):.0f}° at a random phase",
        "pendulum",
        arms,
        [task],
        {
            "runs_per_arm": runs,
            "duration_s": duration,
            "push_times": times,
            "gait_cycle_s": round(cycle, 4),
            "direction": list(direction),
            "target": f"smallest impulse (to {res} N·s) at which >= {target}/{runs} runs "
            "without modification fall",
            "impulse": o.impulse if o.impulse is not None else "searched",
            "varies": "seed: push time uniform over one gait cycle after "
            f"{t0} s; the impulse per search probe",
            "overrides": merge(PUSH_SENSORS, IN_PLACE),
        },
        REFERENCE["pendulum"],
    )


def speed(o: Options) -> Experiment:
    """Per direction the largest speed sustained (:mod:`walk_control.experiments.speed`)."""
    from walk_control.experiments.speed import speed_experiment

    return speed_experiment(o)


BUILDERS = {
    "speed": speed,
    "model-error": model_error,
    "obstacle": obstacle,
    "push": push,
    "push-grid": push_grid,
    "pendulum": pendulum,
}


def resolve_controllers(options: Options) -> Options:
    """The controllers to run: ``--controllers``, else a ``--set zmp_controller.controller``
    (taken out of the overrides: the arms set it), else preview; both given must agree."""
    ov = {n: dict(p) for n, p in options.overrides.items()}
    chosen = ov.get("zmp_controller", {}).pop("controller", None)
    controllers = options.controllers
    if controllers is None:
        controllers = (str(chosen),) if chosen is not None else ("preview",)
    elif chosen is not None and tuple(controllers) != (chosen,):
        raise ValueError(
            f"--set zmp_controller.controller={chosen} contradicts --controllers "
            f"{','.join(controllers)}: give one of them"
        )
    controllers = tuple(dict.fromkeys(controllers))
    return dataclasses.replace(
        options, controllers=controllers, overrides={n: p for n, p in ov.items() if p}
    )


def build(name: str, options: Options) -> Experiment:
    if name not in BUILDERS:
        raise ValueError(f"unknown experiment {name!r}; known: {[*NAMES, 'speed', 'all']}")
    return BUILDERS[name](resolve_controllers(options))
