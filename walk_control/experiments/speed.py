"""The speed experiment: per direction the largest commanded speed the robot sustains.

A run starts standing, commands one constant velocity (through the pattern generator's
acceleration limits) and holds it for ``hold`` seconds (20 s) after the ramp; it passes if the
robot does not fall and the achieved robot-frame velocity over the hold (ground truth, the
least-squares slope of :func:`walk_control.tools.walk_report.achieved_velocities`) is within
:data:`TOLERANCE` of the command: ``|a - c| <= 0.1 |c|`` over the commanded kind (the
translation ``(v_x, v_y)``, or the yaw rate). Per direction the speed is found by bisection
(:class:`~walk_control.experiments.search.ImpulseBisection` on the speed). The velocity
filter is opened wide in every run (``cmd_limits``): the experiment measures the gait, the
filter's limits are then set to what it sustains.

Arms: the shipped gait (speed-dependent, ``speed_gait_enabled``) and the base gait alone
(``speed_gait_enabled: false``), the same disturbance-free runs for both.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from walk_control.experiments.overrides import build_loop_config, merge, validate
from walk_control.experiments.search import ImpulseBisection, Task
from walk_control.experiments.setups import Arm, Experiment, Options, for_controllers
from walk_control.experiments.trial import RunSpec

#: relative velocity error allowed over the hold
TOLERANCE = 0.10
#: the filter opened wide (its parameter ranges' upper ends): the gait decides
OPEN_FILTER = {
    "pattern_generator": {
        "cmd_limits.v_x": 1.0,
        "cmd_limits.v_x_backward": 1.0,
        "cmd_limits.v_y": 1.0,
        "cmd_limits.omega": 5.0,
        # the fast-forward region lies inside the open ellipsoid (it must exceed v_x or be 0)
        "cmd_limits.fast_v_x": 0.0,
    }
}
#: direction name → (unit command (v_x, v_y, ω), upper bound of the search, resolution)
DIRECTIONS: dict[str, tuple[tuple[float, float, float], float, float]] = {
    "forward": ((1.0, 0.0, 0.0), 0.48, 0.04),
    "backward": ((-1.0, 0.0, 0.0), 0.24, 0.04),
    # sideways 0.01: the target (0.15) and the gait's bound (0.143) lie between 0.04 grid points
    "left": ((0.0, 1.0, 0.0), 0.24, 0.01),
    "right": ((0.0, -1.0, 0.0), 0.24, 0.01),
    "turn-left": ((0.0, 0.0, 1.0), 1.6, 0.2),
    "turn-right": ((0.0, 0.0, -1.0), 1.6, 0.2),
    "diagonal": ((math.sqrt(0.5), math.sqrt(0.5), 0.0), 0.40, 0.08),
}
#: the base-gait arm only forward, where the speed gait changes the answer most (CPU: on two
#: shared cores a 25 s run takes 1-2.5 min; ``--resolution`` refines every search)
WITHOUT_DIRECTIONS = ("forward",)
QUICK_DIRECTIONS = ("forward",)
WITH_SPEED_GAIT = {"pattern_generator": {"speed_gait_enabled": True}}
WITHOUT_SPEED_GAIT = {"pattern_generator": {"speed_gait_enabled": False}}


def tracking_error(command: Any, achieved: Any) -> float:
    """``|a - c| / |c|`` over the commanded kind: translation, or the yaw rate alone."""
    c = np.asarray(command, dtype=float)
    a = np.asarray(achieved, dtype=float)
    sel = slice(0, 2) if np.hypot(c[0], c[1]) > 0 else slice(2, 3)
    return float(np.linalg.norm(a[sel] - c[sel]) / np.linalg.norm(c[sel]))


def tracked(record: dict[str, Any]) -> bool:
    """Did not fall, ran without error, and the achieved velocity is within the tolerance."""
    if record.get("error") is not None or record.get("fell") is not False:
        return False
    ach = record.get("achieved")
    if ach is None:
        return False
    return tracking_error(record["speed"], ach) <= TOLERANCE


def settle_time(overrides: dict[str, Any], command: tuple[float, float, float]) -> float:
    """[s] from standing until the command has taken full effect: the commit horizon, the start
    weight shift, the acceleration limits' ramp and two steps (of the base gait)."""
    p = build_loop_config(overrides).planner.pattern
    acc = (p.max_acc_x, p.max_acc_y, p.max_acc_yaw)
    ramp = max(abs(c) / a for c, a in zip(command, acc, strict=True))
    t = p.commit_samples * p.dt + p.start_ds_duration + ramp + 2 * (p.t_ss + p.t_ds)
    return math.ceil(t * 10) / 10


