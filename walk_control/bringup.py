"""Bring up the walk graph without ROS tooling: as processes (like ``ros2 run``) or composed.

::

    from walk_control.bringup import Graph

    with Graph(mode="processes", domain_id=16, out_dir="out/up") as g:   # or mode="composed"
        g.wait_until(lambda: done, timeout=30.0)

- ``processes``: one process per node, started as ``ros2 run`` would start the executable
  (``python -m walk_control.nodes._exec <module:main> --ros-args --params-file ... -p
  use_sim_time:=true``, or the installed console script), with the parent's environment plus
  ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` and the chosen ``ROS_DOMAIN_ID``. Each
  process's output goes to ``<out_dir>/<name>.log``. A process that dies during start-up (or
  later: :meth:`Graph.check`) raises with the executable and its last log lines. Stop: SIGINT,
  wait, then SIGTERM, then SIGKILL; exit codes are reported.
- ``composed``: every node class instantiated in this process with the same ``--ros-args``
  (as ``cli_args``) in its own rclpy context, all in one SingleThreadedExecutor, spun in a
  background thread (``spin="thread"``) or by the caller (``spin="manual"``). Lockstep is
  event-driven (docs/architecture.md), so this works and is the fast mode for batch runs.
  Composed nodes start without their parameter services (``parameter_services=None``: on in
  processes mode, off composed): six services per node cost the one executor a wait-set entry
  each on every wait (composed walk graph 0.4x → 0.8x real time); in-process
  ``node.set_parameters`` still works, ``ros2 param`` does not. ``parameter_services=True``
  brings them back.

The node list is data (:class:`NodeSpec`); :func:`default_nodes` is the walk graph.
Contract for node modules: ``main(args=None) -> int`` (use
:func:`walk_control.nodes.common.run_node`, which logs the ready marker) and a node class
whose ``__init__(**kwargs)`` forwards ``kwargs`` (``context``, ``cli_args``,
``parameter_overrides``) to :class:`rclpy.node.Node`.
"""

from __future__ import annotations

import importlib
import inspect
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from walk_control.core.params import CONFIG_DIR, ParameterError, load_file

READY_MARKER = "node ready"  # == walk_control.nodes.common.READY_MARKER (no rclpy import here)
MODES = ("processes", "composed")
#: The real-time overlay (not loaded by default): bridge on the wall clock, SCHED_FIFO ranks.
REALTIME_PARAMS = Path(CONFIG_DIR) / "overlays" / "realtime.yaml"


# -- errors ---------------------------------------------------------------------------------


class GraphError(RuntimeError):
    """Something went wrong bringing up or running the graph."""


class NodeStartError(GraphError):
    """A node failed during start-up; names the executable and shows its last log lines."""

    def __init__(self, name: str, reason: str, log_tail: str = "", log: Path | None = None):
        self.name = name
        self.reason = reason
        self.log_tail = log_tail
        self.log = log
        text = f"node {name!r} failed to start: {reason}"
        if log is not None:
            text += f" (log: {log})"
        if log_tail:
            text += "\n--- last log lines ---\n" + log_tail
        super().__init__(text)


class NodeDiedError(GraphError):
    """A node that had started exited (or, composed, a callback raised) while running."""

    def __init__(self, name: str, reason: str, log_tail: str = "", log: Path | None = None):
        self.name = name
        self.reason = reason
        self.log_tail = log_tail
        self.log = log
        text = f"node {name!r} died: {reason}"
        if log is not None:
            text += f" (log: {log})"
        if log_tail:
            text += "\n--- last log lines ---\n" + log_tail
        super().__init__(text)


# -- node list ------------------------------------------------------------------------------


@dataclass(frozen=True)
class NodeSpec:
    """One node of the graph.

    ``name``: executable (lib/walk_control/<name>) and ROS node name; ``entry``: its
    ``module:function`` main (setup.py's console script); ``node_class``: ``module:Class`` for
    composed mode (None: the module's ``NODE_CLASS``, else its only Node subclass);
    ``params_files``: ROS parameter files (None: every parameter file in ``config/``);
    ``parameters``: ``-p`` overrides; ``ready_marker``: log text that says the node is up
    (None: being alive after start-up is enough).
    """

    name: str
    entry: str
    node_class: str | None = None
    params_files: tuple[str | Path, ...] | None = None
    parameters: Mapping[str, Any] = field(default_factory=dict)
    use_sim_time: bool = True
    ready_marker: str | None = READY_MARKER

    @property
    def module(self) -> str:
        return self.entry.split(":", 1)[0]


