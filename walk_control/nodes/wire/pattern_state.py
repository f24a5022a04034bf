"""``/walk/pattern_state`` (``std_msgs/Header``): the pattern generator's state for a restarted
pattern generator to take over (docs/operations.md, Restarts).

``stamp`` = the tick after whose planning the state was taken, ``frame_id`` = the JSON of
:meth:`~walk_control.core.stages.PatternStage.snapshot` plus the node's filtered command.
Published only when the state changes (a segment committed or dropped, a modification applied,
another command): a few times per second, ~4 KB.
"""

from __future__ import annotations

import json
from typing import Any

from std_msgs.msg import Header

from walk_control.nodes.wire.stamps import ns_to_time, stamp_to_ns

__all__ = ["MAX_STATE_CHARS", "PATTERN_STATE_TOPIC", "pattern_state_from_msg", "pattern_state_msg"]

PATTERN_STATE_TOPIC = "/walk/pattern_state"
#: a snapshot longer than this is not one (a plan has ~8 segments: ~4 KB)
MAX_STATE_CHARS = 200_000


def pattern_state_msg(stamp_ns: int, state: dict[str, Any]) -> Header:
    return Header(stamp=ns_to_time(stamp_ns), frame_id=json.dumps(state, separators=(",", ":")))


def pattern_state_from_msg(msg: Header) -> tuple[int, dict[str, Any]]:
    """``(stamp_ns, state)``; ``ValueError`` for anything but a JSON object of bounded size."""
    text = str(msg.frame_id)
    if len(text) > MAX_STATE_CHARS:
        raise ValueError(f"pattern_state of {len(text)} characters")
    try:
        state = json.loads(text)
    except (ValueError, RecursionError) as exc:
        raise ValueError(f"pattern_state is not JSON ({type(exc).__name__})") from None
    if not isinstance(state, dict):
        raise ValueError("pattern_state is not a JSON object")
    return stamp_to_ns(msg.stamp), state
