# Linear MPC with footstep adaptation (dissertation Sec. 3.1, after Diedam 2008 / Herdt 2010):
# an alternative controller of the zmp_controller node, in place of preview control + step
# modification. Own file so that the node can be given it next to controller.yaml
# (--params-file twice); dt, com_height and gravity come from the /** section of
# config/controller.yaml, the support rectangle from walk.yaml (pattern_generator zmp.support_*).
# Loaded by walk_control.core.mpc.load_mpc_params. Units: m, s.
zmp_controller:
  ros__parameters:
    mpc:
      horizon_samples: 100     # N [samples] (1 s: the current and the next two steps)
      footsteps: 4             # M: stance foot + 3 future feet as QP variables
      alpha: 1.0e+6            # velocity tracking (3.16), jerk weight 1
      beta: 1.0e+8             # CoM position tracking (3.16)
      gamma: 1.0e+8            # footstep tracking (3.16): feet move only when the support demands
      stance_epsilon: 1.0e-4   # [m] the stance foot may move this much (3.30/3.31: 0.1 mm)
      step_forward: 0.10       # [m] d^F: future foot vs its plan, along the foot, forward (the
                               # bound Fig. 5.5 has, p_max_m; 0.04 was the binding constraint of
                               # a 1.5 N s forward push, docs/chapter6.md §16)
      step_backward: 0.10      # [m]   ... backward
      step_outward: 0.10       # [m]   ... sideways away from the other foot
      step_inward: 0.02        # [m]   ... towards the other foot (0.10 - 0.02 > 0.07: no crossing)
      swing_deadline: 0.05     # [s] the swing target is fixed this long before touchdown
      support_margin: 0.0      # [m] shrinks the support rectangle on all sides
      zmp_y_inner: 0.030       # [m] ZMP bound across the sole towards the other foot (3.23); along
                               # the foot walk.yaml's zmp.support_x_* (FSR box). The sole reaches
                               # 40 mm (sim_bridge/model.py), the FSR box 19 mm: with 19/30 a
                               # 1.5 N s push towards the stance side fell (left 2/4, right 2/4
                               # push times), with 30/40 4/4 each (25/35: 3/4), docs/chapter6.md §19
      zmp_y_outer: 0.040       # [m] ... away from the other foot (sole 50 mm, FSR box 30 mm)
      slack_weight: 1.0e+14    # fallback QP: quadratic weight of the ZMP slack [1/m^2]
      slack_linear_weight: 1.0e+10 # ... linear weight [1/m] (an exact penalty: no slack if feasible)
      solver: daqp-direct      # QP backend (mpc_qp.make_solver); daqp through its own API: the same
                               # solver as qpsolvers' "daqp", whose wrapper stacks two-sided rows
                               # into twice as many one-sided ones (about 2x slower, docs/mpc.md)
      feasibility_tol: 1.0e-6  # [m] accepted violation of a returned solution
      warm_start: false        # daqp from the shifted previous solution: median 2 instead of 7
                               # iterations but no faster (setup dominates), and after pushes up
                               # to 110 iterations (cold: 86); max CPU 9.1 vs 2.8 ms (LIPM, 14 s)
      reference_tail: 60       # samples of reference ZMP beyond the horizon for X_ref
      min_modification: 0.005  # [m] smaller changes of the next footstep are not applied (with
                               # sensor noise the QP's next foot dithers by ~1 mm per cycle)
      deviation_gain: [1.5, 1.5]   # QP posed from x̂ + gain·(c_δ, ċ_δ, 0) of the tipping observer
                               # (IMU CoM vs model, core/tipping.py), along/across the stance foot;
                               # 0: the push only through the observer (gain scale 0.1). 1.5: a
                               # 1.5 N s forward push survives at 4/4 push times (0 and 1: the
                               # first falls; [1.5, 1.0]: the third), docs/chapter6.md §16
      deviation_pole: 0.7      # both poles of that deviation observer (swing_leg tipping.pole)
      deviation_deadband: 0.005  # [m] per axis, subtracted (swing_leg tipping.deadband)
      capture_step_gain: 0.0   # footstep reference (the γ term) of the free feet shifted by
                               # gain·ξ_δ·exp(ω τ): the tipping observer's capture-point deviation
                               # grown until the next touchdown (the d^F boxes stay). 0.3-1.0 did
                               # not save the left 1.6 / 135°, 225° 2.6 N s pushes (5-6 of 12
                               # runs, as with 0), docs/chapter6.md §19
      jerk_from_model: false   # true: the QP posed from x̂ + deviation decides the footsteps only,
                               # the model's jerk comes from a second QP posed from x̂ with them
                               # fixed (the offset plan's jerk no longer throws the model after a
                               # push). Left 1.6 N s 4/4 (off: 3/4), right 1.4 3/4 (off: 4/4),
                               # back diagonals 2.6 unchanged, docs/chapter6.md §19 round 6
      observer_q: [1.0, 1.0, 1.0]  # Q_L (diagonal) of the MPC observer (4.2)
      observer_r: [1.0, 1.0]       # R_L (diagonal)
