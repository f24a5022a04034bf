"""NaoKinematics: CoM and masses against PyBullet on the same URDF, frames, input handling."""

from __future__ import annotations

import re

import numpy as np
import pinocchio as pin
import pytest

from walk_control.core.kinematics import NaoKinematics
from walk_control.core.robot_model import BODY_JOINTS, FSR_FRAMES, nao_urdf_path
from walk_control.core.walking_pose import initial_walking_pose


@pytest.fixture(scope="module")
def kin() -> NaoKinematics:
    return NaoKinematics()


def _random_body_q(kin: NaoKinematics, rng: np.random.Generator) -> dict[str, float]:
    q = {}
    for name in BODY_JOINTS:
        lo, hi = kin.joint_limits[name]
        q[name] = float(rng.uniform(lo, hi))
    q["RHipYawPitch"] = q["LHipYawPitch"]
    return q


@pytest.fixture(scope="module")
def bullet(tmp_path_factory: pytest.TempPathFactory):
    """Raw nao.urdf in PyBullet DIRECT, fixed base, <visual>/<collision> stripped (no meshes)."""
    p = pytest.importorskip("pybullet")
    text = nao_urdf_path().read_text()
    text = re.sub(r"<visual\b.*?</visual>", "", text, flags=re.S)
    text = re.sub(r"<collision\b.*?</collision>", "", text, flags=re.S)
    path = tmp_path_factory.mktemp("urdf") / "nao_nomesh.urdf"
    path.write_text(text)
    cid = p.connect(p.DIRECT)
    body = p.loadURDF(str(path), useFixedBase=True, physicsClientId=cid)
    joints = {
        p.getJointInfo(body, i, physicsClientId=cid)[1].decode(): i
        for i in range(p.getNumJoints(body, physicsClientId=cid))
    }
    yield p, cid, body, joints
    p.disconnect(cid)


def _bullet_com(bullet, q: dict[str, float]) -> tuple[np.ndarray, float]:
    p, cid, body, joints = bullet
    for name, idx in joints.items():
        p.resetJointState(body, idx, q.get(name, 0.0), physicsClientId=cid)
    masses = [p.getDynamicsInfo(body, -1, physicsClientId=cid)[0]]
    coms = [np.array(p.getBasePositionAndOrientation(body, physicsClientId=cid)[0])]
    for idx in joints.values():
        masses.append(p.getDynamicsInfo(body, idx, physicsClientId=cid)[0])
        state = p.getLinkState(body, idx, computeForwardKinematics=True, physicsClientId=cid)
        coms.append(np.array(state[0]))  # linkWorldPosition = the link's CoM (inertial frame)
    m = np.array(masses)
    return (m[:, None] * np.array(coms)).sum(axis=0) / m.sum(), float(m.sum())


def test_total_mass_matches_pybullet(kin: NaoKinematics, bullet) -> None:
    """Both libraries see the same total mass (pinocchio's fixed torso included)."""
    _, m_bullet = _bullet_com(bullet, {})
    print(f"total mass: pinocchio {kin.total_mass:.6f} kg, pybullet {m_bullet:.6f} kg")
    assert abs(kin.total_mass - m_bullet) < 1e-6


def test_com_matches_pybullet(kin: NaoKinematics, bullet) -> None:
    """CoM of the initial pose and of random poses agrees with PyBullet within 1 mm."""
    rng = np.random.default_rng(4)
    poses = [{}, initial_walking_pose(0.26)]
    poses += [_random_body_q(kin, rng) for _ in range(5)]
    worst = 0.0
    for q in poses:
        c_pin = kin.com_in_torso(q)
        c_bul, _ = _bullet_com(bullet, q)
        err = float(np.linalg.norm(c_pin - c_bul))
        worst = max(worst, err)
        print(f"CoM pin {np.round(c_pin, 5)} bullet {np.round(c_bul, 5)} |d| = {err:.2e} m")
    print(f"max CoM difference pinocchio vs pybullet: {worst:.3e} m")
    assert worst < 1e-3


