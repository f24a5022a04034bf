"""Solver layer of the linear MPC (Sec. 3.1): one dense QP per cycle in least-distance form.

The MPC's Hessian ``Q`` (eq. 3.19) does not depend on the state, the references or the support
phase, so :mod:`walk_control.core.mpc` factorises it once before walking (``Q = Rᵀ R``) and
hands the solvers the QP in the variables ``y = R u``::

    min_y  ½ |y|² + fᵀ y     s.t.  lb ≤ y ≤ ub   (simple bounds, eq. 3.21)
                                   lo ≤ A y ≤ hi  (general rows, eq. 3.22)

(a least-distance problem, LDP). It is the same QP (``u = R⁻¹ y``), but no solver has to
factorise a dense Hessian each cycle; measured with daqp for N = 100: 9 ms setup with ``Q``,
0.23 ms with ``I``. Every backend gets exactly this problem, so the solver comparison of
``nao-walk bench mpc`` is on the same QPs.

Backends (:func:`make_solver`):

- ``daqp-direct`` — daqp's own API (two-sided rows without stacking, exit flag, iterations,
  ``primal_start`` warm start);
- ``daqp``, ``quadprog``, ``proxqp``, ... — any dense solver installed for ``qpsolvers``
  (two-sided rows are passed as ``G = [A; -A]``); warm start with the previous cycle's
  solution (``initvals``) where the solver uses it (daqp: initial active set; proxqp: primal
  start; quadprog ignores it);
- ``qpoases`` — casadi's qpOASES plugin (the dissertation's solver, 6.2), with casadi's own
  hot start between calls of the same size.

A backend never raises for a bad QP: it returns :class:`QpSolution` with ``status``
``"optimal"``, ``"infeasible"`` or ``"failed"`` and the reason; the MPC turns that into its
fallback (soft constraints, then the shifted previous solution).
"""

from __future__ import annotations

import dataclasses
import math
import time
import warnings
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

__all__ = [
    "DaqpSolver",
    "LdpProblem",
    "QpSolution",
    "QpSolver",
    "QpoasesSolver",
    "QpsolversSolver",
    "available_solvers",
    "make_solver",
]

#: Statuses a backend can report.
OPTIMAL, INFEASIBLE, FAILED = "optimal", "infeasible", "failed"


@dataclass(frozen=True, eq=False)
class LdpProblem:
    """``min ½|y|² + fᵀy`` s.t. ``lb ≤ y ≤ ub``, ``lo ≤ A y ≤ hi`` (bounds may be ±inf)."""

    f: np.ndarray  # (n,)
    A: np.ndarray  # (m, n); may be shared between problems (the MPC caches it): never modify
    lo: np.ndarray  # (m,)
    hi: np.ndarray  # (m,)
    lb: np.ndarray  # (n,)
    ub: np.ndarray  # (n,)

    @property
    def n(self) -> int:
        return int(self.f.shape[0])

    @property
    def m(self) -> int:
        return int(self.A.shape[0])

    def violation(self, y: np.ndarray) -> float:
        """Largest constraint violation of ``y`` (0 if feasible), rows and bounds."""
        r = self.A @ y
        v = max(
            float(np.max(self.lo - r, initial=0.0)),
            float(np.max(r - self.hi, initial=0.0)),
            float(np.max(self.lb - y, initial=0.0)),
            float(np.max(y - self.ub, initial=0.0)),
        )
        return v

    def objective(self, y: np.ndarray) -> float:
        return float(0.5 * y @ y + self.f @ y)


@dataclass(frozen=True)
class QpSolution:
    """A backend's answer; ``y`` is ``None`` unless ``status == "optimal"``."""

    y: np.ndarray | None
    status: str
    solver: str
    solve_time: float  # [s] wall time of the backend call (conversion included)
    iterations: int = -1  # -1: not reported by the backend
    detail: str = ""
    cpu_time: float = float("nan")  # [s] CPU time of this thread in the call
    internal_time: float = float("nan")  # [s] the solver's own time, where it reports one

    @property
    def ok(self) -> bool:
        return self.status == OPTIMAL and self.y is not None


class QpSolver(Protocol):
    """What :class:`walk_control.core.mpc.MpcController` needs from a backend."""

    name: str

    def solve(self, problem: LdpProblem, warm: np.ndarray | None = None) -> QpSolution: ...


def _checked(y: Any, problem: LdpProblem, tol: float) -> tuple[np.ndarray | None, str]:
    """The solution if it is finite and feasible within ``tol``; else ``None`` and why."""
    if y is None:
        return None, "no solution returned"
    y = np.asarray(y, dtype=float).reshape(-1)
    if y.shape != (problem.n,) or not np.all(np.isfinite(y)):
        return None, "non-finite or wrongly sized solution"
    v = problem.violation(y)
    if not (v <= tol):
        return None, f"solution violates constraints by {v:.3g}"
    return y, ""


