"""The velocity commands the gait sustains: constant commands walked in the ROS-free loop.

``python -m walk_control.tools.envelope [--duration 10] [v_x,v_y,omega ...]`` walks each
command (default: a grid of forward/backward, sideways and turning combinations) for
``--duration`` seconds with the command filter opened wide (so the command reaches the
pattern generator unclamped) and prints, per command, whether the robot fell and the
achieved body-frame velocity over the second half of the walk. The ``cmd_limits`` in
``config/walk.yaml`` and the envelope of :mod:`walk_control.core.velocity_command` come
from these numbers (docs/operations.md, Commands).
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
    w = (yaw[-1] - yaw[0]) / (tk[-1] - tk[0])
    return float(vb[:, 0].mean()), float(vb[:, 1].mean()), float(w)


def walk(cmd: tuple[float, float, float], duration: float) -> tuple[bool, float, tuple]:
    from walk_control.walk_loop import run_walk

    log = run_walk(lambda t: cmd, duration, command_limits=WIDE)
    fall_t = log.fall_time if log.fell else math.nan
    return log.fell, fall_t, achieved(log, duration / 2)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--duration", type=float, default=10.0)
    p.add_argument("commands", nargs="*", help="v_x,v_y,omega (default: a grid)")
    args = p.parse_args(argv)
    cmds = [tuple(float(v) for v in c.split(",")) for c in args.commands] or list(GRID)
    print(f"{'command (v_x, v_y, ω)':>26}  fell   at [s]   achieved (v_x, v_y, ω) 2nd half")
    for cmd in cmds:
        fell, t_fall, (ax, ay, aw) = walk(cmd, args.duration)
        print(
            f"({cmd[0]:+.3f}, {cmd[1]:+.3f}, {cmd[2]:+.3f})  {'FELL' if fell else 'ok  '}  "
            f"{t_fall:6.2f}   ({ax:+.3f}, {ay:+.3f}, {aw:+.3f})",
            flush=True,
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
