"""Every message the viewer received, per topic, ordered by header stamp, decoded on demand.

A bag fills it at once (:mod:`~walk_control.viewer.bag_source`), the live graph one message at
a time from the executor's thread (:mod:`~walk_control.viewer.live_source`); the viewer's loop
reads it. Messages are kept as CDR bytes (cheap to take in at 100 Hz per topic) and decoded the
first time the scene or a plot asks (then cached). The time of a message is its header stamp,
which in the walk graph is the tick's sample time ``t_k = k dt`` (lockstep and real time).

Bad input is counted, never fatal: an undecodable message is a *rejection* (logged once per
topic, then counted); a message with the stamp of the previous one (a lockstep re-publish) is a
*duplicate*; a stamp going back means a new run (the simulator was reset or the graph
restarted) and starts the recording afresh (*restarts*).
"""

from __future__ import annotations

import bisect
import logging
import threading
import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from typing import Any

from walk_control.viewer.topics import TOPICS, TopicSpec, header_stamp_ns

__all__ = ["Channel", "Recording", "Sample"]

log = logging.getLogger(__name__)

_REJECTED = object()  # cache marker of an undecodable message


@dataclass(frozen=True, slots=True)
class Sample:
    """A decoded message: header stamp [ns] and value."""

    stamp: int
    value: Any


@dataclass
class Channel:
    """One topic's messages in stamp order (a re-published stamp is kept once)."""

    spec: TopicSpec
    dt: float
    stamps: list[int] = field(default_factory=list)
    raw: list[bytes] = field(default_factory=list)
    rejected: int = 0
    duplicates: int = 0
    last_error: str = ""
    _cache: dict[int, Any] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.stamps)

    def append(self, stamp: int, data: bytes) -> bool:
        """Add a message newer than the last; ``False`` (counted) for a repeated stamp."""
        if self.stamps and stamp == self.stamps[-1]:
            self.duplicates += 1
            return False
        self.stamps.append(stamp)
        self.raw.append(data)
        return True

    def value(self, i: int) -> Any | None:
        """Decoded message ``i`` (``None`` if it was rejected)."""
        v = self._cache.get(i)
        if v is None:
            try:
                v = self.spec.decode(self.raw[i], self.dt)
            except Exception as exc:  # ValueError from the wire decoders, or anything odd
                v = _REJECTED
                self.rejected += 1
                self.last_error = f"{type(exc).__name__}: {exc}"
                if self.rejected == 1:
                    log.warning(
                        "%s: message at t = %.3f s rejected: %s (further rejections counted)",
                        self.spec.name,
                        self.stamps[i] * 1e-9,
                        self.last_error,
                    )
            self._cache[i] = v
        return None if v is _REJECTED else v

    def index_at(self, t_ns: int) -> int:
        """Index of the last message stamped at or before ``t_ns`` (−1: none)."""
        return bisect.bisect_right(self.stamps, t_ns) - 1

    def latest(self, t_ns: int, lookback: int = 5) -> Sample | None:
        """The newest usable message at or before ``t_ns`` (skipping up to ``lookback``
        rejected ones)."""
        i = self.index_at(t_ns)
        for j in range(i, max(i - lookback, -1), -1):
            v = self.value(j)
            if v is not None:
                return Sample(self.stamps[j], v)
        return None

    def exact(self, t_ns: int) -> Any | None:
        """The value stamped exactly ``t_ns`` (``None`` if absent or rejected)."""
        i = self.index_at(t_ns)
        if i >= 0 and self.stamps[i] == t_ns:
            return self.value(i)
        return None

    def between(self, t0_ns: int, t1_ns: int) -> Iterator[Sample]:
        """Usable messages with ``t0 <= stamp <= t1``, in order."""
        i0 = bisect.bisect_left(self.stamps, t0_ns)
        i1 = bisect.bisect_right(self.stamps, t1_ns)
        for i in range(i0, i1):
            v = self.value(i)
            if v is not None:
                yield Sample(self.stamps[i], v)


class Recording:
    """All channels of :data:`~walk_control.viewer.topics.TOPICS`; thread-safe through
    :attr:`lock` (hold it while reading from another thread than the writer's)."""

    def __init__(self, dt: float, topics: Iterable[TopicSpec] = TOPICS) -> None:
        if not dt > 0:
            raise ValueError(f"dt must be > 0, got {dt}")
        self.dt = float(dt)
        self.specs = {t.name: t for t in topics}
        self.lock = threading.RLock()
        self.channels: dict[str, Channel] = {}
        self.restarts = 0
        self.generation = 0  # bumped on every restart: derived state must be rebuilt
        self.unstamped = 0  # messages whose stamp could not be read
        self.last_message_wall: float | None = None
        self._reset()

    def _reset(self) -> None:
        self.channels = {name: Channel(spec, self.dt) for name, spec in self.specs.items()}

    def add(self, topic: str, data: bytes, stamp: int | None = None) -> bool:
        """Take in one message (``stamp`` read from its header unless given)."""
        channel = self.channels.get(topic)
        if channel is None:
            return False
        if stamp is None:
            try:
                stamp = header_stamp_ns(data, channel.spec.msgtype)
            except Exception as exc:
                with self.lock:
                    self.unstamped += 1
                    if self.unstamped == 1:
                        log.warning("%s: message without a readable stamp: %s", topic, exc)
                return False
        with self.lock:
            self.last_message_wall = time.monotonic()
            if channel.stamps and stamp < channel.stamps[-1]:
                self.restarts += 1
                self.generation += 1
                log.warning(
                    "%s: stamp went back from %.3f to %.3f s: a new run, recording restarted",
                    topic,
                    channel.stamps[-1] * 1e-9,
                    stamp * 1e-9,
                )
                self._reset()
                channel = self.channels[topic]
            return channel.append(stamp, data)

    def add_sorted(self, topic: str, messages: Iterable[tuple[int, bytes]]) -> None:
        """Bulk load (a bag): messages in any order, sorted by stamp here (first of a stamp
        kept, later ones counted as duplicates)."""
        channel = self.channels[topic]
        with self.lock:
            for stamp, data in sorted(messages, key=lambda m: m[0]):
                channel.append(stamp, data)

    # -- what is there ----------------------------------------------------------------------
    def present(self) -> list[str]:
        return [name for name, ch in self.channels.items() if len(ch)]

    def missing(self) -> list[str]:
        return [name for name, ch in self.channels.items() if not len(ch)]

    def time_range(self) -> tuple[int, int] | None:
        """First and last stamp over all channels [ns] (``None`` before any message)."""
        with self.lock:
            firsts = [ch.stamps[0] for ch in self.channels.values() if ch.stamps]
            lasts = [ch.stamps[-1] for ch in self.channels.values() if ch.stamps]
        if not firsts:
            return None
        return min(firsts), max(lasts)

    def size(self) -> int:
        """Messages held over all topics (grows with every message taken in)."""
        return sum(len(ch) for ch in self.channels.values())

    def counts(self) -> dict[str, dict[str, int]]:
        """Per topic: messages, rejected, duplicates."""
        with self.lock:
            return {
                name: {
                    "messages": len(ch),
                    "rejected": ch.rejected,
                    "duplicates": ch.duplicates,
                }
                for name, ch in self.channels.items()
            }

    def __getitem__(self, topic: str) -> Channel:
        return self.channels[topic]
