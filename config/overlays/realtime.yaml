# Real-time mode: the bridge steps on the wall clock (100 Hz) instead of waiting for commands.
# An overlay on top of config/*.yaml (not loaded by default):
#   nao-walk up --realtime            (or: --ros-args --params-file config/overlays/realtime.yaml)
# sched_priority: SCHED_FIFO priority of the node's process (walk_control.nodes.sched; 0 = off).
# The sensor-to-command chain ranks first, then the bridge (it simulates the next period while
# the chain computes), then the pattern generator, which plans a tick ahead.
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