#: The walk graph: the bridge and the four walk nodes (entries as in setup.py's NODES).
WALK_NODES: tuple[tuple[str, str], ...] = (
    ("sim_bridge", "sim_bridge.node:main"),
    ("pattern_generator", "walk_control.nodes.pattern_generator:main"),
    ("zmp_controller", "walk_control.nodes.zmp_controller:main"),
    ("swing_leg", "walk_control.nodes.swing_leg:main"),
    ("ik", "walk_control.nodes.ik:main"),
)


#: Nodes that own time: the bridge publishes /clock and steps on wall-clock timers.
WALL_TIME_NODES = frozenset({"sim_bridge"})


def default_nodes(names: Iterable[str] | None = None) -> list[NodeSpec]:
    """Specs for the walk graph (optionally only ``names``), each with every config file.

    Every node runs on sim time except the bridge, which makes it (docs/architecture.md).
    """
    specs = [
        NodeSpec(name, entry, use_sim_time=name not in WALL_TIME_NODES)
        for name, entry in WALK_NODES
    ]
    if names is None:
        return specs
    wanted = list(names)
    known = {s.name for s in specs}
    unknown = [n for n in wanted if n not in known]
    if unknown:
        raise GraphError(f"unknown node(s) {unknown}; known: {sorted(known)}")
    return [s for s in specs if s.name in wanted]


def config_params_files(config_dir: str | Path = CONFIG_DIR) -> list[Path]:
    """Every ROS parameter file in ``config_dir`` (files that are not are skipped)."""
    out = []
    for path in sorted(Path(config_dir).glob("*.yaml")):
        try:
            load_file(path)
        except ParameterError:
            continue
        out.append(path)
    return out


