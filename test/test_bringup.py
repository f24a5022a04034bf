"""Bring-up of a node graph as processes and composed, with the small test nodes."""

from __future__ import annotations

import dataclasses
import itertools
import os
import re
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
import yaml
from ros_helpers import process_alive
from toy_graph import toy_nodes

from walk_control.bringup import (
    READY_MARKER,
    WALK_NODES,
    Graph,
    GraphError,
    NodeDiedError,
    NodeSpec,
    NodeStartError,
    default_nodes,
)

REPO = Path(__file__).resolve().parents[1]
DOMAIN = int(os.environ["ROS_DOMAIN_ID"])
TESTING = "toy_graph"


class Observer:
    """A parent-side rclpy node (own context) recording stamps on ``tick_cmd``/``heard``."""

    def __init__(self, context=None) -> None:
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node
        from rclpy.qos import QoSProfile
        from std_msgs.msg import Header, Int64

        from walk_control.nodes.common import LOCKSTEP_QOS, RELIABLE_QOS
        from walk_control.nodes.wire.stamps import stamp_to_ns

        self.own = context is None
        if self.own:
            context = Context()
            rclpy.init(context=context, domain_id=DOMAIN)
        self.context = context
        self.node = Node("observer", context=context)
        self.stamps: list[int] = []
        self.heard: list[int] = []
        deep = QoSProfile(depth=10000, reliability=LOCKSTEP_QOS.reliability)  # miss nothing
        self.node.create_subscription(
            Header, "tick_cmd", lambda m: self.stamps.append(stamp_to_ns(m.stamp)), deep
        )
        self.node.create_subscription(
            Int64, "heard", lambda m: self.heard.append(m.data), RELIABLE_QOS
        )
        self.executor = SingleThreadedExecutor(context=context) if self.own else None
        if self.executor is not None:
            self.executor.add_node(self.node)

    def spin(self) -> None:
        """Spin for 50 ms. Keep a reader spinning: a reader that sleeps between short spins
        was measured to slow cross-process lockstep from ~500 Hz to ~90 Hz."""
        if self.executor is not None:
            t_end = time.monotonic() + 0.05
            while time.monotonic() < t_end:
                self.executor.spin_once(timeout_sec=0.005)

    def close(self) -> None:
        import rclpy

        if self.executor is not None:
            self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        if self.own:
            rclpy.try_shutdown(context=self.context)


@pytest.fixture
def observer() -> Iterator[Observer]:
    obs = Observer()
    yield obs
    obs.close()


def _consecutive(stamps: list[int]) -> bool:
    """Lockstep ticks are 10 ms apart; a tick may be seen twice (retry), never skipped."""
    uniq = sorted(set(stamps))
    return all(b - a == 10_000_000 for a, b in itertools.pairwise(uniq))


def test_processes_chatter_and_clean_stop(tmp_path: Path, observer: Observer) -> None:
    """Two processes talk; SIGINT stops both with exit code 0; logs hold the ready marker."""
    t0 = time.monotonic()
    with Graph(toy_nodes("chatter"), domain_id=DOMAIN, out_dir=tmp_path) as g:
        t_up = time.monotonic() - t0
        ok = g.wait_until(lambda: (observer.spin(), len(observer.heard) >= 5)[1], timeout=15)
        alive = g.alive()
    print(f"up in {t_up:.2f} s; heard {observer.heard[:8]}; exits {g.exits}")
    assert ok and alive == {"talker": True, "listener": True}
    assert all(e.clean for e in g.exits.values()), g.exits
    for name in ("talker", "listener"):
        text = (tmp_path / f"{name}.log").read_text()
        assert READY_MARKER in text and "Traceback" not in text
        assert f"{TESTING}:{name}_main" in text.splitlines()[0]


