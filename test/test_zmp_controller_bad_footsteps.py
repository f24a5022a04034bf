"""The controller with a malformed ``/walk/footsteps`` and no other for its tick: the tick is
computed with the last good timeline (contracts.md, Bad input) — it used to fail
(``UnboundLocalError``: no timeline), publish nothing, and the lockstep graph waited for that
tick for ever (the fuzz test's stall at 13.85 s)."""

from __future__ import annotations

import math

import numpy as np
from ros_helpers import spin_until
from test_node_zmp_controller import (
    FOOT_Y,
    TICK_NS,
    Driver,
    _scenario,
    footsteps_path,
    reference_path,
    sensor_msgs,
    sole,
)


def test_malformed_footsteps_use_the_last_timeline(ros) -> None:
    from walk_control.nodes.zmp_controller import ZmpControllerNode

    executor, add = ros
    node = add(ZmpControllerNode())
    drv = add(Driver())
    assert spin_until(executor, drv.ready, 10.0)
    n1 = node.stage.params.preview_samples + 1
    rng = np.random.default_rng(5)
    keys = [("l_sole", 0, sole(0.0, FOOT_Y)), ("r_sole", 0, sole(0.0, -FOOT_Y))]
    for k in range(4):
        ns = k * TICK_NS
        s = _scenario(k, rng)
        steps = footsteps_path(keys, ns)
        if k == 2:  # malformed, and no other comes for this tick
            steps.poses[0].pose.position.x = math.nan
        ref = np.column_stack([np.linspace(0, 0.02, n1), np.full(n1, 0.01)])
        js, imu, raw = sensor_msgs(ns, s["q"], s["quat"], s["acc"], s["fsr"])
        drv.pubs["/walk/footsteps"].publish(steps)
        drv.pubs["/walk/zmp_reference"].publish(reference_path(ref, ns))
        drv.pubs["/joint_states"].publish(js)
        drv.pubs["/imu"].publish(imu)
        drv.pubs["/fsr/raw"].publish(raw)
        assert spin_until(executor, lambda n=k + 1: len(drv.state) >= n, 10.0), (
            k,
            node.counters,
        )
    print("counters:", {k: v for k, v in node.counters.items() if v})
    assert node.counters["compute_errors"] == 0 and node.counters["skipped"] == 0
    assert node.counters["bad_footsteps"] >= 1
    got = np.array([m.position for m in drv.state])
    assert np.all(np.isfinite(got[:, :6]))
