"""A :class:`~walk_control.viewer.walk_state.WalkFrame` as viser scene nodes.

Every node is created once (:class:`SceneView`) and then only moved, re-shaped or hidden, so a
browser that connects later gets the current scene and a scrub is one batch of small updates.
Node names (the page's scene tree, used by the browser tests):

``/robot/<link>_<shape>``    the simulator's primitives, posed by FK on the torso pose
``/footsteps/planned``       outlines of the touchdowns still to come (left blue, right red)
``/footsteps/taken``         outlines of the touchdowns so far, as planned when they landed
``/footsteps/soles``         where the soles really were at those touchdowns (FK, ground truth)
``/footsteps/modified``      planned footsteps a step modification moved (orange)
``/modifications/arrows``    each recent modification, from the old to the new target
``/zmp/reference``           reference ZMP over the preview window (5.2), ``/zmp/reference_now``
``/zmp/model``, ``/zmp/measured``   model ZMP p̂ (5.3), measured ZMP (eq. 4.2)
``/com/model``, ``/com/measured``, ``/com/true``   CoM at c_z, ``/com/<same>_ground`` below
``/support/polygon``, ``/support/area``   support polygon (outline and translucent area)
``/fall/marker``, ``/fall/label``   marker and label at the torso where the fall was detected
"""

from __future__ import annotations

from typing import Any

import numpy as np

from walk_control.core.gait import Side
from walk_control.core.rotations import rotation_to_quaternion
from walk_control.viewer.bodies import RobotBodies, footprint
from walk_control.viewer.walk_state import Footstep, WalkFrame

__all__ = ["COLOURS", "SceneView"]

COLOURS: dict[str, tuple[int, int, int]] = {
    "left": (40, 90, 220),
    "right": (220, 50, 50),
    "modified": (255, 140, 0),
    "reference": (30, 160, 60),
    "model_zmp": (30, 60, 200),
    "measured_zmp": (0, 190, 210),
    "model_com": (20, 20, 20),
    "measured_com": (120, 120, 120),
    "true_com": (200, 0, 200),
    "support": (60, 200, 90),
    "fall": (230, 0, 0),
}
_Z_LINES = 0.002  # [m] lines drawn just above the ground
_EMPTY_SEGMENTS = np.zeros((1, 2, 3), dtype=np.float32)
_UNSET = object()


def _wxyz(T: np.ndarray) -> tuple[float, float, float, float]:
    x, y, z, w = rotation_to_quaternion(T[:3, :3])
    return (w, x, y, z)


def _rgb(rgba: tuple[float, ...]) -> tuple[int, int, int]:
    return (round(255 * rgba[0]), round(255 * rgba[1]), round(255 * rgba[2]))


def _side_colour(side: Side) -> tuple[int, int, int]:
    return COLOURS["left"] if side is Side.LEFT else COLOURS["right"]


_FOOTPRINTS = {side: footprint(side) for side in Side}


def _segments_of(
    steps: list[tuple[Side, float, float, float]], z: float = _Z_LINES
) -> tuple[np.ndarray, np.ndarray]:
    """Segments (4 per step) and per-point colours of sole outlines placed at ``(x, y, yaw)``."""
    if not steps:
        return _EMPTY_SEGMENTS, np.zeros((1, 2, 3), dtype=np.uint8)
    pose = np.array([(x, y, yaw) for _, x, y, yaw in steps])
    corners = np.stack([_FOOTPRINTS[side] for side, *_ in steps])  # (n, 4, 2)
    c, s = np.cos(pose[:, 2:3]), np.sin(pose[:, 2:3])
    px = corners[..., 0] * c - corners[..., 1] * s + pose[:, 0:1]
    py = corners[..., 0] * s + corners[..., 1] * c + pose[:, 1:2]
    pts = np.stack([px, py, np.full_like(px, z)], axis=-1)  # (n, 4, 3)
    segs = np.stack([pts, np.roll(pts, -1, axis=1)], axis=2).reshape(-1, 2, 3)
    colours = np.array([_side_colour(side) for side, *_ in steps], dtype=np.uint8)
    cols = np.broadcast_to(colours[:, None, None, :], (len(steps), 4, 2, 3)).reshape(-1, 2, 3)
    return segs.astype(np.float32), np.ascontiguousarray(cols)


def _polyline(xy: np.ndarray, z: float = _Z_LINES, closed: bool = False) -> np.ndarray:
    pts = np.column_stack([xy, np.full(len(xy), z)])
    nxt = np.roll(pts, -1, axis=0) if closed else pts[1:]
    return np.stack([pts[: len(nxt)], nxt], axis=1).astype(np.float32)


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return (
            isinstance(a, np.ndarray)
            and isinstance(b, np.ndarray)
            and a.shape == b.shape
            and bool(np.array_equal(a, b))
        )
    return bool(a == b)