def test_processes_lockstep(tmp_path: Path, observer: Observer) -> None:
    """A bridge-like ticker and a synchronizing joiner in two processes run in lockstep."""
    with Graph(toy_nodes("lockstep"), domain_id=DOMAIN, out_dir=tmp_path) as g:
        t0 = time.monotonic()
        ok = g.wait_until(lambda: (observer.spin(), len(set(observer.stamps)) >= 200)[1], 20)
        dt = time.monotonic() - t0
    n = len(set(observer.stamps))
    print(f"{n} lockstep ticks in {dt:.2f} s ({n / dt:.0f} Hz) across processes; {g.exits}")
    assert ok and _consecutive(observer.stamps)
    assert all(e.clean for e in g.exits.values())


def test_composed_lockstep_with_params(tmp_path: Path) -> None:
    """Composed: one executor, nodes reachable, parameter overrides applied, lockstep fast."""
    params_file = tmp_path / "ticker.yaml"
    params_file.write_text("ticker:\n  ros__parameters:\n    retry: 0.3\n")
    specs = toy_nodes("lockstep")
    specs[0] = dataclasses.replace(specs[0], params_files=(params_file,))
    with Graph(specs, mode="composed", domain_id=DOMAIN, params={"joiner": {"x": 1}}) as g:
        obs = Observer(g.context)
        g.add_node(obs.node)
        ticker = g.nodes["ticker"]
        t0 = time.monotonic()
        ok = g.wait_until(lambda: ticker.k >= 300, timeout=20)
        dt = time.monotonic() - t0
        k, retries = ticker.k, ticker.retries
        joiner_x = g.nodes["joiner"].get_parameter_or("x").value
        assert ticker.params.retry == 0.3
        obs.node.destroy_node()
    print(f"composed: {k} ticks in {dt:.2f} s ({k / dt:.0f} Hz), retries {retries}")
    assert ok and _consecutive(obs.stamps) and len(set(obs.stamps)) >= 250
    assert joiner_x is None  # undeclared override does not create a parameter
    assert set(g.exits) == {"ticker", "joiner"} and all(e.clean for e in g.exits.values())
    assert g.nodes["joiner"].sync.counters.fired >= 300


def test_composed_param_override_reaches_node() -> None:
    """``params={node: {...}}`` becomes ``-p`` for that node (composed, in-process check)."""
    with Graph(
        toy_nodes("chatter"),
        mode="composed",
        domain_id=DOMAIN,
        params={"talker": {"period": 0.02}},
    ) as g:
        period = g.nodes["talker"].params.period
        sim = g.nodes["listener"].get_parameter("use_sim_time").value
    print("talker period", period, "listener use_sim_time", sim)
    assert period == 0.02 and sim is False


def test_process_dying_at_start_is_reported(tmp_path: Path) -> None:
    """A node that fails at start: error names it and shows its last log lines; others stop."""
    specs = [*toy_nodes("chatter"), NodeSpec("crasher", f"{TESTING}:crasher_main")]
    g = Graph(specs, domain_id=DOMAIN, out_dir=tmp_path)
    t0 = time.monotonic()
    with pytest.raises(NodeStartError) as err:
        g.start()
    print(f"after {time.monotonic() - t0:.2f} s:\n{err.value}\nexits {g.exits}")
    assert err.value.name == "crasher"
    assert "crasher_main exited with code 1" in str(err.value)
    assert "simulated start-up failure" in err.value.log_tail
    assert "model file looks odd" in err.value.log_tail
    assert str(tmp_path / "crasher.log") in str(err.value)
    assert set(g.exits) == {"talker", "listener", "crasher"}
    assert all(p.poll() is not None for p in g._procs.values())


def test_process_dying_later_is_reported(tmp_path: Path) -> None:
    """A node that dies while running makes wait_until raise NodeDiedError with its log."""
    late = NodeSpec("late_crasher", f"{TESTING}:late_crasher_main", use_sim_time=False)
    specs = [*toy_nodes("chatter"), late]
    with Graph(specs, domain_id=DOMAIN, out_dir=tmp_path) as g:
        t0 = time.monotonic()
        with pytest.raises(NodeDiedError) as err:
            g.wait_until(lambda: False, timeout=15)
        dt = time.monotonic() - t0
    print(f"after {dt:.2f} s: {err.value}\nexits {g.exits}")
    assert err.value.name == "late_crasher" and dt < 10
    assert "simulated failure while running" in err.value.log_tail
    assert g.exits["late_crasher"].stopped_by == "exited"
    assert g.exits["late_crasher"].returncode == 1
    assert g.exits["talker"].clean and g.exits["listener"].clean


