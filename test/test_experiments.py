"""The Chapter 6 experiment runner: overrides, determinism, resume, searches, Ray, outputs."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from walk_control.core.params import ParameterError
from walk_control.experiments.overrides import build_loop_config, parse_set, validate
from walk_control.experiments.runner import RunStore, run_tasks
from walk_control.experiments.search import (
    FallQuantileSearch,
    FixedRuns,
    ImpulseBisection,
)
from walk_control.experiments.trial import RunSpec, classify_fall, run_trial

# -- overrides ---------------------------------------------------------------------------------


def test_overrides_parse_validate_and_reach_the_loop() -> None:
    """The brief's three examples parse, validate and land in the loop's parameters."""
    ov = validate(
        parse_set(
            [
                "zmp_controller.observer_gain_scale=0.3",
                "sim_bridge.actuator.delay_cycles=1",
                "swing_leg.step_modification.min_norm=0.005",
                "swing_leg.step_modification.enabled=false",
                "sim_bridge.push.direction=[0, 1, 0]",  # YAML ints → floats (ROS DOUBLE_ARRAY)
                "pattern_generator.step_in_place=true",
            ]
        )
    )
    assert ov["sim_bridge"]["push.direction"] == [0.0, 1.0, 0.0]
    cfg = build_loop_config(ov)
    assert cfg.feedback.observer_gain_scale == 0.3
    assert cfg.sim.actuator.delay_cycles == 1
    assert cfg.planner.modification.min_norm == 0.005
    assert cfg.sim.push.direction == (0.0, 1.0, 0.0)
    assert cfg.modification is False and cfg.step_in_place is True
    # no overrides: exactly what the loop loads by default
    from sim_bridge.params import load_sim_params
    from walk_control.core.mpc import load_mpc_params
    from walk_control.core.preview_control import load_controller_params
    from walk_control.core.stages import load_feedback_params, load_walk_params

    base = build_loop_config({})
    assert base.sim == load_sim_params()
    assert base.planner == load_walk_params()
    assert base.mpc == load_mpc_params() and base.controller_kind == "preview"
    assert base.feedback == load_feedback_params()
    assert base.controller == load_controller_params()
    assert base.modification is True


def test_tipping_and_the_shared_delay_reach_the_loop() -> None:
    """``swing_leg.tipping.*`` lands in the swing-leg stage's parameters; ``/**``'s
    ``measurement_delay`` reaches both the observer and the tipping observer, and a node-local
    copy is refused (it would split them)."""
    ov = validate(parse_set(["swing_leg.tipping.deadband=0.002", "/**.measurement_delay=2"]))
    cfg = build_loop_config(ov)
    assert cfg.planner.tipping.deadband == 0.002
    assert cfg.feedback.measurement_delay == 2 and cfg.planner.measurement_delay == 2
    with pytest.raises(ParameterError, match="measurement_delay"):
        validate(parse_set(["zmp_controller.measurement_delay=2"]))


def test_catch_step_reaches_the_loop() -> None:
    """``swing_leg.catch_step.*`` lands in the swing-leg stage's parameters (validated)."""
    ov = validate(parse_set(["swing_leg.catch_step.single_support=0.2"]))
    assert build_loop_config(ov).planner.catch.single_support == 0.2
    assert build_loop_config({}).planner.catch.enabled  # shipped on
    with pytest.raises(ParameterError, match="single_support"):
        build_loop_config(validate(parse_set(["swing_leg.catch_step.single_support=0.001"])))


def test_model_error_arms_differ_only_in_the_sensors() -> None:
    """6.4: both arms without orientation controller and step modification; "with sensors"
    is the shipped observer (joint CoM, FSR ZMP) with the sole-height estimate from the IMU,
    "without" neither."""
    from walk_control.experiments.setups import Options, model_error

    exp = model_error(Options(runs=1, duration=1.0, gait="walk"))
    cfgs = {t.specs[0].arm: build_loop_config(t.specs[0].overrides) for t in exp.tasks}
    with_, without = cfgs["walk-sensors"], cfgs["walk-no-sensors"]
    for cfg in (with_, without):
        assert cfg.use_imu_tilt is False and cfg.modification is False
        assert cfg.sim.left_sole_extra == 0.01
    fb = with_.feedback
    assert (fb.zmp_source, fb.com_source, fb.observer_gain_scale) == ("fsr", "joints", 0.1)
    assert with_.planner.sole_height.enabled and not without.planner.sole_height.enabled
    assert not without.feedback.observer_on