class SceneView:
    """The scene of one viser server; :meth:`show` draws a frame, sending only what changed
    (a paused scene costs the browser nothing)."""

    def __init__(self, server: Any, bodies: RobotBodies | None, com_height: float) -> None:
        self.server = server
        self.bodies = bodies
        self.com_height = float(com_height)
        scene = server.scene
        scene.set_up_direction("+z")
        scene.add_grid(
            "/ground",
            width=6.0,
            height=6.0,
            plane="xy",
            cell_size=0.1,
            section_size=1.0,
            position=(1.0, 0.0, -0.001),
        )
        self.robot: list[Any] = []
        if bodies is not None:
            seen: dict[str, int] = {}
            for shape in bodies.shapes:
                base = f"/robot/{shape.link}_{shape.kind}"
                seen[base] = seen.get(base, 0) + 1
                name = base if seen[base] == 1 else f"{base}_{seen[base]}"
                colour = _rgb(shape.rgba)
                if shape.kind == "box":
                    h = scene.add_box(name, dimensions=shape.size, color=colour, visible=False)
                elif shape.kind == "cylinder":
                    r, length = shape.size
                    h = scene.add_cylinder(
                        name, radius=r, height=length, color=colour, visible=False
                    )
                else:
                    h = scene.add_icosphere(
                        name, radius=shape.size[0], color=colour, visible=False
                    )
                self.robot.append(h)
        seg = _EMPTY_SEGMENTS
        zero = np.zeros((1, 2, 3), dtype=np.uint8)
        self.planned = scene.add_line_segments(
            "/footsteps/planned", seg, zero, thickness=0.004, visible=False
        )
        self.taken = scene.add_line_segments(
            "/footsteps/taken", seg, zero, thickness=0.003, visible=False
        )
        self.soles = scene.add_line_segments(
            "/footsteps/soles", seg, zero, thickness=0.008, visible=False
        )
        self.modified = scene.add_line_segments(
            "/footsteps/modified", seg, COLOURS["modified"], thickness=0.008, visible=False
        )
        self.mod_arrows = scene.add_arrows(
            "/modifications/arrows",
            seg,
            COLOURS["modified"],
            shaft_radius=0.003,
            head_radius=0.008,
            head_length=0.012,
            visible=False,
        )
        self.reference = scene.add_line_segments(
            "/zmp/reference", seg, COLOURS["reference"], thickness=0.006, visible=False
        )
        sphere = scene.add_icosphere
        self.reference_now = sphere(
            "/zmp/reference_now", radius=0.008, color=COLOURS["reference"], visible=False
        )
        self.zmp_model = sphere(
            "/zmp/model", radius=0.008, color=COLOURS["model_zmp"], visible=False
        )
        self.zmp_measured = sphere(
            "/zmp/measured", radius=0.008, color=COLOURS["measured_zmp"], visible=False
        )
        self.com: dict[str, tuple[Any, Any]] = {}
        for key, colour in (
            ("model", COLOURS["model_com"]),
            ("measured", COLOURS["measured_com"]),
            ("true", COLOURS["true_com"]),
        ):
            ball = sphere(f"/com/{key}", radius=0.012, color=colour, visible=False)
            ground = sphere(f"/com/{key}_ground", radius=0.005, color=colour, visible=False)
            self.com[key] = (ball, ground)
        self.support_outline = scene.add_line_segments(
            "/support/polygon", seg, COLOURS["support"], thickness=0.004, visible=False
        )
        self.support_area = scene.add_mesh_simple(
            "/support/area",
            vertices=np.zeros((3, 3), dtype=np.float32),
            faces=np.array([[0, 1, 2]], dtype=np.uint32),
            color=COLOURS["support"],
            opacity=0.35,
            side="double",
            visible=False,
        )
        self.fall_marker = sphere(
            "/fall/marker", radius=0.03, color=COLOURS["fall"], visible=False
        )
        self.fall_label = scene.add_label("/fall/label", "FALL", visible=False)
        self._sent: dict[tuple[int, str], Any] = {}
        server.initial_camera.position = (-0.6, -1.2, 0.8)
        server.initial_camera.look_at = (0.3, 0.0, 0.15)

    def _set(self, handle: Any, attr: str, value: Any) -> None:
        """``handle.attr = value`` unless that is what the browser has already."""
        key = (id(handle), attr)
        old = self._sent.get(key, _UNSET)
        if old is not _UNSET and _same(old, value):
            return
        setattr(handle, attr, value)
        self._sent[key] = value

    # -- drawing ---------------------------------------------------------------------------
    def show(self, f: WalkFrame) -> None:
        """Move every node to frame ``f`` (one batch for the browser)."""
        with self.server.atomic():
            self._robot(f)
            self._footsteps(f)
            self._zmp_com(f)
            self._support(f)
            self._fall(f)

    def _robot(self, f: WalkFrame) -> None:
        if f.shapes is None:
            for h in self.robot:
                self._set(h, "visible", False)
            return
        for h, T in zip(self.robot, f.shapes, strict=True):
            self._set(h, "position", tuple(T[:3, 3]))
            self._set(h, "wxyz", _wxyz(T))
            self._set(h, "visible", True)

    def _set_segments(self, handle: Any, segs: np.ndarray, cols: Any = None) -> None:
        if cols is not None:
            self._set(handle, "colors", cols)
        self._set(handle, "points", segs)

    def _footsteps(self, f: WalkFrame) -> None:
        moved = {(m.side, m.k_touchdown) for m in f.modifications}
        planned = [(s.side, s.x, s.y, s.yaw) for s in f.planned]
        segs, cols = _segments_of(planned)
        self._set_segments(self.planned, segs, cols)
        self._set(self.planned, "visible", bool(planned))
        taken = [(s.planned.side, s.planned.x, s.planned.y, s.planned.yaw) for s in f.landed]
        segs, cols = _segments_of(taken)
        self._set_segments(self.taken, segs, cols)
        self._set(self.taken, "visible", bool(taken))
        soles = [
            (s.planned.side, s.actual[0], s.actual[1], s.actual[3]) for s in f.landed if s.actual
        ]
        segs, cols = _segments_of(soles, z=2 * _Z_LINES)
        self._set_segments(self.soles, segs, cols)
        self._set(self.soles, "visible", bool(soles))
        steps: dict[tuple[Side, int], Footstep] = {(s.side, s.k): s for s in f.planned}
        steps.update({(s.planned.side, s.planned.k): s.planned for s in f.landed})
        mod = [(s.side, s.x, s.y, s.yaw) for key, s in steps.items() if key in moved]
        segs, _ = _segments_of(mod, z=3 * _Z_LINES)
        self._set_segments(self.modified, segs)
        self._set(self.modified, "visible", bool(mod))
        arrows = [
            [[*m.old_xy, 0.01], [*m.new_xy, 0.01]]
            for m in f.modifications
            if m.old_xy is not None and m.shift > 0
        ]
        if arrows:
            self._set(self.mod_arrows, "points", np.array(arrows, dtype=np.float32))
        self._set(self.mod_arrows, "visible", bool(arrows))

    def _place(self, handle: Any, xy: np.ndarray | None, z: float) -> None:
        if xy is None:
            self._set(handle, "visible", False)
            return
        self._set(handle, "position", (float(xy[0]), float(xy[1]), z))
        self._set(handle, "visible", True)

    def _zmp_com(self, f: WalkFrame) -> None:
        if f.zmp_ref is not None and len(f.zmp_ref) >= 2:
            self._set(self.reference, "points", _polyline(f.zmp_ref))
            self._set(self.reference, "visible", True)
        else:
            self._set(self.reference, "visible", False)
        self._place(self.reference_now, None if f.zmp_ref is None else f.zmp_ref[0], 0.004)
        self._place(self.zmp_model, f.zmp_model, 0.006)
        self._place(self.zmp_measured, f.zmp_measured, 0.006)
        true_xy = None if f.com_true is None else f.com_true[:2]
        true_z = self.com_height if f.com_true is None else float(f.com_true[2])
        for key, xy, z in (
            ("model", f.com_model, self.com_height),
            ("measured", f.com_measured, self.com_height),
            ("true", true_xy, true_z),
        ):
            ball, ground = self.com[key]
            self._place(ball, xy, z)
            self._place(ground, xy, 0.004)

    def _support(self, f: WalkFrame) -> None:
        poly = f.support
        if poly is None or len(poly) < 3:
            self._set(self.support_outline, "visible", False)
            self._set(self.support_area, "visible", False)
            return
        self._set(self.support_outline, "points", _polyline(poly, closed=True))
        verts = np.column_stack([poly, np.full(len(poly), 0.001)]).astype(np.float32)
        faces = np.array([[0, i, i + 1] for i in range(1, len(poly) - 1)], dtype=np.uint32)
        self._set(self.support_area, "vertices", verts)
        self._set(self.support_area, "faces", faces)
        self._set(self.support_outline, "visible", True)
        self._set(self.support_area, "visible", True)

    def _fall(self, f: WalkFrame) -> None:
        show = f.fallen and f.torso is not None
        if show:
            p = f.torso[:3, 3]
            self._set(self.fall_marker, "position", tuple(p))
            self._set(self.fall_label, "position", (float(p[0]), float(p[1]), float(p[2]) + 0.15))
            self._set(self.fall_label, "text", f"FALL at t = {f.fall_stamp * 1e-9:.2f} s")
        self._set(self.fall_marker, "visible", show)
        self._set(self.fall_label, "visible", show)