def _format_value(value: Any) -> str:
    """A ``-p name:=value`` value in YAML syntax (what rcl parses)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return value if value and all(c.isalnum() or c in "_./-" for c in value) else repr(value)
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_format_value(v) for v in value) + "]"
    if isinstance(value, float):
        return repr(value)
    return str(value)


def ros_args(
    spec: NodeSpec,
    *,
    extra_params_files: Sequence[str | Path] = (),
    overrides: Mapping[str, Any] | None = None,
    config_dir: str | Path = CONFIG_DIR,
) -> list[str]:
    """``--ros-args`` of one node: params files, then ``-p`` (spec, then ``overrides``)."""
    files = config_params_files(config_dir) if spec.params_files is None else spec.params_files
    args = ["--ros-args", "-r", f"__node:={spec.name}"]
    for f in [*files, *extra_params_files]:
        path = Path(f)
        if not path.is_absolute() and not path.exists():
            path = Path(config_dir) / path
        if not path.is_file():
            raise GraphError(f"node {spec.name!r}: parameter file {path} does not exist")
        args += ["--params-file", str(path)]
    params: dict[str, Any] = {"use_sim_time": spec.use_sim_time}
    params.update(spec.parameters)
    params.update(overrides or {})
    # ``-p`` rules apply to ``/**`` and lose against the node's own section of a config file
    # (measured: record_gif and observer_gain_scale were silently ignored). The overrides go
    # into a last parameter file under the node's name instead, which wins over the configs.
    args += ["--params-file", str(_overrides_file(spec.name, params))]
    return args


def _nested(params: Mapping[str, Any]) -> dict[str, Any]:
    """Dotted parameter names as nested YAML mappings (``a.b: 1`` → ``{a: {b: 1}}``)."""
    out: dict[str, Any] = {}
    for key, value in params.items():
        node = out
        *parents, leaf = key.split(".")
        for part in parents:
            node = node.setdefault(part, {})
        node[leaf] = list(value) if isinstance(value, tuple) else value
    return out


def _overrides_file(node_name: str, params: Mapping[str, Any]) -> Path:
    """A parameter file holding ``params`` for ``node_name`` only (content-addressed, reused)."""
    import hashlib

    import yaml

    text = yaml.safe_dump({node_name: {"ros__parameters": _nested(params)}}, sort_keys=True)
    digest = hashlib.sha1(text.encode()).hexdigest()[:16]
    path = Path(tempfile.gettempdir()) / "walk_control_overrides" / f"{node_name}-{digest}.yaml"
    if not path.is_file():
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(text)
        tmp.replace(path)
    return path


def resolve_node_class(spec: NodeSpec) -> type:
    """The node class for composed mode (see :class:`NodeSpec`)."""
    from rclpy.node import Node

    target = spec.node_class
    if target is not None:
        mod_name, _, cls_name = target.partition(":")
        module = importlib.import_module(mod_name)
        try:
            return getattr(module, cls_name)
        except AttributeError as exc:
            raise GraphError(f"node {spec.name!r}: {mod_name} has no class {cls_name!r}") from exc
    module = importlib.import_module(spec.module)
    cls = getattr(module, "NODE_CLASS", None)
    if cls is not None:
        return cls
    found = [
        obj
        for obj in vars(module).values()
        if inspect.isclass(obj)
        and issubclass(obj, Node)
        and obj is not Node
        and obj.__module__ == module.__name__
    ]
    if len(found) != 1:
        raise GraphError(
            f"node {spec.name!r}: cannot tell the node class of {spec.module} "
            f"(candidates: {[c.__name__ for c in found]}); set NODE_CLASS in the module "
            "or NodeSpec.node_class"
        )
    return found[0]


# -- the graph ------------------------------------------------------------------------------


@dataclass
class NodeExit:
    """How one node process ended."""

    name: str
    returncode: int | None
    stopped_by: str  # "exited" (before stop), "sigint", "sigterm", "sigkill", "composed"
    log: Path | None

    @property
    def clean(self) -> bool:
        return self.returncode == 0 and self.stopped_by in ("sigint", "composed")


def _tail(path: Path | None, lines: int = 15) -> str:
    if path is None or not path.exists():
        return ""
    text = path.read_text(errors="replace").splitlines()
    return "\n".join(text[-lines:])


def default_domain_id() -> int:
    """``ROS_DOMAIN_ID`` from the environment, else one derived from the pid (as the Makefile)."""
    env = os.environ.get("ROS_DOMAIN_ID")
    if env:
        return int(env)
    return os.getpid() % 100 + 101


class Graph:
    """The bridge and the walk nodes as processes or composed; a context manager.

    ``params``: per-node parameter overrides ``{node_name: {param: value}}`` (``"/**"`` for
    all); ``params_files``: extra parameter files for every node (after the spec's);
    ``parameter_services``: start the nodes' parameter services (default: processes only,
    see the module docstring).
    """

    def __init__(
        self,
        nodes: Sequence[NodeSpec] | None = None,
        *,
        mode: str = "processes",
        domain_id: int | None = None,
        out_dir: str | Path | None = None,
        params: Mapping[str, Mapping[str, Any]] | None = None,
        params_files: Sequence[str | Path] = (),
        config_dir: str | Path = CONFIG_DIR,
        launcher: str = "module",
        startup_timeout: float = 60.0,  # a generous bound: imports take > 20 s at load 19
        stop_timeout: float = 5.0,
        spin: str = "thread",
        parameter_services: bool | None = None,
    ) -> None:
        if mode not in MODES:
            raise GraphError(f"mode must be one of {MODES}, got {mode!r}")
        if launcher not in ("module", "script"):
            raise GraphError(f"launcher must be 'module' or 'script', got {launcher!r}")
        if spin not in ("thread", "manual"):
            raise GraphError(f"spin must be 'thread' or 'manual', got {spin!r}")
        self.specs = list(default_nodes() if nodes is None else nodes)
        names = [s.name for s in self.specs]
        if len(set(names)) != len(names):
            raise GraphError(f"duplicate node names in {names}")
        self.mode = mode
        self.domain_id = default_domain_id() if domain_id is None else int(domain_id)
        self.out_dir = Path(out_dir) if out_dir else None  # processes: a temp dir at start
        self.params = {k: dict(v) for k, v in (params or {}).items()}
        unknown = set(self.params) - set(names) - {"/**"}
        if unknown:
            raise GraphError(f"params for unknown node(s) {sorted(unknown)}; nodes: {names}")
        self.params_files = list(params_files)
        self.config_dir = Path(config_dir)
        self.launcher = launcher
        self.startup_timeout = float(startup_timeout)
        self.stop_timeout = float(stop_timeout)
        self.spin_mode = spin
        self.parameter_services = (
            mode == "processes" if parameter_services is None else bool(parameter_services)
        )
        self.logs: dict[str, Path] = {}
        self.exits: dict[str, NodeExit] = {}
        self._procs: dict[str, subprocess.Popen] = {}
        self._files: dict[str, Any] = {}
        self.nodes: dict[str, Any] = {}  # composed: name -> node instance
        self.context: Any = None
        self._sched_applied = False  # composed: this process runs SCHED_FIFO (until stop)
        self.executor: Any = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._error: tuple[str, BaseException] | None = None
        self._started = False

    # -- public ------------------------------------------------------------------------
    def args_for(self, spec: NodeSpec) -> list[str]:
        overrides = {**self.params.get("/**", {}), **self.params.get(spec.name, {})}
        return ros_args(
            spec,
            extra_params_files=self.params_files,
            overrides=overrides,
            config_dir=self.config_dir,
        )

    def command_for(self, spec: NodeSpec) -> list[str]:
        """The command line of one node process (how ``ros2 run`` would start it)."""
        if self.launcher == "script":
            script = Path(sys.executable).parent / spec.name
            if not script.exists():
                raise GraphError(f"node {spec.name!r}: no console script {script}")
            return [str(script), *self.args_for(spec)]
        return [sys.executable, "-m", "walk_control.nodes._exec", spec.entry, *self.args_for(spec)]

    def env(self) -> dict[str, str]:
        """The parent's environment, kept on loopback, with this graph's domain (and one BLAS
        thread, :func:`walk_control.process.single_blas_thread`, unless the parent set one)."""
        from walk_control.process import single_blas_thread

        env = single_blas_thread(dict(os.environ))
        env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
        env["ROS_DOMAIN_ID"] = str(self.domain_id)
        env.setdefault("PYTHONUNBUFFERED", "1")
        env.setdefault("RCUTILS_COLORIZED_OUTPUT", "0")
        env.setdefault("RCUTILS_LOGGING_BUFFERED_STREAM", "0")
        return env

    def start(self) -> Graph:
        if self._started:
            raise GraphError("graph already started")
        self._started = True
        if self.mode == "processes":
            if self.out_dir is None:
                self.out_dir = Path(tempfile.mkdtemp(prefix="walk-graph-"))
            self.out_dir.mkdir(parents=True, exist_ok=True)
        try:
            if self.mode == "processes":
                self._start_processes()
            else:
                self._start_composed()
        except BaseException:
            self.stop()
            raise
        return self

    def stop(self) -> dict[str, NodeExit]:
        """Stop every node; returns how each ended (idempotent)."""
        if self.mode == "processes":
            self._stop_processes()
        else:
            self._stop_composed()
        return self.exits

    def __enter__(self) -> Graph:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def alive(self) -> dict[str, bool]:
        if self.mode == "processes":
            return {n: p.poll() is None for n, p in self._procs.items()}
        ok = self._error is None and self.context is not None and self.context.ok()
        return {n: ok for n in self.nodes}

    def check(self) -> None:
        """Raise :class:`NodeDiedError` if a node has died since start."""
        if self.mode == "composed":
            if self._error is not None:
                name, exc = self._error
                raise NodeDiedError(name, f"{type(exc).__name__}: {exc}")
            return
        for name, proc in self._procs.items():
            code = proc.poll()
            if code is not None and name not in self.exits:
                self.exits[name] = NodeExit(name, code, "exited", self.logs.get(name))
                raise NodeDiedError(
                    name, f"exited with code {code}", _tail(self.logs.get(name)), self.logs[name]
                )

    def add_node(self, node: Any) -> None:
        """Composed mode: add a caller's node (made with ``context=g.context``) to the executor."""
        if self.mode != "composed" or self.executor is None:
            raise GraphError("add_node needs a started composed graph")
        self.executor.add_node(node)

    def spin_once(self, timeout: float = 0.05) -> None:
        """Manual composed spinning: one executor iteration (processes: just sleep)."""
        if self.mode == "composed" and self.spin_mode == "manual":
            if self._error is None:
                try:
                    self.executor.spin_once(timeout_sec=timeout)
                except Exception as exc:  # a callback raised: the graph is dead
                    self._error = (self._guess_node(exc), exc)
        else:
            time.sleep(timeout)
        self.check()

    def wait_until(
        self, predicate: Callable[[], bool], timeout: float, poll: float = 0.02
    ) -> bool:
        """Spin/poll until ``predicate()`` holds or ``timeout`` [s] passes; raises if a node died.

        ``predicate`` runs in the caller's thread; in processes mode the caller spins its own
        observer nodes inside ``predicate`` if it has any (spin them most of the time: an
        observer that sleeps between short spins slows reliable lockstep traffic), and
        ``poll`` [s] is the pause between calls.
        """
        deadline = time.monotonic() + timeout
        while True:
            if predicate():
                return True
            if time.monotonic() >= deadline:
                return False
            self.spin_once(0.01 if self.spin_mode == "manual" else poll)

    def spin_for(self, seconds: float) -> None:
        """Run for ``seconds`` (wall) or until interrupted; raises if a node dies."""
        self.wait_until(lambda: False, seconds)

    def restart_node(self, name: str, sig: int = signal.SIGKILL) -> None:
        """Processes mode: end node ``name`` with ``sig`` (default ``kill -9``), wait for it and
        start it again with the same command line, as an operator's ``ros2 run`` would (the
        restart experiment, docs/operations.md). Its log goes on in the same file."""
        if self.mode != "processes" or name not in self._procs:
            raise GraphError(f"restart_node needs a running processes graph with {name!r}")
        proc = self._procs[name]
        if proc.poll() is None:
            os.kill(proc.pid, sig)
            proc.wait()
        fh = self._files[name]
        fh.write(f"\n# --- ended by signal {int(sig)} and started again ---\n")
        fh.flush()
        spec = next(s for s in self.specs if s.name == name)
        self._procs[name] = self._popen(self.command_for(spec), fh, self.env())

    # -- processes ---------------------------------------------------------------------
    @staticmethod
    def _popen(cmd: list[str], log: Any, env: dict[str, str]) -> subprocess.Popen:
        """One node process: in a session of its own (a terminal's Ctrl-C reaches us only; we
        forward it), and it dies with this process (:func:`walk_control.process.
        parent_death_preexec`: SIGTERM when we die, also by SIGKILL; docs/operations.md)."""
        from walk_control.process import parent_death_preexec

        return subprocess.Popen(
            cmd,
            stdout=log,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            env=env,
            start_new_session=True,
            preexec_fn=parent_death_preexec(),
        )

    def _start_processes(self) -> None:
        env = self.env()
        for spec in self.specs:
            log = self.out_dir / f"{spec.name}.log"
            self.logs[spec.name] = log
            fh = open(log, "w")  # closed in _stop_processes
            self._files[spec.name] = fh
            cmd = self.command_for(spec)
            fh.write("# " + " ".join(cmd) + "\n")
            fh.flush()
            self._procs[spec.name] = self._popen(cmd, fh, env)
        deadline = time.monotonic() + self.startup_timeout
        waiting = {s.name: s for s in self.specs}
        min_alive = time.monotonic() + 1.0
        while waiting:
            for name, spec in list(waiting.items()):
                code = self._procs[name].poll()
                if code is not None:
                    self.exits[name] = NodeExit(name, code, "exited", self.logs[name])
                    raise NodeStartError(
                        name,
                        f"{spec.entry} exited with code {code} during start-up",
                        _tail(self.logs[name]),
                        self.logs[name],
                    )
                if spec.ready_marker is None:
                    if time.monotonic() >= min_alive:
                        del waiting[name]
                elif spec.ready_marker in self.logs[name].read_text(errors="replace"):
                    del waiting[name]
            if not waiting:
                break
            if time.monotonic() >= deadline:
                name = next(iter(waiting))
                raise NodeStartError(
                    name,
                    f"no {waiting[name].ready_marker!r} in its log within "
                    f"{self.startup_timeout:.0f} s",
                    _tail(self.logs[name]),
                    self.logs[name],
                )
            time.sleep(0.05)

    def _stop_processes(self) -> None:
        running = {n: p for n, p in self._procs.items() if n not in self.exits}
        for name, proc in running.items():
            if proc.poll() is not None:
                self.exits[name] = NodeExit(name, proc.returncode, "exited", self.logs[name])
        running = {n: p for n, p in running.items() if n not in self.exits}
        for sig, how, wait in (
            (signal.SIGINT, "sigint", self.stop_timeout),
            (signal.SIGTERM, "sigterm", 2.0),
            (signal.SIGKILL, "sigkill", 5.0),
        ):
            if not running:
                break
            for proc in running.values():
                try:
                    proc.send_signal(sig)
                except ProcessLookupError:
                    pass
            deadline = time.monotonic() + wait
            while running and time.monotonic() < deadline:
                for name, proc in list(running.items()):
                    if proc.poll() is not None:
                        self.exits[name] = NodeExit(name, proc.returncode, how, self.logs[name])
                        del running[name]
                time.sleep(0.02)
        for fh in self._files.values():
            fh.close()
        self._files.clear()

    # -- composed ----------------------------------------------------------------------
    def _start_composed(self) -> None:
        import rclpy
        from rclpy.context import Context

        from walk_control.nodes.lean import make_executor

        os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
        self.context = Context()
        rclpy.init(context=self.context, domain_id=self.domain_id)
        self.executor = make_executor(context=self.context)  # $WALK_EXECUTOR, default events
        for spec in self.specs:
            try:
                cls = resolve_node_class(spec)
                node = cls(
                    context=self.context,
                    cli_args=self.args_for(spec),
                    start_parameter_services=self.parameter_services,
                )
            except Exception as exc:
                raise NodeStartError(spec.name, f"{type(exc).__name__}: {exc}") from exc
            self.nodes[spec.name] = node
            self.executor.add_node(node)
        self._apply_sched_priority()
        if self.spin_mode == "thread":
            self._thread = threading.Thread(target=self._spin, name="walk-graph", daemon=True)
            self._thread.start()

    def _apply_sched_priority(self) -> None:
        """Composed: one process, so the highest ``sched_priority`` of its nodes (0: none) for
        every thread of it — this one included — until :meth:`stop`."""
        from walk_control.nodes.common import declare_sched_priority
        from walk_control.nodes.sched import apply_priority

        priority = max((declare_sched_priority(n) for n in self.nodes.values()), default=0)
        if priority:
            ok, text = apply_priority(priority)
            print(f"composed graph: {text}", flush=True)
            self._sched_applied = ok

    def _spin(self) -> None:
        while not self._stop.is_set() and self.context.ok():
            try:
                self.executor.spin_once(timeout_sec=0.05)
            except Exception as exc:  # a callback raised: the graph is dead
                self._error = (self._guess_node(exc), exc)
                return

    def _guess_node(self, exc: BaseException) -> str:
        """Name of the node the failing callback belongs to: the deepest frame whose ``self``
        is one of the graph's nodes (also for methods inherited from shared base classes),
        else the deepest frame in a node class's module."""
        tb = exc.__traceback__
        by_self = by_module = None
        ids = {id(n): k for k, n in self.nodes.items()}
        mods = {type(n).__module__: k for k, n in self.nodes.items()}
        while tb is not None:
            frame = tb.tb_frame
            owner = frame.f_locals.get("self")
            if owner is not None and id(owner) in ids:
                by_self = ids[id(owner)]
            mod = frame.f_globals.get("__name__")
            if mod in mods:
                by_module = mods[mod]
            tb = tb.tb_next
        return by_self or by_module or "unknown node"

    def _stop_composed(self) -> None:
        import rclpy

        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        if self.executor is not None:
            self.executor.shutdown(timeout_sec=1.0)
        for name, node in self.nodes.items():
            if name not in self.exits:
                try:
                    node.destroy_node()
                except Exception:
                    pass
                self.exits[name] = NodeExit(name, 0, "composed", None)
        if self.context is not None:
            rclpy.try_shutdown(context=self.context)
        if self._sched_applied:
            from walk_control.nodes.sched import apply_priority

            apply_priority(0)  # back to normal scheduling for the rest of this process
            self._sched_applied = False
