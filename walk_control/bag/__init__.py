"""rosbag2 tooling for the walk graph on the ``rosbags`` library (mcap default, sqlite3 option).

- ``BagWriter`` / ``BagRecorder``: record serialized messages (raw subscriptions) in-process.
- ``load_bag``: open and validate a whole bag (storage, counts, CDR, types) before use.
- ``BagPlayer``: publish with recorded timing (wall clock × rate, or synchronised to /clock).
- ``bag_info``, ``compare_bags``: summaries and field-by-field comparisons.

rclpy is imported only by the recorder and player (``info`` and ``compare`` do not need it).
"""

from walk_control.bag.common import BagError, flatten, from_rosbags, normalize_cdr, to_rosbags
from walk_control.bag.compare import CompareReport, compare_bags
from walk_control.bag.info import bag_info, format_info
from walk_control.bag.reader import BagMessage, LoadedBag, load_bag
from walk_control.bag.writer import BagWriter

__all__ = [
    "BagError",
    "BagMessage",
    "BagPlayer",
    "BagRecorder",
    "BagWriter",
    "CompareReport",
    "LoadedBag",
    "bag_info",
    "compare_bags",
    "flatten",
    "format_info",
    "from_rosbags",
    "load_bag",
    "normalize_cdr",
    "to_rosbags",
]


def __getattr__(name: str) -> object:
    """Lazy access to the rclpy-using classes."""
    if name == "BagPlayer":
        from walk_control.bag.player import BagPlayer

        return BagPlayer
    if name == "BagRecorder":
        from walk_control.bag.recorder_node import BagRecorder

        return BagRecorder
    raise AttributeError(name)
