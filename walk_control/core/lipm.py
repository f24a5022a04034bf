"""3D linear inverted pendulum (3D-LIPM) in the cart-table form used by preview control.

Eq. 2.1: ``p = c - (c_z / g) c̈`` with fixed CoM height ``c_z``; the x and y axes are decoupled
and identical in form, so one 3×3 model serves both (state arrays are 3×2, columns x, y).
Eq. 3.32–3.34: state ``x = (c, ċ, p)``, input ``u = ṗ``::

    x_{k+1} = A x_k + B u_k,   y_k = C x_k = p_k
    A = [[1, dt, 0], [g/c_z dt, 1, -g/c_z dt], [0, 0, 1]],  B = [0, 0, dt]ᵀ,  C = (0, 0, 1)
"""

from __future__ import annotations

import numpy as np

from walk_control.core.params import require_positive

__all__ = ["C_MEASURED", "lipm_matrices", "zmp_from_com"]

#: Eq. 4.3: the measurable components of the state, CoM position and ZMP.
C_MEASURED = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
C_MEASURED.setflags(write=False)


def lipm_matrices(
    dt: float, com_height: float, gravity: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(A (3,3), B (3,1), C (1,3))`` of eq. 3.32–3.34 (Euler discretisation, as printed)."""
    require_positive("dt", dt)
    require_positive("com_height", com_height)
    require_positive("gravity", gravity)
    w2dt = gravity / com_height * dt
    A = np.array([[1.0, dt, 0.0], [w2dt, 1.0, -w2dt], [0.0, 0.0, 1.0]])
    B = np.array([[0.0], [0.0], [dt]])
    C = np.array([[0.0, 0.0, 1.0]])
    return A, B, C


def zmp_from_com(com: np.ndarray, com_acc: np.ndarray, com_height: float, gravity: float):
    """Eq. 2.1: ZMP of the 3D-LIPM, ``p = c - (c_z / g) c̈`` (any broadcastable shapes)."""
    return np.asarray(com) - (com_height / gravity) * np.asarray(com_acc)
