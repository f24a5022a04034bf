"""Open and validate a rosbag2 bag completely before anything is published or compared.

``load_bag`` reads every selected message into memory (the walk's bags are a few MB) and checks
the storage (truncated or corrupt files), the message counts against ``metadata.yaml``, each
message's CDR, and that every type is known; so a player never half-publishes a broken bag.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rosbags.interfaces import Qos
from rosbags.rosbag2 import Reader

from walk_control.bag.common import BagError, ensure_type, normalize_cdr, rclpy_class, typestore
from walk_control.bag.writer import CHECKSUM_KEY, message_checksum

__all__ = ["BagMessage", "LoadedBag", "TopicMeta", "load_bag"]

log = logging.getLogger(__name__)


@dataclass(frozen=True, slots=True)
class BagMessage:
    """One recorded message: bag timestamp [ns] and its serialized CDR bytes."""

    topic: str
    timestamp: int
    data: bytes


@dataclass(frozen=True)
class TopicMeta:
    """A recorded topic as metadata.yaml describes it."""

    name: str
    msgtype: str
    count: int
    qos: tuple[Qos, ...]


@dataclass
class LoadedBag:
    """A validated bag in memory: its topics, messages (time order) and what was skipped."""

    path: Path
    storage: str
    start_ns: int
    end_ns: int
    message_count: int
    files: list[Path]
    topics: dict[str, TopicMeta]
    messages: list[BagMessage]
    skipped: dict[str, str] = field(default_factory=dict)  # topic -> reason

    def deserialize(self, message: BagMessage) -> Any:
        """The rosbags dataclass of a message."""
        return typestore().deserialize_cdr(message.data, self.topics[message.topic].msgtype)

    def of_topic(self, topic: str) -> list[BagMessage]:
        return [m for m in self.messages if m.topic == topic]


def _storage_files(path: Path) -> list[Path]:
    if path.is_file():
        return [path]
    return sorted(p for p in path.iterdir() if p.suffix in (".mcap", ".db3"))


def load_bag(
    path: str | Path,
    topics: Iterable[str] | None = None,
    *,
    validate: bool = True,
    need_rclpy: bool = True,
    check_types: bool = True,
    strict_types: bool = False,
    keep_data: bool = True,
) -> LoadedBag:
    """Read and check a whole bag; raise ``BagError`` naming the file and the problem.

    ``topics``: restrict to these (an absent topic is an error). A topic whose type is neither
    in the Jazzy type store nor defined in the bag (or, with ``need_rclpy``, not importable as
    an rclpy message) is skipped with a warning (an error with ``strict_types``).
    ``validate`` parses every message's CDR with rosbags.
    """
    path = Path(path)
    if not path.exists():
        raise BagError(f"{path}: no such bag (directory or .mcap/.db3 file)")
    if path.is_dir() and not (path / "metadata.yaml").is_file():
        raise BagError(
            f"{path / 'metadata.yaml'}: missing; {path} is not a rosbag2 bag "
            "(or its recording was not closed)"
        )
    reader = Reader(path)
    try:
        reader.open()
    except Exception as exc:  # ReaderError, YAML, sqlite3, struct errors of a damaged file
        files = ", ".join(str(p) for p in _storage_files(path)) or str(path)
        raise BagError(f"{files}: cannot open bag: {type(exc).__name__}: {exc}") from exc
    try:
        return _load(
            reader, path, topics, validate, need_rclpy, check_types, strict_types, keep_data
        )
    finally:
        reader.close()


def _load(
    reader: Reader,
    path: Path,
    topics: Iterable[str] | None,
    validate: bool,
    need_rclpy: bool,
    check_types: bool,
    strict_types: bool,
    keep_data: bool,
) -> LoadedBag:
    files = _storage_files(path)
    where = ", ".join(str(p) for p in files) or str(path)
    metas: dict[str, TopicMeta] = {}
    conns_by_topic: dict[str, list[Any]] = {}
    for conn in reader.connections:
        conns_by_topic.setdefault(conn.topic, []).append(conn)
    wanted = list(topics) if topics is not None else sorted(conns_by_topic)
    missing = [t for t in wanted if t not in conns_by_topic]
    if missing:
        raise BagError(f"{path}: topic(s) {missing} not in bag (has {sorted(conns_by_topic)})")
    skipped: dict[str, str] = {}
    selected = []
    for topic in wanted:
        conns = conns_by_topic[topic]
        msgtype = conns[0].msgtype
        reason = ""
        if check_types:
            if not ensure_type(msgtype, conns[0].msgdef.data):
                reason = f"unknown message type {msgtype!r} (not in the Jazzy type store)"
            elif need_rclpy:
                try:
                    rclpy_class(msgtype)
                except BagError as exc:
                    reason = str(exc)
        if reason:
            if strict_types:
                raise BagError(f"{path}: topic {topic}: {reason}")
            log.warning("%s: skipping topic %s: %s", path, topic, reason)
            skipped[topic] = reason
            continue
        qos = tuple(q for c in conns for q in getattr(c.ext, "offered_qos_profiles", []))
        metas[topic] = TopicMeta(topic, msgtype, sum(c.msgcount for c in conns), qos)
        selected.extend(conns)

    messages: list[BagMessage] = []
    counts = dict.fromkeys(metas, 0)
    sums = dict.fromkeys(metas, 0)
    meta = _bag_metadata(path, where)
    expected_sums = _checksums(meta, where)
    if selected:
        try:
            for conn, timestamp, data in reader.messages(connections=selected):
                counts[conn.topic] += 1
                if expected_sums:
                    sums[conn.topic] += message_checksum(timestamp, data)
                if validate:
                    try:
                        normalize_cdr(data, conn.msgtype)
                    except BagError as exc:
                        raise BagError(
                            f"{where}: message {counts[conn.topic]} of {conn.topic} "
                            f"(t = {timestamp} ns) is corrupt: {exc}"
                        ) from None
                messages.append(
                    BagMessage(conn.topic, timestamp, bytes(data) if keep_data else b"")
                )
        except BagError:
            raise
        except Exception as exc:  # truncated/corrupt storage: mcap, sqlite3, zstd errors
            raise BagError(
                f"{where}: corrupt or truncated storage after {len(messages)} messages: "
                f"{type(exc).__name__}: {exc}"
            ) from exc
    short = {t: (counts[t], m.count) for t, m in metas.items() if counts[t] != m.count}
    if short:
        detail = ", ".join(f"{t}: {got} of {exp}" for t, (got, exp) in short.items())
        raise BagError(
            f"{where}: truncated: storage holds fewer messages than metadata.yaml says ({detail})"
        )
    bad = [t for t in metas if t in expected_sums and sums[t] & 0xFFFFFFFF != expected_sums[t]]
    if bad:
        raise BagError(
            f"{where}: corrupt: message data of {bad} do not match the checksums "
            f"recorded in metadata.yaml"
        )
    storage = str(meta.get("storage_identifier", "")) or (
        "mcap" if any(p.suffix == ".mcap" for p in files) else "sqlite3"
    )
    return LoadedBag(
        path=path,
        storage=storage,
        start_ns=reader.start_time if reader.message_count else 0,
        end_ns=reader.end_time - 1 if reader.message_count else 0,  # rosbags: exclusive end
        message_count=reader.message_count,
        files=files,
        topics=metas,
        messages=messages,
        skipped=skipped,
    )


def _bag_metadata(path: Path, where: str) -> dict[str, Any]:
    """``rosbag2_bagfile_information`` of metadata.yaml ({} for a bare storage file)."""
    if not path.is_dir():
        return {}
    import yaml

    try:
        data = yaml.safe_load((path / "metadata.yaml").read_text()) or {}
        return dict(data.get("rosbag2_bagfile_information") or {})
    except (OSError, yaml.YAMLError, AttributeError, TypeError, ValueError) as exc:
        raise BagError(f"{path / 'metadata.yaml'}: unreadable: {exc}") from exc


def _checksums(meta: dict[str, Any], where: str) -> dict[str, int]:
    """Per-topic checksums our writer stored in custom_data (empty for other bags)."""
    text = (meta.get("custom_data") or {}).get(CHECKSUM_KEY)
    if not text:
        return {}
    try:
        return {str(k): int(v) for k, v in json.loads(text).items()}
    except (ValueError, AttributeError) as exc:
        raise BagError(f"{where}: unreadable {CHECKSUM_KEY} in metadata.yaml: {exc}") from exc
