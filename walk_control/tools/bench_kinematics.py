"""``nao-walk bench kinematics``: per-call times of the leg IK and of FK + CoM.

Prints median and 99th percentile over many calls on varied walking-like targets (targets
≤ 100 µs for both legs' IK and ≤ 50 µs for FK + CoM per cycle). Numbers only, never a
pass/fail on timing.
"""

from __future__ import annotations

import argparse
import time
from collections import Counter

import numpy as np


def _stats(samples: list[float]) -> str:
    a = np.asarray(samples) * 1e6
    return f"median {np.median(a):7.1f} us   p99 {np.percentile(a, 99):7.1f} us   (n={len(a)})"


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="nao-walk bench kinematics", description=__doc__)
    parser.add_argument("-n", "--calls", type=int, default=5000, help="calls per benchmark")
    args = parser.parse_args(argv)
    n = max(10, args.calls)

    from walk_control.core.kinematics import NaoKinematics
    from walk_control.core.leg_ik import LegIK
    from walk_control.core.walking_pose import initial_walking_pose

    t0 = time.perf_counter()
    kin = NaoKinematics()
    ik = LegIK(kin)
    print(f"model load: {1e3 * (time.perf_counter() - t0):.1f} ms (once)")
    q0 = initial_walking_pose(0.26)
    base_l = kin.sole_pose_in_torso(q0, "left").copy()
    base_r = kin.sole_pose_in_torso(q0, "right").copy()

    rng = np.random.default_rng(0)
    targets = []
    for _ in range(n):  # steps of up to ±4 cm, lifts up to 2 cm, turns up to ±0.3 rad
        L, R = base_l.copy(), base_r.copy()
        L[:3, 3] += rng.uniform([-0.04, -0.01, 0.0], [0.04, 0.02, 0.02])
        R[:3, 3] += rng.uniform([-0.04, -0.02, 0.0], [0.04, 0.01, 0.02])
        yaw = rng.uniform(-0.3, 0.3)
        for T, s in ((L, 1.0), (R, -1.0)):
            c, sn = np.cos(s * yaw), np.sin(s * yaw)
            T[:3, :3] = [[c, -sn, 0.0], [sn, c, 0.0], [0.0, 0.0, 1.0]]
        targets.append((L, R))

    times, n_ok, reasons, worst_yaw = [], 0, Counter(), 0.0
    for L, R in targets:
        t = time.perf_counter()
        res = ik.solve(L, R)
        times.append(time.perf_counter() - t)
        n_ok += res.reachable
        reasons.update(res.reasons)
        worst_yaw = max(worst_yaw, *map(abs, res.yaw_residual))
    print(f"leg IK, both legs (solve):      {_stats(times)}   reachable {n_ok}/{n}")
    print(f"  flags: {dict(reasons)}; max yaw left by the shared HipYawPitch {worst_yaw:.4f} rad")

    stack_l = np.stack([t[0] for t in targets])
    stack_r = np.stack([t[1] for t in targets])
    t = time.perf_counter()
    ik.solve_batch(stack_l, stack_r)
    dt = time.perf_counter() - t
    print(f"leg IK, batch of {n}:          {1e6 * dt / n:7.2f} us per pose")

    names = list(q0)
    qs = []
    for _ in range(n):
        q = dict(q0)
        for name in names:
            q[name] += float(rng.normal(0.0, 0.02))
        qs.append(q)
    times = []
    for q in qs:  # distinct q every call: no cache hits
        t = time.perf_counter()
        st = kin.state(q)
        st.com_in_sole("left")
        times.append(time.perf_counter() - t)
    print(f"FK + CoM + both soles (dict q): {_stats(times)}")
    arrays = [np.array([q[k] for k in names]) for q in qs]
    from walk_control.core.robot_model import BODY_JOINTS

    if names == list(BODY_JOINTS):
        times = []
        for a in arrays:
            t = time.perf_counter()
            kin.com_in_torso(a)
            times.append(time.perf_counter() - t)
        print(f"FK + CoM + both soles (array):  {_stats(times)}")
    return 0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Allow ``python -m``-style use through the dispatcher's conventions as well."""
    parser.add_argument("rest", nargs=argparse.REMAINDER)


def run(args: argparse.Namespace) -> int:
    return main(list(args.rest))


if __name__ == "__main__":
    import sys

    sys.exit(main(sys.argv[1:]))
