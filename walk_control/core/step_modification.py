"""Step modification gains (Sec. 4.3, Satz 4.3.1, eq. 4.7–4.31).

For an impulse observer error ``e_T`` (``e_t = 0`` for ``t ≠ T``), shifting the future
reference ZMP by the constant ``m = G_e,t0 e_T`` from sample ``T + t0`` on (4.8–4.10) makes the
ZMP of ``x̂_{T+2}`` equal the undisturbed one (4.7)::

    G_e,t0 = (C B Σ_{j=t0-1..N} G_d,j)⁻¹ C (A - B G_I C - B G_x),   t0 ∈ {2..N+1}   (4.30)

The lower summation bound ``t0 - 1``: at cycle ``T + 1`` the preview term reads
``p̂ref_{T+1+j}``, which is modified iff ``T + 1 + j ≥ T + t0``. The table is computed in
:func:`walk_control.core.preview_control.design` (``design.G_e[t0-2]``); the modification is
applied right after ``x̂_{T+1}`` is computed and before ``û_{T+1}``, i.e. between the
controller's step at ``T`` and its step at ``T + 1`` (:meth:`ZmpIpController.modify_reference`,
or pass :func:`reference_offset` as ``ref_offset``). Choosing the step (Fig. 5.5) is the swing-leg
controller's job, not this module's.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from walk_control.core.preview_control import PreviewDesign

__all__ = ["gain", "modification", "reference_offset"]


def _check_t0(design: PreviewDesign, t0: int) -> int:
    if isinstance(t0, bool) or not isinstance(t0, int | np.integer):
        raise ValueError(f"t0 must be an integer in 2..{design.N + 1}, got {t0!r}")
    if not (2 <= t0 <= design.N + 1):
        raise ValueError(f"t0 must be in 2..{design.N + 1}, got {t0}")
    return int(t0)


def gain(design: PreviewDesign, t0: int) -> np.ndarray:
    """``G_e,t0`` (3,) from the precomputed table (4.30)."""
    return design.G_e[_check_t0(design, t0) - 2]


def modification(design: PreviewDesign, e_T: Any, t0: int) -> np.ndarray:
    """``m = G_e,t0 e_T`` (4.31) per axis: ``e_T`` (3,2) → ``m`` (2,) [m].

    ``e_T`` is the observer error of sample ``T`` (:meth:`Observer.error`); ``m`` is to be
    added to the reference ZMP of every sample ``≥ T + t0``.
    """
    g = gain(design, t0)
    e = e_T if type(e_T) is np.ndarray else np.asarray(e_T, dtype=float)
    if e.shape != (3, 2):
        raise ValueError(f"e_T must have shape (3, 2), got {e.shape}")
    with np.errstate(invalid="ignore", over="ignore"):
        m = g @ e
    if not math.isfinite(float(m[0]) + float(m[1])):
        raise ValueError(f"e_T must be finite, got {e.tolist()}")
    return m


def reference_offset(design: PreviewDesign, m: Any, t0: int) -> np.ndarray:
    """Offset (N+1,2) for the window of cycle ``T + 1``: rows ``≥ t0 - 1`` are ``m``.

    Row ``j`` of that window is sample ``T + 1 + j``; sample ``T + t0`` is row ``t0 - 1``
    (4.9–4.10). For later cycles ``T + 1 + i`` shift by ``i`` rows and keep ``m`` at the end
    (the controller's own buffer, :meth:`ZmpIpController.modify_reference`, does that).
    """
    t0 = _check_t0(design, t0)
    mm = np.asarray(m, dtype=float)
    if mm.shape != (2,) or not np.all(np.isfinite(mm)):
        raise ValueError(f"m must be a finite (2,) array, got {m!r}")
    out = np.zeros((design.N + 1, 2))
    out[t0 - 1 :] = mm
    return out
