"""Walk-specific replays of recorded walk bags (issue 6): closed loop and open loop.

One module per job; this one is their public API:

- :mod:`~walk_control.bag.graph_params`: the graph's seed and parameter overrides in a walk
  bag's ``custom_data`` (key :data:`GRAPH_KEY`), ``NODE:NAME=VALUE`` overrides;
- :mod:`~walk_control.bag.session`: the gated lockstep session (simulator + walk nodes from
  tick 0, every tick recorded), driven by :mod:`walk_control.driver`;
- :mod:`~walk_control.bag.walk_replay`: :func:`record_walk` (a profile walk) and
  :func:`replay_walk` (closed loop: a fresh graph driven by the bag's ``/cmd_vel``, each
  command applied at its stamp; in lockstep the difference is exactly 0);
- :mod:`~walk_control.bag.controller_replay`: :func:`replay_controller` (open loop: the
  recorded sensors into the four walk nodes, no simulator; same parameters: 0, a changed
  parameter shows as a difference);
- :mod:`~walk_control.bag.series`: the per-stamp comparison of two runs (:class:`SeriesDiff`);
- :mod:`~walk_control.bag.order_counters`: where a run depended on arrival order, so that a
  replay need not reproduce it exactly.
"""

from walk_control.bag.controller_replay import ControllerReplay, replay_controller
from walk_control.bag.graph_params import GRAPH_KEY, graph_metadata, parse_overrides
from walk_control.bag.order_counters import recorded_order_counters
from walk_control.bag.series import SeriesDiff, compare_series, compare_walk_bags
from walk_control.bag.session import SessionResult
from walk_control.bag.walk_replay import WalkReplay, record_walk, replay_walk

__all__ = [
    "GRAPH_KEY",
    "ControllerReplay",
    "SeriesDiff",
    "SessionResult",
    "WalkReplay",
    "compare_series",
    "compare_walk_bags",
    "graph_metadata",
    "parse_overrides",
    "record_walk",
    "recorded_order_counters",
    "replay_controller",
    "replay_walk",
]
