"""Closed-loop walk replays: record a profile walk, replay a walk bag's ``/cmd_vel``.

- :func:`record_walk`: record a profile walk from tick 0 (:func:`~walk_control.bag.session.
  run_gated_walk`) with the seed and parameter overrides in the bag's ``custom_data``.
- :func:`replay_walk`: a fresh lockstep graph (simulator + walk nodes) driven by the bag's
  ``/cmd_vel``: each command is published once the graph's ``/clock`` reaches its header stamp
  minus the lead (as the live driver), so it is applied at its stamp; the new run is recorded
  and compared with the recorded one (CoM of ``/walk/controller_state``, every joint of
  ``/joint_commands``) by header stamp. In lockstep the difference is exactly 0.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from walk_control.bag.common import BagError, stamp_ns
from walk_control.bag.graph_params import GRAPH_KEY, graph_metadata, merge_params, walk_params
from walk_control.bag.order_counters import order_warnings, recorded_order_counters
from walk_control.bag.reader import load_bag
from walk_control.bag.series import SeriesDiff, compare_walk_bags
from walk_control.bag.session import SessionResult, run_gated_walk
from walk_control.driver import CMD_LEAD_TICKS, DT_NS, profile_commands

__all__ = ["WalkReplay", "record_walk", "replay_walk"]


def record_walk(
    segments: Sequence[Any],
    out_bag: str | Path,
    *,
    mode: str = "processes",
    seed: int = 0,
    params: Mapping[str, Mapping[str, Any]] | None = None,
    domain_id: int | None = None,
    progress: bool = True,
    listeners: int = 0,
) -> SessionResult:
    """Record a profile walk (``walk_report.Segment`` list) from tick 0 into ``out_bag``
    (``listeners``: see :func:`~walk_control.bag.session.run_gated_walk`)."""
    from walk_control.bringup import default_domain_id

    out_bag = Path(out_bag)
    duration_ns = round(sum(s.duration for s in segments) * 1e9)
    commands = profile_commands(segments)
    all_params = walk_params(seed, params)
    meta = {
        "seed": int(all_params["sim_bridge"]["seed"]),
        "params": all_params,
        "lead_ticks": CMD_LEAD_TICKS,
        "mode": mode,
        "segments": [[s.name, s.duration, list(s.command)] for s in segments],
    }
    return run_gated_walk(
        commands,
        out_bag,
        end_ns=duration_ns,
        mode=mode,
        domain_id=int(default_domain_id() if domain_id is None else domain_id),
        params=all_params,
        logs=out_bag.parent / (out_bag.name + "-logs"),
        custom_data={GRAPH_KEY: json.dumps(meta, sort_keys=True)},
        progress=progress,
        listeners=listeners,
    )


@dataclass
class WalkReplay:
    """Result of :func:`replay_walk`."""

    recorded: Path
    replayed: Path
    session: SessionResult
    diffs: dict[str, SeriesDiff]
    seed: int
    params: dict[str, dict[str, Any]]
    tolerance: float
    warnings: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return all(self.diffs[k].ok for k in ("com", "joint_commands") if k in self.diffs) and (
            "com" in self.diffs and "joint_commands" in self.diffs
        )

    def to_json(self) -> dict[str, Any]:
        return {
            "recorded": str(self.recorded),
            "replayed": str(self.replayed),
            "seed": self.seed,
            "params": self.params,
            "ticks": self.session.ticks,
            "commands_sent": self.session.commands_sent,
            "wall_time_s": round(self.session.wall_time_s, 3),
            "real_time_factor": round(self.session.real_time_factor, 3),
            "tolerance": self.tolerance,
            "warnings": self.warnings,
            "ok": self.ok,
            **{k: v.to_json() for k, v in self.diffs.items()},
        }


def replay_walk(
    bag: str | Path,
    out_dir: str | Path,
    *,
    mode: str = "processes",
    seed: int | None = None,
    params: Mapping[str, Mapping[str, Any]] | None = None,
    domain_id: int | None = None,
    tolerance: float = 0.0,
    lead_ticks: int = CMD_LEAD_TICKS,
    progress: bool = True,
) -> WalkReplay:
    """Drive a fresh lockstep graph with the bag's ``/cmd_vel``; record; compare (module doc).

    Seed and parameters: the recording's custom_data (:func:`record_walk`), else ``seed``
    (default 0) and ``pattern_generator.cmd_vel_stamped: true``; ``params`` override them.
    """
    from walk_control.bringup import default_domain_id

    bag = Path(bag)
    meta = graph_metadata(bag)
    recorded = load_bag(bag, ["/cmd_vel"])
    if recorded.topics["/cmd_vel"].msgtype != "geometry_msgs/msg/TwistStamped":
        raise BagError(
            f"{bag}: /cmd_vel is {recorded.topics['/cmd_vel'].msgtype}: a deterministic replay "
            "needs geometry_msgs/msg/TwistStamped (pattern_generator cmd_vel_stamped)"
        )
    commands: dict[int, bytes] = {}
    for m in recorded.of_topic("/cmd_vel"):
        s = stamp_ns(recorded.deserialize(m))
        if s is not None and s not in commands:
            commands[s] = m.data
    if not commands:
        raise BagError(f"{bag}: no /cmd_vel messages to replay")
    ends = load_bag(bag, ["/joint_commands"], need_rclpy=False)
    stamps = [stamp_ns(ends.deserialize(m)) for m in ends.of_topic("/joint_commands")]
    end_ns = max((s for s in stamps if s is not None), default=max(commands) - lead_ticks * DT_NS)
    base = meta.get("params") or {}
    used_seed = int(seed if seed is not None else meta.get("seed", 0))
    all_params = merge_params(walk_params(used_seed, base), params)
    if seed is not None:
        all_params["sim_bridge"]["seed"] = used_seed
    out_dir = Path(out_dir)
    session = run_gated_walk(
        sorted(commands.items()),
        out_dir / "bag",
        end_ns=end_ns,
        mode=mode,
        domain_id=int(default_domain_id() if domain_id is None else domain_id),
        params=all_params,
        logs=out_dir / "logs",
        custom_data={
            GRAPH_KEY: json.dumps(
                {**meta, "seed": used_seed, "params": all_params, "replay_of": str(bag)},
                sort_keys=True,
            )
        },
        lead_ns=lead_ticks * DT_NS,
        progress=progress,
    )
    diffs = compare_walk_bags(bag, session.bag, tolerance)
    return WalkReplay(
        bag,
        session.bag,
        session,
        diffs,
        used_seed,
        all_params,
        tolerance,
        order_warnings(bag) + order_warnings(session.bag, recorded_order_counters(session.bag)),
    )