def test_com_equals_mass_weighted_link_coms(kin: NaoKinematics) -> None:
    """eq. 4.1: the CoM is the mass-weighted mean of all link CoMs (independent sum)."""
    rng = np.random.default_rng(1)
    q = _random_body_q(kin, rng)
    m = kin.model
    d = m.createData()
    pin.forwardKinematics(m, d, kin.q_vector(q))
    total = m.inertias[0].mass * m.inertias[0].lever
    mass = m.inertias[0].mass
    for j in range(1, m.njoints):
        total = total + m.inertias[j].mass * d.oMi[j].act(m.inertias[j].lever)
        mass += m.inertias[j].mass
    ref = total / mass
    err = np.linalg.norm(kin.com_in_torso(q) - ref)
    print(f"CoM vs explicit link sum: {err:.2e} m")
    assert err < 1e-12


def test_com_in_sole_and_world(kin: NaoKinematics) -> None:
    """com_world = planned stance pose · com_in_sole; com_in_sole = sole⁻¹ · com_torso."""
    rng = np.random.default_rng(2)
    q = _random_body_q(kin, rng)
    T = kin.sole_pose_in_torso(q, "left")
    c_s = kin.com_in_sole(q, "left")
    np.testing.assert_allclose(T[:3, :3] @ c_s + T[:3, 3], kin.com_in_torso(q), atol=1e-14)
    yaw = 0.7
    plan = np.eye(4)
    plan[:3, :3] = [[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]]
    plan[:3, 3] = [0.3, -0.1, 0.01]
    c_w = kin.com_world(q, "left", plan)
    expected = plan[:3, 3] + np.array(
        [
            np.cos(yaw) * c_s[0] - np.sin(yaw) * c_s[1],
            np.sin(yaw) * c_s[0] + np.cos(yaw) * c_s[1],
            c_s[2],
        ]
    )
    print("CoM in sole", c_s, "world", c_w)
    np.testing.assert_allclose(c_w, expected, atol=1e-14)


def test_initial_pose_geometry(kin: NaoKinematics) -> None:
    """Initial walking pose: CoM 0.26 m above both flat soles at y = ±0.05, over their middle."""
    q = initial_walking_pose(0.26)
    st = kin.state(q)
    for side, y in (("left", 0.05), ("right", -0.05)):
        T = st.sole_in_torso[side]
        np.testing.assert_allclose(T[:3, :3], np.eye(3), atol=1e-9)
        assert abs(T[1, 3] - y) < 1e-9
        c = st.com_in_sole(side)
        print(side, "CoM in sole", c)
        assert abs(c[2] - 0.26) < 1e-6 and abs(c[0]) < 1e-6 and abs(c[1] + y) < 1e-6
    assert q["LHipYawPitch"] == q["RHipYawPitch"]
    assert 0.3 < q["LKneePitch"] < 1.5, q["LKneePitch"]


def test_fsr_positions_from_urdf(kin: NaoKinematics) -> None:
    """FSR positions in the sole frames: on the sole plane, front ahead of rear, left/right."""
    both = kin.fsr_positions_both()
    print("FSR positions (sole frames):\n", both)
    assert both.shape == (len(FSR_FRAMES), 3)
    np.testing.assert_allclose(both[:, 2], 0.0, atol=1e-12)
    for side in ("left", "right"):
        r = kin.fsr_positions_in_sole(side)
        assert r[0, 0] > 0.05 and r[2, 0] < -0.02  # front / rear
        assert r[0, 1] > r[1, 1] and r[2, 1] > r[3, 1]  # FL left of FR, RL left of RR
    # mirror symmetry of the two feet's x
    np.testing.assert_allclose(both[:4, 0], both[4:, 0], atol=1e-12)


def test_joint_input_forms(kin: NaoKinematics) -> None:
    """Mapping and BODY_JOINTS array give the same CoM; one HipYawPitch sets both."""
    rng = np.random.default_rng(3)
    q = _random_body_q(kin, rng)
    arr = np.array([q[n] for n in BODY_JOINTS])
    np.testing.assert_array_equal(kin.com_in_torso(q), kin.com_in_torso(arr))
    only_left = {"LHipYawPitch": -0.4}
    qv = kin.q_vector(only_left)
    assert qv[kin.joint_index("RHipYawPitch")] == -0.4
    with pytest.raises(ValueError, match="unknown joint"):
        kin.com_in_torso({"LKnee": 0.1})
    with pytest.raises(ValueError, match="non-finite"):
        kin.com_in_torso({"LKneePitch": float("nan")})
    with pytest.raises(ValueError, match="shape"):
        kin.com_in_torso(np.zeros(5))
    with pytest.raises(ValueError, match="side"):
        kin.com_in_sole(q, "middle")
