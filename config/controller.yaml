# ZMP/IP controller (preview control, Sec. 3.2), observer (4.2) and step-modification gains (4.3).
# Reference design of the dissertation's author (SPEC §1). ROS 2 parameter-file format.
/**:
  ros__parameters:
    dt: 0.01               # [s] control period, shared by every node
    com_height: 0.26       # [m] c_z of the 3D-LIPM (eq. 2.1)
    gravity: 9.8           # [m/s^2]
    preview_samples: 100   # N, preview horizon [samples]
    # Dead-time compensation (zmp_controller's observer and swing_leg's tipping observer): the
    # sensors of tick k show the model state of tick k - d (the simulated joints reach a target
    # one tick after it is sent; measured best match lag 1; with actuator.delay_cycles: 1 one
    # more, see overlays/realtime.yaml). d = 0 reads the tracking lag as a disturbance (step
    # modification then walks against the command: diagonal walking reached 0.013 of 0.035 m/s
    # sideways; with d = 1: 0.042, endpoint estimates; by the report's least-squares slope,
    # d = 1 gives 0.034).
    measurement_delay: 1
zmp_controller:
  ros__parameters:
    q_e: 10.0              # Q_e, ZMP error weight (eq. 3.37)
    q_x: 1.0e-10           # Q_x on the ZMP increment, blkdiag(Q_e, C^T Q_x C) (eq. 3.43)
    r: 1.0e-10             # R, input increment weight (eq. 3.37)
    observer_q: [1.0, 1.0, 1.0]   # Q_L: diagonal (3) or row-major 3x3 (9)
    observer_r: [1.0, 1.0]        # R_L: diagonal (2) or row-major 2x2 (4)
    # Sensor feedback (Ch. 4): which measurements close the loop through the observer.
    zmp_source: fsr        # fsr (eq. 4.2) | accelerometer (eq. 2.1) | none
    com_source: joints     # joints (eq. 4.1) | imu (Fig. 4.2) | none
    min_fsr_force: 5.0     # [N] below this summed force the FSR ZMP is undefined
    # The accelerometer ZMP (eq. 2.1) rotates the specific force into the world with the IMU's
    # orientation (imu) or with the torso orientation the joint angles give on the flat planned
    # stance sole (kinematic, 4.1): then a robot leaning on a pitched foot keeps g sin(tilt) in
    # it, the ZMP shift of its lean, which the kinematic CoM does not show (chapter6.md §25).
    accelerometer_frame: imu
    # e_k is scaled by this factor. With the reference design (Q_L = I, R_L = I) the observer
    # and the position-controlled simulated robot form an unstable loop (measured: divergence
    # within 0.1 s standing; a ZMP error moves the CoM velocity estimate, whose change of
    # acceleration moves the measured ZMP the same way with a gain of ~ c_z/(g dt) |L_21| ~ 1).
    # 0.1 keeps that loop gain near 0.1; walks measured stable for 0.05..0.2.
    observer_gain_scale: 0.1
