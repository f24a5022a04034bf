"""State observer of the ZMP/IP controller (Sec. 4.2, eq. 4.3–4.6).

``x̂_{k+1} = A x̂_k + L (ŷ_k - C_m x̂_k) + B û_k`` with ``C_m = [[1,0,0],[0,0,1]]`` (measured CoM
and ZMP, eq. 4.3–4.4) and ``L = dlqr(Aᵀ, C_mᵀ, Q_L, R_L)ᵀ`` (computed in
:func:`walk_control.core.preview_control.design`). The observer only computes the error
``e_k = L (ŷ_k - C_m x̂_k)``; the controller owns the state and adds ``e_k`` to it (5.3).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from walk_control.core.preview_control import PreviewDesign

__all__ = ["Observer"]


class Observer:
    """Observer error ``e_k`` (3,2) for both axes from the measured CoM and ZMP."""

    def __init__(self, design: PreviewDesign) -> None:
        self._design = design
        L = design.L
        self._l = [float(v) for v in L.ravel()]  # row-major 3×2

    @property
    def L(self) -> np.ndarray:
        """Observer gain (3,2): rows = state (c, ċ, p), columns = measured (CoM, ZMP)."""
        return self._design.L

    def error(self, x_hat: Any, measured_com: Any, measured_zmp: Any) -> np.ndarray:
        """``e_k = L (ŷ_k - C_m x̂_k)`` (4.5), shape (3,2), columns x, y.

        ``x_hat`` (3,2) is the controller's state ``x̂_k`` of the same sample as the
        measurements ``measured_com`` (2,) and ``measured_zmp`` (2,) [m], world frame.
        Raises ``ValueError`` on wrong shapes or non-finite values (never returns NaN).
        """
        x = x_hat if type(x_hat) is np.ndarray else np.asarray(x_hat, dtype=float)
        if x.shape != (3, 2):
            raise ValueError(f"x_hat must have shape (3, 2), got {x.shape}")
        (cx, cy), _, (px, py) = x.tolist()
        mc = measured_com if type(measured_com) is np.ndarray else np.asarray(measured_com, float)
        mz = measured_zmp if type(measured_zmp) is np.ndarray else np.asarray(measured_zmp, float)
        if mc.shape != (2,) or mz.shape != (2,):
            raise ValueError(
                f"measured_com and measured_zmp must have shape (2,), got {mc.shape}, {mz.shape}"
            )
        mcx, mcy = mc.tolist()
        mzx, mzy = mz.tolist()
        dcx, dcy, dpx, dpy = mcx - cx, mcy - cy, mzx - px, mzy - py
        l00, l01, l10, l11, l20, l21 = self._l
        e = [
            l00 * dcx + l01 * dpx,
            l00 * dcy + l01 * dpy,
            l10 * dcx + l11 * dpx,
            l10 * dcy + l11 * dpy,
            l20 * dcx + l21 * dpx,
            l20 * dcy + l21 * dpy,
        ]
        if not math.isfinite(e[0] + e[1] + e[2] + e[3] + e[4] + e[5]):
            names = [
                n
                for n, v in (("x_hat", x), ("measured_com", mc), ("measured_zmp", mz))
                if not np.all(np.isfinite(v))
            ]
            raise ValueError(f"observer inputs not finite: {names or 'overflow'}")
        return np.array(e).reshape(3, 2)