def test_hanging_clean_up_is_bounded_and_leaves_its_stack(tmp_path: Path) -> None:
    """A node whose clean-up hangs after SIGINT exits 1 after SHUTDOWN_TIMEOUT_S (inside the
    bring-up's SIGINT grace), with the hanging frame in its log — not a SIGTERM/SIGKILL."""
    from walk_control.nodes.common import SHUTDOWN_TIMEOUT_S

    spec = NodeSpec("hanging_stop", f"{TESTING}:hanging_stop_main", use_sim_time=False)
    g = Graph([spec], domain_id=DOMAIN, out_dir=tmp_path).start()
    t0 = time.monotonic()
    exits = g.stop()
    dt = time.monotonic() - t0
    ex = exits["hanging_stop"]
    log = ex.log.read_text()
    print(f"stopped in {dt:.2f} s: {ex}\n{log[-600:]}")
    assert ex.stopped_by == "sigint" and ex.returncode == 1
    assert SHUTDOWN_TIMEOUT_S - 0.5 < dt < g.stop_timeout
    assert "Timeout" in log and "in destroy_node" in log


def test_composed_dying_at_start_is_reported() -> None:
    """Composed: a failing constructor raises NodeStartError naming the node."""
    specs = [*toy_nodes("chatter"), NodeSpec("crasher", f"{TESTING}:crasher_main")]
    specs[-1] = NodeSpec("crasher", f"{TESTING}:crasher_main", node_class=f"{TESTING}:CrasherNode")
    with pytest.raises(NodeStartError, match=r"crasher.*simulated start-up failure") as err:
        Graph(specs, mode="composed", domain_id=DOMAIN).start()
    print(err.value)


def test_missing_module_is_reported(tmp_path: Path) -> None:
    """A node whose module does not exist yet fails start-up with the import error shown."""
    spec = NodeSpec("nonexistent", "walk_control.nodes.no_such_node:main", params_files=())
    with pytest.raises(NodeStartError) as err:
        Graph([spec], domain_id=DOMAIN, out_dir=tmp_path).start()
    print(err.value)
    assert "ModuleNotFoundError" in err.value.log_tail


def test_stop_escalates_for_stubborn_process(tmp_path: Path) -> None:
    """A process ignoring SIGINT and SIGTERM is killed; the report says how it ended."""
    code = "import signal, time; print('up', flush=True); "
    code += "signal.signal(signal.SIGINT, signal.SIG_IGN); "
    code += "signal.signal(signal.SIGTERM, signal.SIG_IGN); time.sleep(60)"
    stub = tmp_path / "stubborn.py"
    stub.write_text(f"def main():\n    exec({code!r})\n")
    sys.path.insert(0, str(tmp_path))
    spec = NodeSpec("stubborn", "stubborn:main", params_files=(), ready_marker="up")
    env_pp = os.environ.get("PYTHONPATH")
    os.environ["PYTHONPATH"] = f"{tmp_path}{os.pathsep}{env_pp}" if env_pp else str(tmp_path)
    try:
        g = Graph([spec], domain_id=DOMAIN, out_dir=tmp_path / "out", stop_timeout=0.5).start()
        t0 = time.monotonic()
        exits = g.stop()
    finally:
        sys.path.remove(str(tmp_path))
        if env_pp is None:
            del os.environ["PYTHONPATH"]
        else:
            os.environ["PYTHONPATH"] = env_pp
    print(f"stopped in {time.monotonic() - t0:.2f} s: {exits}")
    assert exits["stubborn"].stopped_by == "sigkill" and exits["stubborn"].returncode == -9
    assert not exits["stubborn"].clean


