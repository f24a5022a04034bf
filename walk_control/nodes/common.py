"""Shared node infrastructure: QoS profiles, dataclass parameters, sim time, logging, main().

Every walk node is message conversion and scheduling around a core object
(docs/architecture.md). What they all need lives here:

- QoS profiles of ``docs/interfaces.md`` (:data:`LOCKSTEP_QOS`, :data:`SENSOR_QOS`,
  :data:`RELIABLE_QOS`, :data:`LATCHED_QOS`),
- :func:`declare_dataclass_parameters`: a frozen core dataclass as ROS parameters, with
  descriptors (doc, ranges, read-only), validation by the dataclass itself on every set;
  :func:`config_defaults` gives a node's sections of the shipped config files as defaults,
- :func:`default_use_sim_time`: sim time unless the command line says otherwise,
- :class:`RateLimitedLogger`: one warning per key per period, with a counter,
- :func:`run_node`: the body of every ``main()`` (init, one executor of ``lean``, clean
  shutdown on SIGINT/SIGTERM without a traceback),
- :class:`~walk_control.nodes.sync.StampSynchronizer` (re-exported) for lockstep inputs.
"""

from __future__ import annotations

import array
import dataclasses
import faulthandler
import gc
import math
import signal
import sys
import time
import types
import typing
from collections.abc import Callable, Collection, Mapping, Sequence
from pathlib import Path
from typing import Any, Generic, TypeVar

import rclpy
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
    qos_profile_sensor_data,
)
from rclpy.signals import SignalHandlerOptions

from walk_control.core.params import ParameterError, config_path, from_mapping, load_section
from walk_control.nodes.sched import PARAMETER as SCHED_PARAMETER
from walk_control.nodes.sched import apply_priority
from walk_control.nodes.sync import StampSynchronizer

__all__ = [
    "LATCHED_QOS",
    "LOCKSTEP_INPUT_QOS",
    "LOCKSTEP_QOS",
    "READY_MARKER",
    "RELIABLE_QOS",
    "SENSOR_QOS",
    "ParameterBinding",
    "RateLimitedLogger",
    "StampSynchronizer",
    "config_defaults",
    "declare_dataclass_parameters",
    "default_use_sim_time",
    "run_node",
    "sim_time_parameter",
]

T = TypeVar("T")

# -- QoS (docs/interfaces.md) ----------------------------------------------------------------

#: "sensor": best effort, volatile, depth 5. For subscribers that may miss a sample (plots,
#: monitors). Compatible with the RELIABLE publishers below.
SENSOR_QOS: QoSProfile = qos_profile_sensor_data

#: Sensor streams and commands in lockstep: a lost sample stalls the bridge, so RELIABLE,
#: volatile, keep last 10 (docs/contracts.md).
LOCKSTEP_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=10,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)

#: The readers of a lockstep node's inputs (LockstepNode): LOCKSTEP_QOS with keep last 100.
#: A burst of malformed messages on a topic (the fuzz test's: ~40 at once when the fuzzer fell
#: behind) pushed the real message of a tick out of a 10-deep reader queue before the node
#: took it: the tick waited LATE_WAIT_TIMEOUT (10 s) and went on without it (docs/operations.md,
#: Fuzzing). Matches every LOCKSTEP_QOS publisher (depth is not part of QoS matching).
LOCKSTEP_INPUT_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=100,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)

#: "reliable": reliable, volatile, depth 10 (commands such as /cmd_vel, events).
RELIABLE_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=10,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)

#: "latched": reliable, transient-local, depth 1 (plans, gains: late joiners get the last).
LATCHED_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)


# -- parameters from a frozen dataclass ------------------------------------------------------

_SCALAR_TYPES: dict[Any, Parameter.Type] = {
    float: Parameter.Type.DOUBLE,
    int: Parameter.Type.INTEGER,
    bool: Parameter.Type.BOOL,
    str: Parameter.Type.STRING,
}
_ARRAY_TYPES: dict[Any, Parameter.Type] = {
    float: Parameter.Type.DOUBLE_ARRAY,
    int: Parameter.Type.INTEGER_ARRAY,
    bool: Parameter.Type.BOOL_ARRAY,
    str: Parameter.Type.STRING_ARRAY,
}