def test_obstacle_arms_differ_only_in_the_observer() -> None:
    """6.3: both arms estimate the ground's pitch under the feet, orientation controller and
    step modification off; "with observer": the accelerometer ZMP in the kinematic frame and no
    CoM measurement, "without": no observer."""
    from walk_control.experiments.setups import Options, obstacle

    exp = obstacle(Options(runs=1, duration=1.0))
    cfgs = {t.specs[0].arm: build_loop_config(t.specs[0].overrides) for t in exp.tasks}
    with_, without = cfgs["observer"], cfgs["no-observer"]
    for cfg in (with_, without):
        assert cfg.use_imu_tilt is False and cfg.modification is False
        assert cfg.planner.sole_pitch.enabled and cfg.sim.obstacle.kind == "step"
    fb = with_.feedback
    assert (fb.zmp_source, fb.com_source, fb.accelerometer_frame) == (
        "accelerometer",
        "none",
        "kinematic",
    )
    assert fb.observer_on and not without.feedback.observer_on


@pytest.mark.parametrize(
    ("item", "named"),
    [
        ("zmp_controller.observer_gain_scal=0.3", "zmp_controller.observer_gain_scal"),
        ("zmp_controller.observer_gain_scale=30", "zmp_controller.observer_gain_scale"),
        ("sim_bridge.actuator.delay_cycles=1.5", "sim_bridge.actuator.delay_cycles"),
        ("swing_leg.step_modification.min_norm=-1", "swing_leg.step_modification.min_norm"),
        ("zmp_controller.zmp_source=fsrr", "zmp_controller.zmp_source"),
        ("walk_node.q_e=1", "walk_node"),
        ("swing_leg.dt=0.02", "swing_leg.dt"),
        ("sim_bridge.push.direction=[0, 0, 0]", "sim_bridge.push.direction"),
        ("q_e", "q_e"),
    ],
)
def test_bad_override_is_a_clear_error(item: str, named: str) -> None:
    with pytest.raises(ParameterError) as exc:
        validate(parse_set([item]))
    assert named in str(exc.value)