def test_default_nodes_match_setup_py() -> None:
    """The default graph is setup.py's five executables, each with every config file; each
    executable is the :mod:`walk_control.process` door that runs the graph's entry."""
    import walk_control.process as process

    setup = (REPO / "setup.py").read_text()
    entries = dict(re.findall(r'"(\w+)": "([\w.:]+)"', setup.split("NODES = {")[1].split("}")[0]))
    print(entries)
    assert entries == {name: f"walk_control.process:{name}" for name, _ in WALK_NODES}
    assert all(callable(getattr(process, name)) for name in entries)
    g = Graph(domain_id=DOMAIN)
    configs = sorted(p.name for p in (REPO / "config").glob("*.yaml"))
    for spec in default_nodes():
        cmd = g.command_for(spec)
        files = [Path(cmd[i + 1]) for i, a in enumerate(cmd) if a == "--params-file"]
        # every config file, then the node's own overrides file (last: it wins)
        assert sorted(f.name for f in files[:-1]) == configs
        overrides = yaml.safe_load(files[-1].read_text())
        assert overrides[spec.name]["ros__parameters"]["use_sim_time"] is (
            spec.name != "sim_bridge"
        )
        assert cmd[cmd.index("-r") + 1] == f"__node:={spec.name}"
    from walk_control.nodes.common import READY_MARKER as COMMON_MARKER

    assert COMMON_MARKER == READY_MARKER  # run_node logs what bring-up waits for
    script_graph = Graph(domain_id=DOMAIN, launcher="script")
    script = Path(sys.executable).parent / "pattern_generator"  # pip's console script
    if script.exists():
        assert script_graph.command_for(default_nodes(["pattern_generator"])[0])[0] == str(script)
    with pytest.raises(GraphError, match="no console script"):
        script_graph.command_for(toy_nodes("chatter")[0])
    assert g.env()["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    assert g.env()["ROS_DOMAIN_ID"] == str(DOMAIN)
    with pytest.raises(GraphError, match="unknown node"):
        default_nodes(["ik", "nope"])
    with pytest.raises(GraphError, match="unknown node"):
        Graph(params={"nope": {}})


def _up_command(toy: str, *args: str) -> list[str]:
    """``nao-walk up ARGS`` with the toy graph in place of the walk graph (test-only nodes)."""
    code = (
        "import argparse, sys\n"
        "from toy_graph import toy_nodes\n"
        "from walk_control.tools import up\n"
        "parser = argparse.ArgumentParser()\n"
        "up.add_arguments(parser)\n"
        f"sys.exit(up.run(parser.parse_args(sys.argv[1:]), specs=toy_nodes({toy!r})))"
    )
    return [sys.executable, "-c", code, *args]


def test_nao_walk_up_cli(tmp_path: Path) -> None:
    """``nao-walk up --duration 1.5`` (toy chatter graph) starts, runs, stops cleanly, exits 0."""
    out = subprocess.run(
        _up_command(
            "chatter", *("--duration", "1.5", "--out", str(tmp_path), "--domain-id", str(DOMAIN))
        ),
        capture_output=True,
        text=True,
        timeout=60,
    )
    print(out.returncode, out.stdout[-1500:], out.stderr[-1500:])
    assert out.returncode == 0
    assert re.search(r"talker\s+exit 0", out.stdout) and re.search(
        r"listener\s+exit 0", out.stdout
    )
    assert (tmp_path / "talker.log").exists()


def test_composed_manual_spin_and_callback_failure() -> None:
    """spin="manual": the caller's wait_until spins; a raising callback is a NodeDiedError."""
    from rclpy.node import Node

    with Graph(toy_nodes("lockstep"), mode="composed", spin="manual", domain_id=DOMAIN) as g:
        ticker = g.nodes["ticker"]
        ok = g.wait_until(lambda: ticker.k >= 100, timeout=20)
        print("manual spin: ticks", ticker.k)
        assert ok
        bomb = Node("bomb", context=g.context)

        def explode() -> None:
            raise RuntimeError("callback failure")

        bomb.create_timer(0.01, explode)
        g.add_node(bomb)
        with pytest.raises(NodeDiedError, match="callback failure"):
            g.wait_until(lambda: False, timeout=2)
    with Graph(toy_nodes("lockstep"), mode="composed", domain_id=DOMAIN) as g:
        bomb = Node("bomb", context=g.context)
        bomb.create_timer(0.01, explode)
        g.add_node(bomb)
        with pytest.raises(NodeDiedError, match="callback failure") as err:
            g.wait_until(lambda: False, timeout=5)
        print(err.value)


def test_nao_walk_up_sigint(tmp_path: Path) -> None:
    """Ctrl-C (SIGINT) on ``nao-walk up`` (toy lockstep graph) stops every node cleanly and
    exits 0."""
    proc = subprocess.Popen(
        _up_command("lockstep", *("--out", str(tmp_path), "--domain-id", str(DOMAIN))),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    lines = []
    t0 = time.monotonic()
    while time.monotonic() - t0 < 30:
        line = proc.stdout.readline()
        lines.append(line)
        if not line or "all nodes up" in line:
            break
    time.sleep(0.5)
    proc.send_signal(signal.SIGINT)
    out, _ = proc.communicate(timeout=30)
    text = "".join(lines) + out
    print(proc.returncode, text)
    assert proc.returncode == 0 and "interrupted" in text
    assert re.search(r"ticker\s+exit 0 \(sigint\)", text)
    assert re.search(r"joiner\s+exit 0 \(sigint\)", text)


def test_composed_callback_failure_names_its_node() -> None:
    """Composed: a callback that raises names its own node, also when other nodes share its
    module (the failing frame's ``self``, not the module, decides)."""
    late = NodeSpec(
        "late_crasher",
        f"{TESTING}:late_crasher_main",
        use_sim_time=False,
        node_class=f"{TESTING}:LateCrasherNode",
    )
    specs = [late, *toy_nodes("chatter")]  # talker and listener live in the same module
    with Graph(specs, mode="composed", domain_id=DOMAIN) as g:
        with pytest.raises(NodeDiedError) as err:
            g.wait_until(lambda: False, timeout=15)
    print(err.value)
    assert err.value.name == "late_crasher" and "simulated failure" in str(err.value)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux's")
def test_nodes_die_with_a_killed_parent(tmp_path: Path) -> None:
    """A process running a graph is SIGKILLed (no clean-up of its own): its node processes,
    in sessions of their own, end too (PR_SET_PDEATHSIG), within a generous bound."""
    code = (
        "import sys, time\n"
        "from toy_graph import toy_nodes\n"
        "from walk_control.bringup import Graph\n"
        f"g = Graph(toy_nodes('lockstep'), domain_id={DOMAIN}, out_dir={str(tmp_path)!r})\n"
        "g.start()\n"
        "print('pids', *(p.pid for p in g._procs.values()), flush=True)\n"
        "time.sleep(600)\n"
    )
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(REPO / "test"), env.get("PYTHONPATH")]))
    parent = subprocess.Popen(
        [sys.executable, "-c", code], stdout=subprocess.PIPE, text=True, env=env
    )
    pids: list[int] = []
    try:
        line = parent.stdout.readline()  # the graph's start-up: bounded by Graph (60 s)
        assert line.startswith("pids "), line
        pids = [int(p) for p in line.split()[1:]]
        assert len(pids) == 2 and all(process_alive(p) for p in pids)
        parent.kill()
        parent.wait(timeout=30)
        deadline = time.monotonic() + 60.0  # an upper bound on the event, not a latency
        while any(process_alive(p) for p in pids) and time.monotonic() < deadline:
            time.sleep(0.1)
        left = [p for p in pids if process_alive(p)]
        print(f"node pids {pids}; alive {time.monotonic() - deadline + 60:.1f} s after: {left}")
        assert not left
    finally:
        parent.kill()
        for p in pids:
            if process_alive(p):
                os.kill(p, signal.SIGKILL)
