"""Joint-command sanitising: unknown names, NaN/inf, limits, the shared HipYawPitch motor.

Never raises on bad input and never lets a non-finite value through. Rules (counted):

- unknown joint name → ignored (``unknown``);
- NaN or ±inf → ignored, the joint keeps its previous target (``non_finite``);
- outside [lower, upper] → clamped to the limit (``clamped``);
- ``LHipYawPitch`` and ``RHipYawPitch`` are one motor: if only one is given both get it; if
  both are given and differ (> 1e-9 rad) ``LHipYawPitch`` wins (the URDF's ``RHipYawPitch``
  mimics it) (``hip_mismatch``);
- ``name``/``position`` of different lengths → the whole message is rejected (``malformed``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

HIP_MASTER = "LHipYawPitch"
HIP_SLAVE = "RHipYawPitch"


@dataclass
class CommandCounters:
    """Running counts of command problems (exposed on /sim/diagnostics)."""

    messages: int = 0
    unknown: int = 0
    non_finite: int = 0
    clamped: int = 0
    hip_mismatch: int = 0
    malformed: int = 0

    def as_dict(self) -> dict[str, int]:
        return dict(self.__dict__)


@dataclass
class CommandFilter:
    """Turns raw (name, position) pairs into safe targets for the known joints."""

    limits: Mapping[str, tuple[float, float]]
    counters: CommandCounters = field(default_factory=CommandCounters)

    def apply(
        self,
        names: Sequence[str],
        positions: Sequence[float],
        targets: dict[str, float],
    ) -> list[tuple[str, str]]:
        """Update ``targets`` in place; return warnings as (key, text) for rate-limited logs."""
        self.counters.messages += 1
        warnings: list[tuple[str, str]] = []
        if len(names) != len(positions):
            self.counters.malformed += 1
            warnings.append(
                ("malformed", f"command rejected: {len(names)} names, {len(positions)} positions")
            )
            return warnings
        given: dict[str, float] = {}
        for name, raw in zip(names, positions, strict=True):
            if name not in self.limits:
                self.counters.unknown += 1
                warnings.append((f"unknown:{name}", f"unknown joint {name!r} ignored"))
                continue
            try:
                value = float(raw)
            except (TypeError, ValueError):
                value = math.nan
            if not math.isfinite(value):
                self.counters.non_finite += 1
                warnings.append((f"nonfinite:{name}", f"non-finite target {raw!r} for {name}"))
                continue
            lo, hi = self.limits[name]
            if not (lo <= value <= hi):
                self.counters.clamped += 1
                clamped = min(max(value, lo), hi)
                warnings.append(
                    (f"clamp:{name}", f"{name} target {value:.4f} clamped to [{lo:.4f}, {hi:.4f}]")
                )
                value = clamped
            given[name] = value
        if HIP_MASTER in given and HIP_SLAVE in given:
            if abs(given[HIP_MASTER] - given[HIP_SLAVE]) > 1e-9:
                self.counters.hip_mismatch += 1
                warnings.append(
                    (
                        "hip",
                        f"HipYawPitch mismatch (L {given[HIP_MASTER]:.4f}, "
                        f"R {given[HIP_SLAVE]:.4f}): using LHipYawPitch for both",
                    )
                )
            given[HIP_SLAVE] = given[HIP_MASTER]
        elif HIP_SLAVE in given:
            given[HIP_MASTER] = given[HIP_SLAVE]
        elif HIP_MASTER in given:
            given[HIP_SLAVE] = given[HIP_MASTER]
        targets.update(given)
        return warnings
