"""Fuzzing the walking lockstep graph: malformed messages on every input topic of every node.

The graph runs as processes (each node as ``ros2 run`` starts it) and walks forward; a fuzzer
node publishes, per tick and topic, malformed messages (NaN, ±inf, 1e308, empty and
wrong-length arrays, unknown joint names, zero and non-unit quaternions, stamps in the past,
the future and at zero, malformed JSON on the ``/sim/*`` topics, huge strings) — at least
``TARGET`` per topic. Checked (contracts.md, Rejection rules): no node dies or logs a
traceback, no non-finite or out-of-limit value reaches ``/joint_commands`` from the walk, the
rejections are counted in ``/diagnostics``, the robot does not fall — and the walk is the
same walk as without the fuzzer (the same seed, run first): no forged message changed any
message the walk published (docs/operations.md, Fuzzing).

The fuzzer is paced by the simulation, not the wall clock: for every tick it sees it sends
``PER_TICK`` malformed messages per topic (the ticks it did not see are made up at the next
one), so the count per topic is ``PER_TICK`` x the ticks walked whatever the machine's speed,
and the walk is long enough for ``TARGET`` per topic. The default run is short (~15 s sim);
``FUZZ_SOAK_S=<seconds of sim time>`` runs the soak (``make fuzz-soak``).
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
import pytest

from walk_control.tools.fuzz import PER_TICK, START_TICK, compare, run_walk

pytestmark = pytest.mark.slow

SOAK_S = float(os.environ.get("FUZZ_SOAK_S", "0") or 0)
TARGET = 2500  # per topic in the default run
#: [s sim] the default walk: TARGET per topic from START_TICK on, plus 1 s of margin (the
#: fuzzer sees the last ticks after the bridge stepped them)
WALK_S = SOAK_S or max(15.0, (START_TICK + math.ceil(TARGET / PER_TICK)) / 100 + 1.0)


def _counter(diag: dict[str, dict[str, str]], node: str, *keys: str) -> int:
    values = diag.get(node, {})
    return sum(int(values.get(k, "0")) for k in keys)


def test_fuzz_every_input_topic_of_the_walking_graph(tmp_path: Path) -> None:
    from walk_control.core.kinematics import NaoKinematics
    from walk_control.core.robot_model import BODY_JOINTS

    base = int(os.environ.get("ROS_DOMAIN_ID", "120"))
    domain = (base + 7) % 200 + 1
    # the same walk (same seed) without the fuzzer: lockstep is deterministic, so every
    # message of the fuzzed walk must be the same (walk_control.tools.fuzz)
    _, clean = run_walk(tmp_path / "clean", WALK_S, fuzz=False, record=True, domain_id=domain)
    run, fz = run_walk(tmp_path / "fuzzed", WALK_S, record=True, domain_id=domain)
    rep = run.report
    print(f"\nsent per topic: {fz.sent}")
    print(
        f"fell={rep['fell']} duration {rep['duration_s']:.1f} s, wall {rep['wall_time_s']:.0f} s"
    )
    for name, values in sorted(fz.diagnostics.items()):
        shown = {k: v for k, v in values.items() if v not in ("0", "0.0") and "ms" not in k}
        print(f"  {name}: {shown}")
    for name, ex in run.exits.items():
        print(f"  exit {name}: {ex}")
    # at least the required number per input topic
    need = TARGET if not SOAK_S else 0
    assert min(fz.sent.values()) >= need, fz.sent
    # no node died, every one ended cleanly, none logged a traceback
    assert all(ex.clean for ex in run.exits.values()), run.exits
    for log in (tmp_path / "fuzzed" / "logs").glob("*.log"):
        text = log.read_text(errors="replace")
        assert "Traceback" not in text, f"{log.name}: {text[text.find('Traceback') :][:2000]}"
    # the robot walked on: the bridge's sim time (the collector in this loaded process may
    # not have taken the last messages before the graph stopped)
    bridge = fz.diagnostics.get("sim_bridge", {})
    # every tick stepped on the walk's own command: a forged one with the tick's stamp (an
    # empty JointState stepped 24-28 ticks per run, the walk's command then came late) never
    assert int(bridge.get("late_commands", "0")) == 0, bridge
    bridge_t = float(bridge.get("time", "nan"))
    print(f"bridge sim time {bridge_t:.2f} s, collected {rep['duration_s']:.2f} s")
    assert not rep["fell"] and bridge_t >= WALK_S - 0.5
    # no forged message changed the walk: the walk's messages of every tick both records
    # have are those of the clean run (the first difference names the tick and the topics in
    # the order of the chain: the first one's producer is the node a forged message reached)
    assert clean.record is not None and fz.record is not None
    inf = compare(clean.record, fz.record)
    print(f"compared per topic: {inf.compared}")
    assert inf.compared["/joint_commands"] > 200, inf.compared
    assert inf.first is None, (
        f"the fuzzed walk differs from the clean one from t = {inf.first[0] * 1e-9:.3f} s on "
        f"{inf.first[1]} ({ {t: len(v) for t, v in inf.differing.items()} } ticks differ; "
        f"largest joint command difference {inf.max_command_diff:.3g} rad)"
    )
    # the walk's joint commands: finite, inside the joint limits, every joint
    limits = NaoKinematics().joint_limits
    assert len(fz.commands) > 200  # those this loaded process received
    for names, q in fz.commands:
        assert names == list(BODY_JOINTS) and np.all(np.isfinite(q))
        for n, v in zip(names, q, strict=True):
            lo, hi = limits[n]
            assert lo - 1e-9 <= v <= hi + 1e-9, (n, v)
    # rejections counted on /diagnostics by the node that got them
    d = fz.diagnostics
    stamps = ("stamp_future", "stamp_past", "sync_dropped_late")
    assert _counter(d, "zmp_controller", "bad_joint_states", *stamps) > 0
    assert _counter(d, "zmp_controller", "bad_imu") > 0
    assert _counter(d, "zmp_controller", "bad_fsr") > 0
    assert _counter(d, "zmp_controller", "bad_reference") > 0
    assert _counter(d, "zmp_controller", "bad_footsteps") > 0
    assert _counter(d, "zmp_controller", "bad_foot_targets") > 0
    assert _counter(d, "swing_leg", "bad_controller_state") > 0
    assert _counter(d, "ik", "bad_targets") > 0
    assert _counter(d, "pattern_generator", "bad_modification_msgs") > 0
    assert _counter(d, "pattern_generator", "cmd_rejected") > 0
    assert _counter(d, "pattern_generator", "stamp_future", "stamp_past") > 0
    for node in ("zmp_controller", "swing_leg", "ik", "pattern_generator"):
        assert _counter(d, node, "bad_epoch") > 0, node
        assert _counter(d, node, "bad_takeover_msgs") > 0, node  # malformed requests
    assert _counter(d, "sim_bridge", "bad_disturbances", "bad_resets") > 0
    assert _counter(d, "sim_bridge", "cmd_unknown", "cmd_non_finite", "cmd_malformed") > 0
