"""Record through real rclpy topics, then read back with rosbags directly: every message equal."""

from __future__ import annotations

import math
import os
import time
from pathlib import Path

import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message, serialize_message
from ros_helpers import destroy_nodes_after_each_test
from rosbags.rosbag2 import Reader
from rosbags.serde import SerdeError
from rosbags.typesys import Stores, get_typestore

from walk_control.bag import (
    BagRecorder,
    BagWriter,
    bag_info,
    flatten,
    from_rosbags,
    normalize_cdr,
    to_rosbags,
)
from walk_control.bag.common import rclpy_class
from walk_control.bag.samples import sample_messages

# The run's own domain (Makefile/conftest: per process; 21 when exported by hand), so that
# two concurrent test runs do not cross-talk.
DOMAIN = int(os.environ.get("ROS_DOMAIN_ID", "21"))


@pytest.fixture(autouse=True)
def _destroy_nodes(monkeypatch: pytest.MonkeyPatch):
    yield from destroy_nodes_after_each_test(monkeypatch)


@pytest.fixture(scope="module")
def ros():
    rclpy.init(args=None, domain_id=DOMAIN)
    yield
    rclpy.try_shutdown()


def _same(a: object, b: object) -> bool:
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return a == b


def _field_diffs(got: object, expected: object) -> list[str]:
    fa, fe = flatten(got), flatten(expected)
    out = [f"{k}: missing" for k in fa.keys() ^ fe.keys()]
    out += [
        f"{k}: {fa[k]!r} != {fe[k]!r}" for k in fa.keys() & fe.keys() if not _same(fa[k], fe[k])
    ]
    return out


def test_rclpy_cdr_with_empty_trailing_arrays_is_rejected_by_rosbags_and_normalized():
    """Reproduces the rclpy/rosbags CDR mismatch and shows normalize_cdr repairs it."""
    from sensor_msgs.msg import JointState

    store = get_typestore(Stores.ROS2_JAZZY)
    msg = JointState(name=["LHipRoll"], position=[0.25])  # velocity, effort empty
    raw = serialize_message(msg)
    with pytest.raises(SerdeError, match="size mismatch"):
        store.deserialize_cdr(raw, "sensor_msgs/msg/JointState")
    fixed = normalize_cdr(raw, "sensor_msgs/msg/JointState")
    print(
        f"rclpy CDR {len(raw)} bytes, message {len(fixed)} bytes, "
        f"garbage tail cut: {len(raw) - len(fixed)} bytes"
    )
    assert len(fixed) < len(raw)
    back = store.deserialize_cdr(fixed, "sensor_msgs/msg/JointState")
    assert back.name == ["LHipRoll"] and back.position.tolist() == [0.25]
    assert back.velocity.size == 0 and back.effort.size == 0
    assert deserialize_message(fixed, JointState) == msg
    canonical = normalize_cdr(raw, "sensor_msgs/msg/JointState", canonical=True)
    assert canonical == normalize_cdr(
        serialize_message(msg), "sensor_msgs/msg/JointState", canonical=True
    )


def test_cdr_length_walker_agrees_with_rosbags_and_catches_truncation():
    """The fast layout walker gives rosbags' parsed length; every truncation is an error."""
    from walk_control.bag import BagError
    from walk_control.bag.common import _rosbags_length, cdr_length

    checked = 0
    for topic, msgtype, msg in sample_messages():
        raw = serialize_message(msg)
        assert cdr_length(raw, msgtype) == _rosbags_length(raw, msgtype), topic
        exact = normalize_cdr(raw, msgtype)
        for cut in range(4, len(exact) - 3):
            with pytest.raises(BagError):
                cdr_length(exact[:cut], msgtype)
            checked += 1
    print(f"{len(sample_messages())} types/cases agree; {checked} truncations all rejected")


