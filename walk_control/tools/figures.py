"""``nao-walk figures --out DIR``: the dissertation's Ch. 2–4 figures, from the control core alone.

Writes ``fig2_4.png``, ``fig3_2.png``, ``fig4_3.png``, ``fig4_4.png``, ``fig4_5.png``,
``fig4_6.png`` and ``figures.json`` (the key numbers). The scenario functions are importable
(the tests use them); matplotlib is imported only for plotting.

Scenarios (ours where the dissertation gives no numbers, stated in each caption):

- walking-like ZMP reference: standing at the origin until 1.25 s, then 8 steps of 0.35 s,
  sagittal +25 mm per step, lateral ±50 mm alternating, then standing (instant support changes);
  support changes at 1.25 + 0.35 i s, so the modifications of Example 4.3.2 start at 1.95 s and
  2.3 s, as in the dissertation.
- Fig. 4.3: "plant" = a second 3D-LIPM driven by the controller's input; the CoM disturbance
  displaces the plant's CoM by 5 mm at 1.8 s, the ZMP disturbance is a −5 cm spike of one
  measured ZMP sample at 1.8 s (lateral axis).
- Fig. 4.4–4.6: the robot executes the controller's state, so a measured CoM disturbance is
  an impulse error ``e_T`` (the setting of Satz 4.3.1); lateral axis.
"""

from __future__ import annotations

import argparse
import json
import textwrap
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from walk_control.core.observer import Observer
from walk_control.core.preview_control import (
    ControllerParams,
    PreviewDesign,
    ZmpIpController,
    design,
    load_controller_params,
    preview_windows,
    track,
)
from walk_control.core.step_modification import modification

WALK_START = 1.25  # [s]
STEP_TIME = 0.35  # [s]
N_STEPS = 8
STEP_LENGTH = 0.025  # [m] sagittal ZMP advance per step
STEP_WIDTH = 0.05  # [m] lateral ZMP excursion
DURATION = 5.0  # [s]


def walking_reference(dt: float, duration: float = DURATION) -> tuple[np.ndarray, np.ndarray]:
    """``(t (K,), p_ref (K,2))``: the walking-like ZMP reference described in the module doc."""
    t = np.arange(round(duration / dt)) * dt
    p = np.zeros((t.size, 2))
    s = np.floor((t - WALK_START) / STEP_TIME + 1e-9)
    walking = (s >= 0) & (s < N_STEPS)
    p[walking, 0] = STEP_LENGTH * s[walking]
    p[walking, 1] = np.where(s[walking] % 2 == 0, STEP_WIDTH, -STEP_WIDTH)
    p[s >= N_STEPS, 0] = STEP_LENGTH * N_STEPS
    return t, p


def support_changes(dt: float) -> np.ndarray:
    """Sample indices where the reference ZMP changes support (incl. the final stop)."""
    return np.array([round((WALK_START + i * STEP_TIME) / dt) for i in range(N_STEPS + 1)])


def rms_tracking(d: PreviewDesign, p_ref: np.ndarray) -> float:
    """RMS of ``C x_k - p_ref_k`` over both axes for an open-loop run."""
    x = track(d, p_ref)
    return float(np.sqrt(np.mean((x[:-1, 2, :] - p_ref) ** 2)))


@dataclass
class Run:
    """Recorded run: estimated states (K+1,3,2), effective references p̂ref (K,2), extra."""

    x: np.ndarray
    p_ref: np.ndarray
    plant: np.ndarray | None = None
    m: list[tuple[int, int, float]] | None = None  # (T, t0, m) for each modification