def speed_experiment(o: Options) -> Experiment:
    """Per direction the largest commanded speed sustained ``hold`` s within 10 %."""
    hold = o.duration if o.duration is not None else (3.0 if o.quick else 20.0)
    names = o.speed_directions or (QUICK_DIRECTIONS if o.quick else tuple(DIRECTIONS))
    unknown = [n for n in names if n not in DIRECTIONS]
    if unknown:
        raise ValueError(f"unknown speed directions {unknown}; known: {', '.join(DIRECTIONS)}")
    base = merge(OPEN_FILTER, o.overrides)
    arms = [
        Arm("speed-gait", "speed-dependent gait", WITH_SPEED_GAIT, "with"),
        Arm("fixed-gait", "base gait only", WITHOUT_SPEED_GAIT, "without"),
    ]
    arms = for_controllers(arms, o.controllers or ("preview",))
    for arm in arms:  # fail early on a bad override
        validate(merge(base, arm.overrides))
    tasks: list[Task] = []
    settle: dict[str, float] = {}
    for name in names:
        unit, hi, res = DIRECTIONS[name]
        hi = o.max_impulse if o.max_impulse is not None else hi
        res = o.resolution if o.resolution is not None else (hi / 4 if o.quick else res)
        # the longest ramp of the search (at its upper bound) for every probe: one duration
        settle[name] = settle_time(base, tuple(u * hi for u in unit))
        for arm in arms:
            if arm.role == "without" and name not in WITHOUT_DIRECTIONS and not o.quick:
                continue

            def make(
                s: float, j: int, arm: Arm = arm, unit: tuple = unit, name: str = name
            ) -> RunSpec:
                cmd = tuple(round(u * s, 9) + 0.0 for u in unit)
                t0 = settle[name]
                return RunSpec(
                    "speed",
                    arm.name,
                    j + 1,
                    o.seed + j,
                    merge(base, arm.overrides),
                    cmd,  # type: ignore[arg-type]
                    round(t0 + hold, 2),
                    track_from=t0,
                    varying={"direction": name, "speed": s},
                    tags={"direction": name},
                )

            tasks.append(ImpulseBisection(f"{arm.key}/{name}", make, 1, hi, res, accept=tracked))
    return Experiment(
        "speed",
        f"Speed: largest command sustained {hold:g} s within {TOLERANCE:.0%} per direction",
        "speed",
        arms,
        tasks,
        {
            "directions": {n: {"unit": DIRECTIONS[n][0], "settle_s": settle[n]} for n in names},
            "hold_s": hold,
            "base_gait_arm_directions": list(WITHOUT_DIRECTIONS),
            "tolerance": TOLERANCE,
            "criterion": "no fall and |achieved - command| <= 10 % |command| (translation, or "
            "yaw rate), achieved = least-squares slope of the ground-truth robot-frame path "
            "over the hold",
            "overrides": OPEN_FILTER,
        },
        {"source": "Urbann 2017, 5.6: record 0.445 m/s forward (real Nao, 2010); B-Human ~0.27"},
    )


# -- report ----------------------------------------------------------------------------------


