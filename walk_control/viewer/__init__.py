"""``nao-walk view``: a browser viewer (viser) for a running walk graph or a recorded bag.

Pieces, from the bytes to the page:

- :mod:`~walk_control.viewer.topics`: the topics the viewer reads, what each one is drawn as,
  and their decoders (the walk's own ``walk_control.nodes.wire`` modules do the work);
- :mod:`~walk_control.viewer.recording`: every received message per topic, by header stamp,
  decoded on demand; filled from a bag (:mod:`~walk_control.viewer.bag_source`) or from the
  live graph (:mod:`~walk_control.viewer.live_source`);
- :mod:`~walk_control.viewer.walk_state`: what the scene shows at one time (robot bodies by
  forward kinematics, footsteps planned and taken, ZMP and CoM, support polygon, step
  modifications, fall), ROS-free and browser-free;
- :mod:`~walk_control.viewer.scene` and :mod:`~walk_control.viewer.plots`: that state as viser
  scene nodes and uPlot time plots; :mod:`~walk_control.viewer.app` serves them with the
  play / pause / speed / time-slider controls.
"""

from __future__ import annotations

__all__: list[str] = []
