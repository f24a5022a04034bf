"""The world interface (``sim_bridge.backend.World``) both worlds implement, and the sensor
synthesis of ``sim_bridge.sensors`` the PyBullet world observes through."""

from __future__ import annotations

import inspect
import math
import subprocess
import sys

import numpy as np
import pytest

from sim_bridge import sensors
from sim_bridge.backend import World
from sim_bridge.mock_world import MockWorld
from sim_bridge.params import ImuParams
from walk_control.core.robot_model import BODY_JOINTS
from walk_control.core.walking_pose import initial_walking_pose

G = 9.81
QUAD = np.array([[0.07, 0.03], [0.07, -0.02], [-0.03, 0.03], [-0.03, -0.02]])  # FL FR RL RR


def test_both_worlds_implement_the_interface() -> None:
    """NaoWorld and MockWorld are Worlds with every abstract method; World itself is abstract;
    the mock needs no PyBullet."""
    code = (
        "import sys\n"
        "from sim_bridge.mock_world import MockWorld\n"
        "MockWorld().reset()\n"
        "sys.exit(1 if 'pybullet' in sys.modules else 0)\n"
    )
    assert subprocess.run([sys.executable, "-c", code]).returncode == 0
    from sim_bridge.world import NaoWorld

    for cls in (NaoWorld, MockWorld):
        assert issubclass(cls, World)
        assert not inspect.isabstract(cls), cls.__abstractmethods__
    assert World.__abstractmethods__ >= {"reset", "step", "close", "_queue_push", "total_mass"}
    with pytest.raises(TypeError):
        World()  # type: ignore[abstract]


def test_shared_command_path_on_the_mock() -> None:
    """Before reset: clear errors. Reset: the walking pose (with overrides, sanitised). Targets:
    NaN keeps the joint's previous target, out of limits is clamped, unknown names counted."""
    w = MockWorld()
    with pytest.raises(RuntimeError, match="before reset"):
        w.get_observation()
    with pytest.raises(RuntimeError, match="before reset"):
        w.step({})
    o = w.reset(initial_joints={"HeadYaw": 0.3, "LKneePitch": math.nan})
    pose = initial_walking_pose(w.params.com_height)
    expected = [0.3 if j == "HeadYaw" else pose[j] for j in BODY_JOINTS]
    np.testing.assert_array_equal(o.q, expected)
    with pytest.raises(ValueError, match="unknown joints"):
        w.reset(initial_joints={"Tail": 0.0})
    w.reset()
    hi = w.joint_limits["LKneePitch"][1]
    o = w.step({"LKneePitch": hi + 1.0, "HeadYaw": math.nan, "Tail": 1.0})
    q = dict(zip(BODY_JOINTS, o.q, strict=True))
    assert q["LKneePitch"] == hi and q["HeadYaw"] == pose["HeadYaw"]
    c = w.command_filter.counters
    assert (c.clamped, c.non_finite, c.unknown) == (1, 1, 1)
    with pytest.raises(ValueError, match="bad direction"):
        w.apply_push(1.0, (0.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="impulse"):
        w.apply_push(-1.0)


def test_imu_reading_level_and_still() -> None:
    """Level and still: the accelerometer reads +g on z, the gyro its bias, the orientation the
    identity; noise draws come from the given generator (same seed, same reading)."""
    imu = ImuParams()
    q, gyro, acc = sensors.imu_reading(
        np.eye(3), np.zeros(3), np.zeros(3), G, (np.array([0.01, 0, 0]), 0.0), imu, None
    )
    np.testing.assert_array_equal(q, [0, 0, 0, 1])
    np.testing.assert_array_equal(acc, [0, 0, G])
    np.testing.assert_array_equal(gyro, [0.01, 0, 0])
    noisy = ImuParams(gyro_noise=0.1, acc_noise=0.1)

    def reading(seed: int) -> tuple[np.ndarray, ...]:
        still = (np.eye(3), np.zeros(3), np.zeros(3), G, (0.0, 0.0))
        return sensors.imu_reading(*still, noisy, np.random.default_rng(seed))

    r1, r2 = reading(1), reading(1)
    assert all(np.array_equal(a, b) for a, b in zip(r1, r2, strict=True))
    assert not np.array_equal(r1[2], [0, 0, G])


def test_foot_contacts_to_fsrs_keep_force_and_cop() -> None:
    """Contacts → per-foot normal forces (along the sole's z) and points in the sole frame →
    eight FSRs whose sum and CoP (eq. 4.2) equal the contacts' inside the quad."""
    R = np.eye(3)
    soles = [(np.array([0.0, 0.05, 0.0]), R), (np.array([0.0, -0.05, 0.0]), R)]
    up = (0.0, 0.0, 1.0)
    contacts = [
        (10, (0.04, 0.06, 0.0), up, 20.0),
        (10, (0.00, 0.05, 0.0), up, 10.0),
        (11, (0.01, -0.05, 0.0), up, 15.0),
        (11, (0.01, -0.05, 0.0), (0.0, 0.0, -1.0), 5.0),  # pulling: not a contact force
        (3, (0.0, 0.0, 0.2), up, 99.0),  # not a foot
    ]
    forces, points = sensors.foot_contacts(contacts, (10, 11), soles)
    assert forces == [[20.0, 10.0], [15.0]]
    np.testing.assert_allclose(points[0][0], [0.04, 0.01], atol=1e-15)
    fsr, totals, cops, c_tot, c_cop = sensors.fsr_readings(forces, points, [QUAD, QUAD], 0.0, None)
    np.testing.assert_allclose(c_tot, [30.0, 15.0])
    np.testing.assert_allclose(c_cop[0], [(20 * 0.04) / 30, (20 * 0.01) / 30], atol=1e-15)
    np.testing.assert_allclose(totals, c_tot, rtol=1e-12)
    np.testing.assert_allclose(cops, c_cop, atol=1e-12)
    np.testing.assert_allclose([fsr[:4].sum(), fsr[4:].sum()], c_tot, rtol=1e-12)
    assert np.all(fsr >= 0)
