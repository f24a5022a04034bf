"""The walk graph's parameters and recorded metadata in a walk bag (no rclpy).

A walk recording keeps the seed and the parameter overrides in the bag's ``custom_data``
(key :data:`GRAPH_KEY`), so a replay can start the same graph; overrides are given as
``NODE:NAME=VALUE`` and reach the nodes as a parameter file (:func:`overrides_file`).
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from walk_control.bag.common import BagError

__all__ = [
    "GRAPH_KEY",
    "SENSOR_TOPICS",
    "STAMPED_COMMANDS",
    "WALK_NODES",
    "graph_metadata",
    "merge_params",
    "overrides_file",
    "parse_overrides",
    "walk_params",
]

#: custom_data key: JSON ``{"seed", "params", "lead_ticks", "mode", "segments"}``.
GRAPH_KEY = "walk_control.graph"
WALK_NODES = ("pattern_generator", "zmp_controller", "swing_leg", "ik")
#: The simulator bridge's sensor topics, in the order it publishes them per tick.
SENSOR_TOPICS = ("/clock", "/joint_states", "/imu", "/fsr/left", "/fsr/right", "/fsr/raw")
#: A deterministic walk: commands stamped with their tick, which the pattern generator awaits.
STAMPED_COMMANDS = {"pattern_generator": {"cmd_vel_stamped": True, "wait_for_commands": True}}


def parse_overrides(items: Iterable[str]) -> dict[str, dict[str, Any]]:
    """``["NODE:NAME=VALUE", ...]`` → ``{node: {name: value}}`` (values parsed as YAML)."""
    import yaml

    out: dict[str, dict[str, Any]] = {}
    for item in items:
        node, sep, rest = item.partition(":")
        name, eq, text = rest.partition("=")
        if not (sep and eq and node and name):
            raise BagError(f"parameter {item!r}: expected NODE:NAME=VALUE")
        try:
            value = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            raise BagError(f"parameter {item!r}: value is not YAML: {exc}") from exc
        out.setdefault(node, {})[name] = value
    return out


def merge_params(*layers: Mapping[str, Mapping[str, Any]] | None) -> dict[str, dict[str, Any]]:
    """``{node: {name: value}}`` layers merged, later ones winning per parameter."""
    out: dict[str, dict[str, Any]] = {}
    for layer in layers:
        for node, values in (layer or {}).items():
            out.setdefault(node, {}).update(values)
    return out


def overrides_file(params: Mapping[str, Mapping[str, Any]], directory: Path) -> Path:
    """The overrides as a ROS parameter file, passed to the graph after the config files.

    ``-p name:=value`` (what ``Graph(params=...)`` passes) loses against a node-specific
    entry of a parameter file (rcl precedence: node-specific before ``/**`` wildcard), e.g.
    ``zmp_controller: observer_gain_scale`` of config/controller.yaml; a later file with the
    node's own section wins.
    """
    import yaml

    directory.mkdir(parents=True, exist_ok=True)
    path = directory / "overrides.yaml"
    data = {node: {"ros__parameters": dict(values)} for node, values in params.items() if values}
    path.write_text(yaml.safe_dump(data, sort_keys=True) if data else "{}\n")
    return path


def graph_metadata(bag: str | Path) -> dict[str, Any]:
    """The recording's :data:`GRAPH_KEY` custom_data ({} for bags recorded otherwise)."""
    import yaml

    path = Path(bag)
    meta = path / "metadata.yaml" if path.is_dir() else path.with_name("metadata.yaml")
    if not meta.is_file():
        return {}
    try:
        info = (yaml.safe_load(meta.read_text()) or {}).get("rosbag2_bagfile_information", {})
        text = (info.get("custom_data") or {}).get(GRAPH_KEY)
        return dict(json.loads(text)) if text else {}
    except (OSError, yaml.YAMLError, ValueError, AttributeError, TypeError) as exc:
        raise BagError(f"{meta}: unreadable {GRAPH_KEY}: {exc}") from exc


def walk_params(seed: int, params: Mapping[str, Mapping[str, Any]] | None) -> dict:
    """The parameters of a deterministic walk session: stamped commands the pattern generator
    waits for, the simulator's ``seed``, then ``params`` on top."""
    out = merge_params(STAMPED_COMMANDS, params)
    out.setdefault("sim_bridge", {}).setdefault("seed", int(seed))
    return out
