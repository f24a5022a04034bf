"""Damaged bags fail loudly, naming the file and the problem, before anything is published."""

from __future__ import annotations

import logging
import os
import shutil
import time
from pathlib import Path

import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from sensor_msgs.msg import JointState

from walk_control import cli
from walk_control.bag import BagError, BagWriter, load_bag
from walk_control.bag.common import typestore
from walk_control.bag.samples import write_synthetic_walk

# The run's own domain (Makefile/conftest: per process; 21 when exported by hand), so that
# two concurrent test runs do not cross-talk.
DOMAIN = int(os.environ.get("ROS_DOMAIN_ID", "21"))


@pytest.fixture(scope="module")
def good(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("errors")
    out = {}
    for storage in ("mcap", "sqlite3"):
        out[storage] = root / f"good_{storage}"
        write_synthetic_walk(out[storage], duration=0.5, storage=storage)
    return out


def _copy(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst)
    return next(p for p in dst.iterdir() if p.suffix in (".mcap", ".db3"))


def test_missing_bag_and_missing_metadata(tmp_path: Path, good: dict[str, Path]):
    with pytest.raises(BagError, match="no such bag") as exc:
        load_bag(tmp_path / "nope")
    print(exc.value)
    storage_file = _copy(good["mcap"], tmp_path / "nometa")
    (tmp_path / "nometa" / "metadata.yaml").unlink()
    with pytest.raises(BagError, match=r"nometa/metadata\.yaml: missing") as exc:
        load_bag(tmp_path / "nometa")
    print(exc.value)
    # the storage file alone is still readable (rosbags reads bare .mcap files)
    assert len(load_bag(storage_file, need_rclpy=False).messages) == 5 * 50 + 5


def test_unparsable_metadata(tmp_path: Path, good: dict[str, Path]):
    _copy(good["mcap"], tmp_path / "badmeta")
    (tmp_path / "badmeta" / "metadata.yaml").write_text("rosbag2_bagfile_information: [1, 2\n")
    with pytest.raises(BagError, match=r"metadata\.yaml") as exc:
        load_bag(tmp_path / "badmeta")
    print(exc.value)


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
@pytest.mark.parametrize("damage", ["truncate_half", "truncate_tail", "flip_byte"])
def test_truncated_or_corrupt_storage(tmp_path: Path, good: dict[str, Path], storage, damage):
    f = _copy(good[storage], tmp_path / "bag")
    data = bytearray(f.read_bytes())
    if damage == "truncate_half":
        data = data[: len(data) // 2]
    elif damage == "truncate_tail":
        data = data[:-100]
    else:
        data[len(data) // 3] ^= 0xFF
    f.write_bytes(bytes(data))
    with pytest.raises(BagError) as exc:
        load_bag(tmp_path / "bag")
    print(f"{storage} {damage}: {exc.value}")
    assert str(f) in str(exc.value)
    assert any(w in str(exc.value) for w in ("corrupt", "truncated", "cannot open", "malformed"))


def test_unknown_type_is_skipped_with_warning_or_rejected(tmp_path: Path, caplog):
    """A type with a definition in the bag but no rclpy package: warning + skip (or strict)."""
    from rosbags.typesys import get_types_from_msg

    typestore().register(get_types_from_msg("float64 x\nstring label", "walk_test_msgs/msg/Foo"))
    foo = typestore().types["walk_test_msgs/msg/Foo"]
    path = tmp_path / "unknown"
    with BagWriter(path) as writer:
        writer.add_topic("/foo", "walk_test_msgs/msg/Foo")
        writer.write(
            "/foo", 1, bytes(typestore().serialize_cdr(foo(x=1.5, label="a"), foo.__msgtype__))
        )
        writer.write_message("/joint_states", 2, JointState(name=["a"], position=[1.0]))
    with caplog.at_level(logging.WARNING):
        bag = load_bag(path)
    print(f"skipped: {bag.skipped}")
    assert set(bag.topics) == {"/joint_states"}
    assert "walk_test_msgs/msg/Foo" in bag.skipped["/foo"]
    assert any("/foo" in r.getMessage() for r in caplog.records)
    assert [m.topic for m in bag.messages] == ["/joint_states"]
    with pytest.raises(BagError, match="/foo"):
        load_bag(path, strict_types=True)
    assert set(load_bag(path, need_rclpy=False).topics) == {"/foo", "/joint_states"}


def test_type_without_definition_is_skipped(tmp_path: Path):
    """A foreign bag whose type is in no type store and has no parsable definition."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    path = tmp_path / "foreign"
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        conn = writer.add_connection(
            "/bar", "other_msgs/msg/Bar", msgdef="?? not a message definition", rihs01="RIHS01_0"
        )
        writer.write(conn, 1, b"\x00\x01\x00\x00\x01\x00\x00\x00")
    bag = load_bag(path, need_rclpy=False)
    print(f"skipped: {bag.skipped}")
    assert bag.topics == {}
    assert "unknown message type 'other_msgs/msg/Bar'" in bag.skipped["/bar"]
    with pytest.raises(BagError, match="other_msgs/msg/Bar"):
        load_bag(path, strict_types=True)


def test_corrupt_bag_publishes_nothing(tmp_path: Path, good: dict[str, Path], capsys):
    """`nao-walk bag play` on a corrupt bag exits 1 naming the file; no message is sent."""
    f = _copy(good["mcap"], tmp_path / "bag")
    data = bytearray(f.read_bytes())
    data[int(len(data) * 0.9)] ^= 0x55  # late in the file: the first messages are intact
    f.write_bytes(bytes(data))
    rclpy.init(args=None, domain_id=DOMAIN)
    try:
        node = rclpy.create_node("bag_error_sink")
        got = []
        node.create_subscription(JointState, "/joint_states", got.append, 10)
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        rc = cli.main(["bag", "play", str(tmp_path / "bag"), "--max-rate"])
        t_end = time.monotonic() + 0.3
        while time.monotonic() < t_end:
            executor.spin_once(timeout_sec=0.02)
        err = capsys.readouterr().err
        print(err.strip())
        assert rc == 1
        assert str(f) in err
        assert got == []
        node.destroy_node()
    finally:
        rclpy.try_shutdown()
