# Real-time mode: the bridge steps on the wall clock (100 Hz) instead of waiting for commands.
# An overlay on top of config/*.yaml (not loaded by default):
#   nao-walk up --realtime            (or: --ros-args --params-file config/overlays/realtime.yaml)
# sched_priority: SCHED_FIFO priority of the node's process (walk_control.nodes.sched; 0 = off).
# The sensor-to-command chain ranks first, then the bridge (it simulates the next period while
# the chain computes), then the pattern generator, which plans a tick ahead.
/**:
  ros__parameters:
    # the DCM's cycle of command delay adds one to the sensors' lag behind the model (observer
    # and tipping observer). Measured (ROS-free loop, delay_cycles 1, demo profile): with 1 the
    # tipping observer sees the extra lag as a deviation (283 modifications, sideways 0.038 of
    # 0.05 m/s, diagonal 0.017 of 0.035); with 2: 72 modifications, sideways 0.050, diagonal
    # (0.070, 0.034).
    measurement_delay: 2
sim_bridge:
  ros__parameters:
    mode: realtime
    # the Nao's DCM: a command drives the servos one cycle later; the bridge simulates that
    # period while the walk computes the next command (pipelined, see sim_bridge/node.py)
    actuator:
      delay_cycles: 1
    sched_priority: 70
pattern_generator:
  ros__parameters:
    # a late swing leg must not stall the plan: a late modification is applied (counted) next
    wait_for_modification: false
    # the bridge runs from its first subscriber on, the walk nodes come up one by one: stand
    # until the chain has commanded the robot for 0.5 s (/joint_commands of 50 ticks in a row)
    start_ready_ticks: 50
    sched_priority: 60
zmp_controller:
  ros__parameters:
    sched_priority: 80
swing_leg:
  ros__parameters:
    sched_priority: 80
ik:
  ros__parameters:
    sched_priority: 80
