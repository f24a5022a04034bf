"""``report.json``, ``table.md`` (the dissertation's Table 6.1 / 6.2 formats) and plots.

Every arm is run once per controller (``--controllers``): ``report.json`` has the arms per
controller (``arms[controller][arm]``, likewise ``grid`` and ``graph_check``), ``table.md`` one
table per experiment with the controllers side by side.

Plots: falls per arm; for a representative run of each arm the Fig. 6.8 / 6.10 analogue
(feet x over time, and the measured CoP x inside the support polygon's x extent); fall times
per run (model-error); the largest impulse per direction as a polar plot (push-grid); the
pendulum search (falls against impulse).
"""

from __future__ import annotations

import json
import math
import statistics
from pathlib import Path
from typing import Any

import numpy as np

from walk_control.experiments.search import (
    FallQuantileSearch,
    FixedRuns,
    ImpulseBisection,
)
from walk_control.experiments.setups import Arm, Experiment
from walk_control.experiments.trial import CONTACT_FORCE


def _median(values: list[float]) -> float | None:
    vals = [v for v in values if v is not None and math.isfinite(v)]
    return round(statistics.median(vals), 4) if vals else None


def arm_records(
    exp: Experiment, results: dict[str, dict[str, Any]] | None = None
) -> dict[str, list[dict[str, Any]]]:
    """The records that make up each arm's row, by :attr:`Arm.key`: the arm's runs (pendulum:
    the final runs, not the search probes; push-grid: every bisection run, from ``results``)."""
    out: dict[str, list[dict[str, Any]]] = {a.key: [] for a in exp.arms}
    if exp.kind in ("grid", "speed"):
        for r in (results or {}).values():
            out.setdefault(f"{r.get('controller', 'preview')}/{r['arm']}", []).append(r)
        return out
    for task in exp.tasks:
        if isinstance(task, FixedRuns):
            out[task.name] = [task.results[i] for i in sorted(task.results)]
        elif isinstance(task, FallQuantileSearch):
            for arm, res in task.final_results.items():
                out[arm] = [res[i] for i in sorted(res)]
    return out


def summarize_arm(records: list[dict[str, Any]]) -> dict[str, Any]:
    ok = [r for r in records if r.get("error") is None]
    falls = [r for r in ok if r.get("fell")]
    immediate = [r for r in falls if r.get("immediate") is True]
    later = [r for r in falls if r.get("immediate") is False]
    n_mods = [r.get("n_modifications", 0) for r in ok]
    return {
        "runs": len(records),
        "errors": len(records) - len(ok),
        "falls": len(falls),
        "fall_fraction": round(len(falls) / len(ok), 4) if ok else None,
        "immediate_falls": len(immediate),
        "later_falls": len(later),
        "unclassified_falls": len(falls) - len(immediate) - len(later),
        "fall_times_s": [r.get("fall_time") for r in records],
        "fall_time_median_s": _median([r["fall_time"] for r in falls]),
        "fall_time_range_s": [
            min(r["fall_time"] for r in falls),
            max(r["fall_time"] for r in falls),
        ]
        if falls
        else None,
        "modifications_median": _median([float(n) for n in n_mods]),
        "modification_max_m": max((r.get("max_modification_m") or 0.0 for r in ok), default=0.0),
        "max_tilt_deg_median": _median([r.get("max_tilt_deg") for r in ok]),
        "distance_m_median": _median([r.get("distance_m") for r in ok]),
        "walked_s_total": round(sum(r.get("walked_s") or 0.0 for r in ok), 2),
    }


def arm_report(report: dict[str, Any], arm: Arm) -> dict[str, Any]:
    """The summary of ``arm`` in ``report`` (``report["arms"][controller][arm]``)."""
    return report["arms"][arm.controller][arm.name]


