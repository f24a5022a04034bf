"""The simulated Nao: PyBullet world and sensors (no rclpy) plus its ROS node (``node``).

Public API (imported lazily, so ``import sim_bridge`` stays cheap)::

    from sim_bridge import World, NaoWorld, MockWorld, SimParams, initial_walking_pose
"""

from __future__ import annotations

import importlib
from typing import Any

_API = {
    "NaoWorld": "sim_bridge.world",
    "World": "sim_bridge.backend",
    "Observation": "sim_bridge.backend",
    "GroundTruth": "sim_bridge.backend",
    "initial_walking_pose": "walk_control.core.walking_pose",
    "MockWorld": "sim_bridge.mock_world",
    "SimParams": "sim_bridge.params",
    "load_sim_params": "sim_bridge.params",
    "GifRecorder": "sim_bridge.recorder",
    "CommandFilter": "sim_bridge.commands",
}
__all__ = sorted(_API)


def __getattr__(name: str) -> Any:
    if name in _API:
        return getattr(importlib.import_module(_API[name]), name)
    raise AttributeError(f"module 'sim_bridge' has no attribute {name!r}")
