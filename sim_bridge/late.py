"""Late or missing joint commands: what the joints get, and a reproducible fault that makes them.

A real Nao's DCM takes whatever target is there at its cycle; a command that misses the
deadline is applied one cycle late or never. :class:`LateCommandPolicy` decides the targets
for a tick whose command is not there (docs/operations.md, Late commands):

- ``extrapolate`` (default): the joint trajectory of the last two on-time commands is
  continued linearly, q = q_1 + m (q_1 - q_0) for the m-th missed tick in a row, for at most
  ``max_ticks`` ticks; then the joints hold the last extrapolated target (the bridge's
  ``command_hold_timeout`` later commands the safe walking pose);
- ``hold``: the joints keep the last command (what a servo does by itself: the naive arm).

:class:`DelayInjector` is the fault: the command of a tick chosen with probability
``fraction`` (a pure function of ``seed`` and the tick, so the same seed delays the same ticks
whatever the wall-clock timing) arrives ``delay_ticks`` ticks after its deadline.

ROS-free: the bridge calls it (sim_bridge.node), the unit tests call it directly.
"""

from __future__ import annotations

import math

import numpy as np

LATE_POLICIES = ("extrapolate", "hold")


class LateCommandPolicy:
    """The joint targets [rad] for a tick whose command missed its deadline (module doc).

    Commands are ``{joint: angle}`` maps; the trajectory is the walk's commands by tick, on
    time or late (a late one is a real point of it, only too late to be applied)."""

    def __init__(self, policy: str, max_ticks: int) -> None:
        if policy not in LATE_POLICIES:
            raise ValueError(f"late_policy must be one of {LATE_POLICIES}, got {policy!r}")
        if not (isinstance(max_ticks, int) and max_ticks >= 0):
            raise ValueError(f"late_extrapolate_ticks must be an integer >= 0, got {max_ticks!r}")
        self.policy = policy
        self.max_ticks = max_ticks
        self._points: list[tuple[int, dict[str, float]]] = []  # the two newest (tick, command)
        self.extrapolated = 0  # missed ticks whose targets were extrapolated
        self.held = 0  # missed ticks whose joints kept their targets

    def reset(self) -> None:
        """A new run: no trajectory to continue."""
        self._points = []

    @property
    def newest_tick(self) -> int | None:
        """The newest tick of the trajectory (``None``: none yet)."""
        return self._points[-1][0] if self._points else None

    def known(self, tick: int, command: dict[str, float]) -> None:
        """The walk's command of ``tick`` (finite entries kept; an older tick is ignored)."""
        if self._points and tick <= self._points[-1][0]:
            return
        clean = {k: float(v) for k, v in command.items() if math.isfinite(v)}
        self._points = [*self._points[-1:], (int(tick), clean)]

    def target(self, tick: int) -> dict[str, float] | None:
        """Tick ``tick``'s command is not there: the targets to command, ``None`` to hold."""
        if self.policy == "extrapolate" and len(self._points) == 2:
            (t0, q0), (t1, q1) = self._points
            ahead = tick - t1
            if 0 < ahead <= self.max_ticks:
                self.extrapolated += 1
                s = ahead / (t1 - t0)
                return {k: v + s * (v - q0[k]) for k, v in q1.items() if k in q0}  # linear
        self.held += 1
        return None  # the joints keep the targets they have (the last extrapolated ones)


class DelayInjector:
    """Which ticks' commands arrive late (the fault, module doc): a tick chosen with
    probability ``fraction`` starts a delay of ``delay_ticks`` ticks — its command and those of
    the ``delay_ticks - 1`` ticks after it all arrive together after the deadline of the last
    of them (a stalled chain catching up; ``delay_ticks`` 1: one command one tick late)."""

    def __init__(self, fraction: float, delay_ticks: int, seed: int) -> None:
        if not (0.0 <= fraction <= 1.0):
            raise ValueError(f"fault_delay_fraction must be in [0, 1], got {fraction!r}")
        if not (isinstance(delay_ticks, int) and delay_ticks >= 1):
            raise ValueError(f"fault_delay_ticks must be an integer >= 1, got {delay_ticks!r}")
        self.fraction = float(fraction)
        self.delay_ticks = delay_ticks
        self.seed = int(seed)

    def starts(self, tick: int) -> bool:
        """Does a delay start at ``tick``? A pure function of (seed, tick)."""
        if self.fraction <= 0.0 or tick < 0:
            return False
        return bool(np.random.default_rng([self.seed, int(tick)]).random() < self.fraction)

    def release_tick(self, tick: int) -> int | None:
        """The bridge tick at whose start the command of ``tick`` arrives (after that tick
        was stepped without it), ``None``: on time."""
        d = self.delay_ticks
        start = next((s for s in range(tick, tick - d, -1) if self.starts(s)), None)
        return None if start is None else start + d