def build_report(
    exp: Experiment, run: dict[str, Any], graph: dict[str, dict[str, Any]] | None = None
) -> dict[str, Any]:
    """``graph``: the graph check per controller."""
    records = arm_records(exp, run.get("results"))
    report: dict[str, Any] = {
        "experiment": exp.name,
        "title": exp.title,
        "setup": exp.setup,
        "dissertation": exp.reference,
        "controllers": exp.controllers,
        "arms": {c: {} for c in exp.controllers},
        "run": {k: v for k, v in run.items() if k not in ("specs", "results")},
    }
    for arm in exp.arms:
        report["arms"][arm.controller][arm.name] = {
            "label": arm.label,
            "controller": arm.controller,
            "role": arm.role,
            "group": arm.group,
            "overrides": arm.overrides,
            **summarize_arm(records[arm.key]),
        }
    if exp.kind == "grid":
        grid: dict[str, dict[str, dict[str, Any]]] = {}
        for task in exp.tasks:
            assert isinstance(task, ImpulseBisection)
            controller, arm, ang = task.name.split("/")
            grid.setdefault(controller, {}).setdefault(arm, {})[ang] = task.summary()
        report["grid"] = grid
    if exp.kind == "pendulum":
        task = exp.tasks[0]
        assert isinstance(task, FallQuantileSearch)
        report["search"] = task.summary()
    if exp.kind == "speed":
        from walk_control.experiments.speed import speed_summary

        report["speed"] = speed_summary(exp)
    sim = run.get("sim_s") or 0.0
    wall = run.get("wall_s") or 0.0
    report["run"]["sim_per_wall"] = round(sim / wall, 2) if wall > 0 else None
    if graph is not None:
        report["graph_check"] = graph
    return report


# -- table.md --------------------------------------------------------------------------------


def _t(value: Any, unit: str = " s") -> str:
    return "–" if value is None else f"{value:.2f}{unit}"


def _without_controller(overrides: dict[str, Any]) -> dict[str, Any]:
    """An arm's overrides without the controller choice (its own column in the tables)."""
    out = {
        n: {k: v for k, v in p.items() if (n, k) != ("zmp_controller", "controller")}
        for n, p in overrides.items()
    }
    return {n: p for n, p in out.items() if p}


def _rows(exp: Experiment) -> list[str]:
    """The arm names in order: one table row each, the controllers side by side."""
    return list(dict.fromkeys(a.name for a in exp.arms))


def _row_label(exp: Experiment, name: str) -> str:
    """The arm's label; where the controllers name the feature differently, both."""
    labels = {a.controller: a.label for a in exp.arms if a.name == name}
    texts = list(dict.fromkeys(labels.values()))
    if len(texts) == 1:
        return texts[0]
    return " / ".join(f"{lab} ({c})" for c, lab in labels.items())


def _arm(exp: Experiment, controller: str, name: str) -> Arm | None:
    return next((a for a in exp.arms if a.controller == controller and a.name == name), None)


def table_md(exp: Experiment, report: dict[str, Any]) -> str:
    controllers = exp.controllers
    lines = [f"# {exp.title}", ""]
    setup = {k: v for k, v in exp.setup.items() if k != "overrides"}
    lines += [f"- {k}: `{json.dumps(v, ensure_ascii=False)}`" for k, v in setup.items()]
    ov = json.dumps(exp.setup.get("overrides", {}), ensure_ascii=False)
    lines += [f"- setup overrides (every arm): `{ov}`"]
    lines += [
        f"- controllers (`zmp_controller.controller`, each arm once per controller): "
        f"{', '.join(controllers)}",
        "",
    ]
    lines += ["Dissertation: " + "; ".join(f"{k}: {v}" for k, v in exp.reference.items()), ""]
    if exp.kind in ("table61", "table62", "pendulum"):
        if exp.kind == "pendulum":
            s = report["search"]
            lines += _pendulum_md(s)
        cols = ["falls / runs", "immediate", "later", "errors", "median max tilt"]
        head = [
            f"{c}: {cols[0]}" if i == 0 else col for c in controllers for i, col in enumerate(cols)
        ]
        lines += [
            "## Falls per arm (Table 6.1 format)",
            "",
            "| arm | overrides | " + " | ".join(head) + " |",
            "|---|---|" + "---|" * len(head),
        ]
        pushed = exp.kind == "pendulum" or exp.name == "push"
        for name in _rows(exp):
            first = next(a for a in exp.arms if a.name == name)
            cells = [
                _row_label(exp, name),
                f"`{json.dumps(_without_controller(first.overrides), ensure_ascii=False)}`",
            ]
            for c in controllers:
                arm = _arm(exp, c, name)
                if arm is None:
                    cells += ["–"] * len(cols)
                    continue
                a = arm_report(report, arm)
                imm, later = (a["immediate_falls"], a["later_falls"]) if pushed else ("–", "–")
                cells += [
                    f"{a['falls']}/{a['runs']}",
                    str(imm),
                    str(later),
                    str(a["errors"]),
                    _t(a["max_tilt_deg_median"], "°"),
                ]
            lines.append("| " + " | ".join(cells) + " |")
        if not pushed:
            lines += ["", "(immediate / later: defined for a push only, 6.5)"]
        lines.append("")
    if exp.kind == "table62" or exp.kind == "table61":
        lines += _per_run_md(exp, report)
    if exp.kind == "grid":
        lines += _grid_md(exp, report)
    if exp.kind == "speed":
        from walk_control.experiments.speed import speed_md

        lines += speed_md(exp, report)
    checks = report.get("graph_check") or {}
    if checks:
        lines += [
            "## Node graph vs ROS-free loop (one run per controller, processes, lockstep)",
            "",
        ]
        lines += [
            "| controller | run | horizon | loop: fell, time | graph: fell, time | agree | "
            "CoM paths | graph wall |",
            "|---|---|---|---|---|---|---|---|",
        ]
        notes = []
        for c, g in checks.items():
            if g.get("error"):
                lines.append(
                    f"| {c} | {g.get('run', '?')} | – | – | error: {g['error']} | no | – | – |"
                )
                continue
            dev = g.get("com_deviation") or {}
            paths = (
                f"max {1000 * dev['max_m']:.3f} mm, apart (> 1 nm) from "
                f"{_t(dev.get('first_above_1nm_s'))}"
                if dev.get("ticks")
                else "–"
            )
            lines.append(
                f"| {c} | {g['run']} | {g['horizon_s']:.2f} s | {g['loop']['fell']}, "
                f"{_t(g['loop']['fall_time'])} | {g['graph']['fell']}, "
                f"{_t(g['graph']['fall_time'])} | {'yes' if g['agree'] else 'NO'} | {paths} | "
                f"{g['graph']['wall_s']:.1f} s |"
            )
            notes.append(
                f"{c}: same seed, same loop result when run again: {g.get('loop_repeat_same')}; "
                "disturbances sent on the /sim topics: "
                + (
                    ", ".join(k for k, v in g.get("disturbances_on_topics", {}).items() if v)
                    or "none"
                )
            )
        lines += ["", *(f"- {n}" for n in notes), ""]
    r = report["run"]
    lines += [
        "## Run",
        "",
        f"- runs executed {r.get('ran')}, taken from runs.jsonl (resume) {r.get('resumed')}, "
        f"cancelled by searches {r.get('cancelled')}, errors {r.get('errors')}",
        f"- wall {r.get('wall_s')} s, simulated {r.get('sim_s')} s "
        f"({r.get('sim_per_wall')} s simulated per wall second), config digest "
        f"`{r.get('digest')}`",
        "",
    ]
    return "\n".join(lines)