def _ros_type(name: str, tp: Any) -> tuple[Parameter.Type, Any]:
    """ROS parameter type and element type for a dataclass field annotation."""
    if tp in _SCALAR_TYPES:
        return _SCALAR_TYPES[tp], tp
    origin = typing.get_origin(tp)
    if origin is tuple or (isinstance(tp, types.GenericAlias) and origin is tuple):
        args = [a for a in typing.get_args(tp) if a is not Ellipsis]
        if args and all(a == args[0] for a in args) and args[0] in _ARRAY_TYPES:
            return _ARRAY_TYPES[args[0]], args[0]
    raise ParameterError(
        f"field {name!r}: type {tp!r} has no ROS parameter type "
        "(use float, int, bool, str or a homogeneous tuple of them)"
    )


def _to_ros_value(value: Any, ptype: Parameter.Type) -> Any:
    """Coerce a Python default to what rclpy accepts for ``ptype`` (int → float, tuple → list)."""
    if ptype == Parameter.Type.DOUBLE and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if ptype == Parameter.Type.DOUBLE_ARRAY:
        return [float(v) for v in value]
    if ptype in (
        Parameter.Type.INTEGER_ARRAY,
        Parameter.Type.BOOL_ARRAY,
        Parameter.Type.STRING_ARRAY,
    ):
        return list(value)
    return value


def _from_ros_value(value: Any) -> Any:
    """rclpy gives arrays as ``array.array`` or lists; the core loaders want lists."""
    if isinstance(value, array.array):
        return value.tolist()
    return value


def _descriptor(
    name: str, f: dataclasses.Field, ptype: Parameter.Type, read_only: bool
) -> ParameterDescriptor:
    meta = f.metadata or {}
    doc = str(meta.get("doc", "")) or f"{name} (see the core dataclass docstring)"
    desc = ParameterDescriptor(
        name=name, type=ptype.value, description=doc, read_only=bool(read_only)
    )
    rng = meta.get("range")
    if rng is not None:
        lo, hi = rng
        if ptype in (Parameter.Type.DOUBLE, Parameter.Type.DOUBLE_ARRAY):
            desc.floating_point_range = [
                FloatingPointRange(from_value=float(lo), to_value=float(hi), step=0.0)
            ]
        elif ptype in (Parameter.Type.INTEGER, Parameter.Type.INTEGER_ARRAY):
            desc.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=0)]
    return desc


class ParameterBinding(Generic[T]):
    """A node's parameters bound to a frozen dataclass; ``value`` is always the valid current.

    Created by :func:`declare_dataclass_parameters`. ``names`` are the ROS parameter names
    (prefix + field).
    """

    def __init__(
        self,
        node: Node,
        cls: type[T],
        prefix: str,
        fields: Mapping[str, dataclasses.Field],
        on_change: Callable[[T], None] | None,
    ) -> None:
        self.node = node
        self.cls = cls
        self.prefix = prefix
        self._fields = dict(fields)  # ros name -> field
        self._on_change = on_change
        self._pending: T | None = None
        self.value: T = self._build({})
        self.changes = 0  # accepted run-time changes
        self.refusals = 0  # refused run-time changes

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(self._fields)

    def _build(self, new: Mapping[str, Any]) -> T:
        values = {
            n: _from_ros_value(self.node.get_parameter(n).value) for n in self._fields.keys()
        }
        values.update({n: _from_ros_value(v) for n, v in new.items()})
        return from_mapping(
            self.cls, values, source=f"node {self.node.get_name()!r}", prefix=self.prefix
        )

    def _on_set(self, params: list[Parameter]) -> SetParametersResult:
        """Validate by constructing the dataclass with the new values; refuse with the reason."""
        ours = {p.name: p.value for p in params if p.name in self._fields}
        if not ours:
            return SetParametersResult(successful=True)
        try:
            candidate = self._build(ours)
        except (ParameterError, TypeError, ValueError) as exc:
            self.refusals += 1
            return SetParametersResult(successful=False, reason=str(exc))
        self._pending = candidate
        return SetParametersResult(successful=True)

    def _post_set(self, params: list[Parameter]) -> None:
        """Commit after every on-set callback agreed; then tell the user."""
        if self._pending is None or not any(p.name in self._fields for p in params):
            return
        self.value, self._pending = self._pending, None
        self.changes += 1
        if self._on_change is not None:
            self._on_change(self.value)


def config_defaults(node_name: str, files: Sequence[str | Path]) -> dict[str, Any]:
    """Parameters node ``node_name`` gets from shipped ``files`` (names in config/ or paths).

    ``/**`` and the node's own section of each file, later files winning: what
    ``--params-file`` would give, as ``defaults`` for :func:`declare_dataclass_parameters`
    when a node is built without parameter files (tests, scripts).
    """
    out: dict[str, Any] = {}
    for f in files:
        path = Path(f)
        out.update(load_section(path if path.is_file() else config_path(str(f)), node_name))
    return out


