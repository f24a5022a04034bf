# Walk planning (dissertation Ch. 5): pattern generator (5.1), ZMP reference (5.2),
# swing leg + step modification (5.4, Fig. 5.5), orientation controller (5.5).
# ROS 2 parameter-file format. dt, com_height and preview_samples (N) come from the /** section
# of config/controller.yaml. Units: m, s, rad.
pattern_generator:
  ros__parameters:
    t_ss: 0.30                 # [s] T_ss single support (multiple of dt)
    t_ds: 0.08                 # [s] T_ds double support; cycle = 2 (T_ss + T_ds)
    start_ds_duration: 0.30    # [s] weight shift in DS before the first step
    stop_ds_duration: 0.30     # [s] DS after the closing step, ZMP back between the feet
    foot_width: 0.10           # [m] nominal lateral distance of the sole origins (Nao hip width)
    max_step_x: 0.08           # [m] forward step per step (relative to the stance foot)
    max_step_x_backward: 0.04  # [m] backward step per step
    max_step_y: 0.04           # [m] lateral opening of the outer foot per step
    max_step_yaw: 0.5          # [rad] turning opening of the outer foot per step
    speed_gait_enabled: true   # faster gait levels above the base gait's step limits: each
                               # step takes the slowest level whose limits contain its planned
                               # velocity (below 0.21 m/s forward the base gait, bit-identical)
    # Three faster levels, T = 0.28 s each: the first carries backward, sideways and turning
    # to 0.89 rad/s (its forward step 0.058 m stays below the base gait's 0.21 m/s), the second
    # forward above 0.21 m/s: a longer single support and a 0.02 s double support (0.24/0.04 fell
    # at 0.32-0.34 m/s, 0.26/0.02 walks 0.34; docs/speed.md). Its 0.095 m step bounds forward at
    # 0.339 m/s, the speed the gait sustains (0.10 m: 0.35 m/s fell in every variant tried).
    # The third turns faster than 0.89 rad/s: the first's timing, a 0.9 rad opening on a
    # 0.14 m stance (at 0.10 m the opened heel overlaps the other sole by up to 4.8 cm^2 at
    # 1.5 rad/s); its other limits equal the second's (docs/speed.md, Turning to 1.5 rad/s).
    speed_t_ss: [0.24, 0.26, 0.24]   # [s] T_ss per faster level (multiples of dt)
    speed_t_ds: [0.04, 0.02, 0.04]   # [s] T_ds per faster level
    speed_max_step_x: [0.058, 0.095, 0.095]   # [m] forward step per level (0.207, 0.339 m/s)
    speed_max_step_x_backward: [0.05, 0.05, 0.05]  # [m] (0.18 m/s)
    speed_max_step_y: [0.08, 0.08, 0.08]     # [m] lateral opening (0.14 m/s)
    speed_max_step_yaw: [0.5, 0.5, 0.9]      # [rad] (0.89, 0.89, 1.61 rad/s: 1.5 -> 1.51
                                             # both ways, 20 s)
    speed_foot_width: [0.10, 0.10, 0.14]     # [m] lateral distance of the sole origins
    turn_width_opening: 0.30   # [rad] the stance widens with the per-step opening 2 |w| T above
    turn_width_gain: 0.20      # this, by 0.2 m per rad (0.116 m at 0.5 rad/s, 0.14 at 0.89), at
    turn_width_max: 0.14       # most to 0.14 m: with colliding soles 0.5-0.89 rad/s on 0.10 m
                               # stepped on the other foot and fell (docs/speed.md, Turning)
    max_acc_x: 0.3             # [m/s^2] acceleration limit of the planned velocity
    max_acc_y: 0.2             # [m/s^2]
    max_acc_yaw: 1.0           # [rad/s^2]
    stop_threshold: 1.0e-4     # all |v| below this = stop command
    margin_samples: 20         # plan N + 1 + margin samples ahead
    commit_samples: 101        # segments beginning within N + 1 samples are fixed: the preview
                               # window never changes except by step modification
    stop_commit_samples: 40    # a stop re-plans the committed steps beginning later than this:
                               # stand 0.8-1.1 s after a stop command instead of 1.4-1.7 s,
                               # 0.05-0.07 m instead of 0.11-0.13 m travelled at 0.1 m/s, model
                               # ZMP error unchanged (docs/operations.md, Stopping)
    zmp:
      foot_usable_length: 0.08 # [m] l_f (5.2): the SS ZMP travels at most l_f
      zmp_offset_x: 0.02       # [m] centre of the SS sagittal ZMP motion in the sole frame
      lateral_control_points: [0.010, -0.004, -0.004, 0.010]  # p1..p4 [m], inwards (Fig. 5.2)
      support_x_min: -0.030    # [m] support rectangle in the sole frame (Nao FSR rectangle)
      support_x_max: 0.070
      support_y_inner: 0.019
      support_y_outer: 0.030
    cmd_limits:                # velocity-command filter (walk_control.core.velocity_command):
                               # the ellipsoid through these limits is what the gait sustains
                               # (nao-walk experiment speed: 20 s within 10 %, docs/speed.md);
                               # outside it a command is scaled back along its direction
      v_x: 0.20                # [m/s] forward. Forward alone sustains 0.33 (0.32 -> 0.321,
                               # docs/speed.md), but the ellipsoid through 0.32 scales
                               # (0.32, 0, +-0.5) to (0.226, 0, +-0.354): falls at 7.1 / 5.5 s
      v_x_backward: 0.18       # [m/s] backward |v_x| (-0.20 -> -0.181: the fast level's bound)
      v_y: 0.12                # [m/s] max |v_y| (right 0.12 -> 0.122, 0.16 -> 0.143; left 0.16)
      omega: 0.5               # [rad/s] max |omega|. Turning alone sustains 1.6 (the turning
                               # level, docs/speed.md), but the ellipsoid through 0.9 scaled
                               # (0.25, 0, -0.5) to (0.183, 0, -0.366), which fell at 5.6 s
                               # (before the orientation fix; the surface is to be re-measured)
      exponent: 1.5            # |v_x/V_x|^e + |v_y/V_y|^e + |w/W|^e <= 1: the axes stay, the
                               # combinations shrink (corners to 83 %). Its 26-direction surface
                               # walked 20 s each: 24 track (2 was 22: the forward-left diagonal
                               # missed by 19 %); docs/operations.md, Commands
      fast_v_x: 0.32           # [m/s] the fast-forward region: a second, narrow ellipsoid
      fast_v_y: 0.03           # through (0.32, 0.03, 0.15); a command inside either is taken.
      fast_omega: 0.15         # Its surface walked 20 s each: 0.32 -> 0.318, (0.226, +-0.021, 0)
                               # and (0.226, 0, +-0.106) within 4 % (tools/envelope.py --surface)
      timeout: 0.5             # [s] no valid command this long -> zero command (stop)
      warn_period: 1.0         # [s] rate limit of the filter's warnings