def _per_run_md(exp: Experiment, report: dict[str, Any]) -> list[str]:
    """Table 6.2 format: time to fall per run (``> D s``: survived the whole run); one row per
    controller and arm."""
    recs = arm_records(exp)
    n = max((len(v) for v in recs.values()), default=0)
    if n == 0:
        return []
    title = "Time to fall per run (Table 6.2 format)"
    if exp.kind == "table61":
        title = "Per run: time to fall (Table 6.2 format)"
    out = [
        f"## {title}",
        "",
        "| controller | arm | " + " | ".join(str(i + 1) for i in range(n)) + " |",
    ]
    out.append("|---|---|" + "---|" * n)
    for arm in exp.arms:
        cells = []
        for r in recs[arm.key]:
            if r.get("error"):
                cells.append("error")
            elif r.get("fell"):
                mark = "" if r.get("immediate") is not False else " (later)"
                cells.append(f"{r['fall_time']:.2f} s{mark}")
            else:
                cells.append(f"> {r['walked_s']:.0f} s")
        out.append(f"| {arm.controller} | {arm.label} | " + " | ".join(cells) + " |")
    varying = sorted({k for v in recs.values() for r in v for k in r if k.startswith("push.")})
    if varying or any("obstacle.x" in r for v in recs.values() for r in v):
        key = "push.time" if "push.time" in varying else "obstacle.x"
        first = recs[exp.arms[0].key]
        out.append(f"| | *{key}* | " + " | ".join(f"{r.get(key)}" for r in first) + " |")
    out.append("")
    return out


def _grid_md(exp: Experiment, report: dict[str, Any]) -> list[str]:
    grid = report["grid"]
    arms = [a for a in exp.arms if a.name in grid.get(a.controller, {})]
    pair = [_arm(exp, c, "modification") for c in ("preview", "mpc")]
    compare = all(a is not None and a in arms for a in pair)
    head = [f"{a.controller}: {a.label}" for a in arms]
    if compare:
        head.append("MPC with ≥ preview with")
    out = [
        "## Largest impulse survived at every push time [N·s] (bisection)",
        "",
        "| direction | " + " | ".join(head) + " |",
        "|---|" + "---|" * len(head),
    ]

    def value(a: Arm, ang: float) -> dict[str, Any]:
        return grid[a.controller][a.name][f"{ang:g}"]

    for ang in exp.setup["directions_deg"]:
        cells = []
        for a in arms:
            s = value(a, ang)
            cells.append(("≥ " if s["at_least"] else "") + f"{s['max_impulse']:.2f}")
        if compare:
            p, m = (value(a, ang) for a in pair)  # type: ignore[arg-type]
            # "at least hi" is a lower bound: MPC ≥ preview holds if MPC reached the bound
            ok = m["max_impulse"] >= p["max_impulse"] - 1e-9 or m["at_least"]
            cells.append("yes" if ok else "**no**")
        out.append(f"| {ang:g}° | " + " | ".join(cells) + " |")
    out += ["", "0° pushes forward (+x), 90° to the left (+y), 180° backward.", ""]
    return out


