"""Report and plots of one walk, from per-tick arrays (ROS-free).

Input: a mapping of arrays sampled every control tick (any source: the node graph's recorded
topics or :mod:`walk_control.walk_loop`):

- ``t`` (n,) [s]; ``cmd`` (n, 3) commanded ``(v_x, v_y, ω)`` (robot frame);
- ``torso_true`` (n, 3) and ``yaw_true`` (n,): simulator ground truth of the torso;
- ``tilt`` (n,) [deg] true torso tilt; ``com_true`` (n, 3);
- ``zmp_ref`` (n, 2), ``com_model`` (n, 2), ``zmp_model`` (n, 2), ``zmp_measured`` (n, 2);
- ``left`` / ``right`` (n, ≥2) planned sole poses (x, y, ...), optional
  ``left_true`` / ``right_true`` (n, 3).

Achieved velocities are measured per command segment, in the robot frame, from the ground
truth, over the part of the segment after the command can have taken full effect: from
``segment start + lag + ramp`` to ``segment end + lag``, with ``lag`` the planner's delay
(the preview horizon: a command changes only steps beyond it) and ``ramp`` the acceleration
limit's time to reach the command.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np


@dataclass(frozen=True)
class Segment:
    name: str
    duration: float  # [s]
    command: tuple[float, float, float]  # (v_x, v_y, ω) robot frame


def profile_function(segments: Sequence[Segment]):
    """``t -> command`` for a piecewise-constant profile."""
    ends = np.cumsum([s.duration for s in segments])

    def f(t: float) -> tuple[float, float, float]:
        i = int(np.searchsorted(ends, t, side="right"))
        return segments[min(i, len(segments) - 1)].command

    return f


def achieved_velocities(
    data: Mapping[str, np.ndarray],
    segments: Sequence[Segment],
    lag: float,
    max_acc: tuple[float, float, float],
    start_lag: float = 0.0,
    step_time: float = 0.0,
) -> list[dict[str, Any]]:
    """Per segment: commanded and achieved mean ``[v_x, v_y, ω]`` (robot frame), window used.

    The window starts ``lag`` (+ ``start_lag`` when the robot was standing) + the ramp time of
    the acceleration limit + one ``step_time`` (the limit acts per step) after the segment
    start, and ends ``lag`` after the segment end.

    ``achieved`` is the least-squares slope of the robot-frame path (the per-tick world
    displacements rotated by the heading, summed) and of the heading over the window: the
    torso sways with every step, and a window that is not a whole number of gait cycles
    biases the endpoint difference (sideways at 0.05 m/s, the gait repeats every ~3 s:
    0.038–0.061 m/s for windows shifted by ±0.6 s, the slope 0.0495–0.0506, the feet's
    midpoint 0.050). ``achieved_endpoints`` is that endpoint difference, for comparison.
    """
    t = np.asarray(data["t"])
    pos = np.asarray(data["torso_true"])[:, :2]
    yaw = np.unwrap(np.asarray(data["yaw_true"]))
    out = []
    start = 0.0
    prev = (0.0, 0.0, 0.0)
    for seg in segments:
        c = np.asarray(seg.command, float)
        ramp = max(abs(c[i] - prev[i]) / max_acc[i] for i in range(3))
        standing = not any(abs(v) > 1e-9 for v in prev)
        w0 = start + lag + (start_lag if standing else 0.0) + ramp + step_time
        w1 = start + seg.duration + lag
        m = (t >= w0) & (t <= w1)
        entry: dict[str, Any] = {
            "name": seg.name,
            "commanded": [float(v) for v in c],
            "window_s": [round(float(w0), 3), round(float(w1), 3)],
        }
        if m.sum() >= 3:
            idx = np.nonzero(m)[0]
            i0, i1 = idx[0], idx[-1]
            dt_w = t[i1] - t[i0]
            # mean robot-frame velocity: world displacement per tick rotated by the heading
            dp = np.diff(pos[i0 : i1 + 1], axis=0)
            yy = yaw[i0:i1]
            vx = np.cos(yy) * dp[:, 0] + np.sin(yy) * dp[:, 1]
            vy = -np.sin(yy) * dp[:, 0] + np.cos(yy) * dp[:, 1]
            entry["achieved_endpoints"] = [
                float(vx.sum() / dt_w),
                float(vy.sum() / dt_w),
                float((yaw[i1] - yaw[i0]) / dt_w),
            ]
            tw = t[i0 : i1 + 1]
            path = np.zeros((len(tw), 3))
            path[1:, 0], path[1:, 1] = np.cumsum(vx), np.cumsum(vy)
            path[:, 2] = yaw[i0 : i1 + 1]
            slope = np.polyfit(tw - tw[0], path, 1)[0]
            ach = [float(v) for v in slope]
            entry["achieved"] = ach
            entry["ratio"] = [
                (a / cv if abs(cv) > 1e-9 else None) for a, cv in zip(ach, c, strict=True)
            ]
        else:
            entry["achieved"] = None
            entry["ratio"] = None
        out.append(entry)
        start += seg.duration
        prev = tuple(c)
    return out


def percentiles_ms(samples_s: Sequence[float]) -> dict[str, float | int]:
    a = np.asarray(samples_s, float)
    a = a[np.isfinite(a)]
    if a.size == 0:
        return {"median": math.nan, "p99": math.nan, "n": 0}
    return {
        "median": float(np.median(a) * 1e3),
        "p99": float(np.percentile(a, 99) * 1e3),
        "n": int(a.size),
    }


def build_report(
    data: Mapping[str, np.ndarray],
    segments: Sequence[Segment],
    *,
    fell: bool,
    fall_time: float,
    lag: float,
    max_acc: tuple[float, float, float],
    node_compute_s: Mapping[str, Sequence[float]],
    latency_s: Sequence[float],
    extra: Mapping[str, Any] | None = None,
    start_lag: float = 0.0,
    step_time: float = 0.0,
) -> dict[str, Any]:
    t = np.asarray(data["t"])
    pos = np.asarray(data["torso_true"])[:, :2]
    # path length of the torso with the lateral sway of the steps averaged out (one gait cycle)
    win = max(round(2 * step_time / max(float(t[1] - t[0]), 1e-9)), 1) if len(t) > 1 else 1
    if len(pos) > win:
        kern = np.ones(win) / win
        smooth = np.column_stack([np.convolve(pos[:, i], kern, mode="valid") for i in range(2)])
    else:
        smooth = pos
    dist = float(np.sum(np.hypot(*np.diff(smooth, axis=0).T))) if len(smooth) > 1 else 0.0
    rep: dict[str, Any] = {
        "fell": bool(fell),
        "fall_time_s": None if not math.isfinite(fall_time) else float(fall_time),
        "duration_s": float(t[-1] - t[0] + (t[1] - t[0] if len(t) > 1 else 0.0)),
        "distance_m": dist,
        "net_displacement_m": float(np.hypot(*(pos[-1] - pos[0]))) if len(pos) else 0.0,
        "segments": achieved_velocities(data, segments, lag, max_acc, start_lag, step_time),
        "max_torso_tilt_deg": float(np.nanmax(data["tilt"])),
        "node_compute_ms": {k: percentiles_ms(v) for k, v in node_compute_s.items()},
        "latency_ms": percentiles_ms(latency_s),
    }
    if extra:
        rep.update(extra)
    return rep


def write_report(report: Mapping[str, Any], path: Path) -> None:
    def clean(o: Any) -> Any:
        if isinstance(o, float) and not math.isfinite(o):
            return None
        if isinstance(o, dict):
            return {k: clean(v) for k, v in o.items()}
        if isinstance(o, list | tuple):
            return [clean(v) for v in o]
        return o

    path.write_text(json.dumps(clean(dict(report)), indent=2) + "\n")


def plot_walk(
    data: Mapping[str, np.ndarray],
    out_dir: Path,
    footsteps: Sequence[tuple[str, float, float, float]] = (),
    title: str = "",
) -> list[Path]:
    """Top view (Fig. 5.3), ZMP/CoM per axis, foot x over time (Fig. 6.3). Returns the files."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    out_dir.mkdir(parents=True, exist_ok=True)
    files = []
    t = np.asarray(data["t"])
    # --- top view
    fig, ax = plt.subplots(figsize=(9, 7))
    for side, x, y, yaw in footsteps:
        col = "tab:blue" if side.startswith("l") else "tab:red"
        r = Rectangle((-0.05, -0.025), 0.15, 0.05, fill=False, ec=col, lw=0.8)
        tr = matplotlib.transforms.Affine2D().rotate(yaw).translate(x, y) + ax.transData
        r.set_transform(tr)
        ax.add_patch(r)
    ax.plot(*np.asarray(data["zmp_ref"]).T, "g-", lw=1, label="reference ZMP (5.2)")
    ax.plot(*np.asarray(data["com_model"]).T, "k-", lw=1, label="model CoM x̂ (3.38)")
    ax.plot(*np.asarray(data["com_true"])[:, :2].T, "m--", lw=1, label="true CoM (simulator)")
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(f"Top view: footsteps (blue left, red right), ZMP and CoM {title}")
    ax.legend(loc="best", fontsize=8)
    ax.grid(alpha=0.3)
    f = out_dir / "top_view.png"
    fig.savefig(f, dpi=110, bbox_inches="tight")
    plt.close(fig)
    files.append(f)
    # --- ZMP and CoM per axis
    fig, axs = plt.subplots(2, 1, figsize=(12, 7), sharex=True)
    for i, name in enumerate(("x (sagittal)", "y (lateral)")):
        a = axs[i]
        a.plot(t, np.asarray(data["zmp_ref"])[:, i], "g-", lw=1, label="reference ZMP")
        if "zmp_measured" in data:
            a.plot(t, np.asarray(data["zmp_measured"])[:, i], "c-", lw=0.6, label="measured ZMP")
        a.plot(t, np.asarray(data["zmp_model"])[:, i], "b-", lw=0.8, label="model ZMP p̂")
        a.plot(t, np.asarray(data["com_model"])[:, i], "k-", lw=1, label="model CoM ĉ")
        a.plot(t, np.asarray(data["com_true"])[:, i], "m--", lw=1, label="true CoM")
        a.set_ylabel(f"{name} [m]")
        a.grid(alpha=0.3)
        a.legend(loc="upper left", fontsize=7, ncol=5)
    axs[1].set_xlabel("time [s]")
    axs[0].set_title(f"ZMP and CoM over time {title}")
    f = out_dir / "zmp_com.png"
    fig.savefig(f, dpi=110, bbox_inches="tight")
    plt.close(fig)
    files.append(f)
    # --- foot x over time (Fig. 6.3)
    fig, ax = plt.subplots(figsize=(12, 4))
    ax.plot(t, np.asarray(data["left"])[:, 0], "b-", lw=1, label="left foot x (planned)")
    ax.plot(t, np.asarray(data["right"])[:, 0], "r-", lw=1, label="right foot x (planned)")
    if "left_true" in data:
        ax.plot(t, np.asarray(data["left_true"])[:, 0], "b:", lw=1, label="left sole x (true)")
        ax.plot(t, np.asarray(data["right_true"])[:, 0], "r:", lw=1, label="right sole x (true)")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("x [m]")
    ax.set_title(f"Foot positions along x over time (cf. Fig. 6.3) {title}")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    f = out_dir / "feet_x.png"
    fig.savefig(f, dpi=110, bbox_inches="tight")
    plt.close(fig)
    files.append(f)
    return files