def speed_summary(exp: Experiment) -> dict[str, dict[str, dict[str, Any]]]:
    """``{controller: {arm: {direction: ...}}}``: the maximum, the first failing speed and
    every probe with its achieved velocity and why it failed."""
    out: dict[str, dict[str, dict[str, Any]]] = {}
    for task in exp.tasks:
        assert isinstance(task, ImpulseBisection)
        controller, arm, name = task.name.split("/")
        probes = []
        for p in task.probes:
            rec = p.records.get(0)
            if rec is None:
                continue
            ach = rec.get("achieved")
            err = None if ach is None else round(tracking_error(rec["speed"], ach), 4)
            probes.append(
                {
                    "speed": p.impulse,
                    "command": rec["speed"],
                    "achieved": ach,
                    "error": err,
                    "passed": p.decision == "survived",
                    "fell": rec.get("fell"),
                    "fall_time": rec.get("fall_time"),
                    "unreachable_ticks": rec.get("unreachable_ticks"),
                    "max_tilt_deg": rec.get("max_tilt_deg"),
                }
            )
        at_max = next((q for q in probes if q["speed"] == task.lo), None)
        first_fail = next((q for q in probes if q["speed"] == task.hi and not q["passed"]), None)
        out.setdefault(controller, {}).setdefault(arm, {})[name] = {
            "max_speed": task.lo,
            "at_least": task.at_least,
            "first_failed_speed": None if task.at_least else task.hi,
            "resolution": task.res,
            "at_max": at_max,
            "first_failure": first_fail,
            "probes": sorted(probes, key=lambda q: q["speed"]),
        }
    return out


def _why(q: dict[str, Any] | None) -> str:
    if q is None:
        return "–"
    if q["fell"]:
        return f"fell at {q['fall_time']} s"
    if q["error"] is None:
        return "no velocity"
    return f"tracking error {q['error']:.0%}"


def speed_md(exp: Experiment, report: dict[str, Any]) -> list[str]:
    unit = {n: ("rad/s" if DIRECTIONS[n][0][2] else "m/s") for n in DIRECTIONS}
    lines = [
        "## Largest command sustained per direction",
        "",
        "| controller | arm | direction | max command | achieved there (v_x, v_y, ω) | "
        "error | first failing | why |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for controller, arms in report["speed"].items():
        for arm, dirs in arms.items():
            for name, d in dirs.items():
                q = d["at_max"]
                ach = "–" if q is None or q["achieved"] is None else str(q["achieved"])
                err = "–" if q is None or q["error"] is None else f"{q['error']:.1%}"
                mx = f"{'≥ ' if d['at_least'] else ''}{d['max_speed']:g} {unit[name]}"
                ff = d["first_failed_speed"]
                lines.append(
                    f"| {controller} | {arm} | {name} | {mx} | {ach} | {err} | "
                    f"{'–' if ff is None else f'{ff:g}'} | {_why(d['first_failure'])} |"
                )
    lines.append("")
    return lines


def plot_speed(report: dict[str, Any], path: Path) -> None:
    """Achieved against commanded speed (along the direction), per direction and arm."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    dirs = list(
        dict.fromkeys(n for arms in report["speed"].values() for d in arms.values() for n in d)
    )
    cols = min(4, len(dirs))
    rows = math.ceil(len(dirs) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4 * cols, 3.6 * rows), squeeze=False)
    for ax, name in zip(axes.flat, dirs, strict=False):
        unit = np.asarray(DIRECTIONS[name][0])
        top = 0.0
        for controller, arms in report["speed"].items():
            for arm, dd in arms.items():
                if name not in dd:  # the base-gait arm runs some directions only
                    continue
                qs = [q for q in dd[name]["probes"] if q["achieved"] is not None]
                cmd = [q["speed"] for q in qs]
                ach = [float(np.dot(q["achieved"], unit)) for q in qs]
                top = max([top, *cmd])
                ax.plot(cmd, ach, "o-", label=f"{controller}: {arm}")
                bad = [(c, a) for c, a, q in zip(cmd, ach, qs, strict=True) if not q["passed"]]
                if bad:
                    ax.plot(*zip(*bad, strict=True), "x", color="k")
        xs = np.array([0.0, top or 1.0])
        ax.plot(xs, xs, "k--", lw=0.8)
        ax.fill_between(xs, 0.9 * xs, 1.1 * xs, color="0.85")
        ax.set_title(name)
        ax.set_xlabel("commanded (rad/s)" if unit[2] else "commanded (m/s)")
        ax.set_ylabel("achieved along the command")
    for ax in list(axes.flat)[len(dirs) :]:
        ax.axis("off")
    axes.flat[0].legend(fontsize=7)
    fig.suptitle("Speed: achieved vs commanded (x: failed; band ±10 %)")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
