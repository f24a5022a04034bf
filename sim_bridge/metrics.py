"""Numbers that judge a simulated run (used by the tests and benchmarks)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from sim_bridge.backend import Observation
from walk_control.core.rotations import quaternion_matrix, roll_pitch, tilt_angle


def standing_metrics(obs: Sequence[Observation], mass: float, gravity: float) -> dict[str, float]:
    """Worst-case deviations over ``obs`` of a robot standing still.

    - ``force_err``: max |Σ FSR − m g| / (m g);
    - ``cop_err``: max distance [m] between each loaded foot's FSR CoP and the CoP of
      PyBullet's contact points (sole frame);
    - ``acc_err``: max |acc − (0, 0, g)| [m/s²] (norm of the difference);
    - ``tilt``: max tilt of the IMU orientation [rad];
    - ``fallen``: 1.0 if any sample says fallen.
    """
    weight = mass * gravity
    force = np.array([o.fsr.sum() for o in obs])
    cop = [
        np.linalg.norm(o.fsr_cop[k] - o.truth.contact_cop[k])
        for o in obs
        for k in range(2)
        if o.truth.contact_force[k] > 1.0
    ]
    acc = np.array([o.acc for o in obs]) - np.array([0.0, 0.0, gravity])
    tilt = [tilt_angle(quaternion_matrix(o.imu_orientation)) for o in obs]
    return {
        "force_err": float(np.max(np.abs(force - weight)) / weight),
        "cop_err": float(max(cop) if cop else np.inf),
        "acc_err": float(np.max(np.linalg.norm(acc, axis=1))),
        "tilt": float(max(tilt)),
        "fallen": float(any(o.truth.fallen for o in obs)),
    }


def torso_roll_pitch(o: Observation) -> tuple[float, float]:
    """True torso roll and pitch [rad] (ground truth)."""
    return roll_pitch(quaternion_matrix(o.truth.torso_orientation))
