"""What an experiment asks the runner for: fixed batches of runs, or searches over the impulse.

A task is pure bookkeeping, no I/O: :meth:`Task.wanted` lists the runs whose results it
needs now, :meth:`Task.feed` takes a result. The runner sends wanted runs to the workers,
feeds results back (or old ones from ``runs.jsonl`` on resume) and cancels runs that are no
longer wanted (a bisection step that one fall has already decided). Searches are
deterministic functions of the results, so a resumed search takes the same path.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from walk_control.experiments.trial import RunSpec


def survived(record: dict[str, Any]) -> bool:
    """A run counts as survived only if it ran without error and did not fall."""
    return record.get("error") is None and record.get("fell") is False


class Task:
    """Base: a named producer of runs."""

    name: str = ""

    def wanted(self) -> list[RunSpec]:
        raise NotImplementedError

    def feed(self, spec: RunSpec, record: dict[str, Any]) -> None:
        raise NotImplementedError

    @property
    def done(self) -> bool:
        raise NotImplementedError

    def remaining_estimate(self) -> int:
        """Upper bound of the runs still to come (for the progress bar's total)."""
        return len(self.wanted())

    def summary(self) -> dict[str, Any]:
        return {}


class FixedRuns(Task):
    """A fixed list of runs (an arm's N runs)."""

    def __init__(self, name: str, specs: Sequence[RunSpec]) -> None:
        self.name = name
        self.specs = list(specs)
        self.results: dict[int, dict[str, Any]] = {}

    def wanted(self) -> list[RunSpec]:
        return [s for i, s in enumerate(self.specs) if i not in self.results]

    def feed(self, spec: RunSpec, record: dict[str, Any]) -> None:
        for i, s in enumerate(self.specs):
            if s == spec:
                self.results[i] = record

    @property
    def done(self) -> bool:
        return len(self.results) == len(self.specs)


def _r(x: float) -> float:
    return round(float(x), 6)


@dataclass
class Probe:
    """One impulse tried by a search and what its runs gave so far (index → survived)."""

    impulse: float
    outcome: dict[int, bool] = field(default_factory=dict)
    records: dict[int, dict[str, Any]] = field(default_factory=dict)
    decision: str | None = None  # "survived" / "fell" (bisection), "high" / "low" (quantile)

    def as_dict(self) -> dict[str, Any]:
        falls = sum(1 for ok in self.outcome.values() if not ok)
        return {
            "impulse": self.impulse,
            "runs": len(self.outcome),
            "falls": falls,
            "decision": self.decision,
            "fell_at": sorted(i for i, ok in self.outcome.items() if not ok),
        }


class ImpulseBisection(Task):
    """Largest impulse that *every* run of a set survives (push-grid: every push time); any
    other bisected value with ``accept`` (speed: the largest speed tracked within 10 %).

    Bisection on the grid ``resolution · n`` between ``lo`` (assumed survived; 0 = no push)
    and ``hi`` (assumed to fall; tried at the end if everything below survived, then the
    answer is reported as "at least hi"). One fall decides a probe: the rest of its runs are
    no longer wanted. ``make(impulse, i)`` builds run ``i`` of a probe."""

    def __init__(
        self,
        name: str,
        make: Callable[[float, int], RunSpec],
        n_points: int,
        hi: float,
        resolution: float = 0.1,
        lo: float = 0.0,
        accept: Callable[[dict[str, Any]], bool] = survived,
    ) -> None:
        if not (resolution > 0 and hi > lo >= 0 and n_points >= 1):
            raise ValueError(f"bad bisection bounds lo={lo} hi={hi} res={resolution}")
        self.name = name
        self.make = make
        self.accept = accept  # what passes a run (default: survived; speed: also tracked)
        self.n = int(n_points)
        self.res = float(resolution)
        self.lo = _r(lo)
        self.hi = _r(hi)
        self.hi_verified = False
        self.at_least = False
        self.probes: list[Probe] = []
        self.current: Probe | None = None
        self._advance()

    def _candidate(self) -> float | None:
        steps = round((self.hi - self.lo) / self.res)
        if steps > 1:
            return _r(self.lo + (steps // 2) * self.res)
        if not self.hi_verified and not self.at_least and self.lo < self.hi:
            return self.hi  # everything below survived: does the upper bound itself?
        return None

    def _advance(self) -> None:
        c = self._candidate()
        self.current = None if c is None else Probe(c)
        if self.current is not None:
            self.probes.append(self.current)

    def wanted(self) -> list[RunSpec]:
        p = self.current
        if p is None:
            return []
        return [self.make(p.impulse, i) for i in range(self.n) if i not in p.outcome]

    def feed(self, spec: RunSpec, record: dict[str, Any]) -> None:
        p = self.current
        if p is None:
            return
        for i in range(self.n):
            if i not in p.outcome and self.make(p.impulse, i) == spec:
                p.outcome[i] = self.accept(record)
                p.records[i] = record
        if any(not ok for ok in p.outcome.values()):
            p.decision = "fell"
            self.hi_verified = True  # the upper bound is now a tried impulse that fell
            self.hi = p.impulse
            self._advance()
        elif len(p.outcome) == self.n:
            p.decision = "survived"
            if p.impulse == self.hi:
                self.at_least = True
            self.lo = p.impulse
            self._advance()

    @property
    def done(self) -> bool:
        return self.current is None

    def remaining_estimate(self) -> int:
        if self.done:
            return 0
        steps = max(1, math.ceil(math.log2(max((self.hi - self.lo) / self.res, 1.0))))
        return len(self.wanted()) + (steps - 1) * self.n + (0 if self.hi_verified else self.n)

    @property
    def value(self) -> float:
        """The largest impulse every run survived (``lo``)."""
        return self.lo

    def summary(self) -> dict[str, Any]:
        return {
            "max_impulse": self.lo,
            "first_fall_impulse": None if self.at_least else self.hi,
            "at_least": self.at_least,
            "resolution": self.res,
            "probes": [p.as_dict() for p in self.probes],
        }


class FallQuantileSearch(Task):
    """The smallest impulse at which at least ``target`` of ``n`` runs fall (pendulum: a third),
    then both arms at that impulse.

    Bisection between ``lo`` (fewer than ``target`` falls) and ``hi`` (at least ``target``) to
    ``resolution``; the first probe is ``start`` (the dissertation's 1.13 N·s), the upper
    bound is searched by doubling up to ``max_impulse``. A probe is decided as soon as its
    count can no longer change the answer (``target`` falls, or more than ``n - target``
    survivors); the final impulse is run in full for both arms. ``make(arm, impulse, i)``
    builds run ``i``; ``search_arm`` is the arm without modification.
    """

    def __init__(
        self,
        name: str,
        make: Callable[[str, float, int], RunSpec],
        arms: Sequence[str],
        search_arm: str,
        n: int,
        target: int,
        start: float = 1.13,
        resolution: float = 0.05,
        max_impulse: float = 4.0,
        fixed: float | None = None,
    ) -> None:
        if not (1 <= target <= n) or search_arm not in arms:
            raise ValueError(f"bad quantile search: target {target} of {n}, arms {arms}")
        self.name = name
        self.make = make
        self.arms = list(arms)
        self.search_arm = search_arm
        self.n = int(n)
        self.target = int(target)
        self.res = float(resolution)
        self.max_impulse = float(max_impulse)
        self.lo: float | None = 0.0
        self.hi: float | None = None
        self.probes: list[Probe] = []
        self.final: float | None = _r(fixed) if fixed is not None else None
        self.final_results: dict[str, dict[int, dict[str, Any]]] = {a: {} for a in self.arms}
        self.found = fixed is not None
        self.current: Probe | None = None if fixed is not None else Probe(_r(start))
        if self.current is not None:
            self.probes.append(self.current)

    # -- search phase ----------------------------------------------------------------------
    def _next(self) -> None:
        if self.hi is None:
            assert self.lo is not None
            nxt = _r(min(max(2 * self.lo, self.lo + self.res), self.max_impulse))
            if nxt <= self.lo:  # max_impulse reached without a third falling
                self.current = None
                self.final = None
                return
        elif self.hi - (self.lo or 0.0) <= self.res + 1e-9:
            self.current = None
            self.final = self.hi
            self.found = True
            for q in self.probes:  # its runs so far are the search arm's final runs
                if q.impulse == self.final:
                    self.final_results[self.search_arm].update(q.records)
            return
        else:
            nxt = _r(round(((self.lo or 0.0) + self.hi) / 2 / 0.01) * 0.01)
        self.current = Probe(nxt)
        self.probes.append(self.current)

    def wanted(self) -> list[RunSpec]:
        if self.current is not None:
            p = self.current
            return [
                self.make(self.search_arm, p.impulse, i)
                for i in range(self.n)
                if i not in p.outcome
            ]
        if self.final is None:
            return []
        return [
            self.make(a, self.final, i)
            for a in self.arms
            for i in range(self.n)
            if i not in self.final_results[a]
        ]

    def feed(self, spec: RunSpec, record: dict[str, Any]) -> None:
        p = self.current
        if p is not None:
            for i in range(self.n):
                if i not in p.outcome and self.make(self.search_arm, p.impulse, i) == spec:
                    p.outcome[i] = survived(record)
                    p.records[i] = record
            falls = sum(1 for ok in p.outcome.values() if not ok)
            ok = len(p.outcome) - falls
            if falls >= self.target:
                p.decision = "high"
                self.hi = p.impulse
                self._next()
            elif ok > self.n - self.target:
                p.decision = "low"
                self.lo = p.impulse
                self._next()
            return
        if self.final is None:
            return
        for a in self.arms:
            for i in range(self.n):
                if i not in self.final_results[a] and self.make(a, self.final, i) == spec:
                    self.final_results[a][i] = record

    @property
    def done(self) -> bool:
        return self.current is None and not self.wanted()

    def remaining_estimate(self) -> int:
        if self.current is not None:
            return len(self.wanted()) + 4 * self.n + len(self.arms) * self.n
        return len(self.wanted())

    def summary(self) -> dict[str, Any]:
        return {
            "impulse": self.final,
            "found": self.found,
            "target_falls": self.target,
            "runs": self.n,
            "resolution": self.res,
            "below": self.lo,
            "probes": [p.as_dict() for p in self.probes],
        }
