"""The simulated Nao (world level, no ROS): model, pose, standing, push, model error, seeds."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from sim_bridge import sensors
from sim_bridge.commands import CommandFilter
from sim_bridge.metrics import standing_metrics, torso_roll_pitch
from sim_bridge.model import fixed_frame_offsets, sole_box
from sim_bridge.params import ImuParams, ParameterError, SimParams, load_sim_params
from sim_bridge.world import NaoWorld
from walk_control.core.robot_model import (
    BODY_JOINTS,
    LEFT_FSR_FRAMES,
    RIGHT_FSR_FRAMES,
    nao_urdf_path,
)
from walk_control.core.rotations import quaternion_matrix
from walk_control.core.walking_pose import initial_walking_pose

G = 9.81


@pytest.fixture(scope="module")
def pose() -> dict[str, float]:
    return dict(initial_walking_pose(0.26))


@pytest.fixture(scope="module")
def world() -> NaoWorld:
    w = NaoWorld(load_sim_params())
    yield w
    w.close()


def test_config_loads_and_rejects_bad_values() -> None:
    """config/sim.yaml loads; NaN and too coarse physics steps are refused by name."""
    prm = load_sim_params()
    print(prm)
    assert prm.dt == 0.01 and prm.dt / prm.substeps <= 1 / 240
    with pytest.raises(ParameterError, match="substeps"):
        SimParams(substeps=2)
    with pytest.raises(ParameterError, match="gyro_noise"):
        ImuParams(gyro_noise=float("nan"))


def test_config_typo_is_named(tmp_path) -> None:
    """A misspelt key in the sim_bridge section fails loudly; node keys match the node's."""
    import dataclasses as dc

    from sim_bridge.node import BridgeParams
    from sim_bridge.params import NODE_KEYS

    bad = tmp_path / "sim.yaml"
    bad.write_text("sim_bridge:\n  ros__parameters:\n    actuator:\n      positon_gain: 0.3\n")
    with pytest.raises(ParameterError, match=r"actuator\.positon_gain"):
        load_sim_params(bad)
    process_keys = {"use_sim_time", "sched_priority"}  # declared for every node process
    assert {f.name for f in dc.fields(BridgeParams)} == set(NODE_KEYS) - process_keys


def test_model_mass_inertia_and_sole_geometry(world: NaoWorld, pose: dict[str, float]) -> None:
    """URDF mass kept (≈ 5.3 kg); CoM equals pinocchio's on the original URDF; FSRs in soles."""
    import pinocchio as pin

    obs = dataclasses.replace  # noqa: F841 (keeps import list honest)
    w = NaoWorld(dataclasses.replace(world.params, settle_time=0.0))
    o = w.reset()
    mass = w.total_mass
    model = pin.buildModelFromUrdf(str(nao_urdf_path()), pin.JointModelFreeFlyer())
    data = model.createData()
    q = pin.neutral(model)
    for j, v in pose.items():
        q[model.joints[model.getJointId(j)].idx_q] = v
    com_pin = pin.centerOfMass(model, data, q)
    R = quaternion_matrix(o.truth.torso_orientation)
    com_sim = R.T @ (o.truth.com - o.truth.torso_position)
    print(f"total mass {mass:.4f} kg (pinocchio {pin.computeTotalMass(model):.4f})")
    print(f"CoM in torso frame: sim {com_sim}, pinocchio {com_pin}")
    w.close()
    assert abs(mass - pin.computeTotalMass(model)) < 1e-6
    assert 5.2 < mass < 5.4
    assert np.linalg.norm(com_sim - com_pin) < 1e-6
    frames = fixed_frame_offsets((*LEFT_FSR_FRAMES, *RIGHT_FSR_FRAMES))
    for side, names in (("left", LEFT_FSR_FRAMES), ("right", RIGHT_FSR_FRAMES)):
        box = sole_box(side)
        lo = np.array(box.center) - np.array(box.size) / 2
        hi = np.array(box.center) + np.array(box.size) / 2
        for name in names:
            x = frames[name][1][:3, 3]
            print(side, name, x, "box", lo, hi)
            assert np.all(x[:2] > lo[:2]) and np.all(x[:2] < hi[:2])
            assert lo[2] - 1e-9 <= x[2] <= hi[2]  # on the sole plane = the box's bottom face


