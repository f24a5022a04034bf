"""Stamp synchronizer for the lockstep graph: fire when every required topic of a tick is in.

The walk nodes run in lockstep with the bridge (docs/architecture.md): tick k's sensors, the ZMP
reference for tick k, ... all carry ``header.stamp = t_k``. A node that needs several of
them (the controller needs the sensors *and* the reference of tick k) feeds every message
into a :class:`StampSynchronizer`, which calls back once per complete stamp, in stamp order.

Pure Python on ``(stamp, topic, msg)``; no rclpy, so it is unit-tested without a graph.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from typing import Any

Stamp = int  # nanoseconds since the (sim) epoch


@dataclass
class SyncCounters:
    """What the synchronizer did with its input (exposed for diagnostics and tests)."""

    received: int = 0  # add() calls for known topics
    fired: int = 0  # callbacks made (complete stamps)
    refired: int = 0  # callbacks made again for the last stamp (refire=True)
    dropped_stale: int = 0  # incomplete stamps discarded because a newer one completed
    dropped_late: int = 0  # messages for a stamp at or before the last fired one
    dropped_overflow: int = 0  # incomplete stamps discarded to keep max_pending
    duplicates: int = 0  # a second message for the same (stamp, topic): the newer one wins
    unknown_topic: int = 0  # add() for a topic that is neither required nor optional

    def as_dict(self, prefix: str = "sync_") -> dict[str, int]:
        """The counters as ``{prefix + name: value}`` (how the nodes report them)."""
        return {prefix + k: v for k, v in vars(self).items()}


class StampSynchronizer:
    """Collect messages by stamp; call ``callback(stamp, msgs)`` when all required are present.

    - ``msgs`` maps topic → message for every required topic and for the optional topics that
      arrived for that stamp (before it completed).
    - When stamp s completes, every pending stamp older than s is dropped (counted as stale):
      in lockstep they can no longer complete in order.
    - A message for a stamp at or before the last fired one is late and dropped (counted),
      unless ``refire`` is set: then a message for exactly the last fired stamp replaces the
      stored one and the callback runs again with the updated set (the bridge re-publishes a
      tick whose command was lost).
    - At most ``max_pending`` incomplete stamps are kept; the oldest go first.
    """

    def __init__(
        self,
        required: Iterable[str],
        callback: Callable[[Stamp, dict[str, Any]], None],
        *,
        optional: Iterable[str] = (),
        max_pending: int = 50,
        refire: bool = False,
    ) -> None:
        self.required = tuple(required)
        self.optional = tuple(optional)
        if not self.required:
            raise ValueError("StampSynchronizer needs at least one required topic")
        overlap = set(self.required) & set(self.optional)
        if overlap:
            raise ValueError(f"topics both required and optional: {sorted(overlap)}")
        if not (isinstance(max_pending, int) and max_pending >= 1):
            raise ValueError(f"max_pending must be an integer >= 1, got {max_pending!r}")
        self._topics = frozenset(self.required) | frozenset(self.optional)
        self._callback = callback
        self._max_pending = max_pending
        self._refire = refire
        self._pending: dict[Stamp, dict[str, Any]] = {}
        self._last_fired: Stamp | None = None
        self._last_msgs: dict[str, Any] = {}
        self.counters = SyncCounters()

    @property
    def last_fired(self) -> Stamp | None:
        """Stamp of the last callback, or None."""
        return self._last_fired

    @property
    def pending(self) -> Mapping[Stamp, Mapping[str, Any]]:
        """Incomplete stamps (read-only view), oldest first."""
        return dict(sorted(self._pending.items()))

    def add(self, stamp: Stamp, topic: str, msg: Any) -> bool:
        """Take one message; returns True if it completed a stamp (the callback ran)."""
        c = self.counters
        if topic not in self._topics:
            c.unknown_topic += 1
            return False
        c.received += 1
        stamp = int(stamp)
        if self._last_fired is not None and stamp <= self._last_fired:
            if self._refire and stamp == self._last_fired:
                self._last_msgs[topic] = msg
                c.refired += 1
                self._callback(stamp, dict(self._last_msgs))
                return True
            c.dropped_late += 1
            return False
        slot = self._pending.setdefault(stamp, {})
        if topic in slot:
            c.duplicates += 1
        slot[topic] = msg
        if all(t in slot for t in self.required):
            return self._fire(stamp)
        if len(self._pending) > self._max_pending:
            oldest = min(self._pending)
            del self._pending[oldest]
            c.dropped_overflow += 1
        return False

    def _fire(self, stamp: Stamp) -> bool:
        msgs = self._pending.pop(stamp)
        stale = [s for s in self._pending if s < stamp]
        for s in stale:
            del self._pending[s]
        self.counters.dropped_stale += len(stale)
        self._last_fired = stamp
        self._last_msgs = msgs
        self.counters.fired += 1
        self._callback(stamp, dict(msgs))
        return True

    def mark_fired(self, stamp: Stamp) -> None:
        """The owner computed ``stamp`` without its inputs (ahead of them): treat it as fired
        (older pending stamps are dropped as stale, later messages for it as for a fired one)."""
        stale = [s for s in self._pending if s <= stamp]
        for s in stale:
            del self._pending[s]
        self.counters.dropped_stale += len(stale)
        self._last_fired = int(stamp)
        self._last_msgs = {}

    def reset(self) -> None:
        """Forget everything pending and the last fired stamp (counters are kept)."""
        self._pending.clear()
        self._last_fired = None
        self._last_msgs = {}


class ClockFilter:
    """Which ``/clock`` values to believe (pure; used by the nodes' TimeSource guard and the
    lockstep driver). The bridge moves one tick at a time: a value more than ``max_jump_ns``
    ahead of the last accepted one, or behind it (a reset), is taken only once it continues
    a chain of ``confirmations`` earlier rejected values, each a little (at most
    ``confirm_ns``) after the one before — interleaved with anything else. Single forged
    values (100 s ahead, 0, repeated) form no chain. Negative: never."""

    MAX_CHAINS = 8

    def __init__(
        self,
        max_jump_ns: int = 1_000_000_000,
        confirm_ns: int = 100_000_000,
        confirmations: int = 2,
    ) -> None:
        self.max_jump_ns = int(max_jump_ns)
        self.confirm_ns = int(confirm_ns)
        self.confirmations = int(confirmations)
        self.last: int | None = None
        self.rejected = 0
        self._chains: dict[int, int] = {}  # newest value of a chain -> its length - 1

    def accept(self, ns: int) -> bool:
        """True if ``ns`` [ns] is the graph's time now (then it is the new ``last``)."""
        if ns < 0:
            self.rejected += 1
            return False
        last = self.last
        if last is None or last <= ns <= last + self.max_jump_ns:
            self.last = ns
            self._chains.clear()
            return True
        head = next((h for h in self._chains if h < ns <= h + self.confirm_ns), None)
        seen = self._chains.pop(head) + 1 if head is not None else 0
        if seen >= self.confirmations:
            self.last = ns
            self._chains.clear()
            return True
        self._chains[ns] = max(seen, self._chains.get(ns, 0))
        while len(self._chains) > self.MAX_CHAINS:
            del self._chains[next(iter(self._chains))]
        self.rejected += 1
        return False