def declare_dataclass_parameters(
    node: Node,
    cls: type[T],
    *,
    defaults: Mapping[str, Any] | None = None,
    prefix: str = "",
    read_only: Collection[str] = (),
    on_change: Callable[[T], None] | None = None,
) -> ParameterBinding[T]:
    """Declare one ROS parameter per field of frozen dataclass ``cls``; keep them valid.

    - name ``prefix + field``; type from the annotation (float, int, bool, str, tuples);
    - default: ``defaults[name]`` (e.g. ``walk_control.core.params.load_section(...)``), else
      the field's default; a ``--params-file`` / ``-p`` override wins as usual in ROS;
    - descriptor: ``field(metadata={"doc": ..., "range": (lo, hi), "read_only": True})``, all
      optional; ``read_only`` adds field names (without prefix) that cannot change at run
      time (e.g. ``dt``, horizon lengths);
    - every ``set_parameters`` touching these names builds the dataclass with the new values;
      if its ``__post_init__`` raises, the set is refused with that message as the reason,
      otherwise ``on_change(new_dataclass)`` is called and ``binding.value`` updated.

    Raises :class:`ParameterError` if the values at start-up do not validate.
    """
    if not (dataclasses.is_dataclass(cls) and isinstance(cls, type)):
        raise TypeError(f"{cls!r} is not a dataclass type")
    defaults = dict(defaults or {})
    hints = typing.get_type_hints(cls)
    fixed = set(read_only)
    unknown_ro = fixed - {f.name for f in dataclasses.fields(cls)}
    if unknown_ro:
        raise ParameterError(f"read_only names {sorted(unknown_ro)} are not fields of {cls}")
    declared: dict[str, dataclasses.Field] = {}
    for f in dataclasses.fields(cls):
        if not f.init:
            continue
        name = prefix + f.name
        ptype, _ = _ros_type(name, hints[f.name])
        if name in defaults:
            default = defaults[name]
        elif f.default is not dataclasses.MISSING:
            default = f.default
        elif f.default_factory is not dataclasses.MISSING:
            default = f.default_factory()
        else:
            default = None
        ro = f.name in fixed or bool((f.metadata or {}).get("read_only", False))
        desc = _descriptor(name, f, ptype, ro)
        try:
            if default is None:
                node.declare_parameter(name, ptype, desc)
            else:
                node.declare_parameter(name, _to_ros_value(default, ptype), desc)
        except InvalidParameterTypeException as exc:
            raise ParameterError(
                f"node {node.get_name()!r}: parameter {name} must be of type {ptype.name} "
                f"(write floats with a decimal point in YAML): {exc}"
            ) from exc
        except InvalidParameterValueException as exc:
            raise ParameterError(f"node {node.get_name()!r}: {exc}") from exc
        declared[name] = f
    binding = ParameterBinding(node, cls, prefix, declared, on_change)
    node.add_on_set_parameters_callback(binding._on_set)
    node.add_post_set_parameters_callback(binding._post_set)
    return binding


# -- sim time -------------------------------------------------------------------------------


def sim_time_parameter(enabled: bool = True) -> Parameter:
    """The ``use_sim_time`` override for a node constructor (composed mode)."""
    return Parameter("use_sim_time", Parameter.Type.BOOL, bool(enabled))


def default_use_sim_time(node: Node, default: bool = True) -> bool:
    """Set ``use_sim_time`` to ``default`` unless it was given (``-p``, params file, overrides).

    The walk graph runs on the bridge's ``/clock`` (docs/architecture.md). Returns the value in
    force. Uses rclpy's record of the node's parameter overrides.
    """
    overrides = getattr(node, "_parameter_overrides", {})
    if "use_sim_time" not in overrides:
        node.set_parameters([sim_time_parameter(default)])
    return bool(node.get_parameter("use_sim_time").value)


# -- logging --------------------------------------------------------------------------------


