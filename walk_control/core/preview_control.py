"""Preview control with integral action, the "ZMP/IP controller" (Sec. 3.2, eq. 3.32–3.45).

Design (once, before walking) and runtime (each 10 ms cycle) are separate:

- :func:`design` turns :class:`ControllerParams` into a frozen :class:`PreviewDesign` holding the
  integral gain ``G_I`` (3.39), state gain ``G_x`` (3.40), preview gains ``G_d,j`` (3.41), the
  observer gain ``L`` (4.5) and the step-modification table ``G_e,t0`` (4.30).
- :class:`ZmpIpController` runs control law 3.38 / 4.6 for both axes at once and integrates its
  own model one step ahead (Ch. 3 intro, 5.3): ``step`` returns ``x̂_{k+1}``, whose CoM is what
  the robot gets. The observer error ``e_k`` (4.5) is added to the state by the controller.

Index conventions (used everywhere in this module):

- ``p_ref_window`` has shape ``(N+1, 2)``: row ``j`` is the reference ZMP of sample ``k + j``,
  so row 0 is the *current* sample ``k`` (it enters the integral term) and rows ``1..N`` are the
  preview ``p_ref_{k+1} .. p_ref_{k+N}``. Columns are x, y.
- ``G_d[j-1]`` is ``G_d,j`` (``G_d[0] = G_d,1 = -G_I``).
- ``G_e[t0-2]`` is ``G_e,t0`` for ``t0 = 2 .. N+1``.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import scipy.linalg

from walk_control.core.lipm import C_MEASURED, lipm_matrices
from walk_control.core.params import (
    ParameterError,
    config_path,
    from_mapping,
    load_section,
    require_int_at_least,
    require_nonnegative,
    require_positive,
)

__all__ = [
    "CONTROLLER_NODE",
    "ControllerParams",
    "PreviewDesign",
    "ZmpIpController",
    "design",
    "load_controller_params",
    "preview_windows",
    "track",
]

#: Node name whose section of ``config/controller.yaml`` holds the controller-only weights.
CONTROLLER_NODE = "zmp_controller"


def _check_weight_matrix(name: str, values: tuple[float, ...], n: int, definite: bool) -> None:
    """``values``: ``n`` diagonal entries or ``n*n`` row-major entries of a symmetric matrix."""
    if len(values) not in (n, n * n):
        raise ParameterError(
            f"{name} must have {n} (diagonal) or {n * n} (row-major {n}x{n}) entries, "
            f"got {len(values)}"
        )
    for v in values:
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            raise ParameterError(f"{name} entries must be finite numbers, got {values!r}")
    M = _as_matrix(values, n)
    if not np.allclose(M, M.T, rtol=0.0, atol=1e-12 * max(1.0, float(np.abs(M).max()))):
        raise ParameterError(f"{name} must be symmetric, got {values!r}")
    eig = np.linalg.eigvalsh(M)
    if definite and not (eig.min() > 0):
        raise ParameterError(f"{name} must be positive definite, got eigenvalues {eig}")
    if not definite and not (eig.min() >= -1e-12 * max(1.0, float(np.abs(eig).max()))):
        raise ParameterError(f"{name} must be positive semi-definite, got eigenvalues {eig}")


def _as_matrix(values: tuple[float, ...], n: int) -> np.ndarray:
    arr = np.asarray(values, dtype=float)
    return np.diag(arr) if arr.size == n else arr.reshape(n, n)


@dataclass(frozen=True)
class ControllerParams:
    """Parameters of the ZMP/IP controller and its observer (defaults: the reference design).

    ``dt``, ``com_height``, ``gravity`` and ``preview_samples`` are shared with other nodes
    (``/**`` section of ``config/controller.yaml``); the weights are the controller's own.
    """

    dt: float = 0.01  # [s] control period
    com_height: float = 0.26  # [m] c_z of the 3D-LIPM (eq. 2.1)
    gravity: float = 9.8  # [m/s²]
    preview_samples: int = 100  # N, preview horizon in samples
    q_e: float = 10.0  # Q_e, weight of the ZMP error (eq. 3.37)
    q_x: float = 1e-10  # Q_x on the ZMP increment: blkdiag(Q_e, Cᵀ Q_x C) (eq. 3.43)
    r: float = 1e-10  # R, weight of the input increment (eq. 3.37)
    # Extension: full 3×3 Q_x (row-major, 9 entries) replacing Cᵀ q_x C; empty = unused.
    q_x_full: tuple[float, ...] = ()
    # Observer LQ weights (4.2): Q_L (3 diagonal or 9 row-major), R_L (2 diagonal or 4).
    observer_q: tuple[float, ...] = (1.0, 1.0, 1.0)
    observer_r: tuple[float, ...] = (1.0, 1.0)

    def __post_init__(self) -> None:
        require_positive("dt", self.dt)
        require_positive("com_height", self.com_height)
        require_positive("gravity", self.gravity)
        require_int_at_least("preview_samples", self.preview_samples, 1)
        require_positive("q_e", self.q_e)
        require_nonnegative("q_x", self.q_x)
        require_positive("r", self.r)
        for name in ("q_x_full", "observer_q", "observer_r"):
            if not isinstance(getattr(self, name), tuple):
                raise ParameterError(f"{name} must be a tuple of numbers")
        if self.q_x_full:
            if len(self.q_x_full) != 9:
                raise ParameterError(
                    f"q_x_full must be empty or have 9 entries (row-major 3x3), "
                    f"got {len(self.q_x_full)}"
                )
            _check_weight_matrix("q_x_full", self.q_x_full, 3, definite=False)
        _check_weight_matrix("observer_q", self.observer_q, 3, definite=False)
        _check_weight_matrix("observer_r", self.observer_r, 2, definite=True)

    def replace(self, **changes: Any) -> ControllerParams:
        """A copy with ``changes`` applied (validated again)."""
        return dataclasses.replace(self, **changes)


def load_controller_params(
    path: str | Path | None = None, overrides: Mapping[str, Any] | None = None
) -> ControllerParams:
    """Load :class:`ControllerParams` for node ``zmp_controller`` from a ROS parameter file.

    ``path`` defaults to the shipped ``config/controller.yaml``; ``overrides`` (field names)
    win over the file. Unknown keys in the file are tolerated (the shared ``/**`` section holds
    values for other nodes too); unknown override names raise.
    """
    path = config_path("controller.yaml") if path is None else Path(path)
    values = load_section(path, CONTROLLER_NODE)
    fields = {f.name for f in dataclasses.fields(ControllerParams)}
    merged = {k: v for k, v in values.items() if k in fields}
    if overrides:
        unknown = sorted(set(overrides) - fields)
        if unknown:
            raise ParameterError(f"unknown controller parameter(s) {unknown}; known: {fields}")
        merged.update(overrides)
    try:
        return from_mapping(ControllerParams, merged, source=str(path))
    except ParameterError as exc:
        msg = str(exc)
        raise ParameterError(msg if msg.startswith(str(path)) else f"{path}: {msg}") from exc


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=float)  # own copy
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class PreviewDesign:
    """All gains of the ZMP/IP controller, observer and step modification (read-only arrays).

    Shapes: ``A (3,3)``, ``B (3,1)``, ``C (1,3)``, ``G_x (3,)``, ``G_d (N,)`` with
    ``G_d[j-1] = G_d,j``, ``L (3,2)`` (rows = state, columns = measured CoM, ZMP),
    ``G_e (N,3)`` with ``G_e[t0-2] = G_e,t0`` for ``t0 = 2..N+1``.
    """

    params: ControllerParams
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    G_I: float
    G_x: np.ndarray
    G_d: np.ndarray
    L: np.ndarray
    G_e: np.ndarray
    P: np.ndarray  # Riccati solution of the augmented system (3.45)
    A_c: np.ndarray  # closed loop Ã_c = Ã - B̃ K of the augmented system
    spectral_radius: float  # of Ã_c, < 1 for a stable design
    observer_spectral_radius: float  # of A - L C_m

    @property
    def N(self) -> int:
        """Preview horizon in samples."""
        return int(self.G_d.shape[0])

    @property
    def preview_sum(self) -> float:
        """``Σ_{j=1..N} G_d,j``."""
        return float(self.G_d.sum())

    def modification(self, e_T: Any, t0: int) -> np.ndarray:
        """``m = G_e,t0 e_T`` (4.31); see :func:`.step_modification.modification`."""
        from walk_control.core.step_modification import modification

        return modification(self, e_T, t0)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready gains (the format of ``nao-walk gains``)."""
        t0 = np.arange(2, self.N + 2, dtype=float)[:, None]
        return {
            "G_I": self.G_I,
            "G_x": self.G_x.tolist(),
            "G_d": self.G_d.tolist(),
            "L": self.L.tolist(),
            "G_e": np.hstack([t0, self.G_e]).tolist(),
        }


def design(params: ControllerParams | None = None) -> PreviewDesign:
    """Compute every gain once, before walking (eq. 3.39–3.45, 4.5, 4.30).

    Augmented system (3.42–3.44): ``B̃ = [CB; B]``, ``F = [CA; A]``, ``Ĩ = (1,0,0,0)ᵀ``,
    ``Ã = [Ĩ, F]``, weight ``Q̃ = blkdiag(Q_e, Cᵀ Q_x C)``; ``P`` from the discrete algebraic
    Riccati equation (3.45). With ``W = (R + B̃ᵀ P B̃)⁻¹``::

        G_I = W B̃ᵀ P Ĩ                               (3.39)
        G_x = W B̃ᵀ P F                               (3.40)
        G_d,j = -W B̃ᵀ (Ã_cᵀ)^(j-1) P Ĩ,  j = 1..N     (3.41, Katayama's j-1: G_d,1 = -G_I)

    Observer: ``L = dlqr(Aᵀ, C_mᵀ, Q_L, R_L)ᵀ`` (Sec. 4.2). Raises :class:`ParameterError` if
    the Riccati equation has no stabilising solution or anything comes out non-finite.
    """
    p = ControllerParams() if params is None else params
    A, B, C = lipm_matrices(p.dt, p.com_height, p.gravity)
    N = p.preview_samples
    Bt = np.vstack([C @ B, B])  # (4,1)
    F = np.vstack([C @ A, A])  # (4,3)
    It = np.array([[1.0], [0.0], [0.0], [0.0]])
    At = np.hstack([It, F])  # (4,4)
    Qx = _as_matrix(p.q_x_full, 3) if p.q_x_full else C.T @ C * p.q_x
    Qt = scipy.linalg.block_diag(np.array([[p.q_e]]), Qx)
    R = np.array([[p.r]])
    try:
        P = scipy.linalg.solve_discrete_are(At, Bt, Qt, R)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise ParameterError(
            f"controller weights admit no stabilising Riccati solution: {exc}"
        ) from exc
    W = 1.0 / float(R[0, 0] + (Bt.T @ P @ Bt)[0, 0])
    G_I = W * float((Bt.T @ P @ It)[0, 0])
    G_x = W * (Bt.T @ P @ F)[0]
    K = W * (Bt.T @ P @ At)  # (1,4) = [G_I, G_x]
    A_c = At - Bt @ K
    G_d = np.empty(N)
    X = P @ It  # (Ã_cᵀ)^(j-1) P Ĩ, starting at j = 1
    for j in range(N):
        G_d[j] = -W * float((Bt.T @ X)[0, 0])
        X = A_c.T @ X
    rho = float(np.max(np.abs(np.linalg.eigvals(A_c))))

    # Observer (4.5): LQ design on the dual system.
    QL = _as_matrix(p.observer_q, 3)
    RL = _as_matrix(p.observer_r, 2)
    Cm = np.asarray(C_MEASURED)
    try:
        PL = scipy.linalg.solve_discrete_are(A.T, Cm.T, QL, RL)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise ParameterError(
            f"observer weights admit no stabilising Riccati solution: {exc}"
        ) from exc
    KL = np.linalg.solve(RL + Cm @ PL @ Cm.T, Cm @ PL @ A.T)  # (2,3) = dlqr(Aᵀ, C_mᵀ, ...)
    L = KL.T
    rho_obs = float(np.max(np.abs(np.linalg.eigvals(A - L @ Cm))))

    # Step-modification table (4.30): G_e,t0 = (CB Σ_{j=t0-1..N} G_d,j)⁻¹ C (A - B G_I C - B G_x)
    suffix = np.cumsum(G_d[::-1])[::-1]  # suffix[i] = Σ_{j=i+1..N} G_d,j
    row = (C @ (A - B * G_I @ C - B @ G_x[None, :]))[0]  # (3,)
    CB = float((C @ B)[0, 0])
    with np.errstate(divide="ignore", invalid="ignore"):
        G_e = row[None, :] / (CB * suffix[:, None])  # row t0-2 uses suffix[t0-2]

    for name, value in (("G_I", G_I), ("G_x", G_x), ("G_d", G_d), ("L", L), ("G_e", G_e)):
        if not np.all(np.isfinite(value)):
            raise ParameterError(f"design produced non-finite {name} from {p}")
    if not (rho < 1.0) or not (rho_obs < 1.0):
        raise ParameterError(
            f"design is not stable: spectral radius controller {rho}, observer {rho_obs}"
        )
    return PreviewDesign(
        params=p,
        A=_readonly(A),
        B=_readonly(B),
        C=_readonly(C),
        G_I=G_I,
        G_x=_readonly(G_x),
        G_d=_readonly(G_d),
        L=_readonly(L),
        G_e=_readonly(G_e),
        P=_readonly(P),
        A_c=_readonly(A_c),
        spectral_radius=rho,
        observer_spectral_radius=rho_obs,
    )


def _vec2(name: str, value: Any) -> tuple[float, float]:
    arr = np.asarray(value, dtype=float)
    if arr.shape != (2,):
        raise ValueError(f"{name} must have shape (2,) (x, y), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {arr}")
    return float(arr[0]), float(arr[1])


class ZmpIpController:
    """Runtime ZMP/IP controller for both axes (eq. 3.38 / 4.6), model integrated one step ahead.

    Each cycle ``k``::

        s_k     = s_{k-1} + (C x̂_k - p̂ref_k)                         (integral, i ≤ k)
        û_k     = -G_I s_k - G_x x̂_k - Σ_{j=1..N} G_d,j p̂ref_{k+j}   (4.6)
        x̂_{k+1} = A x̂_k + B û_k + e_k                                (4.5)

    ``p̂ref = p_ref + offset`` (4.8): the offset is the sum of ``ref_offset`` passed to
    :meth:`step` and the modifications registered with :meth:`modify_reference` (piecewise
    constant from their start sample on, 4.9–4.10). The latter enter the preview sum in
    closed form through the suffix sums ``Σ_{j≥a} G_d,j``, so the hot path is scalar
    arithmetic plus one dot product, whatever the number of modifications.
    """

    def __init__(self, design: PreviewDesign) -> None:
        self._design = design
        self._N = design.N
        self._shape = (self._N + 1, 2)
        (
            self._a00,
            self._a01,
            self._a02,
            self._a10,
            self._a11,
            self._a12,
            self._a20,
            self._a21,
            self._a22,
        ) = (float(v) for v in design.A.ravel())
        self._b0, self._b1, self._b2 = (float(v) for v in design.B.ravel())
        self._gi = float(design.G_I)
        self._gx0, self._gx1, self._gx2 = (float(v) for v in design.G_x)
        self._gd = np.ascontiguousarray(design.G_d)
        suffix = np.cumsum(design.G_d[::-1])[::-1]
        # _suf[a] = Σ_{j=a..N} G_d,j for a = 1..N, 0 for a = N+1 (index 0 unused = total)
        self._suf = [float(suffix[0]), *(float(v) for v in suffix), 0.0]
        self._gd_sum = float(suffix[0])
        self._w = np.empty(self._shape)  # window plus ref_offset, reused
        self.reset((0.0, 0.0))

    @property
    def design(self) -> PreviewDesign:
        return self._design

    def reset(
        self,
        com_xy: Any,
        zmp_xy: Any | None = None,
        com_vel_xy: Any | None = None,
    ) -> None:
        """Start at rest: CoM ``com_xy``, ZMP ``zmp_xy`` (default: under the CoM), velocity 0.

        The integral is initialised so that ``û = 0`` when the whole preview window equals
        ``zmp_xy`` (as if the robot had been standing there forever); with ``zmp_xy`` at the
        origin and a zero state this is the textbook zero initial condition. Clears all
        reference modifications; the next step is sample ``k = 0``.
        """
        cx, cy = _vec2("com_xy", com_xy)
        px, py = (cx, cy) if zmp_xy is None else _vec2("zmp_xy", zmp_xy)
        vx, vy = (0.0, 0.0) if com_vel_xy is None else _vec2("com_vel_xy", com_vel_xy)
        self._s = [cx, cy, vx, vy, px, py]  # row-major (3,2)
        self._int = [
            -(self._gx0 * cx + self._gx1 * vx + self._gx2 * px + self._gd_sum * px) / self._gi,
            -(self._gx0 * cy + self._gx1 * vy + self._gx2 * py + self._gd_sum * py) / self._gi,
        ]
        self._u = [0.0, 0.0]
        self._k = 0
        self.clear_reference_offset()

    def take_over(self, state: Any, integral: Any, k: int) -> None:
        """Continue another instance's walk: ``x̂_k`` (3,2) and the integral ``s_{k-1}`` (2,)
        as it published them after its step ``k-1`` (a restarted node joining a running
        walk, docs/operations.md); the next :meth:`step` computes ``û_k`` exactly as the
        other instance would have. Reference modifications (:meth:`modify_reference`) are
        not carried over (the graph moves the plan instead). ``ValueError`` if not finite."""
        s = np.asarray(state, dtype=float)
        i = np.asarray(integral, dtype=float)
        if (
            s.shape != (3, 2)
            or i.shape != (2,)
            or not (np.isfinite(s).all() and np.isfinite(i).all())
        ):
            raise ValueError("take_over needs a finite state (3, 2) and integral (2,)")
        self._s = [float(v) for v in s.ravel()]
        self._int = [float(i[0]), float(i[1])]
        self._u = [0.0, 0.0]
        self._k = int(k)
        self.clear_reference_offset()

    # --- state -----------------------------------------------------------------------------
    @property
    def state(self) -> np.ndarray:
        """``x̂_k`` (3,2): rows c, ċ, p; columns x, y (a fresh copy)."""
        return np.array(self._s).reshape(3, 2)

    @property
    def com(self) -> np.ndarray:
        return np.array(self._s[0:2])

    @property
    def com_vel(self) -> np.ndarray:
        return np.array(self._s[2:4])

    @property
    def zmp(self) -> np.ndarray:
        return np.array(self._s[4:6])

    @property
    def integral(self) -> np.ndarray:
        """``Σ_{i<k} (C x̂_i - p̂ref_i)`` per axis (the integral before the next step)."""
        return np.array(self._int)

    @property
    def last_input(self) -> np.ndarray:
        """``û_{k-1}`` of the last step [m/s], per axis."""
        return np.array(self._u)

    @property
    def sample(self) -> int:
        """Index ``k`` of the state held = the sample the next :meth:`step` computes ``û`` for."""
        return self._k

    @property
    def reference_offset(self) -> np.ndarray:
        """Offsets (N+1,2) from :meth:`modify_reference` for the window of the next step."""
        out = np.empty(self._shape)
        out[:] = self._settled
        k = self._k
        for start, mx, my in self._pending:
            out[max(start - k, 0) :] += (mx, my)
        return out

    # --- reference modification (4.8–4.10) -------------------------------------------------
    def modify_reference(self, m: Any, t0: int) -> None:
        """Add ``m`` (2,) to ``p̂ref`` from sample ``T + t0`` on, ``t0 ∈ {2..N+1}`` (4.8–4.10).

        ``T`` is the sample of the last :meth:`step` (the one whose observer error ``e_T`` was
        added, so the controller now holds ``x̂_{T+1}``). Call it after that step and before
        the next, as Sec. 4.3 prescribes ("after x̂_{T+1}, before û_{T+1}"). In the next
        window, sample ``T + t0`` is row ``t0 - 1``. Accumulates with earlier modifications.
        """
        if isinstance(t0, bool) or not isinstance(t0, int | np.integer):
            raise ValueError(f"t0 must be an integer in 2..{self._N + 1}, got {t0!r}")
        if not (2 <= t0 <= self._N + 1):
            raise ValueError(f"t0 must be in 2..{self._N + 1}, got {t0}")
        if type(m) is np.ndarray and m.shape == (2,):
            mx, my = m.tolist()
        else:
            mx, my = _vec2("m", m)
        if not math.isfinite(mx + my):
            raise ValueError(f"m must be finite, got {(mx, my)}")
        self._pending.append((self._k - 1 + int(t0), mx, my))

    def clear_reference_offset(self) -> None:
        """Forget all modifications (e.g. when the walk re-plans its footsteps with them)."""
        self._settled = [0.0, 0.0]  # offset of every sample ≤ k
        self._pending: list[tuple[int, float, float]] = []  # (start sample, mx, my)

    # --- the cycle ---------------------------------------------------------------------------
    def step(
        self,
        p_ref_window: np.ndarray,
        observer_error: np.ndarray | None = None,
        ref_offset: np.ndarray | None = None,
    ) -> np.ndarray:
        """One cycle: ``û_k`` from ``x̂_k``, then ``x̂_{k+1} = A x̂_k + B û_k + e_k``; returns it.

        ``p_ref_window`` (N+1,2): row ``j`` = reference ZMP of sample ``k + j`` (row 0 = now).
        ``observer_error`` (3,2): ``e_k`` from :meth:`Observer.error` on ``x̂_k`` (this
        controller's :attr:`state` before the call) and the measurements of sample ``k``.
        ``ref_offset`` (N+1,2): an extra additive offset for this window only (4.8).
        Returns ``x̂_{k+1}`` (3,2). Non-finite or wrongly shaped inputs raise ``ValueError``;
        the controller is then unchanged.
        """
        w = p_ref_window
        if type(w) is not np.ndarray:
            w = np.asarray(w, dtype=float)
        if w.shape != self._shape:
            raise ValueError(f"p_ref_window must have shape {self._shape}, got {w.shape}")
        if ref_offset is not None:
            off = np.asarray(ref_offset, dtype=float)
            if off.shape != self._shape:
                raise ValueError(f"ref_offset must have shape {self._shape}, got {off.shape}")
            w = np.add(w, off, out=self._w)
        prx, pry = (self._gd @ w[1:]).tolist()
        rx, ry = w[0].tolist()
        k = self._k
        ox, oy = self._settled
        pending = self._pending
        if pending:
            suf, N1 = self._suf, self._N + 1
            keep = []
            for start, mx, my in pending:
                if start <= k:  # reaches row 0: constant over the whole window from now on
                    ox += mx
                    oy += my
                else:
                    a = start - k
                    g = suf[a if a < N1 else N1]
                    prx += g * mx
                    pry += g * my
                    keep.append((start, mx, my))
        if ox or oy:
            rx += ox
            ry += oy
            prx += self._gd_sum * ox
            pry += self._gd_sum * oy
        if observer_error is None:
            e0x = e0y = e1x = e1y = e2x = e2y = 0.0
        else:
            e = observer_error
            if type(e) is not np.ndarray:
                e = np.asarray(e, dtype=float)
            if e.shape != (3, 2):
                raise ValueError(f"observer_error must have shape (3, 2), got {e.shape}")
            (e0x, e0y), (e1x, e1y), (e2x, e2y) = e.tolist()
        cx, cy, vx, vy, px, py = self._s
        ix = self._int[0] + px - rx
        iy = self._int[1] + py - ry
        gi, g0, g1, g2 = self._gi, self._gx0, self._gx1, self._gx2
        ux = -gi * ix - (g0 * cx + g1 * vx + g2 * px) - prx
        uy = -gi * iy - (g0 * cy + g1 * vy + g2 * py) - pry
        a00, a01, a02 = self._a00, self._a01, self._a02
        a10, a11, a12 = self._a10, self._a11, self._a12
        a20, a21, a22 = self._a20, self._a21, self._a22
        b0, b1, b2 = self._b0, self._b1, self._b2
        s = [
            a00 * cx + a01 * vx + a02 * px + b0 * ux + e0x,
            a00 * cy + a01 * vy + a02 * py + b0 * uy + e0y,
            a10 * cx + a11 * vx + a12 * px + b1 * ux + e1x,
            a10 * cy + a11 * vy + a12 * py + b1 * uy + e1y,
            a20 * cx + a21 * vx + a22 * px + b2 * ux + e2x,
            a20 * cy + a21 * vy + a22 * py + b2 * uy + e2y,
        ]
        if not math.isfinite(s[0] + s[1] + s[2] + s[3] + s[4] + s[5] + ix + iy):
            self._raise_non_finite(p_ref_window, observer_error, ref_offset)
        self._s = s
        self._int = [ix, iy]
        self._u = [ux, uy]
        self._settled = [ox, oy]
        if pending:
            self._pending = keep
        self._k = k + 1
        return np.array(s).reshape(3, 2)

    def _raise_non_finite(self, p_ref_window: Any, observer_error: Any, ref_offset: Any) -> None:
        for name, value in (
            ("p_ref_window", p_ref_window),
            ("observer_error", observer_error),
            ("ref_offset", ref_offset),
        ):
            if value is not None and not np.all(np.isfinite(np.asarray(value, dtype=float))):
                bad = np.argwhere(~np.isfinite(np.asarray(value, dtype=float)))
                raise ValueError(f"{name} contains non-finite values at {bad[:5].tolist()}")
        raise ValueError(
            "controller step would produce a non-finite state (inputs too large?); "
            "controller left unchanged"
        )


def preview_windows(p_ref: np.ndarray, N: int, preview: bool = True) -> np.ndarray:
    """Windows (K, N+1, 2) for an offline reference ``p_ref`` (K,2), padded with its last row.

    ``preview=False`` fills every window with its current sample (a controller that does not
    know the future, Fig. 2.4 "without preview").
    """
    p = np.asarray(p_ref, dtype=float)
    if p.ndim != 2 or p.shape[1] != 2 or p.shape[0] < 1:
        raise ValueError(f"p_ref must have shape (K, 2), got {p.shape}")
    K = p.shape[0]
    if not preview:
        return np.repeat(p[:, None, :], N + 1, axis=1)
    padded = np.vstack([p, np.repeat(p[-1:], N, axis=0)])
    idx = np.arange(K)[:, None] + np.arange(N + 1)[None, :]
    return padded[idx]


def track(
    design: PreviewDesign,
    p_ref: np.ndarray,
    preview: bool = True,
    start_com: Any | None = None,
) -> np.ndarray:
    """Run the controller open loop over ``p_ref`` (K,2); returns states (K+1, 3, 2) x_0..x_K."""
    ctrl = ZmpIpController(design)
    p = np.asarray(p_ref, dtype=float)
    ctrl.reset(p[0] if start_com is None else start_com, p[0])
    out = np.empty((p.shape[0] + 1, 3, 2))
    out[0] = ctrl.state
    for k, w in enumerate(preview_windows(p, design.N, preview)):
        out[k + 1] = ctrl.step(w)
    return out
