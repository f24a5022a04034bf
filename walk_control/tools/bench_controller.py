"""Benchmark: controller + observer + step modification per 10 ms cycle, both axes.

Each cycle: observer error from a (noisy) measurement of the plant (4.5), one controller step
(3.38 / 4.6) and one step-modification lookup ``m = G_e,t0 e`` (4.30) applied to the
controller's reference buffer (4.8–4.10). Prints median and p99 over ``--cycles`` cycles.
Target (issue 2): median ≤ 50 µs, p99 ≤ 200 µs. Timing is printed, never asserted.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from walk_control.core.observer import Observer
from walk_control.core.preview_control import (
    ZmpIpController,
    design,
    load_controller_params,
    preview_windows,
)
from walk_control.core.step_modification import modification
from walk_control.tools.figures import walking_reference


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="nao-walk bench controller", description=__doc__)
    parser.add_argument("--cycles", type=int, default=20000)
    parser.add_argument("--N", type=int, default=None, help="preview samples (default: file)")
    parser.add_argument("--json", action="store_true", help="print one JSON line only")
    args = parser.parse_args(argv)
    overrides = {} if args.N is None else {"preview_samples": args.N}
    d = design(load_controller_params(None, overrides))
    _, p_ref = walking_reference(d.params.dt)
    W = preview_windows(p_ref, d.N)
    rng = np.random.default_rng(0)
    noise = rng.normal(0.0, 1e-4, size=(args.cycles, 2, 2))
    ctrl, obs = ZmpIpController(d), Observer(d)
    ctrl.reset(p_ref[0], p_ref[0])
    t0 = min(20, d.N + 1)
    times = np.empty(args.cycles)
    clock = time.perf_counter_ns
    for k in range(args.cycles):
        w = W[k % W.shape[0]]
        if k % W.shape[0] == 0:
            ctrl.reset(p_ref[0], p_ref[0])
        x = ctrl.state  # the measurement source is outside the timed region
        com_meas = x[0] + noise[k, 0]
        zmp_meas = x[2] + noise[k, 1]
        start = clock()
        e = obs.error(ctrl.state, com_meas, zmp_meas)
        ctrl.step(w, e)
        m = modification(d, e, t0)
        ctrl.modify_reference(m, t0)
        times[k] = clock() - start
    us = times / 1e3
    result = {
        "benchmark": "controller+observer+modification, both axes",
        "N": d.N,
        "cycles": args.cycles,
        "median_us": float(np.median(us)),
        "p99_us": float(np.percentile(us, 99)),
        "max_us": float(us.max()),
        "target": "median <= 50 us, p99 <= 200 us",
    }
    if args.json:
        print(json.dumps(result))
    else:
        print(
            f"controller + observer + modification (both axes, N = {d.N}), "
            f"{args.cycles} cycles: median {result['median_us']:.1f} us, "
            f"p99 {result['p99_us']:.1f} us, max {result['max_us']:.1f} us "
            f"(target median <= 50 us, p99 <= 200 us)"
        )
    return 0