class RateLimitedLogger:
    """At most one message per key per ``period`` seconds; every occurrence is counted.

    ``logger`` is anything with ``warning``/``info``/``error`` (an rclpy logger, a
    ``logging.Logger``); ``clock`` returns seconds (default: monotonic wall time; pass e.g.
    ``lambda: node.get_clock().now().nanoseconds * 1e-9`` for sim time). A message after
    suppressed ones says how many were suppressed.
    """

    def __init__(
        self, logger: Any, period: float = 1.0, clock: Callable[[], float] = time.monotonic
    ) -> None:
        if not (period >= 0 and math.isfinite(period)):
            raise ValueError(f"period must be a finite number >= 0, got {period!r}")
        self._logger = logger
        self.period = float(period)
        self._clock = clock
        self._last: dict[str, float] = {}
        self.counts: dict[str, int] = {}  # occurrences per key
        self.suppressed: dict[str, int] = {}  # suppressed since the last emitted message

    def _log(self, level: str, key: str, text: str) -> bool:
        now = self._clock()
        self.counts[key] = self.counts.get(key, 0) + 1
        last = self._last.get(key)
        if last is not None and now - last < self.period and now >= last:
            self.suppressed[key] = self.suppressed.get(key, 0) + 1
            return False
        self._last[key] = now
        n = self.suppressed.pop(key, 0)
        suffix = f" [{self.counts[key]} in total, {n} suppressed since last]" if n else ""
        # one call site per severity: rclpy refuses a second severity from the same line
        # ("Logger severity cannot be changed between calls")
        if level == "error":
            self._logger.error(f"{text}{suffix}")
        elif level == "info":
            self._logger.info(f"{text}{suffix}")
        elif hasattr(self._logger, "warning"):
            self._logger.warning(f"{text}{suffix}")
        else:
            self._logger.warn(f"{text}{suffix}")
        return True

    def warning(self, key: str, text: str) -> bool:
        """Log ``text`` as a warning unless ``key`` was logged within the period."""
        return self._log("warning", key, text)

    def info(self, key: str, text: str) -> bool:
        return self._log("info", key, text)

    def error(self, key: str, text: str) -> bool:
        return self._log("error", key, text)


# -- main -----------------------------------------------------------------------------------


#: Logged by :func:`run_node` once the node is constructed and spinning (bring-up waits for it).
READY_MARKER = "node ready"


def declare_sched_priority(node: Node) -> int:
    """Declare ``sched_priority`` (:mod:`walk_control.nodes.sched`) if needed; its value."""
    if not node.has_parameter(SCHED_PARAMETER):
        desc = ParameterDescriptor(
            description="0: normal scheduling; 1..99: SCHED_FIFO priority of every thread of "
            "this process (real-time mode, walk_control.nodes.sched)",
            read_only=True,
            integer_range=[IntegerRange(from_value=0, to_value=99, step=1)],
        )
        try:
            node.declare_parameter(SCHED_PARAMETER, 0, desc)
        except (InvalidParameterValueException, InvalidParameterTypeException) as exc:
            raise ParameterError(f"{SCHED_PARAMETER}: {exc}") from exc
    return int(node.get_parameter(SCHED_PARAMETER).value)


def _sched_priority(node: Node) -> int:
    """Declare and apply ``sched_priority`` for this process; returns it."""
    priority = declare_sched_priority(node)
    if priority:
        ok, text = apply_priority(priority)
        (node.get_logger().info if ok else node.get_logger().warning)(text)
    return priority


class CallbackGuard:
    """An exception escaping a callback is counted and logged as one line, never the end of
    the process: one malformed message (or a negative ``/clock`` inside rclpy's TimeSource)
    must not stop a walk node. The same error is logged at most once per second."""

    def __init__(self, logger: Any, counters: dict[str, int] | None = None) -> None:
        self.log = RateLimitedLogger(logger, period=1.0)
        self.count = 0
        self.counters = counters  # a node's counters: ``callback_errors`` (on /diagnostics)

    def caught(self, exc: BaseException) -> None:
        self.count += 1
        if self.counters is not None:
            self.counters["callback_errors"] = self.counters.get("callback_errors", 0) + 1
        where = ""
        tb = exc.__traceback__
        while tb is not None and tb.tb_next is not None:
            tb = tb.tb_next
        if tb is not None:
            where = f" at {Path(tb.tb_frame.f_code.co_filename).name}:{tb.tb_lineno}"
        kind = type(exc).__name__
        self.log.error(
            f"cb:{kind}{where}",
            f"callback error {kind}{where}: {str(exc)[:300]} (input dropped, node keeps "
            f"running; {self.count} callback errors so far)",
        )


#: [s] a node's clean-up after the spin (executor, node, context) longer than this: the
#: stacks of all threads go to stderr and the process exits 1 (faulthandler).
SHUTDOWN_TIMEOUT_S = 3.0