def _pendulum_md(s: dict[str, Any]) -> list[str]:
    out = ["## Impulse search (runs without modification)", ""]
    out += ["| impulse [N·s] | runs done | falls | decision |", "|---|---|---|---|"]
    for p in s["probes"]:
        out.append(f"| {p['impulse']:.3f} | {p['runs']} | {p['falls']} | {p['decision']} |")
    if s["impulse"] is None:
        out += ["", "No impulse up to the search's maximum made a third of the runs fall.", ""]
    else:
        out += [
            "",
            f"Chosen impulse: **{s['impulse']:.3f} N·s** (smallest with >= "
            f"{s['target_falls']}/{s['runs']} falls to {s['resolution']} N·s; below: "
            f"{s['below']}).",
            "",
        ]
    return out


# -- plots -----------------------------------------------------------------------------------


def representative(
    exp: Experiment, arm: str, results: dict[str, dict[str, Any]] | None = None
) -> dict[str, Any] | None:
    """With the feature: the first run that survived; without: the first that fell (``arm``:
    :attr:`Arm.key`)."""
    recs = [r for r in arm_records(exp, results)[arm] if r.get("error") is None]
    if not recs:
        return None
    role = exp.arm(arm).role
    pick = [r for r in recs if bool(r.get("fell")) == (role == "without")]
    return (pick or recs)[0]


def _plot_label(arm: Arm) -> str:
    return f"{arm.controller}: {arm.label}"


