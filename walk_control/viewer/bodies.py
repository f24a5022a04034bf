"""The robot as the simulator sees it: the primitive shapes of ``sim_bridge.model`` posed by
forward kinematics (pinocchio, :class:`~walk_control.core.kinematics.NaoKinematics`).

The shapes are read from the very URDF text the simulator loads
(:func:`sim_bridge.model.primitive_urdf_text`: boxes, cylinders and a sphere per moving link,
fixed links merged), so the viewer shows the bodies that collide in the simulation, and a
change of the simulated model shows up here without a second table. The sole outline
(:func:`sim_bridge.model.sole_box`) gives the support polygon and the footstep outlines.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from walk_control.core.gait import Side
from walk_control.core.kinematics import NaoKinematics
from walk_control.core.robot_model import BODY_JOINTS, SOLE_FRAMES
from walk_control.core.rotations import rot_x, rot_y, rot_z

__all__ = [
    "RobotBodies",
    "Shape",
    "footprint",
    "primitive_shapes",
]


@dataclass(frozen=True)
class Shape:
    """One primitive of a link: ``kind`` box (size x, y, z) / cylinder (radius, length, along
    z) / sphere (radius,), its pose in the link frame and its colour."""

    link: str
    kind: str
    size: tuple[float, ...]
    origin: np.ndarray  # 4×4 in the link frame
    rgba: tuple[float, float, float, float]

    @property
    def name(self) -> str:
        return f"{self.link}_{self.kind}"


def _floats(text: str | None, default: str) -> tuple[float, ...]:
    return tuple(float(v) for v in (text or default).split())


def primitive_shapes() -> tuple[Shape, ...]:
    """The visual primitives of the simulator's URDF (``sim_bridge.model``), link by link."""
    from sim_bridge.model import primitive_urdf_text

    robot = ET.fromstring(primitive_urdf_text())
    shapes = []
    for link in robot.findall("link"):
        for vis in link.findall("visual"):
            geom = vis.find("geometry")
            if geom is None or not len(geom):
                continue
            g = geom[0]
            if g.tag == "box":
                size = _floats(g.get("size"), "0 0 0")
            elif g.tag == "cylinder":
                size = (float(g.get("radius", "0")), float(g.get("length", "0")))
            elif g.tag == "sphere":
                size = (float(g.get("radius", "0")),)
            else:  # meshes never occur in the primitive URDF
                continue
            o = vis.find("origin")
            xyz = _floats(o.get("xyz") if o is not None else None, "0 0 0")
            r, p, y = _floats(o.get("rpy") if o is not None else None, "0 0 0")
            T = np.eye(4)
            T[:3, :3] = rot_z(y) @ rot_y(p) @ rot_x(r)  # URDF rpy
            T[:3, 3] = xyz
            colour = vis.find("material/color")
            rgba = _floats(colour.get("rgba") if colour is not None else None, "0.7 0.7 0.7 1")
            shapes.append(Shape(str(link.get("name")), g.tag, size, T, rgba))  # type: ignore[arg-type]
    return tuple(shapes)


def footprint(side: Side) -> np.ndarray:
    """(4, 2) corners of the sole outline in the sole frame (counter-clockwise): the bottom
    face of the simulator's sole box."""
    from sim_bridge.model import SOLE_X_RANGE, SOLE_Y_RANGE_LEFT

    x0, x1 = SOLE_X_RANGE
    y0, y1 = SOLE_Y_RANGE_LEFT
    if side is Side.RIGHT:
        y0, y1 = -y1, -y0
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])


class RobotBodies:
    """Link and sole poses of one joint configuration, in the torso frame or the world."""

    def __init__(self, kin: NaoKinematics | None = None) -> None:
        self.kin = kin if kin is not None else NaoKinematics()
        self.shapes = primitive_shapes()
        model = self.kin.model
        self.links = tuple(dict.fromkeys(s.link for s in self.shapes))
        missing = [link for link in self.links if not model.existFrame(link)]
        if missing:
            raise ValueError(f"links {missing} of the simulator's model are not in the URDF")
        self._fid = {link: model.getFrameId(link) for link in self.links}
        self._sole_fid = {
            Side.LEFT: model.getFrameId(SOLE_FRAMES["left"]),
            Side.RIGHT: model.getFrameId(SOLE_FRAMES["right"]),
        }
        self._data = model.createData()

    def _fk(self, q: Sequence[float] | np.ndarray) -> None:
        """FK of ``q`` (``BODY_JOINTS`` order; NaN = not measured, taken as 0 like every
        joint the message does not name)."""
        angles = {
            name: float(v) for name, v in zip(BODY_JOINTS, q, strict=True) if math.isfinite(v)
        }
        pin.framesForwardKinematics(self.kin.model, self._data, self.kin.q_vector(angles))

    def poses(
        self, q: Sequence[float] | np.ndarray, torso_world: np.ndarray | None = None
    ) -> tuple[list[np.ndarray], dict[Side, np.ndarray]]:
        """World (or torso-frame, without ``torso_world``) poses of every shape in
        :attr:`shapes` order, and of both soles."""
        self._fk(q)
        base = np.eye(4) if torso_world is None else np.asarray(torso_world, float)
        omf = self._data.oMf
        link_world = {link: base @ omf[fid].homogeneous for link, fid in self._fid.items()}
        shapes = [link_world[s.link] @ s.origin for s in self.shapes]
        soles = {side: base @ omf[fid].homogeneous for side, fid in self._sole_fid.items()}
        return shapes, soles
