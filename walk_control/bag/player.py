"""``BagPlayer``: publish a validated bag on its recorded topics (or remapped ones).

Three clocks to play by:
- ``mode="wall"``: recorded spacing relative to the start, divided by ``rate``;
  ``rate <= 0`` publishes as fast as possible.
- ``mode="sim"``: sim-time-synchronised: the player follows ``/clock`` (a
  :class:`~walk_control.driver.LockstepDriver` with the bag as its
  :class:`~walk_control.driver.CommandFeed`) and publishes each message as soon as the
  graph's simulation time reaches the message's bag time (minus ``lead``). In a lockstep graph
  the simulation only advances when the walk answers, so the replay is keyed to the
  simulation, not to the wall clock: deterministic.
Messages are published as their serialized bytes (``Publisher.publish(bytes)``), with the
reliability/durability the recorded publishers offered. ``publish_clock`` drives ``/clock``
from the bag times (the bag's own ``/clock`` topic is then not replayed).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

from walk_control.bag.common import BagError, as_mapping, qos_to_rclpy, rclpy_class
from walk_control.bag.reader import BagMessage, LoadedBag

__all__ = ["BagPlayer", "PlayStats"]

CLOCK_TOPIC = "/clock"
_SPIN_MARGIN = 0.004  # [s] stop spinning the executor this long before a message is due


@dataclass
class PlayStats:
    """What a play published, and how well it kept the recorded timing (wall mode)."""

    published: int = 0
    per_topic: dict[str, int] = field(default_factory=dict)
    wall_time_s: float = 0.0
    bag_time_s: float = 0.0
    max_lateness_s: float = 0.0  # latest publish after its due time (wall mode)
    loops: int = 0
    complete: bool = True

    @property
    def real_time_factor(self) -> float:
        return self.bag_time_s / self.wall_time_s if self.wall_time_s > 0 else float("inf")


class BagPlayer:
    """Publish ``bag``'s messages from ``node``; ``play()`` blocks, spinning ``executor``."""

    def __init__(
        self,
        node: Any,
        bag: LoadedBag,
        *,
        topics: Iterable[str] | None = None,
        rate: float = 1.0,
        loop: bool = False,
        publish_clock: bool = False,
        start: float = 0.0,
        remap: Mapping[str, str] | Iterable[str] | None = None,
        mode: str = "wall",
        lead: float = 0.0,
        sim_offset: float = 0.0,
        clock_topic: str = CLOCK_TOPIC,
        wait_for_subscribers: float = 0.0,
        spin_every: int = 1,
        queue_depth: int | None = None,
    ) -> None:
        if mode not in ("wall", "sim"):
            raise BagError(f"play mode {mode!r}: expected 'wall' or 'sim'")
        if not (start >= 0.0):
            raise BagError(f"start {start!r}: must be >= 0 s")
        if not (rate >= 0.0) or math.isinf(rate):
            raise BagError(f"rate {rate!r}: must be a finite number >= 0 (0 = maximum rate)")
        if not (math.isfinite(lead) and math.isfinite(sim_offset)):
            raise BagError(f"lead {lead!r} / sim_offset {sim_offset!r}: must be finite")
        if mode == "sim" and loop:
            raise BagError("loop: not possible when synchronised to the simulation clock")
        if mode == "sim" and publish_clock:
            raise BagError("clock: the sim-time player follows /clock, it cannot also drive it")
        self.node = node
        self.bag = bag
        self.rate = float(rate)
        self.loop = loop
        self.mode = mode
        self.lead_ns = int(lead * 1e9)
        self.sim_offset_ns = int(sim_offset * 1e9)
        self.remap = as_mapping(remap)
        self.publish_clock = publish_clock
        self.wait_for_subscribers = wait_for_subscribers
        if not (spin_every >= 1):
            raise BagError(f"spin_every {spin_every!r}: must be >= 1")
        self.spin_every = int(spin_every)
        selected = set(bag.topics if topics is None else topics)
        unknown = selected - set(bag.topics)
        if unknown:
            raise BagError(
                f"{bag.path}: topic(s) {sorted(unknown)} not playable from this bag "
                f"(has {sorted(bag.topics)})"
            )
        if publish_clock:
            selected.discard(clock_topic)
        if queue_depth is None:  # fast replays outrun readers: keep more for re-sending
            queue_depth = 1000 if (mode == "wall" and (rate <= 0 or rate > 1.0)) else 0
        first = bag.start_ns + int(start * 1e9)
        self.messages: list[BagMessage] = [
            m for m in bag.messages if m.topic in selected and m.timestamp >= first
        ]
        self.first_ns = first
        self._pubs: dict[str, Any] = {}
        for topic in sorted(selected):
            meta = bag.topics[topic]
            self._pubs[topic] = node.create_publisher(
                rclpy_class(meta.msgtype),
                self.remap.get(topic, topic),
                qos_to_rclpy(meta.qos, min_depth=queue_depth),
            )
        self._clock_pub = None
        if publish_clock:
            from rclpy.qos import QoSProfile
            from rosgraph_msgs.msg import Clock

            self._clock_msg = Clock()
            self._clock_pub = node.create_publisher(
                Clock, self.remap.get(clock_topic, clock_topic), QoSProfile(depth=10)
            )
        self._last_clock: int | None = None
        self._clock = None
        self.stats = PlayStats(per_topic=dict.fromkeys(self._pubs, 0))
        self._feed = None
        if mode == "sim":
            from rclpy.qos import QoSProfile

            from walk_control.driver import CommandFeed, LockstepDriver

            self._feed = CommandFeed(
                ((m.timestamp, m) for m in self.messages),
                lambda _, message: self._publish(message),
                self.lead_ns - self.sim_offset_ns,
            )
            self._clock = LockstepDriver(
                node, self._feed, qos=QoSProfile(depth=100), clock_topic=clock_topic
            )

    # --- publishing ----------------------------------------------------------------------

    def _publish(self, message: BagMessage) -> None:
        if self._clock_pub is not None and message.timestamp != self._last_clock:
            self._last_clock = message.timestamp
            sec, nsec = divmod(message.timestamp, 1_000_000_000)
            self._clock_msg.clock.sec = sec
            self._clock_msg.clock.nanosec = nsec
            self._clock_pub.publish(self._clock_msg)
        self._pubs[message.topic].publish(message.data)
        self.stats.published += 1
        self.stats.per_topic[message.topic] += 1

    @property
    def done(self) -> bool:
        """Sim mode: everything published (wall mode: only an empty selection is done)."""
        return self._feed.exhausted if self._feed is not None else not self.messages

    # --- blocking play -------------------------------------------------------------------

    def _wait_subscribers(self, executor: Any) -> None:
        """Until every publisher, ``/clock`` included, has a subscriber (or the time is up):
        a message published before the match is lost (the first ``/clock`` was, under load)."""
        pubs = [*self._pubs.values(), *([self._clock_pub] if self._clock_pub else [])]
        t_end = time.monotonic() + self.wait_for_subscribers
        while time.monotonic() < t_end:
            if all(p.get_subscription_count() > 0 for p in pubs):
                return
            self._spin(executor, 0.01)

    @staticmethod
    def _spin(executor: Any, timeout: float) -> None:
        if executor is not None:
            executor.spin_once(timeout_sec=max(timeout, 0.0))
        elif timeout > 0:
            time.sleep(timeout)

    def play(
        self,
        executor: Any = None,
        *,
        timeout: float | None = None,
        should_stop: Callable[[], bool] | None = None,
    ) -> PlayStats:
        """Publish the bag; returns when done (or on timeout / ``should_stop()``).

        ``executor`` (spun while waiting) lets the same process's subscribers and, in sim mode,
        the player's ``/clock`` subscription run. Sim mode needs an executor holding ``node``.
        At maximum rate the executor is spun once (one callback) every ``spin_every``
        messages: 1 (default) lets an in-process subscriber keep up; without in-process
        subscribers pass no executor (a spin with nothing to do costs ~0.4 ms).
        """
        if self.mode == "sim" and executor is None:
            raise BagError("sim-time play needs the executor that spins the player's node")
        self._wait_subscribers(executor)
        t_start = time.monotonic()
        t_end = None if timeout is None else t_start + timeout
        stop = should_stop or (lambda: False)
        if self.mode == "sim":
            while not self.done and not stop() and (t_end is None or time.monotonic() < t_end):
                executor.spin_once(timeout_sec=0.05)
            self.stats.complete = self.done
        else:
            self._play_wall(executor, t_end, stop)
        self.stats.wall_time_s = time.monotonic() - t_start
        if self.messages:
            span = (self.messages[-1].timestamp - self.first_ns) * 1e-9
            self.stats.bag_time_s = span * max(self.stats.loops, 1)
        return self.stats

    def _play_wall(self, executor: Any, t_end: float | None, stop: Callable[[], bool]) -> None:
        scale = 1.0 / self.rate if self.rate > 0 else 0.0
        while True:
            base = time.monotonic()
            for message in self.messages:
                due = base + (message.timestamp - self.first_ns) * 1e-9 * scale
                while True:
                    now = time.monotonic()
                    if now >= due or stop() or (t_end is not None and now >= t_end):
                        break
                    # spin (wakes late by several ms) while far from due, then sleep precisely
                    if executor is not None and due - now > _SPIN_MARGIN:
                        executor.spin_once(timeout_sec=min(due - now - _SPIN_MARGIN, 0.05))
                    else:
                        time.sleep(due - now)
                if stop() or (t_end is not None and time.monotonic() >= t_end):
                    self.stats.complete = False
                    return
                if scale:
                    self.stats.max_lateness_s = max(self.stats.max_lateness_s, now - due)
                self._publish(message)
                if (
                    executor is not None
                    and not scale
                    and self.stats.published % self.spin_every == 0
                ):
                    executor.spin_once(timeout_sec=0.0)
            self.stats.loops += 1
            if not self.loop or not self.messages:
                return

    def wait_acked(self, timeout: float = 2.0) -> list[str]:
        """Wait until reliable subscribers acknowledged everything (before a process exits:
        DDS drops unacknowledged samples of a destroyed publisher). Returns unacked topics."""
        from rclpy.duration import Duration

        t_end = time.monotonic() + timeout
        pubs = [*self._pubs.values(), *([self._clock_pub] if self._clock_pub else [])]
        unacked = []
        for pub in pubs:
            remaining = max(t_end - time.monotonic(), 0.0)
            if not pub.wait_for_all_acked(Duration(nanoseconds=int(remaining * 1e9))):
                unacked.append(pub.topic_name)
        return unacked

    def close(self) -> None:
        for pub in self._pubs.values():
            self.node.destroy_publisher(pub)
        if self._clock_pub is not None:
            self.node.destroy_publisher(self._clock_pub)
        if self._clock is not None:
            self._clock.close()
        self._pubs.clear()