def test_converter_round_trips_every_sample_type():
    """rclpy msg → rosbags dataclass → rclpy msg is the identity for every sample."""
    store = get_typestore(Stores.ROS2_JAZZY)
    rejected = 0
    for topic, msgtype, msg in sample_messages():
        ours = to_rosbags(msg)
        theirs = store.deserialize_cdr(normalize_cdr(serialize_message(msg), msgtype), msgtype)
        assert _field_diffs(ours, theirs) == [], topic
        assert from_rosbags(ours) == msg, topic
        try:
            store.deserialize_cdr(serialize_message(msg), msgtype)
        except SerdeError:
            rejected += 1
    print(f"{len(sample_messages())} samples; rosbags rejects raw rclpy CDR of {rejected}")
    assert rejected >= 1  # the empty-array case exists in the samples


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_record_graph_topics_then_read_with_rosbags(ros, tmp_path: Path, storage: str):
    """Publish every sample over DDS, record all discovered topics, compare field by field."""
    samples = sample_messages()
    pub_node = rclpy.create_node("bag_test_publisher")
    rec_node = rclpy.create_node("bag_test_recorder")
    executor = SingleThreadedExecutor()
    executor.add_node(pub_node)
    executor.add_node(rec_node)
    latched = QoSProfile(depth=5, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    pubs = {}
    for topic, msgtype, _ in samples:
        if topic not in pubs:
            qos = latched if topic == "/walk/state" else QoSProfile(depth=50)
            if topic == "/imu":
                qos = QoSProfile(depth=5, reliability=ReliabilityPolicy.BEST_EFFORT)
            pubs[topic] = pub_node.create_publisher(rclpy_class(msgtype), topic, qos)
    out = tmp_path / f"graph_{storage}"
    recorder = BagRecorder(rec_node, out, storage=storage, discovery_period=0.05)
    t0 = time.monotonic()
    while time.monotonic() - t0 < 10.0 and not (
        set(pubs) <= set(recorder.recorded_topics)
        and all(p.get_subscription_count() > 0 for p in pubs.values())
    ):
        executor.spin_once(timeout_sec=0.02)
    print(f"discovery of {len(pubs)} topics: {time.monotonic() - t0:.2f} s")
    assert set(pubs) <= set(recorder.recorded_topics)
    for _ in range(20):  # let the reliable/best-effort matching settle on both sides
        executor.spin_once(timeout_sec=0.01)
    for topic, _, msg in samples:
        pubs[topic].publish(msg)
        executor.spin_once(timeout_sec=0.0)
    t0 = time.monotonic()
    while recorder.received < len(samples) and time.monotonic() - t0 < 5.0:
        executor.spin_once(timeout_sec=0.02)
    recorder.stop()
    print(f"received {recorder.received}/{len(samples)}, {recorder.overhead_us:.1f} us/message")
    assert recorder.received == len(samples)
    assert recorder.writer.rejected == {}
    assert set(recorder.recorded_topics) == set(pubs)  # hidden topics not recorded

    info = bag_info(out)
    print(
        f"info: {info['message_count']} messages, {len(info['topics'])} topics, "
        f"{info['size_bytes']} bytes, {info['duration_s'] * 1e3:.1f} ms"
    )
    assert info["storage"] == storage
    assert info["message_count"] == len(samples)
    counts = {t["name"]: t["count"] for t in info["topics"]}
    assert counts == {t: sum(1 for s in samples if s[0] == t) for t in pubs}
    qos = {t["name"]: t["qos"] for t in info["topics"]}
    assert qos["/walk/state"]["durability"] == "transient_local"
    assert qos["/imu"]["reliability"] == "best_effort"
    assert qos["/joint_states"] == {
        "reliability": "reliable",
        "durability": "volatile",
        "publishers": 1,
    }

    # Read back with rosbags alone (not our reader); per topic, publication order is kept.
    store = get_typestore(Stores.ROS2_JAZZY)
    got: dict[str, list[object]] = {}
    with Reader(out) as reader:
        assert reader.message_count == len(samples)
        for conn, _, data in reader.messages():
            got.setdefault(conn.topic, []).append(store.deserialize_cdr(data, conn.msgtype))
    compared = 0
    for topic in pubs:
        expected = [m for t, _, m in samples if t == topic]
        assert len(got[topic]) == len(expected), topic
        for g, e in zip(got[topic], expected, strict=True):
            assert _field_diffs(g, to_rosbags(e)) == [], topic
            assert from_rosbags(g) == e, topic
            compared += 1
    print(f"{compared} messages of {len({s[1] for s in samples})} types equal field by field")
    pub_node.destroy_node()
    rec_node.destroy_node()


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_writer_api_round_trips_rclpy_serialized_messages(tmp_path: Path, storage: str):
    """In-process write_message (rclpy serialization, garbage tails) reads back exactly."""
    samples = sample_messages()
    out = tmp_path / "direct"
    with BagWriter(out, storage) as writer:
        for i, (topic, _, msg) in enumerate(samples):
            assert writer.write_message(topic, 1_000_000 * (i + 1), msg)
    store = get_typestore(Stores.ROS2_JAZZY)
    with Reader(out) as reader:
        rows = [(c.topic, t, store.deserialize_cdr(d, c.msgtype)) for c, t, d in reader.messages()]
    assert [t for t, _, _ in rows] == [t for t, _, _ in samples]
    assert [ts for _, ts, _ in rows] == [1_000_000 * (i + 1) for i in range(len(samples))]
    for (topic, _, g), (_, _, e) in zip(rows, samples, strict=True):
        assert _field_diffs(g, to_rosbags(e)) == [], topic
    text = (out / "metadata.yaml").read_text()
    keys = ("version: 9", "storage_identifier", "offered_qos_profiles", "message_count")
    for key in (*keys, "type_description_hash", "relative_file_paths"):
        assert key in text, key
    print(f"{storage}: {len(rows)} messages written with write_message() read back equal")
