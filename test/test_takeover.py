"""Take-over of the walk's state by a restarted node (docs/operations.md, Restarts): what the
nodes publish (``/walk/pattern_state``, ``/walk/controller_state``) is enough for a new stage
to continue the walk bit for bit."""

from __future__ import annotations

import json

import numpy as np
import pytest
from sensor_msgs.msg import JointState

from walk_control.core.kinematics import NaoKinematics
from walk_control.core.rotations import pose_to_matrix
from walk_control.core.stages import (
    ControllerStage,
    FeedbackParams,
    Measurement,
    PatternStage,
    SampleFeet,
    load_walk_params,
)
from walk_control.core.walking_pose import initial_walking_pose
from walk_control.nodes.wire.controller_state import (
    CONTROLLER_STATE_NAMES,
    controller_state_values,
    controller_takeover_from_msg,
)
from walk_control.nodes.wire.pattern_state import pattern_state_from_msg, pattern_state_msg


def _command(k: int) -> tuple[float, float, float]:
    if k < 100:
        return (0.0, 0.0, 0.0)
    return (0.15, 0.0, -0.2) if k < 500 else (0.05, 0.04, 0.0)


def test_pattern_stage_taken_over_from_its_message_continues_bit_for_bit() -> None:
    params = load_walk_params()
    a = PatternStage(params)
    b: PatternStage | None = None
    rows = 0
    for k in range(900):
        ref_a, tl_a = a.tick(k, _command(k))
        if k == 420:  # mid-walk, through the wire message and JSON
            msg = pattern_state_msg(k * 10_000_000, {"stage": a.snapshot()})
            stamp, state = pattern_state_from_msg(msg)
            assert stamp == k * 10_000_000
            b = PatternStage(params)
            b.take_over(state["stage"])
            # a modification decided after the snapshot, applied to both
            f = next(f for f in a.plan.footsteps() if f.k_land > k + 20)
            for st in (a, b):
                st.apply_modification(f.side, f.k_land, f.xy + np.array([0.012, -0.02]))
        elif b is not None:
            ref_b, tl_b = b.tick(k, _command(k))
            assert np.array_equal(ref_a, ref_b), k
            assert tl_a.rows() == tl_b.rows(), k
            assert a.phase_name(k) == b.phase_name(k)
            rows += 1
    assert rows == 479


def test_pattern_stage_refuses_a_malformed_snapshot_and_stays_unchanged() -> None:
    st = PatternStage(load_walk_params())
    st.tick(0, (0.0, 0.0, 0.0))
    before = st.snapshot()
    for bad in ({}, {"planner": {"segments": []}}, {"planner": 5, "last_command": [0, 0, 0]}):
        with pytest.raises(ValueError):
            st.take_over(bad)
    snap = json.loads(json.dumps(before))
    snap["planner"]["segments"][0]["left"][2] = float("nan")
    with pytest.raises(ValueError):
        st.take_over(snap)
    assert st.snapshot() == before
    with pytest.raises(ValueError):
        pattern_state_from_msg(pattern_state_msg(0, {}).__class__(frame_id="[1, 2]"))


def _state_msg(values: list[float]) -> JointState:
    return JointState(name=list(CONTROLLER_STATE_NAMES), position=values)


@pytest.mark.parametrize("delay", [0, 1, 3])
def test_controller_stage_taken_over_from_controller_state_continues_bit_for_bit(
    delay: int,
) -> None:
    """Observer on: noisy FSR forces under a standing robot move the model every tick (the
    observer error depends on the delayed state); at tick 300 a new stage takes over from the
    last ``delay + 1`` messages and makes the identical steps."""
    kin = NaoKinematics()
    # a small observer gain: this fake robot does not move, a full gain would drive the model
    # away from its constant readings
    fb = FeedbackParams(measurement_delay=delay, observer_gain_scale=0.05)
    a = ControllerStage(feedback=fb, kinematics=kin)
    pattern = PatternStage(load_walk_params())
    q = initial_walking_pose(0.26)
    left = pose_to_matrix(np.array([0.0, 0.05, 0, 0, 0, 0]))
    right = pose_to_matrix(np.array([0.0, -0.05, 0, 0, 0, 0]))
    feet = SampleFeet("left", left, right, None)
    rng = np.random.default_rng(4)
    sent: list[list[float]] = []
    b: ControllerStage | None = None
    for k in range(420):
        ref, _ = pattern.tick(k, (0.0, 0.0, 0.0))
        fsr = np.full(8, 6.5) + rng.normal(0.0, 2.0, 8)
        m = Measurement(q, np.array([0.0, 0.0, 0.0, 1.0]), np.array([0.0, 0.0, 9.81]), fsr)
        if k == 300:
            kept = [controller_takeover_from_msg(_state_msg(v)) for v in sent[-(delay + 1) :]]
            b = ControllerStage(feedback=fb, kinematics=kin)
            b.take_over(k, [x for x, _ in kept], kept[-1][1])
        out_a = a.step_sample(ref, feet, m)
        sent.append(controller_state_values(out_a))
        if b is not None:
            out_b = b.step_sample(ref, feet, m)
            assert out_b.k == out_a.k
            assert np.array_equal(out_a.state_next, out_b.state_next), k
            assert np.array_equal(out_a.error, out_b.error), k
    assert np.abs(np.array(sent)[:, 2:4]).max() > 1e-4  # the model did move (CoM velocity)


def test_controller_state_without_integral_is_not_taken_over() -> None:
    vals = [0.0] * len(CONTROLLER_STATE_NAMES)
    vals[CONTROLLER_STATE_NAMES.index("int_x")] = float("nan")  # e.g. the MPC's message
    with pytest.raises(ValueError, match="integral"):
        controller_takeover_from_msg(_state_msg(vals))
