# The simulated Nao (sim_bridge): physics, actuators, sensors, disturbances, ROS node.
# Loaded by sim_bridge.params.load_sim_params() and by the node (--ros-args --params-file).
sim_bridge:
  ros__parameters:
    # --- world (sim_bridge.params.SimParams) ---
    dt: 0.01                  # control and sensor period [s] (100 Hz)
    substeps: 4               # physics sub-steps per period (2.5 ms, 400 Hz; >= 240 Hz)
    gravity: 9.81             # [m/s^2]
    seed: 0                   # all randomness (initial offset, noise, bias)
    com_height: 0.26          # initial walking pose: CoM above the ground [m] (c_z)
    settle_time: 0.5          # physics run at reset before t = 0, holding the pose [s]
    left_sole_extra: 0.0      # model error of §6.4: simulated left sole thicker [m] (0.01)
    right_sole_extra: 0.0     # the same under the right sole [m]
    init_offset_xy: 0.0       # random initial offset, uniform in +-[m]
    init_offset_yaw: 0.0      # random initial yaw, uniform in +-[rad]
    fall_tilt: 0.8            # torso tilt that counts as a fall [rad]
    fall_height: 0.2          # torso height that counts as a fall [m]
    foot_collision: true      # the two soles collide with each other, as on the Nao (no other
                              # self-collision; false: they pass through each other, an easier
                              # robot). Soles apart: bit-identical (docs/speed.md, turning)
    actuator:
      position_gain: 0.2      # PyBullet POSITION_CONTROL positionGain
      velocity_gain: 1.0      # PyBullet velocityGain
      effort_scale: 1.0       # x URDF effort limits (motor force bound)
      velocity_scale: 1.0     # x URDF velocity limits (target rate limit)
      # command delay [cycles]. 1 = the Nao's DCM (dissertation Ch. 1: the angles computed
      # from cycle k's sensors are the servo targets during cycle k+1); in real time the
      # bridge then simulates one period ahead, outside the walk's deadline
      # (config/overlays/realtime.yaml sets 1). Lockstep default 0: with 1 the graph's
      # demo diagonal reaches 0.008 of 0.035 m/s sideways (0.017 by endpoints): the step
      # modification locks into one modification per step (ZMP error ~ -8 mm y at the same
      # phase); 0.041 (endpoints) with it off.
      # Graph and ROS-free loop agree to 1e-8 mm until the turn; then the decisions differ
      delay_cycles: 0
      encoder_noise: 0.0      # [rad] std
      backlash: 0.0           # gear play, full width [rad]
    imu:
      gyro_noise: 0.0         # [rad/s] std per sample
      acc_noise: 0.0          # [m/s^2] std per sample
      gyro_bias: 0.0          # [rad/s] std of the constant bias drawn at reset
      acc_bias: 0.0           # [m/s^2] std of the constant bias drawn at reset
      fsr_noise: 0.0          # [N] std per FSR (clipped at 0)
    contact:
      lateral_friction: 1.0
      spinning_friction: 0.01
      rolling_friction: 0.0
      restitution: 0.0
      stiffness: 100000.0     # contact stiffness [N/m] (soft contact: stable 4-corner support)
      damping: 1000.0         # contact damping [N s/m]
      solver_iterations: 20
      cone_friction: false    # pyramid friction (cone friction makes the stance jitter)
      friction_anchor: true   # anchored static friction (without it the feet creep together)
    obstacle:
      kind: none              # none | step | bar
      x: 0.1                  # front edge in world x [m]
      height: 0.01            # step 0.01, bar 0.005 [m]
      length: 0.02            # extent along x (bar) [m]
      y_min: -0.5             # lateral extent [m]
      y_max: 0.5
    push:
      time: -1.0              # [s]; < 0: no scheduled push
      impulse: 2.0            # [N s]
      direction: [-1.0, 0.0, 0.0]   # world direction
      point: [0.0, 0.0, 0.0]        # torso-frame point [m]
    # --- node (sim_bridge.node) ---
    mode: lockstep            # lockstep | realtime
    timeout: 0.5              # lockstep: wall seconds without the command before re-publishing
    step_on_timeout: false    # lockstep: after a timeout, step with the last command
    wait_for_subscribers: true  # start publishing tick 0 only once /joint_states has a subscriber
    diagnostics_period: 1.0   # /sim/diagnostics period [s wall]
    max_lag: 50               # realtime: ticks behind wall time before skipping ahead (overrun)
    latency_skip: 1.0         # [s wall] latency sampled from 1 s after the first command on
    command_hold_timeout: 0.5 # realtime: no command this long [s wall] -> the walking pose
    # a tick stepped without its command (late, missing; docs/operations.md, Late commands):
    late_policy: extrapolate  # extrapolate (the last two commands' trajectory) | hold
    late_extrapolate_ticks: 5 # extrapolated for at most this many ticks in a row, then held
    # fault injection: a tick chosen with this probability (seeded, per tick: the same ticks
    # whatever the timing) starts a delay of fault_delay_ticks ticks whose commands arrive
    # after their deadlines (0: off)
    fault_delay_fraction: 0.0
    fault_delay_ticks: 1
    fault_seed: 0
    record_gif: ""            # path of a GIF to write at shutdown ("" = off)
    record_every: 5           # GIF: one frame every n ticks
    record_width: 320
    record_height: 240