swing_leg:
  ros__parameters:
    step_height: 0.02          # [m] peak sole height (5.4)
    degree: 3                  # B-spline degree
    control_progress: [0.0, 0.0, 0.0, 0.15, 0.6, 1.0, 1.0, 1.0, 1.0, 1.0]  # along the step
    control_height: [0.0, 0.0, 0.6, 1.0, 1.0, 1.0, 0.7, 0.3, 0.0, 0.0]     # scaled to peak
    step_modification:         # Fig. 5.5
      enabled: true            # step modification on/off
      p_max_m: 0.10            # [m] bound on |s_i + m_i|
      i_max: 3                 # candidates tried before giving up
      swing_deadline: 0.05     # [s] swing target frozen this long before touchdown
      min_lateral_distance: 0.07   # [m] no leg crossing (sole origins)
      max_reach_x: 0.12        # [m] reach along x from the previous foot
      max_lateral_distance: 0.22   # [m] reach sideways from the previous foot
      min_norm: 0.0            # [m] per-cycle modifications smaller than this are left to the
                               # controller. 0 with tipping.enabled (its deadband keeps walking
                               # free of modifications; a threshold per cycle would drop the many
                               # small increments of a push). With the observer's e_k instead
                               # (tipping.enabled: false) use 0.01: normal walking gives median
                               # 0.8 mm, 90 % < 4 mm per cycle, and 0.005 let systematic touchdown
                               # errors drift the walk sideways.
      max_t0: 50               # skip candidates whose reference changes > 0.5 s ahead: |G_e,t0|
                               # grows from 1.1 (t0 = 2) to 19 (50) and 3245 (100)
    tipping:                   # e_T of Fig. 5.5 from the IMU CoM (walk_control.core.tipping)
      enabled: true            # false: e_T = the observer's e_k (4.5) as in the dissertation
      pole: 0.7                # both poles of the deviation observer (c, c-dot), per cycle
      deadband: 0.005          # [m] |IMU CoM - model CoM| of undisturbed walking (4.7 mm rms
                               # sagittal at 0.1 m/s), subtracted per axis
      one_sided: true          # only a growing capture-point deviation modifies: without it the
                               # robot righting itself undoes the step it took (push at 6.31 s:
                               # -6.9 cm then +3.6 cm within 0.1 s, falls)
      fast_t_ss: [0.26]        # [s] steps with one of these single supports (the fast forward level,
                               # pattern_generator speed_t_ss) use the fast deadband: at 0.3 m/s
                               # undisturbed walking deviates in a per-step pattern of +-6 mm
                               # sagittal, +-2.7 mm lateral (the base gait's steps keep 5 mm)
      fast_deadband_sagittal: 0.012  # [m] along the stance foot (0.005: forward 0.3 m/s
                                     # walked 0.235 and fell at 16.9 s)
      fast_deadband_lateral: 0.005   # [m] across it
      max_deviation: 0.1       # [m] per axis; beyond it the IMU CoM is rejected (counted): a
                               # corrupted or foreign /walk/controller_state, not this robot
                               # (a 2 N s push: 13 mm in 0.1 s; 0.1 m is a 21 deg tilt)
    catch_step:                # the catching step (walk_control.core.catch_step, chapter6.md §18)
      enabled: true            # re-time the next step after a late push (with step modification)
      threshold: 0.03          # [m] |capture-point deviation| of the tipping observer that triggers
      step_knee: 0.04          # [m] planned forward step up to which threshold holds (0.1 m/s: 0.038)
      step_slope: 2.0          # [m/m] threshold added per metre of forward step above step_knee:
                               # undisturbed walking's own deviation grows with the step (max
                               # 0 mm at 0.1 m/s, 7.5 mm at 0.15, 62 mm at 0.2: chapter6.md §23);
                               # 0.2 m/s (0.076 m) -> 0.102 m
      single_support: 0.16     # [s] single support of the catching step (planned 0.30)
      double_support: 0.08     # [s] at most this double support before it
      only_in_swing: false     # also trigger in double support (a push late in a swing is seen
                               # only after its touchdown)
      orientation_yields: false  # true: no phase-1 tilt compensation (5.5) of the catching
                               # foot (measured: no better, chapter6.md §18)
      sector: 2.1              # [rad] a first trigger needs the deviation within this angle of
                               # straight back (robot frame); pi = any direction. 2.1 (120 deg)
                               # raises the forward grid values 0.1-0.5 N s (chapter6.md §21,
                               # §23); with the step-following threshold undisturbed walking
                               # triggers no catching step (it did at 0.2 m/s and fell, §21.3)
      follow_up: 0.3           # [s] this long after a trigger any direction triggers (a catch
                               # sequence follows the deviation; triggers come 0.17-0.28 s apart)
      for_mpc: false           # also with controller: mpc (its next QP sees the shorter step).
                               # Measured: at preview's grid values the same 26/32 runs survive
                               # as without, but left and right 1.5 N s fall at one push time
                               # each (without: 4/4), chapter6.md §19
    sole_height:               # the soles' height difference from the IMU roll (gait cycle)
      enabled: true            # (walk_control.core.sole_height; docs/chapter6.md §20, §22, §24:
                               # compensates a leg-length error, the 6.4 model error)
      gain: 0.01               # [1/tick] integrator gain on the cycle's mean (sole distance) *
                               # sin(roll) (0.02: push with modification 6/20; 0.005: too slow
                               # for the model error, §22)
      window: 76               # [ticks] the mean over one gait cycle 2 (T_ss + T_ds); 1 (per
                               # tick) moved the leg lengths with every step: a sideways walk
                               # lost 10 % of its speed (§24)
      max_width_change: 0.005  # [m] integrate only while the planned soles' lateral distance
                               # varied less than this over the cycle, and
      max_yaw_difference: 0.02 # [rad] their yaws differed less: a mirror-symmetric walk (not
                               # sideways steps or turns, whose mean roll is not zero, §24)
      deadband: 0.002          # [m] |estimate| up to this is not applied: on level ground it
                               # wanders within +-1.2 mm (demo), which moved a marginal push
                               # time to a fall (§24); the integrator goes on until the roll
                               # averages zero, so a real difference is applied all the same
      hold_time: 1.5           # [s] no update this long after a step modification or catching
                               # step (a push's recovery rolls the torso; §24)
      max_offset: 0.03         # [m] clip of the estimate
      max_roll: 0.35           # [rad] a larger roll is a fall, not a height difference
    sole_pitch:                # the ground's pitch under the feet from the IMU pitch (fore/aft
      enabled: false           # counterpart of sole_height; walk_control.core.sole_pitch,
                               # docs/chapter6.md §25: a foot on the obstacle's edge; the
                               # obstacle experiment turns it on in both arms)
      gain: 0.003              # [1/tick] integrator gain on sin(pitch), every phase (0.01 and
                               # 0.02: both obstacle arms fall earlier, §25)
      max_pitch: 0.3           # [rad] clip of the estimate
      max_tilt: 0.35           # [rad] a larger pitch is a fall, not a ground pitch
    orientation:               # 5.5
      lambda1: 0.7             # decay of the stored tilt per control sample (6.5: 0.7)
      lambda2: 0.1             # [m/rad] CoM lowering per tilt (6.5: 0.1)
      compensate_roll: true
      lower_com_decays: true
      max_tilt: 0.6            # [rad] clip of the measured tilt
      swing_blend: 0.05        # [s] after lift-off blend stored -> measured tilt (no jump)
      enabled: true
