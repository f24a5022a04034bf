"""``BagWriter``: rosbag2 (mcap or sqlite3) writer on rosbags, for serialized CDR messages.

The same writer serves the ``nao-walk bag record`` node, in-process recording in the demo and
experiments (``BagRecorder``), and the synthetic bags of the benchmark. Every message passes
``normalize_cdr`` (validated, rclpy's trailing garbage cut) so that all CDR readers accept it.
"""

from __future__ import annotations

import json
import threading
import time
import zlib
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Literal

from rosbags.interfaces import Connection, Qos
from rosbags.rosbag2 import StoragePlugin, Writer, WriterError

from walk_control.bag.common import BagError, normalize_cdr, typestore

__all__ = ["CHECKSUM_KEY", "STORAGES", "BagWriter", "message_checksum"]

# custom_data key of the per-topic checksums (mcap chunks carry no CRC when rosbags writes them)
CHECKSUM_KEY = "walk_control.checksums"

STORAGES: dict[str, StoragePlugin] = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}
# Jazzy's rosbag2 (0.26) writes metadata version 9 (offered_qos_profiles as a list).
METADATA_VERSION: Literal[9] = 9


def message_checksum(timestamp_ns: int, data: bytes | memoryview) -> int:
    """CRC-32 of one message (timestamp and bytes); a topic's checksum is their sum mod 2^32,
    independent of the order in which a reader returns messages with equal timestamps."""
    return zlib.crc32(data, zlib.crc32(int(timestamp_ns).to_bytes(8, "little", signed=True)))


class BagWriter:
    """Write serialized messages to a new rosbag2 directory; ``close()`` writes metadata.yaml.

    Bag timestamps are whatever the caller passes (ns); the recorder passes the receive time on
    its node's clock, i.e. the simulation time under ``use_sim_time``.
    ``normalize``: "trim" (default: validate, cut trailing garbage), "canonical" (re-serialise
    with rosbags: zero padding, deterministic bytes) or "none" (trusted exact bytes).
    """

    def __init__(
        self,
        path: str | Path,
        storage: str = "mcap",
        *,
        normalize: str = "trim",
        custom_data: dict[str, str] | None = None,
    ) -> None:
        if storage not in STORAGES:
            raise BagError(f"storage {storage!r}: expected one of {sorted(STORAGES)}")
        if normalize not in ("trim", "canonical", "none"):
            raise BagError(f"normalize {normalize!r}: expected trim, canonical or none")
        self.path = Path(path)
        self.storage = storage
        self.normalize = normalize
        try:
            self._writer = Writer(
                self.path, version=METADATA_VERSION, storage_plugin=STORAGES[storage]
            )
            for key, value in (custom_data or {}).items():
                self._writer.set_custom_data(key, value)
            self._writer.open()
        except (WriterError, OSError) as exc:
            raise BagError(f"{self.path}: cannot create bag: {exc}") from exc
        self._connections: dict[str, Connection] = {}
        self._types: dict[str, str] = {}
        self._lock = threading.Lock()
        self._closed = False
        self.counts: dict[str, int] = {}
        self.rejected: dict[str, int] = {}
        self._sums: dict[str, int] = {}
        self.write_time_s = 0.0  # time spent in write() (normalisation + storage)

    @property
    def topics(self) -> dict[str, str]:
        """Topic → message type of the topics added so far."""
        return dict(self._types)

    def add_topic(self, topic: str, msgtype: str, qos: Sequence[Qos] = ()) -> None:
        """Register a topic with its type and the QoS profiles its publishers offered."""
        if topic in self._connections:
            if self._types[topic] != msgtype:
                raise BagError(
                    f"{self.path}: topic {topic} already recorded as {self._types[topic]}, "
                    f"not {msgtype}"
                )
            return
        store = typestore()
        if msgtype not in store.fielddefs:
            raise BagError(f"{self.path}: unknown message type {msgtype!r} on {topic}")
        store.get_msgdef(msgtype)  # compiles the (de)serializer now, not on the first message
        with self._lock:
            self._connections[topic] = self._writer.add_connection(
                topic, msgtype, typestore=store, offered_qos_profiles=list(qos)
            )
        self._types[topic] = msgtype
        self.counts[topic] = 0
        self._sums[topic] = 0

    def write(self, topic: str, timestamp_ns: int, data: bytes | memoryview) -> bool:
        """Write one serialized message; False (and counted in ``rejected``) if it is invalid."""
        t0 = time.perf_counter()
        msgtype = self._types.get(topic)
        if msgtype is None:
            raise BagError(f"{self.path}: topic {topic} was not added")
        if self.normalize != "none":
            try:
                data = normalize_cdr(data, msgtype, canonical=self.normalize == "canonical")
            except BagError:
                self.rejected[topic] = self.rejected.get(topic, 0) + 1
                return False
        with self._lock:
            if self._closed:
                return False
            self._writer.write(self._connections[topic], int(timestamp_ns), data)
        self.counts[topic] += 1
        self._sums[topic] = (self._sums[topic] + message_checksum(timestamp_ns, data)) & 0xFFFFFFFF
        self.write_time_s += time.perf_counter() - t0
        return True

    def write_message(self, topic: str, timestamp_ns: int, msg: Any) -> bool:
        """Serialize an rclpy message (``rclpy.serialization``) and write it."""
        from rclpy.serialization import serialize_message

        if topic not in self._types:
            module = type(msg).__module__.split(".")
            self.add_topic(topic, f"{module[0]}/{module[1]}/{type(msg).__name__}")
        return self.write(topic, timestamp_ns, serialize_message(msg))

    def close(self) -> None:
        """Finish the storage file and write ``metadata.yaml`` (idempotent)."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            try:
                self._writer.set_custom_data(CHECKSUM_KEY, json.dumps(self._sums, sort_keys=True))
                self._writer.close()
            except (WriterError, OSError) as exc:
                raise BagError(f"{self.path}: cannot finish bag: {exc}") from exc

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