def run_node(
    node_cls: Callable[..., Node],
    args: Sequence[str] | None = None,
    *,
    use_sim_time: bool | None = True,
    node_kwargs: Mapping[str, Any] | None = None,
) -> int:
    """Body of every node's ``main()``: init, spin one executor, shut down.

    The executor: :func:`walk_control.nodes.lean.make_executor` (``$WALK_EXECUTOR``).

    SIGINT and SIGTERM end the spin (handlers of our own, checked at least every 0.1 s), then
    the node is destroyed while the context is still valid (so a node can log its final
    counters in ``destroy_node``), and the process exits 0 without a traceback — or, if that
    clean-up hangs longer than :data:`SHUTDOWN_TIMEOUT_S`, exits 1 with every thread's stack
    on stderr (the node's log in the bring-up). A start-up
    failure (bad parameters) is reported as one error line and exit code 1. ``use_sim_time``
    is the default applied when the command line does not set it (None: ROS's default).
    """
    argv = list(sys.argv if args is None else args)
    rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    # The handlers only set a flag: raising from a handler can land inside a pybind11 call
    # (take_message) and come out as a RuntimeError, i.e. exit code 1 on Ctrl-C (seen).
    stop: list[int] = []
    previous = {
        s: signal.signal(s, lambda signum, frame: stop.append(signum))
        for s in (signal.SIGINT, signal.SIGTERM)
    }
    node: Node | None = None
    from walk_control.nodes.lean import make_executor

    executor = make_executor()  # $WALK_EXECUTOR (default: rclpy's EventsExecutor)
    code = 0
    try:
        node = node_cls(**dict(node_kwargs or {}))
        if use_sim_time is not None:
            default_use_sim_time(node, use_sim_time)
        executor.add_node(node)
        priority = _sched_priority(node)
        # start-up objects (models, modules, messages' classes) out of the collector's sight:
        # a full collection then scans only what the loop allocates (no multi-ms pauses)
        gc.collect()
        gc.freeze()
        sim = node.get_parameter("use_sim_time").value
        node.get_logger().info(f"{READY_MARKER} (use_sim_time={sim})")
        reapply_at = time.monotonic() + 2.0 if priority else math.inf
        counters = getattr(node, "counters", None)
        if not isinstance(counters, dict):  # the bridge: counts
            counters = getattr(node, "counts", None)
        guard = CallbackGuard(node.get_logger(), counters if isinstance(counters, dict) else None)
        while rclpy.ok() and not stop:
            try:
                executor.spin_once(timeout_sec=0.1)
            except (KeyboardInterrupt, ExternalShutdownException):
                raise
            except Exception as exc:  # a callback (ours or rclpy's own) raised: keep spinning
                try:
                    guard.caught(exc)
                except Exception:  # pragma: no cover - the report itself must not end it
                    guard.count += 1
            if time.monotonic() > reapply_at:  # threads the middleware started since
                reapply_at = math.inf
                apply_priority(priority)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except ParameterError as exc:
        print(f"[{getattr(node_cls, '__name__', node_cls)}] parameter error: {exc}", flush=True)
        code = 1
    finally:
        # A second SIGINT/SIGTERM during clean-up only sets the flag again (our handlers stay
        # until the end): no KeyboardInterrupt from inside destroy_node, exit code unchanged.
        # Clean-up once hung past the bring-up's 5 s SIGINT grace (seen once in ~30 suite
        # runs, not reproduced): bound it, and leave every thread's stack in the log (exit 1).
        # A node with long clean-up work (the bridge's GIF) asks for more time.
        budget = SHUTDOWN_TIMEOUT_S + float(getattr(node, "cleanup_budget_s", 0.0) or 0.0)
        faulthandler.dump_traceback_later(budget, exit=True)
        try:
            executor.shutdown(timeout_sec=1.0)
        except Exception as exc:  # pragma: no cover - rclpy's own clean-up
            print(f"[{getattr(node_cls, '__name__', node_cls)}] executor shutdown: {exc}")
        if node is not None:
            try:
                node.destroy_node()
            except Exception as exc:  # never let clean-up hide the exit code
                print(f"[{getattr(node_cls, '__name__', node_cls)}] destroy_node: {exc}")
        rclpy.try_shutdown()
        faulthandler.cancel_dump_traceback_later()
        for s, handler in previous.items():
            # a node process ends now: a late signal during the interpreter's own teardown
            # must not turn exit 0 into a KeyboardInterrupt (-2); in-process callers (tests)
            # get their handlers back
            default = handler in (signal.default_int_handler, signal.SIG_DFL)
            signal.signal(s, signal.SIG_IGN if default and args is None else handler)
    return code
