# Kinematics, leg IK, sensor estimates and arm swing (walk_control.core, issue 4).
# ROS parameter-file format: the same file serves --ros-args --params-file.
leg_ik:
  ros__parameters:
    min_foot_separation: 0.07  # [m] lateral sole distance below which IK flags "crossing"
    yaw_tolerance: 0.01        # [rad] yaw left over by the shared HipYawPitch above which unreachable
    limit_tolerance: 1.0e-9    # [rad] clipping beyond this counts as a joint-limit hit
sensor_estimates:
  ros__parameters:
    min_total_force: 5.0       # [N] summed FSR force below which the FSR ZMP is undefined (None)
    gravity: 9.81              # [m/s^2]
arm_swing:
  ros__parameters:
    gain: 2.0                  # [rad/m] ShoulderPitch offset per metre of opposite-foot x
    max_swing: 0.35            # [rad]
    shoulder_pitch: 1.5        # [rad] base pose (left arm; the right arm mirrors)
    shoulder_roll: 0.15
    elbow_yaw: -1.2
    elbow_roll: -0.4
    wrist_yaw: 0.0
