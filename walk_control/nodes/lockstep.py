"""The lockstep node base: everything a walk node does around its one ``compute`` per tick.

The walk runs in lockstep with the simulator bridge (docs/architecture.md): every message of tick
``k`` carries ``header.stamp = t_k``. A walk node is its parameters plus :meth:`compute`, from
the input messages of one tick to its output messages; :class:`LockstepNode` owns the rest,
once for all four nodes:

- **synchronisation**: the inputs of tick k are joined by stamp
  (:class:`~walk_control.nodes.sync.StampSynchronizer`); tick k fires when all required
  inputs of t_k are in;
- **inputs of the previous tick** (:attr:`Input.previous`): a message the node needs from the
  tick it computed last (the swing leg's foot targets for the controller, the step
  modification for the pattern generator). Once the chain runs, a tick waits for it — for
  determinism — at most ``wait_timeout`` wall seconds (then it goes on without it, counted
  ``<key>_timeouts`` and logged); a newer complete tick ends the wait (``<key>_superseded``).
  In lockstep (``/sim/epoch`` says so) the wall timeout ends the wait only for a producer
  that is gone: while a publisher that produced the topic is still there, a late message is
  waited for (``<key>_late``, logged once per tick) — a loaded machine delays messages by
  seconds, and going on without one made the same seed give a different run;
  With ``fire_ahead`` the previous-tick input alone fires the next tick (the pattern
  generator plans t_k as soon as the modification of t_(k-1) is in, before its clock);
- **re-publish**: a topic delivering the stamp of a tick already computed again (the bridge's
  watchdog re-publishes a tick whose command was lost) re-sends that tick's messages
  unchanged instead of stepping the controller twice (``republished``);
- **restart**: a stamp going back on a :attr:`Input.restart` topic is a simulation reset:
  the node forgets the walk (:meth:`on_restart`) and takes the new run's first messages,
  also those that came before the one that showed it (``restarts``);
- **timing and diagnostics**: compute time per tick (:class:`CycleTimer`), the node's counters
  plus the synchroniser's on ``/diagnostics`` once per second of stamp time, the final
  counters logged at shutdown.

Single-threaded and event-driven (no blocking waits), so the nodes also run composed in one
executor.
"""

from __future__ import annotations

import math
import struct
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.clock import Clock, ClockType
from std_msgs.msg import Header

from walk_control import trace
from walk_control.core.params import ParameterError
from walk_control.nodes.common import (
    LATCHED_QOS,
    LOCKSTEP_INPUT_QOS,
    RELIABLE_QOS,
    RateLimitedLogger,
    declare_dataclass_parameters,
)
from walk_control.nodes.lean import LeanNode
from walk_control.nodes.sync import StampSynchronizer
from walk_control.nodes.takeover import HANDOVER, TakeoverClient, TakeoverKeeper
from walk_control.nodes.wire.diagnostics import diagnostics_msg
from walk_control.nodes.wire.epoch import EPOCH_TOPIC, epoch_from_msg
from walk_control.nodes.wire.stamps import ns_to_time, stamp_to_ns

__all__ = ["CycleTimer", "Input", "JoinParams", "LockstepNode", "Outputs"]

JOIN_MODES = ("take_over", "refuse", "blind")


@dataclass(frozen=True)
class JoinParams:
    """What a stateful walk node (zmp_controller, pattern_generator) started while the walk
    runs does (docs/operations.md, Restarts)."""

    on_join: str = field(
        default="take_over",
        metadata={
            "doc": "take_over: continue from the state the other nodes kept (else refuse); "
            "refuse: compute nothing until /sim/reset; blind: start from scratch (the robot "
            "falls; for the restart experiment's arm only)"
        },
    )

    def __post_init__(self) -> None:
        if self.on_join not in JOIN_MODES:
            raise ParameterError(f"on_join must be one of {JOIN_MODES}, got {self.on_join!r}")


#: ``(publisher, message or CDR bytes)`` in publishing order.
Outputs = list[tuple[Any, Any]]


class CycleTimer:
    """Per-cycle compute times (perf_counter around the step) over the last ``window`` cycles."""

    def __init__(self, window: int = 1000) -> None:
        self._buf = np.zeros(int(window))
        self._n = 0

    def add(self, seconds: float) -> None:
        self._buf[self._n % len(self._buf)] = seconds
        self._n += 1

    @property
    def count(self) -> int:
        return self._n

    def stats(self) -> dict[str, float]:
        """``compute_{median,p99,max}_ms`` of the window (NaN before the first cycle) and
        ``compute_n`` (cycles in the window): the keys the demo report reads."""
        n = min(self._n, len(self._buf))
        if n == 0:
            med = p99 = mx = math.nan
        else:
            v = self._buf[:n] * 1e3
            med, p99, mx = float(np.median(v)), float(np.percentile(v, 99)), float(v.max())
        return {
            "compute_median_ms": med,
            "compute_p99_ms": p99,
            "compute_max_ms": mx,
            "compute_n": n,
        }


def _header_stamp(msg: Any) -> Any:
    return msg.header.stamp


@dataclass(frozen=True)
class Input:
    """One input topic of a lockstep node.

    ``wrap``: subscribe raw (CDR bytes) and hand ``wrap(bytes)`` on (it must have the
    stamp ``stamp(wrapped)`` reads). ``restart``: a stamp going back here is a simulation
    reset. ``previous``: the message of the last computed tick is needed (``previous`` is its
    counter key); ``optional``: joined if it came, not waited for. ``check``: the contract
    check on arrival (``None`` or the reason; it may raise ``ValueError``): a message that
    fails it never enters the synchroniser — it is counted under ``bad`` and logged — so a
    malformed message cannot take the place of the real one of its tick.
    """

    topic: str
    msg_type: Any
    wrap: Callable[[bytes], Any] | None = None
    restart: bool = False
    previous: str = ""
    optional: bool = False
    stamp: Callable[[Any], Any] = _header_stamp
    check: Callable[[Any], str | None] | None = None
    bad: str = ""