class _Timed:
    """Adds the CPU time of the calling thread to a backend's answer (``time.thread_time``:
    it excludes the time the machine gave to other processes, unlike ``solve_time``)."""

    def solve(self, problem: LdpProblem, warm: np.ndarray | None = None) -> QpSolution:
        cpu = time.thread_time()
        sol = self._solve(problem, warm)
        return dataclasses.replace(sol, cpu_time=time.thread_time() - cpu)

    def _solve(self, problem: LdpProblem, warm: np.ndarray | None) -> QpSolution:
        raise NotImplementedError


class QpsolversSolver(_Timed):
    """Any dense solver of ``qpsolvers`` (``daqp``, ``quadprog``, ``proxqp``, ...)."""

    def __init__(self, solver: str, feasibility_tol: float = 1e-6, **settings: Any) -> None:
        import qpsolvers

        if solver not in qpsolvers.available_solvers:
            raise ValueError(
                f"qpsolvers backend {solver!r} is not installed; available: "
                f"{sorted(qpsolvers.available_solvers)}"
            )
        self._qpsolvers = qpsolvers
        self.name = solver
        self.feasibility_tol = feasibility_tol
        self.settings = settings
        self._eye: dict[int, np.ndarray] = {}
        self._stacked: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None

    def _identity(self, n: int) -> np.ndarray:
        eye = self._eye.get(n)
        if eye is None:
            eye = self._eye[n] = np.eye(n)
        return eye

    def _solve(self, problem: LdpProblem, warm: np.ndarray | None) -> QpSolution:
        qps = self._qpsolvers
        tic = time.perf_counter()
        up, low = np.isfinite(problem.hi), np.isfinite(problem.lo)
        st = self._stacked  # G of the last matrix: the MPC hands on cached, read-only ones
        if (
            st is not None
            and st[0] is problem.A
            and np.array_equal(st[1], up)
            and np.array_equal(st[2], low)
        ):
            G = st[3]
        else:  # rows with an infinite side (the soft QP's) are passed one-sided
            G = np.concatenate([problem.A[up], -problem.A[low]])
            self._stacked = (problem.A, up, low, G)
        h = np.concatenate([problem.hi[up], -problem.lo[low]])
        qp = qps.Problem(self._identity(problem.n), problem.f, G, h, lb=problem.lb, ub=problem.ub)
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # "warm start ignored" notices of some solvers
                sol = qps.solve_problem(qp, solver=self.name, initvals=warm, **self.settings)
        except Exception as exc:  # a backend's own error must not end the walk
            return QpSolution(
                None, FAILED, self.name, time.perf_counter() - tic, detail=f"{exc!r}"[:200]
            )
        elapsed = time.perf_counter() - tic
        iters = _iterations(sol.extras)
        if not sol.found:
            status = INFEASIBLE if _says_infeasible(sol.extras) else FAILED
            return QpSolution(None, status, self.name, elapsed, iters, _status_text(sol.extras))
        y, why = _checked(sol.x, problem, self.feasibility_tol)
        if y is None:
            return QpSolution(None, FAILED, self.name, elapsed, iters, why)
        return QpSolution(y, OPTIMAL, self.name, elapsed, iters)


def _iterations(extras: dict) -> int:
    """Iteration count where the backend reports one (quadprog: extras, proxqp: info.iter)."""
    v = extras.get("iterations")
    if v is not None:
        return int(np.asarray(v).reshape(-1)[0])
    info = extras.get("info")
    if info is not None and hasattr(info, "iter"):
        return int(info.iter)
    return -1


def _says_infeasible(extras: dict) -> bool:
    """``True`` if the backend said "infeasible" (daqp via qpsolvers says nothing: ``False``;
    the MPC then finds the cause from the slack of its soft QP)."""
    return "infeasib" in _status_text(extras).lower()


def _status_text(extras: dict) -> str:
    for key in ("exitflag", "status", "error"):
        if key in extras:
            return f"{key}={extras[key]!r}"[:200]
    info = extras.get("info")
    if info is not None and hasattr(info, "status"):
        return f"status={info.status!r}"[:200]
    return ""