def test_cli_refuses_a_bad_override(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    from walk_control.cli import main

    code = main(["experiment", "push", "--set", "swing_leg.nope=1", "--out", str(tmp_path)])
    assert code == 2
    assert "swing_leg.nope" in capsys.readouterr().err
    assert not (tmp_path / "push").exists()


# -- fall classification -------------------------------------------------------------------------


def test_classify_fall() -> None:
    t = np.arange(0.0, 2.0, 0.01)
    push = 0.5
    straight = np.where(t < push, 0.0, -((t - push) ** 2))  # pitches back ever faster
    imm, rev = classify_fall(t, np.zeros_like(t), straight, push, 1.5)
    assert imm is True and rev == pytest.approx(0.0, abs=1e-12)
    # tips back 0.2 rad, is caught (back to 0.05), then falls: changed direction first
    caught = np.interp(t, [0, push, 0.8, 1.1, 1.5], [0, 0, -0.2, -0.05, -0.8])
    imm, rev = classify_fall(t, np.zeros_like(t), caught, push, 1.5)
    assert imm is False and rev == pytest.approx(0.15, abs=0.02)  # 50 ms average: 0.133
    assert classify_fall(t, t, t, None, 1.5) == (None, pytest.approx(math.nan, nan_ok=True))
    assert classify_fall(t, t, t, 1.8, 1.5)[0] is None  # fell before the push


# -- one run: same seed, same result -------------------------------------------------------------


def _spec(seed: int, duration: float = 1.2, **sim: Any) -> RunSpec:
    ov = validate({"sim_bridge": {"init_offset_xy": 0.005, "init_offset_yaw": 0.01, **sim}})
    return RunSpec("test", "arm", 1, seed, ov, (0.1, 0.0, 0.0), duration)


def test_same_seed_same_result() -> None:
    spec = _spec(3, **{"imu.acc_noise": 0.05})
    cfg = build_loop_config(spec.overrides)
    a, b = run_trial(spec, cfg, full_trace=True), run_trial(spec, cfg, full_trace=True)
    strip = {"wall_s"}
    assert {k: v for k, v in a["record"].items() if k not in strip} == {
        k: v for k, v in b["record"].items() if k not in strip
    }
    for k in a["trace"]:
        np.testing.assert_array_equal(a["trace"][k], b["trace"][k])
    c = run_trial(dataclasses.replace(spec, seed=4), cfg, full_trace=True)
    assert not np.array_equal(a["trace"]["com_x"], c["trace"]["com_x"])  # the seed matters
    assert a["record"]["error"] is None and len(a["trace"]["t"]) == 120
    assert a["record"]["n_catching_steps"] == 0


# -- the runner with a fake executor (pure, fast) ---------------------------------------------


class FakeExecutor:
    """In-process stand-in: a run "falls" if its impulse exceeds ``threshold(spec)``."""

    def __init__(self, threshold: Any = lambda s: math.inf, capacity: int = 3) -> None:
        self.threshold = threshold
        self.capacity = capacity
        self.ran: list[RunSpec] = []
        self.pending: list[tuple[RunSpec, dict[str, Any]]] = []

    def submit(self, spec: RunSpec, cfg: Any) -> Any:
        impulse = spec.overrides.get("sim_bridge", {}).get("push.impulse", 0.0)
        fell = impulse > self.threshold(spec)
        handle = [spec, {"record": _record(spec, fell), "trace": {}}, False]
        self.pending.append(handle)
        return handle

    def wait(self, handles: Any, timeout: float) -> list[Any]:
        h = handles[0]  # one at a time, in submission order
        self.pending.remove(h)
        self.ran.append(h[0])
        return [h]

    def result(self, handle: Any) -> dict[str, Any]:
        return handle[1]

    def cancel(self, handle: Any) -> bool:
        if handle in self.pending:
            self.pending.remove(handle)
            return True
        return False

    def close(self) -> None:
        pass


def _no_config(spec: RunSpec) -> None:
    """The fake executor needs no loop parameters."""
    return None


def _record(spec: RunSpec, fell: bool) -> dict[str, Any]:
    return {
        "experiment": spec.experiment,
        "arm": spec.arm,
        "index": spec.index,
        "seed": spec.seed,
        "fell": fell,
        "fall_time": 1.0 if fell else None,
        "walked_s": spec.duration,
        "error": None,
    }


def _push_spec(impulse: float, j: int, arm: str = "a") -> RunSpec:
    ov = {
        "sim_bridge": {"push.impulse": impulse, "push.time": 1.0 + 0.1 * j},
        "swing_leg": {"step_modification.enabled": arm != "nomod"},  # arms differ by parameters
    }
    return RunSpec("grid", arm, j + 1, j, ov, (0.1, 0.0, 0.0), 2.0, event_time=1.0 + 0.1 * j)


def test_resume_skips_done_runs(tmp_path: Path) -> None:
    specs = [_push_spec(0.0, j) for j in range(4)]
    ex = FakeExecutor()
    first = run_tasks(
        [FixedRuns("a", specs)], RunStore(tmp_path), ex, progress=False, config=_no_config
    )
    assert first["ran"] == 4 and len(ex.ran) == 4
    lines = (tmp_path / "runs.jsonl").read_text().splitlines()
    assert len(lines) == 4 and all(json.loads(line)["key"] for line in lines)
    # interrupted half way: the store has two runs; started again, only two more are run
    (tmp_path / "runs.jsonl").write_text("\n".join(lines[:2]) + "\n" + lines[2][:20])
    ex2 = FakeExecutor()
    task = FixedRuns("a", specs)
    again = run_tasks([task], RunStore(tmp_path), ex2, progress=False, config=_no_config)
    assert again["resumed"] == 2 and again["ran"] == 2 and ex2.ran == specs[2:]
    assert task.done and len(task.results) == 4
    # a changed parameter is a different run
    other = [dataclasses.replace(specs[0], duration=3.0)]
    third = run_tasks(
        [FixedRuns("b", other)],
        RunStore(tmp_path),
        FakeExecutor(),
        progress=False,
        config=_no_config,
    )
    assert third["ran"] == 1 and third["resumed"] == 0


def test_bisection_finds_the_weakest_push_time() -> None:
    """Every push time must survive: the answer is the grid value below the smallest
    threshold; one fall decides a probe and its other runs are cancelled."""
    thresholds = [1.93, 1.37, 2.6, 1.55]  # per push time [N·s]
    task = ImpulseBisection("a/0", _push_spec, 4, hi=3.2, resolution=0.1)
    ex = FakeExecutor(lambda s: thresholds[s.index - 1], capacity=8)
    out = run_tasks([task], fresh_store(), ex, progress=False, config=_no_config)
    assert task.done and task.value == pytest.approx(1.3) and not task.at_least
    assert task.summary()["first_fall_impulse"] == pytest.approx(1.4)
    assert [p.impulse for p in task.probes] == pytest.approx([1.6, 0.8, 1.2, 1.4, 1.3])
    # probes 1.6 and 1.4 fell at push time 2: the runs behind it were cancelled, not run
    assert out["cancelled"] >= 2 and len(ex.ran) < 4 * len(task.probes)


def test_bisection_reports_at_least_the_upper_bound() -> None:
    task = ImpulseBisection("a/0", _push_spec, 2, hi=0.8, resolution=0.1)
    while not task.done:  # fed by hand: nothing ever falls
        for spec in task.wanted():
            task.feed(spec, _record(spec, False))
    assert task.value == pytest.approx(0.8) and task.at_least
    assert task.probes[-1].impulse == pytest.approx(0.8)  # the bound itself was tried


def test_fall_quantile_search_then_both_arms() -> None:
    """The smallest impulse (to the resolution) at which a third of the runs fall, then both
    arms at that impulse; the search arm's final runs are its last probe's runs."""
    thr = [0.9, 1.2, 1.5, 1.8, 2.1, 2.4]  # run i falls above thr[i]; 2 of 6 fall above 1.2

    def make(arm: str, impulse: float, i: int) -> RunSpec:
        return _push_spec(impulse, i, arm)

    task = FallQuantileSearch(
        "p", make, ["mod", "nomod"], "nomod", n=6, target=2, start=1.13, resolution=0.05
    )
    # the "mod" arm survives everything up to 2x the threshold
    ex = FakeExecutor(lambda s: thr[s.index - 1] * (2 if s.arm == "mod" else 1), capacity=4)
    run_tasks([task], fresh_store(), ex, progress=False, config=_no_config)
    s = task.summary()
    assert s["found"] and 1.2 < s["impulse"] <= 1.25 and s["below"] <= 1.2
    falls = {a: sum(r["fell"] for r in res.values()) for a, res in task.final_results.items()}
    assert falls == {"nomod": 2, "mod": 0}
    assert all(len(res) == 6 for res in task.final_results.values())


def fresh_store() -> RunStore:
    import tempfile

    return RunStore(Path(tempfile.mkdtemp(prefix="exp-test-")))


# -- Ray (a local instance) ---------------------------------------------------------------------


def test_local_ray_runs_a_tiny_experiment(tmp_path: Path) -> None:
    pytest.importorskip("ray")
    import ray

    from walk_control.experiments.runner import RayExecutor

    specs = [_spec(s, duration=0.3) for s in (1, 2)]
    ex = RayExecutor(jobs=1)
    try:
        assert ray.is_initialized() and ex.cpus == 1
        task = FixedRuns("arm", specs)
        out = run_tasks([task], RunStore(tmp_path), ex, progress=False)
    finally:
        ex.close()
    assert out["ran"] == 2 and out["errors"] == 0 and task.done
    assert [r["walked_s"] for r in task.results.values()] == [0.3, 0.3]
    assert len(list((tmp_path / "traces").glob("*.npz"))) == 2


class _SlowRay:
    """A stand-in for the ``ray`` module whose ``init`` fails ``failures`` times with Ray's
    start-up timeout (as it did once at load 19) before it works."""

    def __init__(self, failures: int) -> None:
        self.failures = failures
        self.inits: list[dict[str, Any]] = []
        self.shutdowns = 0
        self.up = False

    def is_initialized(self) -> bool:
        return self.up

    def init(self, **kwargs: Any) -> None:
        self.inits.append(kwargs)
        if len(self.inits) <= self.failures:
            raise Exception(
                "The current node timed out during startup. This could happen because some "
                "of the raylet failed to startup or the GCS has become overloaded."
            )
        self.up = True

    def shutdown(self) -> None:
        self.shutdowns += 1
        self.up = False

    def remote(self, **_: Any) -> Any:
        return lambda f: f

    def cluster_resources(self) -> dict[str, float]:
        return {"CPU": 1.0}


def test_ray_start_survives_a_slow_start_and_says_why_it_gives_up(monkeypatch) -> None:
    """Ray's start-up timing out (its fixed 30 s waits, on a loaded machine) does not end
    ``--executor ray``: it is tried again within ``start_timeout``; past that, one error
    that names the timeout, the load, Ray's error and what to change."""
    import sys

    from walk_control.experiments.runner import ExecutorStartError, RayExecutor

    slow = _SlowRay(failures=2)
    monkeypatch.setitem(sys.modules, "ray", slow)
    monkeypatch.delenv("RAY_gcs_server_port_wait_time_s", raising=False)
    ex = RayExecutor(jobs=1, start_timeout=60.0)
    assert ex.start_attempts == 3 and len(slow.inits) == 3 and slow.shutdowns == 2
    assert slow.inits[-1]["num_cpus"] == 1 and ex.owned
    import os

    assert os.environ["RAY_gcs_server_port_wait_time_s"] == "60"

    never = _SlowRay(failures=10**6)
    monkeypatch.setitem(sys.modules, "ray", never)
    with pytest.raises(ExecutorStartError) as err:
        RayExecutor(address="10.0.0.1:6379", start_timeout=0.5)
    text = str(err.value)
    print(text)
    assert "the Ray cluster at 10.0.0.1:6379 within 0.5 s" in text
    assert "load average" in text and "timed out during startup" in text
    assert "--ray-start-timeout" in text and "--executor processes" in text
    assert len(never.inits) >= 1 and never.shutdowns == len(never.inits)
    with pytest.raises(ValueError, match="start timeout"):
        RayExecutor(start_timeout=float("nan"))


# -- the command line: --quick outputs -----------------------------------------------------------

RUN_KEYS = {
    "key",
    "arm",
    "seed",
    "push.time",
    "fell",
    "fall_time",
    "immediate",
    "n_modifications",
    "max_modification_m",
    "max_tilt_deg",
    "distance_m",
}


def test_quick_push_writes_its_outputs(tmp_path: Path) -> None:
    """Both controllers, both arms, one short run each: records, report, table, plots."""
    from walk_control.cli import main

    args = ["experiment", "push", "--quick", "--runs", "1", "--no-graph-check", "--jobs", "1"]
    args += ["--push-time", "2.6", "--after", "1.0"]  # short runs
    both = [*args, "--controllers", "preview,mpc", "--out", str(tmp_path), "--no-progress"]
    assert main(both) == 0
    out = tmp_path / "push"
    lines = [json.loads(x) for x in (out / "runs.jsonl").read_text().splitlines()]
    arms = {"modification", "no-modification"}
    assert sorted((r["controller"], r["arm"]) for r in lines) == [
        (c, a) for c in ("mpc", "preview") for a in sorted(arms)
    ]
    for r in lines:
        assert RUN_KEYS <= set(r), RUN_KEYS - set(r)
        assert r["error"] is None and isinstance(r["fell"], bool)
        assert r["overrides"]["zmp_controller.controller"] == r["controller"]
        assert r["overrides"]["swing_leg.step_modification.enabled"] is (
            r["arm"] == "modification"
        )
    report = json.loads((out / "report.json").read_text())
    assert report["controllers"] == ["preview", "mpc"]
    assert set(report["arms"]) == {"preview", "mpc"}
    for controller, by_arm in report["arms"].items():
        assert set(by_arm) == arms
        for arm in by_arm.values():
            assert {"falls", "runs", "immediate_falls", "later_falls", "overrides"} <= set(arm)
            assert arm["runs"] == 1 and arm["controller"] == controller
    assert report["arms"]["mpc"]["modification"]["label"] == "with footstep adaptation"
    table = (out / "table.md").read_text()
    assert "Table 6.1 format" in table and "Table 6.2 format" in table
    # one table, the controllers side by side: every arm row has both controllers' counts
    head = next(line for line in table.splitlines() if line.startswith("| arm | overrides"))
    assert "preview: falls / runs" in head and "mpc: falls / runs" in head
    rows = [line for line in table.splitlines() if line.startswith("| with")]
    assert len(rows) == 2 and all(row.count("/1 |") == 2 for row in rows)
    assert (out / "falls.png").stat().st_size > 0
    assert {p.name for p in out.glob("run_*.png")} == {
        f"run_{c}_{a}.png" for c in ("preview", "mpc") for a in arms
    }
    # started again with the preview only: its runs come from runs.jsonl, the MPC's are not
    # taken for them (the controller is part of the key)
    assert main([*args, "--out", str(tmp_path), "--no-progress"]) == 0
    again = json.loads((out / "report.json").read_text())
    assert again["run"]["ran"] == 0 and again["run"]["resumed"] == 2
    assert set(again["arms"]) == {"preview"}


def test_resume_key_holds_the_controller() -> None:
    """The same parameters with another controller are another run; the config's controller
    (no override) is named in the key as well."""
    from walk_control.experiments.overrides import default_controller

    base = _spec(1)
    explicit = dataclasses.replace(
        base, overrides={**base.overrides, "zmp_controller": {"controller": "preview"}}
    )
    mpc = dataclasses.replace(
        base, overrides={**base.overrides, "zmp_controller": {"controller": "mpc"}}
    )
    assert default_controller() == "preview"
    assert base.identity()["controller"] == "preview" == explicit.controller
    assert mpc.controller == "mpc" and mpc.arm_key == "mpc/arm"
    assert len({s.key("digest") for s in (base, mpc)}) == 2


def test_controllers_option(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    """Every arm once per controller; ``--set zmp_controller.controller`` alone chooses the
    controller, contradicting ``--controllers`` it is an error; unknown names are refused."""
    from walk_control.cli import main
    from walk_control.experiments.setups import Options, build

    exp = build("push", Options(quick=True, runs=1, controllers=("preview", "mpc")))
    assert [a.key for a in exp.arms] == [
        "preview/modification",
        "preview/no-modification",
        "mpc/modification",
        "mpc/no-modification",
    ]
    assert [t.name for t in exp.tasks] == [a.key for a in exp.arms]
    only = build(
        "push", Options(quick=True, runs=1, overrides={"zmp_controller": {"controller": "mpc"}})
    )
    assert only.controllers == ["mpc"]
    assert build("obstacle", Options(quick=True, runs=1)).controllers == ["preview"]
    with pytest.raises(ValueError, match="contradicts"):
        build(
            "push",
            Options(
                quick=True,
                controllers=("preview",),
                overrides={"zmp_controller": {"controller": "mpc"}},
            ),
        )
    out = ["--out", str(tmp_path), "--no-progress"]
    with pytest.raises(SystemExit) as exc:  # argparse: usage and exit status 2
        main(["experiment", "push", "--controllers", "preview,lqr", *out])
    assert exc.value.code == 2 and "preview,lqr" in capsys.readouterr().err
    code = main(
        [
            "experiment",
            "push",
            "--controllers",
            "preview",
            "--set",
            "zmp_controller.controller=mpc",
            *out,
        ]
    )
    assert code == 2 and "contradicts" in capsys.readouterr().err
    assert not (tmp_path / "push").exists()


def test_push_grid_report_has_both_controllers(tmp_path: Path) -> None:
    """The grid per controller and arm, in one table with the MPC-vs-preview column; fed by a
    fake executor whose runs fall above a threshold per controller and arm."""
    from walk_control.experiments.report import build_report, table_md, write_outputs
    from walk_control.experiments.setups import Options, build

    limits = {"preview": 1.2, "mpc": 2.0}  # [N·s] survived with the feature; without: half

    def threshold(spec: RunSpec) -> float:
        lim = limits[spec.controller]
        on = spec.overrides["swing_leg"]["step_modification.enabled"]
        return lim if on else lim / 2

    exp = build(
        "push-grid",
        Options(quick=True, runs=2, resolution=0.1, controllers=("preview", "mpc")),
    )
    store = RunStore(tmp_path)

    class Recording(FakeExecutor):  # the records as the trial writes them: with controller
        def submit(self, spec: RunSpec, cfg: Any) -> Any:
            handle = super().submit(spec, cfg)
            handle[1]["record"]["controller"] = spec.controller
            return handle

    run = run_tasks(
        exp.tasks, store, Recording(threshold, capacity=4), progress=False, config=_no_config
    )
    report = build_report(exp, run)
    grid = report["grid"]
    assert set(grid) == {"preview", "mpc"}
    for c, lim in limits.items():
        for ang in ("0", "180"):
            assert grid[c]["modification"][ang]["max_impulse"] == pytest.approx(lim)
            assert grid[c]["no-modification"][ang]["max_impulse"] == pytest.approx(
                math.floor(lim / 2 * 10 + 1e-9) / 10
            )
    table = table_md(exp, report)
    rows = [line for line in table.splitlines() if line.startswith(("| 0°", "| 180°"))]
    assert rows == [f"| {a}° | 1.20 | 0.60 | 2.00 | 1.00 | yes |" for a in (0, 180)]
    assert "MPC with ≥ preview with" in table
    written = write_outputs(exp, report, store, tmp_path, run["results"])
    assert tmp_path / "push_grid_polar.png" in written


def test_graph_check_runs_the_mpc(tmp_path: Path) -> None:
    """The graph check with ``controller: mpc``: the zmp_controller node runs the MPC (its QP
    counters on /diagnostics), the graph walks the loop's run bit for bit (same outcome, the
    same true CoM path over 1.5 s; it parted at tick 5 while the pattern generator's command
    wait at tick 0 was shorter than the bridge's watchdog, docs/experiments.md)."""
    from walk_control.experiments.graph_check import run_on_graph

    ov = validate({"zmp_controller": {"controller": "mpc"}})
    spec = RunSpec("test", "arm", 1, 0, ov, (0.1, 0.0, 0.0), 1.5)
    loop = run_trial(spec, build_loop_config(ov), full_trace=True)
    assert loop["record"]["controller"] == "mpc" and loop["record"]["fell"] is False
    g = run_on_graph(spec, loop["record"], tmp_path, loop_trace=loop["trace"])
    assert g["agree"] and g["graph"]["fell"] is False and g["graph"]["reached_s"] >= 1.5
    assert int(g["graph"]["mpc"]["mpc_cycles"]) >= 100
    assert g["com_deviation"]["ticks"] >= 140 and g["com_deviation"]["max_m"] == 0.0


def test_quick_speed_search_writes_its_outputs(tmp_path: Path) -> None:
    """Speed experiment, quick: forward, 2 s hold, probes 0.24 then 0.48 m/s. The base gait is
    clamped at its step limit (0.08 m / 0.38 s = 0.21 m/s) and misses 0.24 by more than 10 %;
    the speed-dependent gait walks faster there; a probe fails by a fall or by tracking."""
    from walk_control.cli import main
    from walk_control.experiments.speed import TOLERANCE, tracking_error

    args = ["experiment", "speed", "--quick", "--duration", "2", "--max-impulse", "0.48"]
    args += ["--resolution", "0.24", "--no-graph-check", "--jobs", "1", "--no-progress"]
    assert main([*args, "--out", str(tmp_path)]) == 0
    out = tmp_path / "speed"
    runs = [json.loads(x) for x in (out / "runs.jsonl").read_text().splitlines()]
    assert all(r["error"] is None and (r["achieved"] is not None or r["fell"]) for r in runs)
    report = json.loads((out / "report.json").read_text())
    res = report["speed"]["preview"]
    fixed, fast = res["fixed-gait"]["forward"], res["speed-gait"]["forward"]
    at = {a: {q["speed"]: q for q in d["forward"]["probes"]} for a, d in res.items()}
    slow_q, fast_q = at["fixed-gait"][0.24], at["speed-gait"][0.24]
    assert not slow_q["fell"] and slow_q["achieved"][0] < 0.08 / 0.38 * 1.05
    assert slow_q["error"] > TOLERANCE and not slow_q["passed"]
    assert fast_q["achieved"][0] > slow_q["achieved"][0] + 0.01
    for d in (fixed, fast):  # every probe's verdict is the criterion on its numbers
        for q in d["probes"]:
            ok = not q["fell"] and q["achieved"] is not None
            assert q["passed"] == (ok and tracking_error(q["command"], q["achieved"]) <= TOLERANCE)
        assert d["max_speed"] in (0.0, *[q["speed"] for q in d["probes"] if q["passed"]])
    table = (out / "table.md").read_text()
    assert "| preview | speed-gait | forward |" in table
    assert (out / "speed.png").stat().st_size > 0


def test_speed_directions_select_the_searches() -> None:
    """``--speed-directions`` runs only the named searches (both arms where the base-gait arm
    runs that direction); an unknown name is a clear error, on the command line too."""
    import argparse

    from walk_control.experiments.setups import Options
    from walk_control.experiments.speed import speed_experiment
    from walk_control.tools.experiment import _speed_directions

    exp = speed_experiment(Options(speed_directions=("right", "forward")))
    names = sorted(t.name for t in exp.tasks)
    assert names == [
        "preview/fixed-gait/forward",
        "preview/speed-gait/forward",
        "preview/speed-gait/right",
    ]
    right = next(t for t in exp.tasks if t.name.endswith("/right"))
    assert right.res == 0.01 and right.make(0.15, 0).speed == (0.0, -0.15, 0.0)
    with pytest.raises(ValueError, match="unknown speed directions"):
        speed_experiment(Options(speed_directions=("sideways",)))
    assert _speed_directions("left, right,left") == ("left", "right")
    with pytest.raises(argparse.ArgumentTypeError, match="turn-left"):
        _speed_directions("up")


# -- the process pool ---------------------------------------------------------------------------


def test_pool_workers_die_with_a_killed_parent() -> None:
    """A SIGKILLed experiment process takes its pool's workers with it (PR_SET_PDEATHSIG)."""
    import os
    import signal
    import subprocess
    import sys
    import time

    from ros_helpers import process_alive

    if not sys.platform.startswith("linux"):
        pytest.skip("PR_SET_PDEATHSIG is Linux's")
    code = (
        "import os, time\n"
        "from walk_control.experiments.runner import ProcessExecutor\n"
        "ex = ProcessExecutor(jobs=2)\n"
        "futures = [ex.pool.submit(os.getpid) for _ in range(8)]\n"
        "print('pids', *sorted({f.result() for f in futures}), flush=True)\n"
        "time.sleep(600)\n"
    )
    parent = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    pids: list[int] = []

    try:
        line = parent.stdout.readline()
        assert line.startswith("pids "), line
        children = set()  # the workers (also one not yet used) and multiprocessing's tracker
        for task in Path(f"/proc/{parent.pid}/task").iterdir():
            children |= {int(c) for c in (task / "children").read_text().split()}
        pids = sorted(children)
        assert {int(p) for p in line.split()[1:]} <= children
        assert all(process_alive(p) for p in pids)
        parent.kill()
        parent.wait(timeout=30)
        deadline = time.monotonic() + 60.0  # an upper bound on the event, not a latency
        while any(process_alive(p) for p in pids) and time.monotonic() < deadline:
            time.sleep(0.1)
        print("worker pids", pids, "alive:", [p for p in pids if process_alive(p)])
        assert not [p for p in pids if process_alive(p)]
    finally:
        parent.kill()
        for p in pids:
            if process_alive(p):
                os.kill(p, signal.SIGKILL)
