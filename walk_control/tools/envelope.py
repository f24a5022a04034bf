"""The velocity commands the gait sustains: constant commands walked in the ROS-free loop.

``python -m walk_control.tools.envelope [--duration 10] [v_x,v_y,omega ...]`` walks each
command (default: a grid of forward/backward, sideways and turning combinations) for
``--duration`` seconds with the command filter opened wide (so the command reaches the
pattern generator unclamped) and prints, per command, whether the robot fell and the
achieved body-frame velocity over the second half of the walk. The ``cmd_limits`` in
``config/walk.yaml`` and the envelope of :mod:`walk_control.core.velocity_command` come
from these numbers (docs/operations.md, Commands).

``--surface``: instead, the most demanding commands the shipped filter accepts — the 26
directions of the cube (axes, edges, corners; each axis in units of its limit) scaled onto
the shipped ``cmd_limits`` ellipsoid — each checked per axis with the tolerance of
``nao-walk experiment speed``: no fall and every commanded axis within 10 % (an axis
commanded 0 within 0.01 m/s or 0.05 rad/s). Per axis, not the experiment's translation
norm: a combined command must also turn at its rate. The turning rate is the least-squares slope of
the yaw over the second half (its end points alone swing ±5 % with the step phase in a 4 s
window).
"""

from __future__ import annotations

import argparse
import math
import sys

import numpy as np

from walk_control.core.velocity_command import VelocityCommandParams

WIDE = VelocityCommandParams(v_x=1.0, v_y=1.0, omega=5.0, v_x_backward=1.0, timeout=60.0)

GRID = (
    (0.20, 0.0, 0.0),
    (0.25, 0.0, 0.0),
    (-0.10, 0.0, 0.0),
    (-0.15, 0.0, 0.0),
    (0.0, 0.05, 0.0),
    (0.0, 0.08, 0.0),
    (0.0, 0.0, 0.5),
    (0.0, 0.0, 0.8),
    (0.25, 0.0, -0.5),
    (0.20, 0.0, -0.5),
    (0.15, 0.0, -0.3),
    (0.10, 0.0, -0.25),
    (0.10, 0.025, 0.0),
    (0.14, 0.035, 0.0),
    (0.07, 0.0, 0.25),
    (0.10, 0.0, 0.25),
)


def achieved(log, t0: float) -> tuple[float, float, float]:
    """Mean body-frame (v_x, v_y, ω) of the torso after ``t0`` [s]."""
    t = np.asarray(log.t)
    keep = t >= t0
    if keep.sum() < 10:
        return (math.nan, math.nan, math.nan)
    xy = np.asarray(log.torso_true)[keep, :2]
    yaw = np.unwrap(np.asarray(log.yaw_true)[keep])
    tk = t[keep]
    v = np.gradient(xy, tk, axis=0)
    c, s = np.cos(yaw), np.sin(yaw)
    vb = np.stack([c * v[:, 0] + s * v[:, 1], -s * v[:, 0] + c * v[:, 1]], axis=1)
    w = np.polyfit(tk, yaw, 1)[0]  # the slope: the step phase at the ends does not count
    return float(vb[:, 0].mean()), float(vb[:, 1].mean()), float(w)


def surface_commands(
    shipped: VelocityCommandParams | None = None,
) -> list[tuple[float, float, float]]:
    """The 26 cube directions scaled onto the ``cmd_limits`` ellipsoid (default: shipped),
    and with a fast-forward region the 9 forward directions of its own limits scaled onto
    the envelope (the union)."""
    import itertools

    from walk_control.core.velocity_command import envelope_clamp

    shipped = shipped or VelocityCommandParams.from_file()
    out = []
    if shipped.fast_v_x > 0.0:
        fast = (shipped.fast_v_x, shipped.fast_v_y, shipped.fast_omega)
        for a, b in itertools.product((-1.0, 0.0, 1.0), repeat=2):
            raw = (10.0 * fast[0], 10.0 * a * fast[1], 10.0 * b * fast[2])
            cmd, _ = envelope_clamp(shipped, *raw)
            out.append(tuple(round(v, 4) for v in cmd))
    for d in itertools.product((-1.0, 0.0, 1.0), repeat=3):
        if any(d):  # the direction in units of each axis' limit, then onto the surface
            v_x_lim = shipped.v_x if d[0] >= 0 else shipped.v_x_backward
            lims = (v_x_lim, shipped.v_y, shipped.omega)
            raw = (10.0 * v * lim for v, lim in zip(d, lims, strict=True))
            cmd, _ = envelope_clamp(shipped, *raw)
            out.append(tuple(round(v, 4) for v in cmd))
    return list(dict.fromkeys(out))  # the fast region's axis point is also the cube's


def tracks(cmd: tuple[float, float, float], got: tuple[float, float, float]) -> bool:
    """Every axis within the speed experiment's tolerance (10 %), or near 0 when commanded
    0 — per axis (the experiment's norm over the translation would not see the turning)."""
    from walk_control.experiments.speed import TOLERANCE

    for c, a, zero_tol in zip(cmd, got, (0.01, 0.01, 0.05), strict=True):
        if not math.isfinite(a):
            return False
        if c == 0.0:
            if abs(a) > zero_tol:
                return False
        elif abs(a - c) > TOLERANCE * abs(c):
            return False
    return True


def walk(cmd: tuple[float, float, float], duration: float) -> tuple[bool, float, tuple]:
    from walk_control.walk_loop import run_walk

    log = run_walk(lambda t: cmd, duration, command_limits=WIDE)
    fall_t = log.fall_time if log.fell else math.nan
    return log.fell, fall_t, achieved(log, duration / 2)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--duration", type=float, default=10.0)
    p.add_argument(
        "--surface",
        action="store_true",
        help="the 26 directions on the shipped cmd_limits ellipsoid, with the tracking rule",
    )
    p.add_argument(
        "--limits",
        metavar="KEY=VALUE",
        nargs="+",
        default=[],
        help="with --surface: try these cmd_limits (e.g. exponent=1.5 fast_v_x=0.32) instead "
        "of the shipped ones",
    )
    p.add_argument(
        "--only-fast", action="store_true", help="with --surface: only the fast region's points"
    )
    p.add_argument("commands", nargs="*", help="v_x,v_y,omega (default: a grid)")
    args = p.parse_args(argv)
    cmds = [tuple(float(v) for v in c.split(",")) for c in args.commands]
    if not cmds and args.surface:
        import dataclasses

        kv = dict(item.split("=", 1) for item in args.limits)
        limits = dataclasses.replace(
            VelocityCommandParams.from_file(), **{k: float(v) for k, v in kv.items()}
        )
        cmds = surface_commands(limits)
        if args.only_fast:
            cmds = [c for c in cmds if c[0] > limits.v_x]
    if not cmds:
        cmds = surface_commands() if args.surface else list(GRID)
    print(f"{'command (v_x, v_y, ω)':>26}  fell   at [s]   achieved (v_x, v_y, ω) 2nd half")
    bad = 0
    for cmd in cmds:
        fell, t_fall, got = walk(cmd, args.duration)
        ok = not fell and tracks(cmd, got)
        bad += not ok
        print(
            f"({cmd[0]:+.3f}, {cmd[1]:+.3f}, {cmd[2]:+.3f})  {'FELL' if fell else 'ok  '}  "
            f"{t_fall:6.2f}   ({got[0]:+.3f}, {got[1]:+.3f}, {got[2]:+.3f})"
            f"  {'tracks' if ok else 'MISSES'}",
            flush=True,
        )
    print(f"{len(cmds) - bad} of {len(cmds)} commands walked and tracked", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
