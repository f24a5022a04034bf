"""Frame ids of the walk graph's messages (the interface table in ``docs/interfaces.md``)."""

from __future__ import annotations

from walk_control.core.foot_timeline import Mark
from walk_control.core.gait import Side

ODOM_FRAME = "odom"
TORSO_FRAME = "torso"
FRAME_OF_SIDE = {Side.LEFT: "l_sole", Side.RIGHT: "r_sole"}
SIDE_OF_FRAME = {v: k for k, v in FRAME_OF_SIDE.items()}
MARK_OF_FRAME = {m.value: m for m in Mark}