def test_initial_walking_pose(world: NaoWorld) -> None:
    """Soles flat at y = ±0.05 on the ground, CoM 0.26 m above them and over their midpoint."""
    o = world.reset()
    soles = o.truth.sole_positions
    com = o.truth.com
    mid = soles.mean(axis=0)
    roll, pitch = torso_roll_pitch(o)
    print(f"soles {soles}, CoM {com}, torso roll/pitch {np.degrees([roll, pitch])} deg")
    assert abs(soles[0, 1] - soles[1, 1] - 0.10) < 2e-3
    assert abs(com[2] - mid[2] - 0.26) < 2e-3  # after settling under load
    assert np.linalg.norm(com[:2] - mid[:2]) < 3e-3
    assert abs(mid[2]) < 1e-3
    assert max(abs(roll), abs(pitch)) < np.radians(0.5)


def test_stand_10s(world: NaoWorld, pose: dict[str, float]) -> None:
    """Standing 10 s: no fall, ΣFSR = m g ± 2 %, CoP(FSR) = CoP(contacts) ± 2 mm, IMU = g."""
    world.reset()
    obs = [world.step(pose) for _ in range(1000)]
    m = standing_metrics(obs, world.total_mass, G)
    print(f"mass {world.total_mass:.4f} kg, weight {world.total_mass * G:.3f} N")
    print(
        f"force err {100 * m['force_err']:.4f} %, CoP err {1000 * m['cop_err']:.4f} mm, "
        f"acc err {m['acc_err']:.4f} m/s², tilt {np.degrees(m['tilt']):.3f} deg"
    )
    assert m["fallen"] == 0.0
    assert m["force_err"] < 0.02
    assert m["cop_err"] < 0.002
    assert m["acc_err"] < 0.05
    assert m["tilt"] < np.radians(0.5)
    q_err = np.max(np.abs(np.array([o.q for o in obs]) - [pose[j] for j in BODY_JOINTS]))
    print(f"max joint deviation from the held pose under load: {q_err:.5f} rad")
    assert q_err < 0.01


def test_joint_tracking_lag(world: NaoWorld, pose: dict[str, float]) -> None:
    """A 1 Hz knee/hip/ankle squat streamed at 100 Hz is tracked within about one period after
    the configured command delay (``actuator.delay_cycles``, 1 = the Nao's DCM)."""
    world.reset()
    amp = 0.1
    ref, meas = [], []
    for k in range(200):
        s = amp * np.sin(2 * np.pi * 1.0 * (k + 1) * 0.01)
        t = dict(pose)
        for side in ("L", "R"):
            t[f"{side}KneePitch"] = pose[f"{side}KneePitch"] + s
            t[f"{side}HipPitch"] = pose[f"{side}HipPitch"] - s / 2
            t[f"{side}AnklePitch"] = pose[f"{side}AnklePitch"] - s / 2
        o = world.step(t)
        ref.append(t["LKneePitch"])
        meas.append(o.q[BODY_JOINTS.index("LKneePitch")])
    ref_a, meas_a = np.array(ref[50:]), np.array(meas[50:])
    lags = range(0, 6)
    errs = [np.max(np.abs(meas_a[lag:] - ref_a[: len(ref_a) - lag])) for lag in lags]
    best = int(np.argmin(errs))
    print(
        f"knee tracking: max error {errs[0]:.4f} rad at lag 0; best lag {best} ticks "
        f"({errs[best]:.4f} rad)"
    )
    d = world.params.actuator.delay_cycles
    print(f"delay_cycles {d}: error at that lag {errs[d]:.4f} rad")
    assert errs[d] < 0.02  # amplitude 0.1 rad, 1 Hz
    assert d <= best <= d + 1
    assert not world.get_observation().truth.fallen


