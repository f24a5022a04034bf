"""``/sim/epoch`` (``std_msgs/Header``, latched): which run of the simulation this is, and
whether the robot stands or has fallen.

The bridge publishes it at start-up, at every ``/sim/reset`` and when the robot falls:
``frame_id = "<epoch> walking|fallen [lockstep|realtime]"``, ``stamp`` = the run's first tick.
The epoch is an id unique per run (the bridge's wall clock in µs at the reset, so a restarted
bridge is a new run too). Being latched (depth 1), a node that starts while the walk runs
gets the current state at once. A lockstep node restarts only when another epoch is
announced (contracts.md, Stamps): one odd stamp going back is not a reset.
"""

from __future__ import annotations

from dataclasses import dataclass

from std_msgs.msg import Header

from walk_control.nodes.wire.stamps import ns_to_time, stamp_to_ns

__all__ = ["EPOCH_TOPIC", "SimEpoch", "epoch_from_msg", "epoch_msg"]

EPOCH_TOPIC = "/sim/epoch"
STATES = ("walking", "fallen")
MODES = ("lockstep", "realtime")
MAX_EPOCH = 2**63 - 1


@dataclass(frozen=True)
class SimEpoch:
    """The run's id, its state, and the run's first stamp (see the module docstring)."""

    epoch: int
    fallen: bool
    stamp_ns: int
    mode: str = ""  # the bridge's mode ("" if not said)


def epoch_msg(epoch: SimEpoch) -> Header:
    state = "fallen" if epoch.fallen else "walking"
    text = f"{epoch.epoch} {state}" + (f" {epoch.mode}" if epoch.mode else "")
    return Header(stamp=ns_to_time(epoch.stamp_ns), frame_id=text)


def epoch_from_msg(msg: Header) -> SimEpoch:
    """Parse; ``ValueError`` for anything but ``"<0..2^63> walking|fallen [mode]"``."""
    parts = str(msg.frame_id).split()
    if (
        len(parts) not in (2, 3)
        or parts[1] not in STATES
        or not parts[0].isdigit()
        or (len(parts) == 3 and parts[2] not in MODES)
    ):
        raise ValueError(f"epoch frame_id {str(msg.frame_id)[:80]!r} is not '<n> walking|fallen'")
    n = int(parts[0])
    if n > MAX_EPOCH:
        raise ValueError(f"epoch {n} out of range")
    ns = stamp_to_ns(msg.stamp)
    if ns < 0:
        raise ValueError(f"epoch stamp {ns} ns is negative")
    return SimEpoch(n, parts[1] == "fallen", ns, parts[2] if len(parts) == 3 else "")