def _support_x(tr: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    from sim_bridge.model import SOLE_X_RANGE

    lo = np.full(len(tr["t"]), np.nan)
    hi = np.full(len(tr["t"]), np.nan)
    for side in ("left", "right"):
        on = tr[f"{side}_force"] > CONTACT_FORCE
        x = tr[f"{side}_x"]
        lo = np.where(on, np.fmin(lo, x + SOLE_X_RANGE[0]), lo)
        hi = np.where(on, np.fmax(hi, x + SOLE_X_RANGE[1]), hi)
    return lo, hi


def plot_run(tr: dict[str, np.ndarray], title: str, push: float | None, path: Path) -> None:
    """Fig. 6.8 / 6.10 analogue: feet x; measured CoP x in the support polygon (grey)."""
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 3.8), sharex=True)
    t = tr["t"]
    ax1.plot(t, tr["left_x"], label="left foot x (true sole)")
    ax1.plot(t, tr["right_x"], label="right foot x (true sole)")
    lo, hi = _support_x(tr)
    ax2.fill_between(t, lo, hi, color="0.8", step="mid", label="support polygon (x)")
    ax2.plot(t, tr["cop_x"], "k", lw=1, label="measured CoP x (FSR)")
    ax2.plot(t, tr["com_x"], "C3", lw=1, alpha=0.7, label="CoM x (true)")
    for ax in (ax1, ax2):
        if push is not None:
            ax.axvline(push, color="C1", ls="--", lw=1, label="push")
        ax.set_xlabel("t [s]")
        ax.set_ylabel("x [m]")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="best")
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_falls(exp: Experiment, report: dict[str, Any], path: Path) -> None:
    import matplotlib.pyplot as plt

    arms = [arm_report(report, a) for a in exp.arms]
    fig, ax = plt.subplots(figsize=(max(4, 1.6 * len(arms)), 3.5))
    x = np.arange(len(arms))
    imm = [a["immediate_falls"] for a in arms]
    later = [a["later_falls"] for a in arms]
    other = [a["unclassified_falls"] for a in arms]
    runs = [a["runs"] for a in arms]
    ax.bar(x, runs, color="0.9", edgecolor="0.5", label="runs")
    ax.bar(x, imm, color="C3", label="immediate falls")
    ax.bar(x, later, bottom=imm, color="C1", label="later falls")
    ax.bar(x, other, bottom=np.add(imm, later), color="C7", label="falls (no push)")
    ax.set_xticks(x, [_plot_label(a) for a in exp.arms], rotation=15, fontsize=7, ha="right")
    ax.set_ylabel("runs")
    ax.set_title(f"{exp.name}: falls per arm", fontsize=9)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_fall_times(exp: Experiment, path: Path) -> None:
    import matplotlib.pyplot as plt

    recs = arm_records(exp)
    fig, ax = plt.subplots(figsize=(7, 3.2))
    for i, arm in enumerate(exp.arms):
        for r in recs[arm.key]:
            if r.get("error"):
                continue
            y = r["fall_time"] if r.get("fell") else r["walked_s"]
            ax.plot(y, i, "o" if r.get("fell") else ">", color="C3" if r.get("fell") else "C2")
    ax.set_yticks(range(len(exp.arms)), [_plot_label(a) for a in exp.arms], fontsize=7)
    ax.set_xlabel("time to fall [s] (▸: did not fall in the run)")
    ax.set_title(f"{exp.name}: time to fall per run (Table 6.2)", fontsize=9)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_grid(exp: Experiment, report: dict[str, Any], path: Path) -> None:
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(5, 5))
    ax = fig.add_subplot(projection="polar")
    angles = exp.setup["directions_deg"]
    for arm in exp.arms:  # a colour per controller; solid: with the feature, dashed: without
        g = report["grid"][arm.controller][arm.name]
        vals = [g[f"{a:g}"]["max_impulse"] for a in angles]
        th = np.radians([*angles, angles[0]])
        style = "o-" if arm.role == "with" else "s--"
        color = f"C{exp.controllers.index(arm.controller)}"
        ax.plot(th, [*vals, vals[0]], style, color=color, label=_plot_label(arm))
    ax.set_title("largest impulse survived at every push time [N·s]", fontsize=9)
    ax.legend(fontsize=7, loc="lower left", bbox_to_anchor=(-0.1, -0.15))
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_search(report: dict[str, Any], path: Path) -> None:
    import matplotlib.pyplot as plt

    s = report["search"]
    probes = sorted(s["probes"], key=lambda p: p["impulse"])
    fig, ax = plt.subplots(figsize=(5, 3.2))
    ax.plot(
        [p["impulse"] for p in probes],
        [p["falls"] / max(p["runs"], 1) for p in probes],
        "o-",
        label="falls / runs done (early-decided probes: partial)",
    )
    ax.axhline(s["target_falls"] / s["runs"], color="0.5", ls="--", label="target")
    if s["impulse"] is not None:
        ax.axvline(s["impulse"], color="C1", ls=":", label=f"chosen {s['impulse']:.2f} N·s")
    ax.set_xlabel("impulse [N·s]")
    ax.set_ylabel("fraction fallen (without modification)")
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_outputs(
    exp: Experiment,
    report: dict[str, Any],
    store: Any,
    out: Path,
    results: dict[str, dict[str, Any]] | None = None,
) -> list[Path]:
    """report.json, table.md and the plots; returns the paths written."""
    out.mkdir(parents=True, exist_ok=True)
    written = [out / "report.json", out / "table.md"]
    (out / "report.json").write_text(json.dumps(report, indent=2, default=str) + "\n")
    (out / "table.md").write_text(table_md(exp, report))
    if exp.kind == "speed":
        from walk_control.experiments.speed import plot_speed

        plot_speed(report, out / "speed.png")
        written.append(out / "speed.png")
    if exp.kind not in ("grid", "speed"):
        plot_falls(exp, report, out / "falls.png")
        written.append(out / "falls.png")
    if exp.kind == "table62":
        plot_fall_times(exp, out / "fall_times.png")
        written.append(out / "fall_times.png")
    if exp.kind == "grid":
        plot_grid(exp, report, out / "push_grid_polar.png")
        written.append(out / "push_grid_polar.png")
    if exp.kind == "pendulum":
        plot_search(report, out / "pendulum_search.png")
        written.append(out / "pendulum_search.png")
    for arm in exp.arms:
        rec = representative(exp, arm.key, results)
        if rec is None:
            continue
        tr = store.trace(rec["key"])
        if tr is None or len(tr.get("t", [])) < 2:
            continue
        what = f"fell at {rec['fall_time']:.2f} s" if rec.get("fell") else "did not fall"
        title = (
            f"{exp.name} · {_plot_label(arm)} · run {rec['index']} (seed {rec['seed']}): {what}"
        )
        path = out / f"run_{arm.controller}_{arm.name}.png"
        plot_run(tr, title, rec.get("push_time"), path)
        written.append(path)
    return written