def _topples(world: NaoWorld, pose: dict[str, float], impulse: float) -> bool:
    world.reset()
    world.apply_push(impulse, (-1.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    for _ in range(250):
        if world.step(pose).truth.fallen:
            return True
    return False


def test_push_threshold_by_bisection(world: NaoWorld, pose: dict[str, float]) -> None:
    """Smallest backward torso impulse toppling the frozen robot lies in (0.2, 3) N·s."""
    assert not _topples(world, pose, 0.2)
    lo, hi = 0.2, 3.0
    assert _topples(world, pose, hi)
    for _ in range(5):
        mid = 0.5 * (lo + hi)
        if _topples(world, pose, mid):
            hi = mid
        else:
            lo = mid
    print(
        f"push threshold (backward, torso origin): {lo:.3f} .. {hi:.3f} N·s "
        "(capture-point estimate ≈ 2 N·s)"
    )
    assert 0.2 < lo < hi < 3.0


def test_left_sole_model_error_tilts(pose: dict[str, float]) -> None:
    """§6.4: a 1 cm thicker simulated left sole makes the robot stand with a roll."""
    w = NaoWorld(dataclasses.replace(load_sim_params(), left_sole_extra=0.01))
    o = w.reset()
    for _ in range(100):
        o = w.step(pose)
    roll, pitch = torso_roll_pitch(o)
    print(
        f"left sole +1 cm: torso roll {np.degrees(roll):.2f} deg, pitch "
        f"{np.degrees(pitch):.2f} deg, feet {o.fsr_total} N, fallen {o.truth.fallen}"
    )
    w.close()
    assert not o.truth.fallen
    assert np.degrees(abs(roll)) > 2.0
    assert roll > 0  # left side higher: positive roll about x (torso leans right)


def test_right_sole_model_error_tilts(pose: dict[str, float]) -> None:
    """The same model error under the right sole tilts the other way (mirror of the above)."""
    w = NaoWorld(dataclasses.replace(load_sim_params(), right_sole_extra=0.01))
    o = w.reset()
    for _ in range(100):
        o = w.step(pose)
    roll, _ = torso_roll_pitch(o)
    w.close()
    assert not o.truth.fallen
    assert np.degrees(roll) < -2.0


def test_same_seed_bit_identical(pose: dict[str, float]) -> None:
    """Two runs with the same seed (noise, bias, random offset on) give identical streams."""
    prm = dataclasses.replace(
        load_sim_params(),
        init_offset_xy=0.01,
        init_offset_yaw=0.05,
        imu=ImuParams(gyro_noise=0.01, acc_noise=0.05, gyro_bias=0.01, acc_bias=0.05),
        settle_time=0.1,
    )

    def run(seed: int) -> np.ndarray:
        w = NaoWorld(prm)
        o = w.reset(seed)
        rows = []
        for _ in range(100):
            o = w.step(pose)
            rows.append(
                np.concatenate(
                    [o.q, o.dq, o.tau, o.imu_orientation, o.gyro, o.acc, o.fsr, o.truth.com]
                )
            )
        w.close()
        return np.array(rows)

    a, b, c = run(7), run(7), run(8)
    print(f"same seed: max |diff| {np.max(np.abs(a - b))}; other seed: {np.max(np.abs(a - c))}")
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)


def test_foot_collision_changes_nothing_while_the_feet_are_apart(pose: dict[str, float]) -> None:
    """``foot_collision`` (on by default: the Nao's soles collide) only adds the sole-to-sole
    pair: standing, the streams are bit-identical with and without it."""
    assert load_sim_params().foot_collision is True

    def run(on: bool) -> np.ndarray:
        w = NaoWorld(dataclasses.replace(load_sim_params(), foot_collision=on, settle_time=0.1))
        o = w.reset(0)
        rows = []
        for _ in range(100):
            o = w.step(pose)
            rows.append(np.concatenate([o.q, o.fsr, o.truth.com]))
        w.close()
        return np.array(rows)

    assert np.array_equal(run(False), run(True))


def test_fsr_distribution_preserves_sum_and_cop() -> None:
    """Bilinear FSR split: sum and CoP exact inside the FSR quad; outside, CoP on its edge."""
    frames = fixed_frame_offsets((*LEFT_FSR_FRAMES, "l_sole"))
    quad = np.array([frames[f][1][:2, 3] for f in LEFT_FSR_FRAMES])
    rng = np.random.default_rng(0)
    for _ in range(50):
        c = np.array([rng.uniform(-0.025, 0.065), rng.uniform(-0.015, 0.025)])
        f = sensors.distribute_to_fsrs(40.0, c, quad)
        total, cop = sensors.cop_from_fsrs(f, quad)
        assert np.all(f >= 0) and abs(total - 40.0) < 1e-9 and np.linalg.norm(cop - c) < 1e-9
    f = sensors.distribute_to_fsrs(40.0, np.array([0.1, 0.0]), quad)
    total, cop = sensors.cop_from_fsrs(f, quad)
    print("CoP outside (toe):", cop, f)
    assert abs(total - 40.0) < 1e-9 and abs(cop[0] - 0.07025) < 1e-9 and np.all(f >= 0)


def test_command_filter_rules() -> None:
    """Unknown/NaN/inf ignored, out-of-limit clamped, HipYawPitch forced equal; all counted."""
    limits = {"LHipYawPitch": (-1.0, 0.7), "RHipYawPitch": (-1.0, 0.7), "LKneePitch": (0.0, 2.0)}
    f = CommandFilter(limits)
    t = {"LHipYawPitch": 0.0, "RHipYawPitch": 0.0, "LKneePitch": 1.0}
    f.apply(["Bogus", "LKneePitch"], [0.1, float("nan")], t)
    f.apply(["LKneePitch"], [float("inf")], t)
    f.apply(["LKneePitch"], [5.0], t)
    assert t["LKneePitch"] == 2.0
    f.apply(["LHipYawPitch", "RHipYawPitch"], [-0.2, -0.3], t)
    assert t["LHipYawPitch"] == t["RHipYawPitch"] == -0.2
    f.apply(["RHipYawPitch"], [-0.1], t)
    assert t["LHipYawPitch"] == -0.1
    f.apply(["LKneePitch", "RHipYawPitch"], [0.1], t)
    c = f.counters.as_dict()
    print(c)
    assert c == {
        "messages": 6,
        "unknown": 1,
        "non_finite": 2,
        "clamped": 1,
        "hip_mismatch": 1,
        "malformed": 1,
    }


def test_obstacles_are_placed_as_configured() -> None:
    """A 1 cm step and a 5 mm bar appear where the parameters put them (AABB)."""
    import pybullet as p

    from sim_bridge.params import ObstacleParams

    prm = dataclasses.replace(
        load_sim_params(), settle_time=0.0, obstacle=ObstacleParams(kind="step", x=0.2)
    )
    w = NaoWorld(prm)
    w.reset()
    w.add_obstacle(ObstacleParams(kind="bar", x=0.5, height=0.005, y_min=0.0, y_max=0.3))
    boxes = [np.array(p.getAABB(b, physicsClientId=w.client)) for b in w.obstacles]
    print("step AABB", boxes[0].round(4).tolist(), "bar AABB", boxes[1].round(4).tolist())
    w.close()
    tol = 2e-3  # PyBullet's collision margin
    assert np.allclose(boxes[0], [[0.2, -0.5, 0.0], [2.2, 0.5, 0.01]], atol=tol)
    assert np.allclose(boxes[1], [[0.5, 0.0, 0.0], [0.52, 0.3, 0.005]], atol=tol)


def test_gif_frames_show_the_robot(tmp_path) -> None:
    """Headless TinyRenderer frames show the coloured primitives; the GIF is written."""
    from sim_bridge.recorder import GifRecorder

    w = NaoWorld(dataclasses.replace(load_sim_params(), settle_time=0.0))
    w.reset()
    rec = GifRecorder(tmp_path / "run.gif", every=5, width=320, height=240)
    for k in range(1, 11):
        w.step(None)
        rec.maybe_capture(w, k)
    path = rec.save()
    frame = rec.frames[-1]
    # the thighs and upper arms are blue (0.2, 0.4, 0.9): count clearly blue pixels
    r, g, b = (frame[..., i].astype(int) for i in range(3))
    blue = int(np.sum((b > 150) & (r < 100) & (g < 140)))
    print(f"{len(rec.frames)} frames, {path.stat().st_size} bytes, {blue} robot-blue pixels")
    w.close()
    assert len(rec.frames) == 2 and path.stat().st_size > 1000
    assert blue > 200


def test_world_code_does_not_import_rclpy() -> None:
    """sim_bridge's world modules are ROS-free (only node.py imports rclpy)."""
    import subprocess
    import sys

    code = (
        "import sys, importlib\n"
        "for m in ('model', 'params', 'sensors', 'commands', 'backend', "
        "'world', 'mock_world', 'recorder', 'metrics'):\n"
        "    importlib.import_module('sim_bridge.' + m)\n"
        "bad = [m for m in sys.modules if m.startswith('rclpy')]\n"
        "print(sorted(bad)); sys.exit(1 if bad else 0)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    print(out.stdout, out.stderr[-500:])
    assert out.returncode == 0


def test_actuator_delay_and_backlash(pose: dict[str, float]) -> None:
    """Command delay shifts the response by whole cycles; backlash leaves half the play."""
    from sim_bridge.params import ActuatorParams

    def head_yaw(act: ActuatorParams, targets: list[float]) -> list[float]:
        w = NaoWorld(dataclasses.replace(load_sim_params(), settle_time=0.0, actuator=act))
        w.reset()
        out = []
        for t in targets:
            o = w.step({**pose, "HeadYaw": t})
            out.append(float(o.q[BODY_JOINTS.index("HeadYaw")]))
        w.close()
        return out

    steps = [0.3] * 6
    plain = head_yaw(ActuatorParams(), steps)
    delayed = head_yaw(ActuatorParams(delay_cycles=2), steps)
    print("no delay", np.round(plain, 4), "delay 2", np.round(delayed, 4))
    assert max(abs(v) for v in delayed[:2]) < 1e-3 and plain[0] > 0.02
    assert np.max(np.abs(np.array(delayed[2:]) - plain[:-2])) < 1e-3
    back = head_yaw(ActuatorParams(backlash=0.1), [0.3] * 30 + [0.0] * 30)
    print(f"backlash 0.1 rad: at +0.3 -> {back[29]:.4f}, back at 0 -> {back[-1]:.4f}")
    assert abs(back[29] - 0.25) < 0.01 and abs(back[-1] - 0.05) < 0.01


def test_scheduled_push_from_config(pose: dict[str, float]) -> None:
    """push.* from the parameters: applied once, at that tick, Δp = J (robot in free fall)."""
    import pybullet as p

    from sim_bridge.params import PushParams

    push = PushParams(time=0.2, impulse=0.5, direction=(0.0, 1.0, 0.0))
    w = NaoWorld(dataclasses.replace(load_sim_params(), push=push, settle_time=0.0))
    w.reset()
    p.removeBody(w.plane, physicsClientId=w.client)  # no ground: no friction impulse
    obs = [w.step(pose) for _ in range(30)]
    m = w.total_mass
    p_y = np.array([m * o.truth.com_velocity[1] for o in obs])
    k = int(np.argmax(np.diff(p_y))) + 1
    dp = p_y[k] - p_y[k - 1]
    print(
        f"push at t = {obs[k].time:.2f} s: Δp_y = {dp:.5f} N·s (J = 0.5 N·s), "
        f"pushes applied {w.pushes_applied}"
    )
    w.close()
    assert w.pushes_applied == 1 and abs(obs[k].time - 0.21) < 1e-9
    assert abs(dp - 0.5) < 5e-3
    others = np.delete(np.diff(p_y), k - 1)
    assert np.max(np.abs(others)) < 1e-3  # nothing else changes the momentum in y
