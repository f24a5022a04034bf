"""A recorded bag as the viewer's :class:`~walk_control.viewer.recording.Recording`.

Only the viewer's topics are read (:data:`~walk_control.viewer.topics.TOPICS`), through the
project's validating reader (:func:`walk_control.bag.reader.load_bag`: a damaged bag is a
``BagError`` naming the file, before anything is shown). A topic of the wrong type is left out
and said so (:attr:`BagSource.notes`); absent topics are what :meth:`Recording.missing` lists.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from pathlib import Path

from walk_control.bag.common import BagError
from walk_control.viewer.recording import Recording
from walk_control.viewer.topics import TOPICS, TopicSpec, header_stamp_ns

__all__ = ["BagSource", "bag_topics", "load_recording"]

log = logging.getLogger(__name__)


@dataclass
class BagSource:
    """The loaded recording and what loading it found."""

    path: Path
    recording: Recording
    notes: dict[str, str] = field(default_factory=dict)  # topic -> why it was left out
    load_s: float = 0.0


def bag_topics(path: Path) -> dict[str, str]:
    """Topic -> message type, from the bag's index (``BagError`` for a damaged bag)."""
    from rosbags.rosbag2 import Reader

    try:
        with Reader(path) as reader:
            return {c.topic: c.msgtype for c in reader.connections}
    except Exception:
        from walk_control.bag.reader import load_bag

        load_bag(path, validate=False, need_rclpy=False, check_types=False, keep_data=False)
        raise  # load_bag names the problem; if it did not, the reader's error stands


def load_recording(
    path: str | Path, dt: float, topics: tuple[TopicSpec, ...] = TOPICS
) -> BagSource:
    """Read the viewer's topics of the bag at ``path`` into a :class:`Recording`."""
    from walk_control.bag.reader import load_bag

    t0 = time.perf_counter()
    path = Path(path)
    if not path.exists():
        raise BagError(f"{path}: no such bag (directory or .mcap/.db3 file)")
    have = bag_topics(path)
    notes: dict[str, str] = {}
    wanted = []
    for spec in topics:
        msgtype = have.get(spec.name)
        if msgtype is None:
            continue
        if msgtype != spec.msgtype:
            notes[spec.name] = f"has type {msgtype}, the viewer reads {spec.msgtype}"
            log.warning("%s: topic %s left out: %s", path, spec.name, notes[spec.name])
            continue
        wanted.append(spec.name)
    bag = load_bag(path, wanted, validate=True)
    notes.update({t: f"skipped by the bag reader: {why}" for t, why in bag.skipped.items()})
    rec = Recording(dt, topics)
    by_topic: dict[str, list[tuple[int, bytes]]] = {t: [] for t in wanted}
    for m in bag.messages:
        spec = rec.specs[m.topic]
        try:
            stamp = header_stamp_ns(m.data, spec.msgtype)
        except Exception as exc:  # a message whose header cannot be read: counted
            rec.unstamped += 1
            log.warning("%s: %s message without a readable stamp: %s", path, m.topic, exc)
            continue
        by_topic[m.topic].append((stamp, m.data))
    for topic, messages in by_topic.items():
        rec.add_sorted(topic, messages)
    return BagSource(path, rec, notes, time.perf_counter() - t0)