def run_plant(
    d: PreviewDesign,
    p_ref: np.ndarray,
    k_dist: int,
    com_dist: float = 0.0,
    zmp_dist: float = 0.0,
    axis: int = 1,
    observer: bool = True,
) -> Run:
    """Controller + observer on a simulated LIPM plant (Fig. 4.3 setting, see module doc)."""
    A, B = np.asarray(d.A), np.asarray(d.B)
    ctrl, obs = ZmpIpController(d), Observer(d)
    ctrl.reset(p_ref[0], p_ref[0])
    plant = ctrl.state
    W = preview_windows(p_ref, d.N)
    K = p_ref.shape[0]
    xs, ps = np.empty((K + 1, 3, 2)), np.empty((K + 1, 3, 2))
    for k in range(K):
        if k == k_dist:
            plant[0, axis] += com_dist
        mzmp = plant[2].copy()
        if k == k_dist:
            mzmp[axis] += zmp_dist
        xs[k], ps[k] = ctrl.state, plant
        e = obs.error(xs[k], plant[0], mzmp) if observer else None
        ctrl.step(W[k], e)
        plant = A @ plant + B @ ctrl.last_input[None, :]
    xs[K], ps[K] = ctrl.state, plant
    return Run(x=xs, p_ref=p_ref, plant=ps)


def run_impulses(
    d: PreviewDesign,
    p_ref: np.ndarray,
    disturbances: list[tuple[int, float]],
    modify: bool,
    axis: int = 1,
    dt: float = 0.01,
) -> Run:
    """Measured-CoM impulses ``(k, Δc)`` (Example 4.3.2), with or without step modification.

    The measurement equals the controller's own state except at disturbance samples, so each
    disturbance is an impulse error ``e_T = L (ŷ_T - C_m x̂_T)``. With ``modify``, ``m =
    G_e,t0 e_T`` is added from the next support change ``T + t0`` (``t0 ≥ 2``) on, right after
    the step that produced ``x̂_{T+1}``.
    """
    ctrl, obs = ZmpIpController(d), Observer(d)
    ctrl.reset(p_ref[0], p_ref[0])
    W = preview_windows(p_ref, d.N)
    K = p_ref.shape[0]
    changes = support_changes(dt)
    dist = dict(disturbances)
    xs, refs, mods = np.empty((K + 1, 3, 2)), np.empty((K, 2)), []
    for k in range(K):
        x = ctrl.state
        xs[k] = x
        refs[k] = W[k][0] + ctrl.reference_offset[0]
        com = x[0].copy()
        if k in dist:
            com[axis] += dist[k]
        e = obs.error(x, com, x[2])
        ctrl.step(W[k], e)
        if modify and k in dist:
            later = changes[changes >= k + 2]
            t0 = int(later[0] - k) if later.size else 2
            t0 = min(t0, d.N + 1)
            m = modification(d, e, t0)
            ctrl.modify_reference(m, t0)
            mods.append((k, t0, float(m[axis])))
    xs[K] = ctrl.state
    return Run(x=xs, p_ref=refs, m=mods)


EXAMPLE_4_3_2 = [(1.7, -0.005), (2.0, 0.003), (2.05, -0.007)]  # (time [s], Δc [m])


def example_4_3_2(d: PreviewDesign) -> dict[str, Any]:
    """Runs of Example 4.3.2 and the numbers of Fig. 4.6 (difference to the undisturbed run)."""
    dt = d.params.dt
    _, p_ref = walking_reference(dt)
    dist = [(round(t / dt), dc) for t, dc in EXAMPLE_4_3_2]
    base = run_impulses(d, p_ref, [], modify=False, dt=dt)
    plain = run_impulses(d, p_ref, dist, modify=False, dt=dt)
    mod = run_impulses(d, p_ref, dist, modify=True, dt=dt)
    T = dist[0][0]
    diff = mod.x[:, 2, 1] - base.x[:, 2, 1]
    return {
        "base": base,
        "plain": plain,
        "mod": mod,
        "T": T,
        "zmp_diff": diff,
        "diff_T1": float(diff[T + 1]),
        "diff_T2": float(diff[T + 2]),
        "diff_T3": float(diff[T + 3]),
    }


# --------------------------------------------------------------------------------------------
# plotting


def _save(fig: Any, path: Path, caption: str) -> None:
    width = int(fig.get_figwidth() * 14)  # characters per line at 7.5 pt
    fig.text(0.01, 0.005, textwrap.fill(caption, width), fontsize=7.5, ha="left", va="bottom")
    fig.savefig(path, dpi=110)