class StartGate:
    """When a walk may leave its stand (pure; the pattern generator's ``start_ready_ticks``).

    Real time: the bridge steps on the wall clock from its first subscriber on, whether or not
    the walk chain answers, and the walk nodes come up one by one (DDS discovery, a node
    waiting for a take-over). A walk command planned before the chain commands the robot
    starts a plan the robot does not follow (it stands in the bridge's pose while the model
    walks), and the first commands that do arrive put the robot into a step. Criterion: the
    gate opens once ``/joint_commands`` (the end of the chain) have been seen for
    ``ready_ticks`` ticks of stamp time in a row (a gap of more than ``max_gap`` ticks starts
    the count again; a stamp going back, a new run, too); ``ready_ticks`` 0: always open. Once
    open it stays open until :meth:`reset`. In lockstep the bridge never steps without the
    walk's command, so the robot is under the walk from tick 0 and no gate is needed (0)."""

    def __init__(self, ready_ticks: int, dt_ns: int, max_gap: int = 5) -> None:
        if ready_ticks < 0 or dt_ns <= 0 or max_gap < 1:
            raise ValueError(f"StartGate({ready_ticks}, {dt_ns}, {max_gap})")
        self.ready_ticks = int(ready_ticks)
        self.dt_ns = int(dt_ns)
        self.max_gap = int(max_gap)
        self.reset()

    def reset(self) -> None:
        """Closed again (a new run): the chain has to show itself anew."""
        self.open = self.ready_ticks == 0
        self.opened_at: Stamp | None = None
        self._first: Stamp | None = None  # the first stamp of the current run of commands
        self._last: Stamp | None = None

    def open_at(self, stamp: Stamp) -> None:
        """Open now: the walk already runs (a node that took a running walk over)."""
        self.open, self.opened_at = True, stamp

    def observe(self, stamp: Stamp) -> bool:
        """A ``/joint_commands`` stamp; returns whether the gate is open (now or before)."""
        if self.open:
            return True
        last = self._last
        if last is None or stamp < last or stamp - last > self.max_gap * self.dt_ns:
            self._first = stamp  # the first of a new run
        self._last = stamp
        assert self._first is not None
        if (stamp - self._first) // self.dt_ns + 1 >= self.ready_ticks:
            self.open = True
            self.opened_at = stamp
        return self.open