class LockstepNode(LeanNode):
    """See the module docstring. ``counters``, ``timer``, ``sync`` and ``log`` are public."""

    #: messages of this many newest ticks are kept for a re-publish
    KEEP_TICKS = 3
    DIAGNOSTICS_PERIOD_NS = 1_000_000_000
    #: [s wall] period of the check of a waiting tick
    WAIT_CHECK_PERIOD = 0.02
    #: an input stamped more than this many ticks after the reference (the last computed tick,
    #: or the node's sim clock if newer) is rejected before it enters the synchroniser
    #: (``stamp_future``): in lockstep nothing legitimate is more than 2 ticks ahead; in real
    #: time one that agrees with the node's sim clock is taken (``skipped_ahead``)
    STAMP_WINDOW_TICKS = 20
    #: [s wall] an incomplete tick waiting this long for a required input names the missing
    #: topic and its producer in the log and on ``/diagnostics`` (liveness)
    LIVENESS_TIMEOUT = 0.4
    #: [s wall] period of the liveness check (and of ``/diagnostics`` while nothing fires)
    LIVENESS_PERIOD = 0.1
    #: [s wall] lockstep: how long a tick waits past ``wait_timeout`` for the input of a
    #: producer that is still there (a late message: deterministic up to this) before it
    #: takes it for lost (a reader's queue overflowed, e.g. under a flood of bad messages)
    LATE_WAIT_TIMEOUT = 10.0
    #: [s wall] period of the look at who publishes each flowing input (liveness names them;
    #: a lockstep wait lasts while one of them is there)
    PRODUCER_LOOK_PERIOD = 2.0
    #: [s wall] how long a malformed message waits for the real one of its tick (from its
    #: first arrival: more malformed ones of that tick and topic do not renew the wait)
    BAD_GRACE = 0.1
    #: [s wall] the same in lockstep (``/sim/epoch`` says so): the bound of a late message,
    #: as for a previous-tick input (LATE_WAIT_TIMEOUT). A loaded machine delays the real
    #: message by more than BAD_GRACE: with zmp_controller descheduled for 0.5 s a forged
    #: controller state was used and the same seed gave another walk; 2 s still let 1.5 s
    #: stalls through (4 used in swing_leg) — nothing moves while a tick waits, so waiting
    #: costs wall time only; a real producer that sends a malformed message costs its tick
    #: this long (docs/operations.md, Fuzzing)
    BAD_GRACE_LOCKSTEP = LATE_WAIT_TIMEOUT
    #: [s wall] computing nothing this long, a node takes the time of its restart topic
    RESYNC_AFTER = 2.0
    #: [ns] a first tick this long after the run's start: the node joins a running walk (in
    #: lockstep no tick passes until every node answered, so a node started with the run
    #: computes tick 0)
    JOIN_GRACE_NS = 500_000_000
    #: [s wall] a joining node waits at most this long for the state to take over
    TAKEOVER_WAIT = 3.0
    #: a kept state older than this many ticks is not taken over: the walk went on without
    #: the node (real time), the robot is not where that state has it (in lockstep nothing
    #: moves while a node is away: 1-2 ticks)
    TAKEOVER_MAX_AGE_TICKS = 5

    def __init__(
        self,
        name: str,
        *,
        counters: Iterable[str] = (),
        normal: Sequence[str] = (),
        **kwargs: Any,
    ) -> None:
        """The node; its inputs are subscribed by :meth:`listen` (after its parameters)."""
        super().__init__(name, **kwargs)
        self.node_name = name
        self.normal = tuple(normal)
        self.wait_timeout = 1.0  # [s wall] nodes set it from their parameters
        self.wait_for_previous = True
        self.counters: dict[str, int] = dict.fromkeys(
            [
                "ticks",
                "republished",
                "restarts",
                "skipped",
                "stamp_future",
                "stamp_past",
                "bad_epoch",
                "compute_errors",
                "callback_errors",
                "input_stalls",
                "falls",
                "resyncs",
                "skipped_ahead",
                "takeovers",
                "join_refused",
                "takeover_timeouts",
                "takeover_superseded",
                "bad_takeover_msgs",
                "recomputed",
                *counters,
            ],
            0,
        )
        self.timer = CycleTimer()
        self.log = RateLimitedLogger(self.get_logger(), period=1.0)
        self.pub_diag = self.create_publisher(DiagnosticArray, "/diagnostics", RELIABLE_QOS)
        self.inputs: dict[str, Input] = {}
        self.fire_ahead = False
        self.ahead_counter = ""
        self._ahead: int | None = None  # the tick last fired ahead of its current inputs
        self._sent: dict[int, Outputs] = {}  # the messages of the newest ticks
        self._skipped: tuple[int, dict[str, Any]] | None = None  # newest tick, no outputs
        self._arrived: set[str] = set()  # topics that delivered the newest fired stamp
        self._previous: dict[str, dict[int, Any]] = {}
        self._previous_seen = False  # the chain runs: wait for the previous-tick inputs
        self._past: dict[int, dict[str, Any]] = {}  # messages older than the last tick
        self._waiting: tuple[int, dict[str, Any]] | None = None
        self._waiting_since = 0.0
        self._next_diag_ns = 0
        # epoch (/sim/epoch): once one was seen, a restart needs another one
        self.epoch: int | None = None
        self.epoch_mode = ""
        # joining a running walk (docs/operations.md, Restarts): None until the first tick
        # decides "fresh" (started with the run), "took_over", "refused" or "blind"
        self.join: str | None = None
        self.join_params = JoinParams()
        self.handover: TakeoverClient | None = None
        self.keeper: TakeoverKeeper | None = None
        self._takeover_since: float | None = None
        self._rerequested = False
        self.fallen = False
        self._epoch_start_ns: int | None = None  # the stamp window's reference after a restart
        # liveness: wall time of the newest message per topic, of the first message per stamp
        self._rx: dict[str, float] = {}
        self._held_bad: dict[tuple[int, str], tuple[Any, float, str, Input]] = {}
        self._first_seen: dict[int, float] = {}
        self._producers: dict[str, list[str]] = {}
        # the publisher endpoints (gids) of each input while it flowed: a lockstep wait for a
        # late message ends only when none of them is left (the producer is gone)
        self._producer_gids: dict[str, set[bytes]] = {}
        self._late_logged: int | None = None  # the tick whose late wait was logged
        self._next_producer_look = time.monotonic() + 1.0
        self._stalled: dict[str, float] = {}  # topic -> wall time its stall was reported
        self._last_diag_wall = time.monotonic()
        self._last_diag_ns = 0
        self._started_wall = time.monotonic()
        self._last_fire_wall = time.monotonic()

    def listen(
        self,
        inputs: Sequence[Input],
        *,
        dt: float,
        fire_ahead: bool = False,
        ahead_counter: str = "",
    ) -> None:
        """Subscribe the inputs (tick period ``dt`` [s]); see :class:`Input` and the module
        docstring for ``fire_ahead``."""
        self.dt_ns = round(dt * 1e9)
        self.inputs = {i.topic: i for i in inputs}
        for i in inputs:
            self.counters.setdefault(self._bad_key(i), 0)
        self.fire_ahead = fire_ahead
        self.ahead_counter = ahead_counter
        if ahead_counter:  # counts the current inputs that came after their tick fired ahead
            self.counters[ahead_counter] = 0
        prev = [i for i in inputs if i.previous]
        for key in [i.previous for i in prev] + list(self.extra_waits):
            self.counters[f"{key}_timeouts"] = 0
            self.counters[f"{key}_superseded"] = 0
            self.counters[f"{key}_late"] = 0
        self._previous = {i.topic: {} for i in prev}
        current = [i for i in inputs if not i.previous]
        self.sync = StampSynchronizer(
            [i.topic for i in current if not i.optional],
            self._on_complete,
            optional=[i.topic for i in current if i.optional],
        )  # a fired stamp's messages are handled here (re-publish, ahead), not refired
        for i in inputs:
            self._subscribe(i)
        self.create_subscription(Header, EPOCH_TOPIC, self._on_epoch, LATCHED_QOS)
        # hand-over: keep the other stateful nodes' state; a stateful node asks for its own
        self.keeper = TakeoverKeeper(self, self.node_name)
        if self.node_name in HANDOVER:
            self.join_params = declare_dataclass_parameters(
                self, JoinParams, read_only=["on_join"]
            ).value
            self.handover = TakeoverClient(self, self.node_name, on_reply=self.retry)
            self.handover.request()
        self.create_timer(
            self.LIVENESS_PERIOD,
            self._check_liveness,
            clock=Clock(clock_type=ClockType.STEADY_TIME),
        )
        if prev or self.extra_waits:
            self.create_timer(
                self.WAIT_CHECK_PERIOD,
                self._check_wait,
                clock=Clock(clock_type=ClockType.STEADY_TIME),
            )

    # -- to be provided by the node ------------------------------------------------------------
    def compute(self, stamp_ns: int, msgs: dict[str, Any]) -> Outputs | None:
        """Tick ``stamp_ns``'s output messages from its inputs (``None``: skip, counted)."""
        raise NotImplementedError

    def on_restart(self, stamp_ns: int) -> None:
        """The simulation was reset (time went back to ``stamp_ns``): forget the walk."""

    def missing(self, stamp_ns: int) -> list[str]:
        """Node-specific inputs tick ``stamp_ns`` still waits for (counter keys)."""
        return []

    #: node-specific wait keys (:meth:`missing`), so that the wait timer runs
    extra_waits: tuple[str, ...] = ()
    #: the topic each of :attr:`extra_waits` comes on (its producer's liveness, the log)
    extra_wait_topics: ClassVar[Mapping[str, str]] = {}

    def extra_diagnostics(self) -> dict[str, Any]:
        """More counters for ``/diagnostics`` (e.g. the command filter's)."""
        return {}

    def on_late_previous(self, topic: str, stamp_ns: int, msg: Any) -> None:
        """A previous-tick input that came after the next tick was computed without it."""

    def take_over_missing(self, stamp_ns: int) -> str | None:
        """Why the node cannot yet take over the walk at tick ``stamp_ns`` from the handed-over
        messages (:attr:`handover`); ``None``: it can (only nodes in ``HANDOVER``)."""
        return "this node has no take-over"

    def take_over(self, stamp_ns: int) -> str:
        """Initialise the node's state from the handed-over messages so that tick ``stamp_ns``
        continues the walk; returns what was taken over (for the log); ``ValueError``: it
        cannot (the node then refuses to join)."""
        raise ValueError("this node has no take-over")

    def on_fall(self, stamp_ns: int) -> None:
        """The robot fell (``/sim/epoch``): hold a safe posture / stop stepping (the base
        logs it once and sets :attr:`fallen`; a restart clears it)."""

    # -- inputs --------------------------------------------------------------------------------
    @staticmethod
    def _bad_key(i: Input) -> str:
        return i.bad or "bad_" + i.topic.strip("/").replace("/", "_")

    def _reject(self, i: Input, reason: str) -> None:
        key = self._bad_key(i)
        self.counters[key] = self.counters.get(key, 0) + 1
        self.log.warning(key, f"{i.topic} rejected: {reason[:200]}")

    def _on_raw(self, i: Input, data: bytes) -> None:
        assert i.wrap is not None
        try:
            msg = i.wrap(data)
        except (ValueError, TypeError, IndexError, struct.error) as exc:
            self._reject(i, f"undecodable ({type(exc).__name__}: {exc})")
            return
        self._on_input(i, msg)

    def _subscribe(self, i: Input) -> None:
        if i.wrap is not None:
            self.create_subscription(
                i.msg_type, i.topic, lambda m: self._on_raw(i, m), LOCKSTEP_INPUT_QOS, raw=True
            )
        else:
            self.create_subscription(
                i.msg_type, i.topic, lambda m: self._on_input(i, m), LOCKSTEP_INPUT_QOS
            )

    def mark_received(self, topic: str) -> None:
        """A node's own input (not an :class:`Input`, e.g. the pattern generator's /cmd_vel)
        came: for the liveness log and the producer of its wait (:attr:`extra_wait_topics`)."""
        self._rx[topic] = time.monotonic()

    def previous(self, topic: str, stamp_ns: int) -> Any | None:
        """The previous-tick input ``topic`` stamped ``stamp_ns``, if it came."""
        return self._previous[topic].get(stamp_ns)

    # -- stamps, epoch, fall ---------------------------------------------------------------
    def _stamp_reference(self, topic: str) -> int | None:
        """The newest tick this node knows to be real: the last computed one, else the first
        of the run after a restart, else (a node that just started, also while the walk
        runs) the node's sim clock — never for ``/clock`` itself."""
        ref = self.sync.last_fired
        if ref is None:
            ref = self._epoch_start_ns
        if ref is None and topic != "/clock" and self._time_source_running():
            now = self.get_clock().now().nanoseconds
            if now > 0:
                ref = now
        return ref

    def _matches_clock(self, ns: int) -> bool:
        """``ns`` is within 2 ticks of the node's sim clock (the ClockGuard's: a lone forged
        /clock does not move it)."""
        if not self._time_source_running():
            return False
        return abs(self.get_clock().now().nanoseconds - ns) <= 2 * self.dt_ns

    def _time_source_running(self) -> bool:
        try:
            return bool(self.get_clock().ros_time_is_active)
        except AttributeError:  # a steady/system clock
            return False

    def _stamp_ok(self, topic: str, ns: int) -> bool:
        """Reject (count, log) a stamp far ahead of the reference or before time zero."""
        if ns < 0:
            self.counters["stamp_past"] += 1
            self.log.warning("stamp_neg", f"{topic}: negative stamp {ns} ns rejected")
            return False
        ref = self._stamp_reference(topic)
        if ref is not None and ns > ref + self.STAMP_WINDOW_TICKS * self.dt_ns:
            if self.join is None and self._matches_clock(ns):
                return True  # just started while the walk runs: the sim clock says it is now
            gap_s = (ns - ref) * 1e-9
            if self.epoch_mode == "realtime" and gap_s <= self.RESYNC_AFTER:
                if self._matches_clock(ns):
                    # real time went on while this node's inputs stalled (a hiccup of more
                    # than 20 ticks): the sim clock says it is now, so the jump is a skipped
                    # stretch as a shorter one is — not 2 s of rejected inputs until the
                    # resync (docs/operations.md); a longer outage takes the resync below
                    self.counters["skipped_ahead"] += 1
                    self.log.warning(
                        "skipped_ahead",
                        f"{topic}: {gap_s:.3f} s of real time passed since tick "
                        f"{ref * 1e-9:.3f} s without a computed tick: continuing at "
                        f"{ns * 1e-9:.3f} s",
                    )
                    return True
            # a node that computed nothing for RESYNC_AFTER wall seconds while its restart
            # topic kept coming ahead (real time: a producer was away while the bridge went
            # on) takes the new time; forged stamps cannot do it while the chain runs
            now = time.monotonic()
            i = self.inputs.get(topic)
            if i is not None and i.restart and self._matches_clock(ns):
                if now - self._last_fire_wall > self.RESYNC_AFTER:
                    self.counters["resyncs"] += 1
                    self.get_logger().warning(
                        f"nothing computed for {now - self._last_fire_wall:.1f} s wall while "
                        f"{topic} runs at {ns * 1e-9:.3f} s: taking that time"
                    )
                    self._restart(ns, "resync")
                    return True
            self.counters["stamp_future"] += 1
            self.log.warning(
                "stamp_future",
                f"{topic}: stamp {ns * 1e-9:.3f} s is more than {self.STAMP_WINDOW_TICKS} ticks "
                f"after the current tick {ref * 1e-9:.3f} s: rejected",
            )
            return False
        return True

    def _on_epoch(self, msg: Header) -> None:
        try:
            e = epoch_from_msg(msg)
        except ValueError as exc:
            self.counters["bad_epoch"] += 1
            self.log.warning("epoch", f"{EPOCH_TOPIC} rejected: {exc}")
            return
        self.epoch_mode = e.mode
        if e.epoch != self.epoch:
            known = self.epoch is not None
            self.epoch = e.epoch
            if known and (self.sync.last_fired is not None or self._sent):
                # a /sim/reset (or a new bridge): the walk starts again at the epoch's stamp
                self._restart(e.stamp_ns, f"new simulation epoch {e.epoch}")
            else:
                self._epoch_start_ns = e.stamp_ns
        if self.join is None:
            self.retry()  # a tick waiting for the epoch to decide how to join
        if e.fallen and not self.fallen:
            self.fallen = True
            self.counters["falls"] += 1
            last = self.sync.last_fired
            at = f"{last * 1e-9:.2f} s" if last is not None else "start-up"
            self.get_logger().warning(
                f"the robot has fallen (tick {at}): {self.node_name} stops the walk and "
                "holds its safe output until /sim/reset"
            )
            self.on_fall(last or 0)

    def _on_input(self, i: Input, msg: Any) -> None:
        ns = stamp_to_ns(i.stamp(msg))
        if not self._stamp_ok(i.topic, ns):
            return
        if i.check is not None:
            try:
                reason = i.check(msg)
            except (ValueError, TypeError, IndexError) as exc:
                reason = str(exc) or type(exc).__name__
            if reason:
                self._hold_bad(i, ns, msg, reason)
                return
            held = self._held_bad.pop((ns, i.topic), None)
            if held is not None:  # the real message came: the malformed one is rejected
                self._reject(i, held[2])
        self._accept(i, ns, msg)

    def _hold_bad(self, i: Input, ns: int, msg: Any, reason: str) -> None:
        """A message failing its contract check waits :attr:`BAD_GRACE` wall seconds
        (:attr:`BAD_GRACE_LOCKSTEP` in lockstep) from the first malformed one of its tick and
        topic for the real one (which then replaces it: the bad one is counted as rejected);
        only if none comes is it passed on, for the node's compute to count and hold."""
        last = self.sync.last_fired
        if not i.previous and last is not None and ns <= last:
            self._reject(i, reason)  # its tick is computed already
            return
        key = (ns, i.topic)
        since = time.monotonic()
        if key in self._held_bad:
            self._reject(i, self._held_bad[key][2])  # the older malformed one
            since = self._held_bad[key][1]  # the wait runs from the first one
        self._held_bad[key] = (msg, since, reason, i)
        while len(self._held_bad) > 20:
            oldest = min(self._held_bad)
            _, _, why, j = self._held_bad.pop(oldest)
            self._reject(j, why)

    def _release_bad(self, now: float) -> None:
        """Held malformed messages whose grace is over go on to compute (see _hold_bad) —
        only for a tick that is real (valid messages of its stamp wait in the synchroniser;
        previous-tick inputs: the tick computed last), never one it would create."""
        pending = self.sync.pending
        last = self.sync.last_fired
        # never a tick ahead of time: firing it would drop an older tick that is still to
        # complete (stale) — the bridge waits for that tick's command: the lockstep graph
        # stalled for good after a burst of malformed messages stamped t_(k+1) — nor one the
        # bridge has not published yet (the sim clock; the pattern generator's reference for
        # t_(k+1) waits in the synchroniser before the bridge's tick k+1)
        oldest = min(pending) if pending else None
        clock_ns = self.get_clock().now().nanoseconds if self._time_source_running() else None
        if not clock_ns:  # no /clock yet (a node fed without the bridge): no time to go by
            clock_ns = None
        # a tick whose every input came malformed is real too (else it would never fire)
        held: dict[int, set[str]] = {}
        for ns, topic in self._held_bad:
            held.setdefault(ns, set()).add(topic)
        complete = {ns for ns, topics in held.items() if set(self.sync.required) <= topics}
        grace = self.BAD_GRACE_LOCKSTEP if self.epoch_mode == "lockstep" else self.BAD_GRACE
        for key in [k for k, v in self._held_bad.items() if now - v[1] > grace]:
            ns = key[0]
            msg, _, reason, i = self._held_bad[key]
            if not i.previous and last is not None and ns <= last:
                del self._held_bad[key]
                self._reject(i, reason)  # the tick went on without it
                continue
            if not i.previous and i.topic in pending.get(ns, {}):
                del self._held_bad[key]
                self._reject(i, reason)  # the real one is in (it came first)
                continue
            real = ns in pending or ns in complete
            if not i.previous and (
                (oldest is not None and ns > oldest) or (clock_ns is not None and ns > clock_ns)
            ):
                real = False  # not yet: its time comes after the older tick's
            if (i.previous and ns != self._last_sent) or (not i.previous and not real):
                if i.previous and self._last_sent is not None and ns < self._last_sent:
                    del self._held_bad[key]
                    self._reject(i, reason)
                continue  # no such tick (yet): it stays held, bounded by _hold_bad
            del self._held_bad[key]
            self.log.warning(
                "bad_used",
                f"{i.topic} of {ns * 1e-9:.3f} s malformed ({reason[:120]}), "
                "no other came: the node holds / measures nothing this tick",
            )
            self._accept(i, ns, msg)

    def _accept(self, i: Input, ns: int, msg: Any) -> None:
        self._rx[i.topic] = now = time.monotonic()
        if i.previous:  # an input of the next tick, stamped with this one's
            trace.mark(self.node_name + ".previous", ns, i.topic)
            self._on_previous(i, ns, msg)
            return
        trace.mark(self.node_name + ".in", ns, i.topic)
        last = self.sync.last_fired
        if last is not None and ns < last and i.restart and ns in self._sent:
            # a tick computed already, again on its restart topic (the bridge re-published it
            # after this node went ahead, e.g. planned ahead): re-send it for whoever lost it
            self._resend(ns)
            return
        if last is not None and ns < last:
            if not i.restart or self.epoch is not None:
                # late, or the first message after a simulation reset (replayed once the
                # restart topic shows that time went back, or the new epoch comes); with an
                # epoch known, time going back without a new epoch is no reset
                if i.restart:
                    self.counters["stamp_past"] += 1
                    self.log.warning(
                        "stamp_past",
                        f"{i.topic}: stamp {ns * 1e-9:.3f} s before the last tick "
                        f"{last * 1e-9:.3f} s and no new {EPOCH_TOPIC}: no reset, held back",
                    )
                else:
                    self.sync.counters.dropped_late += 1
                self._past.setdefault(ns, {})[i.topic] = msg
                while len(self._past) > 10:
                    del self._past[min(self._past)]
                return
            self._restart(ns)
        elif last is not None and ns == last:
            skipped = self._skipped
            if i.topic in self._arrived and skipped is not None and skipped[0] == ns:
                # re-published, and the tick produced nothing (compute skipped or failed):
                # compute it again with the new message — else lockstep waits for ever
                skipped[1][i.topic] = msg
                self._skipped = None
                self.counters["recomputed"] += 1
                self._fire(ns, dict(skipped[1]))
            elif i.topic in self._arrived:  # the same tick again: the bridge re-published it
                self._resend(ns)
            else:  # came after its tick was computed without it (ahead, or optional)
                self._arrived.add(i.topic)
                if ns == self._ahead and self.ahead_counter:
                    self.counters[self.ahead_counter] += 1
            return
        if ns not in self._first_seen:
            self._first_seen[ns] = now
            if len(self._first_seen) > 64:
                del self._first_seen[min(self._first_seen)]
        self.sync.add(ns, i.topic, msg)

    def _on_previous(self, i: Input, ns: int, msg: Any) -> None:
        store = self._previous[i.topic]
        store[ns] = msg
        while len(store) > 5:
            del store[min(store)]
        self._previous_seen = True
        last = self._last_sent
        if self._waiting is not None:
            self.retry()
        elif last is not None and ns < last:
            self.on_late_previous(i.topic, ns, msg)  # the tick after it went on without it
        elif self.fire_ahead and ns == last and not self._missing(ns + self.dt_ns):
            # the next tick needs nothing else: compute it before its current inputs come
            nxt = ns + self.dt_ns
            self.sync.mark_fired(nxt)
            self._arrived = set()
            self._ahead = nxt
            self._fire(nxt, {})

    def _restart(self, ns: int, why: str = "") -> None:
        self.counters["restarts"] += 1
        why = why or f"stamp {ns} ns before the last tick {self.sync.last_fired} ns"
        self.get_logger().warning(f"{why}: restart at {ns * 1e-9:.3f} s")
        self._epoch_start_ns = ns
        if self.fallen:
            self.get_logger().info("new run after the fall: walking again on command")
        self.fallen = False
        self.join = "fresh"  # a new run: the node takes part from its first tick
        self._first_seen.clear()
        self._stalled.clear()
        self._held_bad.clear()
        self.sync.reset()
        self._sent.clear()
        self._skipped = None
        self._arrived = set()
        for store in self._previous.values():
            store.clear()
        self._previous_seen = False
        self._waiting = None
        self._ahead = None
        self._next_diag_ns = 0
        self.on_restart(ns)
        for topic, m in self._past.pop(ns, {}).items():
            self.sync.add(ns, topic, m)
        self._past.clear()

    # -- ticks ---------------------------------------------------------------------------------
    def _missing(self, stamp_ns: int) -> list[str]:
        """What tick ``stamp_ns`` waits for: the previous-tick inputs of the last computed
        tick (once the chain runs) and the node's own (:meth:`missing`)."""
        if self.join is None and not self._decide_join(stamp_ns, final=False):
            return ["takeover"]
        out = self.missing(stamp_ns)
        last = self._last_sent
        if self.wait_for_previous and self._previous_seen and last is not None:
            out += [
                self.inputs[t].previous for t, store in self._previous.items() if last not in store
            ]
        return out

    @property
    def _last_sent(self) -> int | None:
        return max(self._sent) if self._sent else None

    def _on_complete(self, stamp_ns: int, msgs: dict[str, Any]) -> None:
        self._arrived = set(msgs)
        if self._waiting is not None:
            # a newer tick while one still waits (real time: a skipped tick upstream): the
            # waiting one goes on without what it waited for rather than stalling the chain
            old, old_msgs = self._waiting
            self._waiting = None
            missing = self._missing(old)
            if "takeover" in missing:
                # the first tick waits for the hand-over (bounded by TAKEOVER_WAIT, not by the
                # wall timeout): the newer tick replaces it and is the first tick decided
                self.counters["takeover_superseded"] += 1
            else:
                for key in missing:
                    self.counters[f"{key}_superseded"] += 1
                self._fire(old, old_msgs)
        if self._missing(stamp_ns):
            self._waiting = (stamp_ns, msgs)
            self._waiting_since = time.monotonic()
            return
        self._fire(stamp_ns, msgs)

    def retry(self) -> None:
        """Something a waiting tick needs may have come (a node's own input): re-check."""
        if self.join == "taking_over":
            return  # the take-over feeds inputs (commands): the tick fires after it
        if self._waiting is not None and not self._missing(self._waiting[0]):
            stamp, msgs = self._waiting
            self._waiting = None
            self._fire(stamp, msgs)

    def _wait_topic(self, key: str) -> str | None:
        """The topic a wait key (:meth:`_missing`) comes on."""
        topic = next((t for t, i in self.inputs.items() if i.previous == key), None)
        return topic or self.extra_wait_topics.get(key)

    def _live_producers(self, key: str) -> list[str]:
        """Lockstep: the nodes still there that produced the input of wait ``key``: its
        publisher endpoints seen while it flowed (none before it flowed: a publisher whose
        first messages went out before DDS matched it, at the start of a run, may never send
        the awaited one)."""
        topic = self._wait_topic(key)
        known = self._producer_gids.get(topic) if topic is not None else None
        if not known:
            return []
        return sorted(
            {
                i.node_name
                for i in self.get_publishers_info_by_topic(topic)
                if bytes(i.endpoint_gid) in known
            }
        )

    def _check_wait(self) -> None:
        if self._waiting is None or time.monotonic() - self._waiting_since <= self.wait_timeout:
            return
        if self.join is None and not self._decide_join(self._waiting[0], final=False):
            return  # still waiting for the hand-over (bounded by TAKEOVER_WAIT)
        stamp, msgs = self._waiting
        waited = time.monotonic() - self._waiting_since
        if self.epoch_mode == "lockstep" and waited <= self.LATE_WAIT_TIMEOUT:
            # a live producer's message is late: going on without it would change the run (the
            # same seed, another walk on a loaded machine); the wall timeout is a bound on a
            # dead producer, LATE_WAIT_TIMEOUT one on a message lost on the way
            late = {k: who for k in self._missing(stamp) if (who := self._live_producers(k))}
            if late:
                if self._late_logged != stamp:
                    self._late_logged = stamp
                    for key, who in late.items():
                        self.counters[f"{key}_late"] += 1
                        self.log.warning(
                            f"{key}_late",
                            f"tick {stamp} ns: no {key} within {self.wait_timeout} s wall, but "
                            f"its producer ({', '.join(who)}) is there: lockstep waits for it",
                        )
                return
        self._waiting = None
        for key in self._missing(stamp):
            self.counters[f"{key}_timeouts"] += 1
            self.log.warning(
                f"{key}_timeout",
                f"tick {stamp} ns: no {key} within {waited:.1f} s wall, going on without",
            )
        self._fire(stamp, msgs)

    def _fire(self, stamp_ns: int, msgs: dict[str, Any]) -> None:
        if self.join is None:
            self._decide_join(stamp_ns, final=True)
        if self.join == "refused":
            self.counters["skipped"] += 1
            return
        last = self._last_sent
        if last is None and self.join == "took_over":
            last = stamp_ns - self.dt_ns  # previous-tick inputs handed over (take_over)
        for topic in self._previous:
            if last is not None and last in self._previous[topic]:
                msgs[topic] = self._previous[topic][last]
        trace.mark(self.node_name + ".fire", stamp_ns)
        tic = time.perf_counter()
        try:
            out = self.compute(stamp_ns, msgs)
        except Exception as exc:  # a bug or an input no check caught: this tick only
            self.counters["compute_errors"] += 1
            self.log.error(
                "compute", f"tick {stamp_ns} ns: compute failed ({type(exc).__name__}: {exc})"
            )
            out = None
        self.timer.add(time.perf_counter() - tic)
        trace.mark(self.node_name + ".computed", stamp_ns)
        if out is None:
            self.counters["skipped"] += 1
            self._skipped = (stamp_ns, msgs)
            return
        self._skipped = None
        # the first output is the one on the sensor-to-command chain (every node lists it
        # first): the trace's "out" follows it, so a fast reader is never "before" the send
        for j, (pub, m) in enumerate(out):
            pub.publish(m)
            if j == 0:
                trace.mark(self.node_name + ".out", stamp_ns)
        if not out:
            trace.mark(self.node_name + ".out", stamp_ns)
        self._sent[stamp_ns] = out
        for old in sorted(self._sent)[: -self.KEEP_TICKS]:
            del self._sent[old]
        self.counters["ticks"] += 1
        self._last_fire_wall = time.monotonic()
        for old in [s for s in self._first_seen if s <= stamp_ns]:
            del self._first_seen[old]
        if self._stalled:
            self.get_logger().info(
                f"tick {stamp_ns * 1e-9:.3f} s computed: {', '.join(self._stalled)} back"
            )
            self._stalled.clear()
        if stamp_ns >= self._next_diag_ns:
            self._next_diag_ns = stamp_ns + self.DIAGNOSTICS_PERIOD_NS
            self.publish_diagnostics(stamp_ns)

    # -- joining a running walk ----------------------------------------------------------------
    def _joins_running(self, stamp_ns: int) -> bool:
        start = self._epoch_start_ns or 0  # no epoch (yet): the run started at 0
        return stamp_ns - start > self.JOIN_GRACE_NS

    def _decide_join(self, stamp_ns: int, final: bool) -> bool:
        """At the node's first tick: does it start with the run, take the walk's state over,
        or refuse to join? ``False``: undecided, wait for the hand-over (not ``final``)."""
        if self.handover is None or not self._joins_running(stamp_ns):
            self.join = "fresh"
            return True
        t = f"t = {stamp_ns * 1e-9:.2f} s"
        now = time.monotonic()
        if self._takeover_since is None:
            self._takeover_since = now
        if self.epoch is None and not final and now - self._takeover_since < self.TAKEOVER_WAIT:
            return False  # the latched /sim/epoch (the run's start, the mode) may still come
        mode = self.join_params.on_join
        if mode == "blind":
            self.join = "blind"
            self.get_logger().warning(
                f"{self.node_name} joins the running walk at {t} without its state (on_join "
                "blind): its model/plan starts from scratch"
            )
            return True
        why = "on_join is refuse"
        if mode == "take_over":
            why = self.take_over_missing(stamp_ns)
            newest = self.handover.newest(self._epoch_start_ns or 0, stamp_ns - self.dt_ns)
            if why is None and newest < stamp_ns - self.TAKEOVER_MAX_AGE_TICKS * self.dt_ns:
                why = (
                    f"the newest kept state is {(stamp_ns - newest) * 1e-9:.2f} s old: the walk "
                    "went on without this node"
                )
                final = True  # waiting does not make it newer
            if why is None:
                self.join = "taking_over"  # take_over may re-enter (retry): decide once
                try:
                    what = self.take_over(stamp_ns)
                except Exception as exc:  # handed-over messages are input: never fatal
                    why = f"the handed-over state is unusable ({type(exc).__name__}: {exc})"
                    self.join = None
                else:
                    self.join = "took_over"
                    # the chain runs: the next tick waits for this one's previous-tick inputs
                    # (else its sensors could overtake them: a plan-based swing sole)
                    self._previous_seen = True
                    self.counters["takeovers"] += 1
                    keepers = ", ".join(sorted(self.handover.keepers)) or "?"
                    self.get_logger().info(
                        f"{self.node_name} joined the running walk at {t}: took over {what} "
                        f"(kept by {keepers})"
                    )
                    return True
            if not self._rerequested:
                self._rerequested = True
                self.handover.request()  # again, in case the first one matched nobody
            if not final and now - self._takeover_since < self.TAKEOVER_WAIT:
                return False
            self.counters["takeover_timeouts"] += 1
            start = self._epoch_start_ns or 0
            if self.epoch_mode != "lockstep" and not self.handover.any_since(start):
                # real time: no node kept anything of this run: the walk has not run with this
                # node (a late start at bring-up), so there is nothing to take over
                self.join = "fresh"
                self.get_logger().info(f"{self.node_name}: nothing to take over at {t}: fresh")
                return True
        self.join = "refused"
        self.counters["join_refused"] += 1
        self.get_logger().error(
            f"{self.node_name} started while the walk runs ({t}) and cannot take its state over "
            f"({why}): it computes nothing until /sim/reset starts a new run (lockstep: the "
            "walk holds; real time: the bridge holds its safe pose)"
        )
        return True

    def _resend(self, stamp_ns: int) -> None:
        out = self._sent.get(stamp_ns)
        if out is None:
            return
        self.counters["republished"] += 1
        for pub, m in out:
            pub.publish(m)

    # -- liveness ------------------------------------------------------------------------------
    def _publishers_of(self, topic: str) -> list[str]:
        me = self.get_name()
        return sorted(
            {
                i.node_name
                for i in self.get_publishers_info_by_topic(topic)
                if i.node_name != me and not i.node_name.startswith("_")
            }
        )

    def waiting_for(self) -> dict[str, float]:
        """Required topics the oldest incomplete tick has waited for longer than
        :attr:`LIVENESS_TIMEOUT`: topic → wall seconds since that tick's first message."""
        pending = self.sync.pending
        if not pending:
            return {}
        stamp, have = next(iter(pending.items()))
        since = self._first_seen.get(stamp)
        if since is None:
            return {}
        age = time.monotonic() - since
        if age <= self.LIVENESS_TIMEOUT:
            return {}
        return {t: age for t in self.sync.required if t not in have}

    def _check_liveness(self) -> None:
        now = time.monotonic()
        if self._held_bad:
            self._release_bad(now)
        missing = self.waiting_for()
        if self._waiting is not None and now - self._waiting_since > self.LIVENESS_TIMEOUT:
            stamp = self._waiting[0]
            for key in self._missing(stamp):
                topic = self._wait_topic(key) or key
                missing.setdefault(topic, now - self._waiting_since)
        for topic, age in missing.items():
            if topic in self._stalled:
                continue
            self._stalled[topic] = now
            self.counters["input_stalls"] += 1
            pubs = self._publishers_of(topic) if topic.startswith("/") else []
            known = self._producers.get(topic, [])
            who = (
                f"publishers now: {', '.join(pubs)}"
                if pubs
                else "no publisher now" + (f" (was: {', '.join(known)})" if known else "")
            )
            last = self._rx.get(topic)
            seen = f"last message {now - last:.2f} s ago" if last is not None else "never seen"
            self.get_logger().warning(
                f"{self.node_name} waits for {topic} since {age:.2f} s wall ({who}; {seen})"
            )
        # remember who produced each input while it flows (named when it stops; a lockstep
        # wait for a late message lasts while one of these endpoints is there)
        if now >= self._next_producer_look:
            self._next_producer_look = now + self.PRODUCER_LOOK_PERIOD
            topics = {*self.inputs, *self.extra_wait_topics.values()}
            for topic in topics:
                if self._rx.get(topic, -math.inf) > now - 1.0:
                    infos = [
                        i
                        for i in self.get_publishers_info_by_topic(topic)
                        if i.node_name != self.get_name() and not i.node_name.startswith("_")
                    ]
                    if infos:
                        self._producers[topic] = sorted({i.node_name for i in infos})
                        self._producer_gids[topic] = {bytes(i.endpoint_gid) for i in infos}
        if now - self._last_diag_wall > 1.0:  # nothing fired for a second: still report
            self.publish_diagnostics(self._last_diag_ns)

    # -- diagnostics ---------------------------------------------------------------------------
    def diagnostics(self) -> dict[str, Any]:
        """Counters, the node's extras, synchroniser counters and compute times [ms]."""
        out: dict[str, Any] = dict(self.counters)
        out.update(self.extra_diagnostics())
        out.update(self.sync.counters.as_dict())
        out.update(self.timer.stats())
        return out

    def publish_diagnostics(self, stamp_ns: int) -> None:
        """Problem counters as key/values (WARN if a fault counter is non-zero); the normal
        traffic counters in the message text."""
        counters = {**self.counters, **self.extra_diagnostics(), **self.sync.counters.as_dict()}
        text = ", ".join(f"{key} {counters.pop(key)}" for key in self.normal if key in counters)
        waiting = self.waiting_for()
        if waiting:
            text = "waiting for " + ", ".join(waiting) + (f"; {text}" if text else "")
        if self.fallen:
            text = "fallen: holding" + (f"; {text}" if text else "")
        self._last_diag_wall = time.monotonic()
        self._last_diag_ns = stamp_ns
        self.pub_diag.publish(
            diagnostics_msg(
                ns_to_time(stamp_ns), self.node_name, counters, self.timer.stats(), text
            )
        )

    def destroy_node(self) -> None:
        self.get_logger().info(f"{self.node_name}: {self.diagnostics()}")
        super().destroy_node()