def make_figures(out: Path, params: ControllerParams) -> dict[str, Any]:
    """Write all PNGs and ``figures.json`` into ``out``; returns the key numbers."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    d = design(params)
    dt = params.dt
    numbers: dict[str, Any] = {"params": params.__dict__ | {}}

    # Fig. 2.4: ZMP step with and without preview.
    K = round(3.0 / dt)
    step_k = round(1.5 / dt)
    p_step = np.zeros((K, 2))
    p_step[step_k:, 0] = 0.05
    t = np.arange(K + 1) * dt
    with_pv = track(d, p_step)
    without = track(d, p_step, preview=False)
    moved = np.abs(with_pv[:, 0, 0]) > 1e-4
    first_move = float(t[np.argmax(moved)]) if moved.any() else None
    numbers["fig2_4"] = {
        "zmp_step_time_s": step_k * dt,
        "com_first_moves_0.1mm_with_preview_s": first_move,
        "com_before_step_without_preview_m": float(np.abs(without[: step_k + 1, 0, 0]).max()),
        "zmp_min_without_preview_m": float(without[:, 2, 0].min()),
    }
    fig, (ax, ax2) = plt.subplots(2, 1, figsize=(8, 6.4), sharex=True)
    for a in (ax, ax2):
        a.step(t[:-1], p_step[:, 0] * 1e3, "k--", where="post", label="reference ZMP")
        a.grid(alpha=0.3)
    ax.plot(t, with_pv[:, 0, 0] * 1e3, "g", label=f"CoM, preview N = {d.N}")
    ax.plot(t, with_pv[:, 2, 0] * 1e3, "r", lw=0.8, label=f"ZMP, preview N = {d.N}")
    ax.plot(t, without[:, 0, 0] * 1e3, "g:", label="CoM, without preview")
    ax.set(ylabel="x [mm]", ylim=(-10, 60), title="cf. Fig. 2.4")
    ax.legend(fontsize=8)
    ax2.plot(t, without[:, 2, 0] * 1e3, "r:", lw=0.9, label="ZMP, without preview")
    ax2.plot(t, without[:, 0, 0] * 1e3, "g:", label="CoM, without preview")
    ax2.set(xlabel="time [s]", ylabel="x [mm]")
    ax2.legend(fontsize=8)
    fig.subplots_adjust(bottom=0.15)
    _save(
        fig,
        out / "fig2_4.png",
        "Cf. dissertation Fig. 2.4: reference ZMP step of 50 mm at 1.5 s. With preview the CoM "
        "starts moving before the step; a controller that sees only the current reference "
        "(same gains, window filled with p_ref_k) moves only after it, with a large ZMP "
        "undershoot.",
    )
    plt.close(fig)

    # Fig. 3.2: tracking of a walking-like reference for N = 20, 40, 60, 100.
    tw, p_walk = walking_reference(dt)
    rms = {}
    fig, axes = plt.subplots(4, 1, figsize=(8, 9), sharex=True)
    for ax, N in zip(axes, (20, 40, 60, 100), strict=True):
        dN = design(params.replace(preview_samples=N))
        x = track(dN, p_walk)
        rms[N] = float(np.sqrt(np.mean((x[:-1, 2, :] - p_walk) ** 2)))
        ax.plot(tw, p_walk[:, 1] * 1e3, "k--", lw=0.8, label="reference ZMP (y)")
        ax.plot(tw, x[:-1, 2, 1] * 1e3, "r", lw=0.9, label="ZMP (y)")
        ax.plot(tw, x[:-1, 0, 1] * 1e3, "g", lw=0.9, label="CoM (y)")
        ax.set(ylabel="y [mm]", ylim=(-90, 90))
        ax.set_title(
            f"N = {N} ({N * dt:.2f} s preview): RMS ZMP error {rms[N] * 1e3:.2f} mm", fontsize=9
        )
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7, ncol=3, loc="upper right")
    axes[-1].set_xlabel("time [s]")
    fig.subplots_adjust(bottom=0.1, hspace=0.35)
    _save(
        fig,
        out / "fig3_2.png",
        "Cf. dissertation Fig. 3.2: lateral ZMP tracking of a walking-like reference (0.35 s "
        "steps, ±50 mm) for preview horizons N = 20, 40, 60, 100 samples (dt = 10 ms). RMS over "
        "both axes in the titles.",
    )
    plt.close(fig)
    numbers["fig3_2_rms_zmp_error_m"] = {str(k): v for k, v in rms.items()}

    # Fig. 4.3: measured disturbances balanced by controller + observer.
    kd = round(1.8 / dt)
    base = run_plant(d, p_walk, kd)
    com_run = run_plant(d, p_walk, kd, com_dist=0.005)
    zmp_run = run_plant(d, p_walk, kd, zmp_dist=-0.05)
    tt = np.arange(p_walk.shape[0] + 1) * dt
    dev = np.abs(com_run.x[:, 0, 1] - base.x[:, 0, 1])
    back = np.nonzero(dev[kd:] > 1e-3)[0]
    numbers["fig4_3"] = {
        "com_disturbance_m": 0.005,
        "zmp_disturbance_m": -0.05,
        "t_s": 1.8,
        "com_estimate_max_deviation_m": float(dev.max()),
        "com_estimate_back_within_1mm_after_s": float((back[-1] + 1) * dt) if back.size else 0,
        "zmp_estimate_peak_deviation_com_case_m": float(
            np.abs(com_run.x[:, 2, 1] - base.x[:, 2, 1]).max()
        ),
        "zmp_estimate_peak_deviation_zmp_case_m": float(
            np.abs(zmp_run.x[:, 2, 1] - base.x[:, 2, 1]).max()
        ),
    }
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.6), sharey=True)
    for ax, run, title in (
        (axes[0], com_run, "CoM disturbance +5 mm at 1.8 s"),
        (axes[1], zmp_run, "measured ZMP disturbance −50 mm at 1.8 s"),
    ):
        ax.plot(tw, p_walk[:, 1] * 1e3, "k--", lw=0.8, label="reference ZMP")
        ax.plot(tt, run.x[:, 2, 1] * 1e3, "r", lw=0.9, label="estimated ZMP")
        ax.plot(tt, run.x[:, 0, 1] * 1e3, "g", lw=0.9, label="estimated CoM")
        ax.plot(tt, run.plant[:, 0, 1] * 1e3, "b:", lw=0.9, label="plant CoM")
        ax.set(xlim=(1.4, 2.6), xlabel="time [s]", title=title)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("y [mm]")
    axes[0].legend(fontsize=8)
    fig.subplots_adjust(bottom=0.2)
    _save(
        fig,
        out / "fig4_3.png",
        "Cf. dissertation Fig. 4.3 (Example 4.2.1), lateral axis: left the plant's CoM is "
        "displaced by 5 mm at 1.8 s, right one measured ZMP sample is off by −50 mm at 1.8 s; "
        "controller + observer (Q_L = I3, R_L = I2) balance both.",
    )
    plt.close(fig)

    # Fig. 4.4–4.6: Example 4.3.2.
    ex = example_4_3_2(d)
    T = ex["T"]
    numbers["fig4_6"] = {
        "T_s": T * dt,
        "zmp_diff_T+1_m": ex["diff_T1"],
        "zmp_diff_T+2_m": ex["diff_T2"],
        "zmp_diff_T+3_m": ex["diff_T3"],
        "dissertation_T+1_m": -1.2e-6,
    }
    numbers["fig4_4_modifications"] = [
        {"T_s": k * dt, "t0": t0, "from_s": (k + t0) * dt, "m_m": m} for k, t0, m in ex["mod"].m
    ]
    fig, axes = plt.subplots(2, 1, figsize=(9, 7), sharex=True)
    for ax, key, title in (
        (axes[0], "plain", "without modification of the reference ZMP"),
        (axes[1], "mod", "with modification (step modification, Satz 4.3.1)"),
    ):
        run = ex[key]
        ax.plot(tw, p_walk[:, 1] * 1e3, "k--", lw=0.8, label="reference ZMP")
        if key == "mod":
            ax.plot(tw, run.p_ref[:, 1] * 1e3, "m", lw=1.2, label="modified reference ZMP")
        ax.plot(tt, run.x[:, 2, 1] * 1e3, "r", lw=0.9, label="estimated ZMP")
        ax.plot(tt, run.x[:, 0, 1] * 1e3, "g", lw=0.9, label="estimated CoM")
        for tdist, _ in EXAMPLE_4_3_2:
            ax.axvline(tdist, color="0.6", lw=0.6)
        ax.set(ylabel="y [mm]", title=title, xlim=(1.4, 3.2))
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="lower left")
    axes[-1].set_xlabel("time [s]")
    fig.subplots_adjust(bottom=0.13)
    _save(
        fig,
        out / "fig4_4.png",
        "Cf. dissertation Fig. 4.4 (Example 4.3.2), lateral axis: measured CoM disturbances "
        "−5 mm at 1.7 s, +3 mm at 2.0 s, −7 mm at 2.05 s (grey lines). Bottom: reference "
        "modified from the next support change (1.95 s, 2.3 s).",
    )
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(8, 4.6))
    for key, style, label in (("plain", "b", "without modification"), ("mod", "r", "with")):
        run = ex[key]
        ax.plot(tw, (run.p_ref[:, 1] - run.x[:-1, 2, 1]) * 1e3, style, lw=0.9, label=label)
    ax.set(xlabel="time [s]", ylabel="p̂_ref − p̂ (y) [mm]", xlim=(1.4, 3.2), title="cf. Fig. 4.5")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.subplots_adjust(bottom=0.18)
    _save(
        fig,
        out / "fig4_5.png",
        "Cf. dissertation Fig. 4.5: difference between the (modified) reference ZMP and the "
        "estimated ZMP, without and with modification, Example 4.3.2.",
    )
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(8, 4.6))
    ks = np.arange(T - 3, T + 8)
    ax.plot(ks * dt, ex["zmp_diff"][ks] * 1e3, "ro-", lw=0.9)
    lines = [
        f"{lab} ({(T + i) * dt:.2f} s): {ex['zmp_diff'][T + i] * 1e3:+.5f} mm"
        for i, lab in ((1, "T+1"), (2, "T+2"), (3, "T+3"))
    ]
    ax.text(
        0.03,
        0.95,
        "\n".join(lines),
        transform=ax.transAxes,
        va="top",
        fontsize=9,
        bbox={"boxstyle": "round", "fc": "white", "ec": "0.7"},
    )
    ax.set(
        xlabel="time [s]",
        ylabel="p̂ (modified) − p (undisturbed) (y) [mm]",
        title="cf. Fig. 4.6 (disturbance at T = 1.70 s)",
    )
    ax.grid(alpha=0.3)
    fig.subplots_adjust(bottom=0.18)
    _save(
        fig,
        out / "fig4_6.png",
        "Cf. dissertation Fig. 4.6: estimated ZMP with modification minus undisturbed ZMP around "
        "the −5 mm CoM disturbance at T = 1.7 s: zero at T+2 (eq. 4.7), tiny at T+1 "
        "(dissertation: about −0.0012 mm), diverging from T+3.",
    )
    plt.close(fig)

    numbers["design"] = {
        "G_I": d.G_I,
        "G_x": d.G_x.tolist(),
        "spectral_radius": d.spectral_radius,
        "observer_spectral_radius": d.observer_spectral_radius,
    }
    (out / "figures.json").write_text(json.dumps(numbers, indent=2, default=float) + "\n")
    return numbers


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", type=Path, default=Path("out/figures"), help="output folder")
    parser.add_argument("--params", type=Path, default=None, help="controller parameter file")


def run(args: argparse.Namespace) -> int:
    from walk_control.core.params import ParameterError

    try:
        params = load_controller_params(args.params)
    except ParameterError as exc:
        print(f"nao-walk figures: {exc}")
        return 2
    numbers = make_figures(args.out, params)
    print(json.dumps({k: numbers[k] for k in ("fig2_4", "fig4_3", "fig4_6")}, indent=2))
    print(f"figures written to {args.out}")
    return 0