class DaqpSolver(_Timed):
    """daqp through its own API: two-sided rows as they are, exit flag and iteration count,
    warm start from the previous solution (``primal_start``: initial active set)."""

    name = "daqp-direct"
    _BIG = 1e30  # daqp's "no bound"

    def __init__(self, feasibility_tol: float = 1e-6, **settings: Any) -> None:
        import daqp

        self._daqp = daqp
        self.feasibility_tol = feasibility_tol
        self.settings = settings
        self._eye: dict[int, np.ndarray] = {}
        self._A: tuple[np.ndarray, np.ndarray] | None = None  # (read-only original, copy)

    def _writable(self, A: np.ndarray) -> np.ndarray:
        """daqp's binding needs a writable buffer; the MPC's cached matrices are read-only."""
        if A.flags.writeable:
            return A
        if self._A is None or self._A[0] is not A:
            self._A = (A, np.array(A))
        return self._A[1]

    def _solve(self, problem: LdpProblem, warm: np.ndarray | None) -> QpSolution:
        tic = time.perf_counter()
        n = problem.n
        eye = self._eye.get(n)
        if eye is None:
            eye = self._eye[n] = np.eye(n)
        big = self._BIG
        bu = np.clip(np.concatenate([problem.ub, problem.hi]), -big, big)
        bl = np.clip(np.concatenate([problem.lb, problem.lo]), -big, big)
        sense = np.zeros(bu.shape[0], dtype=np.intc)
        try:
            x, _f, flag, info = self._daqp.solve(
                eye,
                problem.f,
                self._writable(problem.A),
                bu,
                bl,
                sense,
                primal_start=warm,
                **self.settings,
            )
        except Exception as exc:
            return QpSolution(
                None, FAILED, self.name, time.perf_counter() - tic, detail=f"{exc!r}"[:200]
            )
        elapsed = time.perf_counter() - tic
        iters = int(info.get("iterations", -1))
        own = float(info.get("setup_time", 0.0)) + float(info.get("solve_time", 0.0))
        if flag < 1:
            kind = INFEASIBLE if flag == -1 else FAILED
            return QpSolution(
                None, kind, self.name, elapsed, iters, f"exitflag={flag}", internal_time=own
            )
        y, why = _checked(x, problem, self.feasibility_tol)
        if y is None:
            return QpSolution(None, FAILED, self.name, elapsed, iters, why, internal_time=own)
        return QpSolution(y, OPTIMAL, self.name, elapsed, iters, internal_time=own)


class QpoasesSolver(_Timed):
    """qpOASES through casadi's ``conic`` plugin (dense), hot-started between calls."""

    name = "qpoases"

    def __init__(self, feasibility_tol: float = 1e-6, **options: Any) -> None:
        import casadi

        if not casadi.has_conic("qpoases"):
            raise ValueError("casadi has no qpoases plugin")
        self._casadi = casadi
        self.feasibility_tol = feasibility_tol
        self.options = {"printLevel": "none", "error_on_fail": False, **options}
        self._fn: dict[tuple[int, int], Any] = {}
        self._eye: dict[int, Any] = {}

    def _function(self, n: int, m: int) -> Any:
        fn = self._fn.get((n, m))
        if fn is None:
            ca = self._casadi
            qp = {"h": ca.Sparsity.dense(n, n), "a": ca.Sparsity.dense(m, n)}
            fn = self._fn[(n, m)] = ca.conic("mpc_qp", "qpoases", qp, self.options)
            self._eye[n] = ca.DM.eye(n)
        return fn

    def _solve(self, problem: LdpProblem, warm: np.ndarray | None) -> QpSolution:
        tic = time.perf_counter()
        try:
            fn = self._function(problem.n, problem.m)
            args = {
                "h": self._eye[problem.n],
                "g": problem.f,
                "a": problem.A,
                "lba": problem.lo,
                "uba": problem.hi,
                "lbx": problem.lb,
                "ubx": problem.ub,
            }
            if warm is not None:
                args["x0"] = warm
            res = fn(**args)
            stats = fn.stats()
        except Exception as exc:
            return QpSolution(
                None, FAILED, self.name, time.perf_counter() - tic, detail=f"{exc!r}"[:200]
            )
        elapsed = time.perf_counter() - tic
        iters = int(stats.get("iter_count", -1)) if isinstance(stats, dict) else -1
        status = str(stats.get("return_status", "")) if isinstance(stats, dict) else ""
        own = float(stats.get("t_proc_solver", float("nan")))  # qpOASES itself, CPU
        if not stats.get("success", False):
            kind = INFEASIBLE if "infeasib" in status.lower() else FAILED
            return QpSolution(None, kind, self.name, elapsed, iters, status, internal_time=own)
        y, why = _checked(np.asarray(res["x"]).reshape(-1), problem, self.feasibility_tol)
        if y is None:
            return QpSolution(None, FAILED, self.name, elapsed, iters, why, internal_time=own)
        return QpSolution(y, OPTIMAL, self.name, elapsed, iters, internal_time=own)


def available_solvers() -> list[str]:
    """Backend names :func:`make_solver` accepts on this machine."""
    out: list[str] = []
    try:
        import qpsolvers

        out += [s for s in qpsolvers.dense_solvers if s in qpsolvers.available_solvers]
    except ImportError:
        pass
    try:
        import casadi

        if casadi.has_conic("qpoases"):
            out.append("qpoases")
    except ImportError:
        pass
    try:
        import daqp  # noqa: F401

        out.append("daqp-direct")
    except ImportError:
        pass
    return out


def make_solver(name: str, feasibility_tol: float = 1e-6, **settings: Any) -> QpSolver:
    """Backend by name: ``"qpoases"`` (casadi) or a ``qpsolvers`` dense solver."""
    if not isinstance(name, str) or not name:
        raise ValueError(f"solver name must be a non-empty string, got {name!r}")
    if not (feasibility_tol > 0) or not math.isfinite(feasibility_tol):
        raise ValueError(f"feasibility_tol must be finite > 0, got {feasibility_tol!r}")
    if name == "qpoases":
        return QpoasesSolver(feasibility_tol, **settings)
    if name == "daqp-direct":
        return DaqpSolver(feasibility_tol, **settings)
    return QpsolversSolver(name, feasibility_tol, **settings)
