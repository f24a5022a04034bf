"""A PyBullet-ready Nao model: qibullet's ``nao.urdf`` with primitive shapes instead of meshes.

The mesh archive is licence-locked and never opened. This module rewrites the URDF *text*:
every ``<visual>``/``<collision>`` element is dropped and replaced by boxes, cylinders and
spheres; all ``<inertial>`` elements, joints and limits stay as they are, so masses, inertias
and kinematics are the URDF's. The sole boxes lie around ``l_sole``/``r_sole`` (bottom face on
the sole plane) and cover the four FSR frames of each foot. The root ``base_link`` (mass 1e-10,
zero inertia, fixed to ``torso``) is removed so that ``torso`` is PyBullet's base; the frames
coincide (contracts: robot coordinates = ``torso`` = ``base_link``). Hands and fingers (not
in ``BODY_JOINTS``) become fixed joints held at 0, and every fixed-joint child (sensor frames,
fingers, soles) is merged into its moving parent with exact mass, CoM and inertia, leaving the
24 body joints: 3x fewer bodies for PyBullet. Sensor frames are recovered from the original
URDF by :func:`fixed_frame_offsets`.

Model error of §6.4: ``left_sole_extra`` makes the simulated left sole box thicker (downwards)
while the kinematic URDF the controller loads stays unchanged.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from walk_control.core.robot_model import BODY_JOINTS, nao_urdf_path
from walk_control.core.rotations import rot_x, rot_y, rot_z

# Nao sole outline around the sole frame (left foot; the right one is mirrored in y) [m].
# The FSR frames lie at x in [-0.0303, 0.0703], y in [-0.0231, 0.0299] (left foot).
SOLE_X_RANGE: tuple[float, float] = (-0.055, 0.105)
SOLE_Y_RANGE_LEFT: tuple[float, float] = (-0.040, 0.050)
SOLE_THICKNESS = 0.015  # [m] box height above the sole plane (ankle is 45 mm above)
SOLE_Z_IN_ANKLE = -0.04511  # l_sole origin in the l_ankle frame (URDF)

# (link, shape, size, xyz origin, rgba, collide). Sizes: box (x,y,z), cylinder (r, length),
# sphere (r,). Only feet, shins, thighs, torso and head collide (with the ground/obstacles;
# self-collision is off in the world).
_PRIMITIVES: list[tuple[str, str, tuple[float, ...], tuple[float, float, float], str, bool]] = [
    ("torso", "box", (0.085, 0.13, 0.17), (-0.005, 0.0, 0.035), "0.9 0.9 0.92 1", True),
    ("Head", "sphere", (0.062,), (-0.005, 0.0, 0.055), "0.95 0.95 0.95 1", True),
    ("LThigh", "cylinder", (0.028, 0.075), (0.0, 0.0, -0.05), "0.2 0.4 0.9 1", True),
    ("RThigh", "cylinder", (0.028, 0.075), (0.0, 0.0, -0.05), "0.2 0.4 0.9 1", True),
    ("LTibia", "cylinder", (0.026, 0.07), (0.0, 0.0, -0.05), "0.9 0.9 0.92 1", True),
    ("RTibia", "cylinder", (0.026, 0.07), (0.0, 0.0, -0.05), "0.9 0.9 0.92 1", True),
    ("LBicep", "cylinder", (0.02, 0.07), (0.05, 0.0, 0.0), "0.2 0.4 0.9 1", False),
    ("RBicep", "cylinder", (0.02, 0.07), (0.05, 0.0, 0.0), "0.2 0.4 0.9 1", False),
    ("LForeArm", "cylinder", (0.018, 0.06), (0.03, 0.0, 0.0), "0.9 0.9 0.92 1", False),
    ("RForeArm", "cylinder", (0.018, 0.06), (0.03, 0.0, 0.0), "0.9 0.9 0.92 1", False),
]
# Cylinders along the arm point along x (PyBullet cylinders are along z): rotate by 90° about y.
_ARM_LINKS = {"LBicep", "RBicep", "LForeArm", "RForeArm"}


@dataclass(frozen=True)
class SoleBox:
    """The collision box of one sole in its ankle frame: centre and full size [m]."""

    link: str
    center: tuple[float, float, float]
    size: tuple[float, float, float]

    @property
    def bottom_z_in_sole(self) -> float:
        """Height of the box's bottom face in the sole frame (0, or −extra for §6.4)."""
        return self.center[2] - self.size[2] / 2.0 - SOLE_Z_IN_ANKLE


def sole_box(side: str, extra: float = 0.0) -> SoleBox:
    """Sole box of ``side`` ("left"/"right"); ``extra`` thickens it downwards (§6.4)."""
    y0, y1 = SOLE_Y_RANGE_LEFT
    if side == "right":
        y0, y1 = -y1, -y0
    elif side != "left":
        raise ValueError(f"side must be 'left' or 'right', got {side!r}")
    x0, x1 = SOLE_X_RANGE
    h = SOLE_THICKNESS + extra
    zc = SOLE_Z_IN_ANKLE - extra + h / 2.0
    link = "l_ankle" if side == "left" else "r_ankle"
    return SoleBox(link, ((x0 + x1) / 2, (y0 + y1) / 2, zc), (x1 - x0, y1 - y0, h))


def _geometry(parent: ET.Element, shape: str, size: tuple[float, ...]) -> None:
    geom = ET.SubElement(parent, "geometry")
    if shape == "box":
        ET.SubElement(geom, "box", size=" ".join(f"{s:.6g}" for s in size))
    elif shape == "cylinder":
        ET.SubElement(geom, "cylinder", radius=f"{size[0]:.6g}", length=f"{size[1]:.6g}")
    elif shape == "sphere":
        ET.SubElement(geom, "sphere", radius=f"{size[0]:.6g}")
    else:  # pragma: no cover - table above is fixed
        raise ValueError(shape)


def _add_shape(
    link: ET.Element,
    shape: str,
    size: tuple[float, ...],
    xyz: tuple[float, float, float],
    rgba: str,
    collide: bool,
    rpy: str = "0 0 0",
) -> None:
    vis = ET.SubElement(link, "visual")
    ET.SubElement(vis, "origin", rpy=rpy, xyz=" ".join(f"{v:.6g}" for v in xyz))
    _geometry(vis, shape, size)
    mat = ET.SubElement(vis, "material", name=f"mat_{link.get('name')}")
    ET.SubElement(mat, "color", rgba=rgba)
    if collide:
        col = ET.SubElement(link, "collision")
        ET.SubElement(col, "origin", rpy=rpy, xyz=" ".join(f"{v:.6g}" for v in xyz))
        _geometry(col, shape, size)


def _inertial(link: ET.Element) -> tuple[float, np.ndarray, np.ndarray]:
    """(mass, com, inertia about the com) of a link in the link's frame."""
    el = link.find("inertial")
    if el is None:
        return 0.0, np.zeros(3), np.zeros((3, 3))
    m = float(el.find("mass").get("value"))  # type: ignore[union-attr]
    o = el.find("origin")
    xyz = np.array(
        [float(v) for v in (o.get("xyz", "0 0 0") if o is not None else "0 0 0").split()]
    )
    rpy = [float(v) for v in (o.get("rpy", "0 0 0") if o is not None else "0 0 0").split()]
    i = el.find("inertia")
    g = {k: float(i.get(k, "0")) for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")}  # type: ignore[union-attr]
    inertia = np.array(
        [
            [g["ixx"], g["ixy"], g["ixz"]],
            [g["ixy"], g["iyy"], g["iyz"]],
            [g["ixz"], g["iyz"], g["izz"]],
        ]
    )
    R = _rpy_matrix(tuple(rpy))  # type: ignore[arg-type]
    return m, xyz, R @ inertia @ R.T


def _set_inertial(link: ET.Element, m: float, com: np.ndarray, inertia: np.ndarray) -> None:
    old = link.find("inertial")
    if old is not None:
        link.remove(old)
    el = ET.SubElement(link, "inertial")
    ET.SubElement(el, "mass", value=repr(m))
    ET.SubElement(el, "origin", rpy="0 0 0", xyz=" ".join(repr(float(v)) for v in com))
    ET.SubElement(
        el,
        "inertia",
        ixx=repr(float(inertia[0, 0])),
        ixy=repr(float(inertia[0, 1])),
        ixz=repr(float(inertia[0, 2])),
        iyy=repr(float(inertia[1, 1])),
        iyz=repr(float(inertia[1, 2])),
        izz=repr(float(inertia[2, 2])),
    )


def _merge_fixed_links(robot: ET.Element) -> None:
    """Merge every fixed-joint child into its parent, combining mass, CoM and inertia exactly
    (parallel-axis theorem). PyBullet's own URDF_MERGE_FIXED_LINKS drops the inertial origins
    (checked with 3.2.7), so we do it in the URDF text; sensor frames are recovered by
    :func:`fixed_frame_offsets`.
    """
    links = {el.get("name"): el for el in robot.findall("link")}
    while True:
        fixed = [j for j in robot.findall("joint") if j.get("type") == "fixed"]
        children = {j.find("parent").get("link") for j in robot.findall("joint")}  # type: ignore[union-attr]
        # merge leaves first: a fixed child that is nobody's parent
        leaf = next((j for j in fixed if j.find("child").get("link") not in children), None)  # type: ignore[union-attr]
        if leaf is None:
            return
        parent = links[leaf.find("parent").get("link")]  # type: ignore[union-attr]
        child = links.pop(leaf.find("child").get("link"))  # type: ignore[union-attr]
        o = leaf.find("origin")
        xyz = (
            np.array([float(v) for v in o.get("xyz", "0 0 0").split()])
            if o is not None
            else np.zeros(3)
        )
        rpy = [float(v) for v in o.get("rpy", "0 0 0").split()] if o is not None else [0, 0, 0]
        R = _rpy_matrix(tuple(rpy))  # type: ignore[arg-type]
        m1, c1, I1 = _inertial(parent)
        m2, c2, I2 = _inertial(child)
        c2 = xyz + R @ c2
        I2 = R @ I2 @ R.T
        m = m1 + m2
        if m2 > 0:
            c = (m1 * c1 + m2 * c2) / m
            inertia = np.zeros((3, 3))
            for mi, ci, Ii in ((m1, c1, I1), (m2, c2, I2)):
                d = ci - c
                inertia += Ii + mi * (np.dot(d, d) * np.eye(3) - np.outer(d, d))
            _set_inertial(parent, m, c, inertia)
        robot.remove(leaf)
        robot.remove(child)


def primitive_urdf_text(left_sole_extra: float = 0.0, right_sole_extra: float = 0.0) -> str:
    """The rewritten URDF text (see module docstring)."""
    tree = ET.parse(nao_urdf_path())
    robot = tree.getroot()
    # Drop the massless root base_link and its fixed joint: torso becomes the root.
    for el in list(robot):
        if el.tag == "link" and el.get("name") == "base_link":
            robot.remove(el)
        elif el.tag == "joint" and el.get("name") == "base_link_fixedjoint":
            robot.remove(el)
        elif el.tag in ("transmission", "material"):
            robot.remove(el)
    # Hands and fingers are held at 0: a fixed joint holds them exactly (mass kept).
    for el in robot:
        if el.tag == "joint" and el.get("type") == "revolute":
            if el.get("name") not in BODY_JOINTS:
                el.set("type", "fixed")
                for child in list(el):
                    if child.tag in ("mimic", "limit", "axis"):
                        el.remove(child)
    _merge_fixed_links(robot)
    links = {el.get("name"): el for el in robot if el.tag == "link"}
    for link in links.values():
        for child in list(link):
            if child.tag in ("visual", "collision"):
                link.remove(child)
    for name, shape, size, xyz, rgba, collide in _PRIMITIVES:
        rpy = "0 1.5707963 0" if name in _ARM_LINKS else "0 0 0"
        _add_shape(links[name], shape, size, xyz, rgba, collide, rpy)
    for side, extra in (("left", left_sole_extra), ("right", right_sole_extra)):
        box = sole_box(side, extra)
        _add_shape(links[box.link], "box", box.size, box.center, "0.95 0.55 0.1 1", True)
        # ankle block (visual only)
        _add_shape(
            links[box.link],
            "box",
            (0.07, 0.05, 0.03),
            (0.0, box.center[1], -0.025),
            "0.9 0.9 0.92 1",
            False,
        )
    return ET.tostring(robot, encoding="unicode")


def cache_dir() -> Path:
    """Directory for generated model files (``$WALK_CONTROL_CACHE`` or the temp dir)."""
    base = os.environ.get("WALK_CONTROL_CACHE") or os.path.join(
        tempfile.gettempdir(), f"walk_control_{os.getuid()}"
    )
    path = Path(base) / "sim_model"
    path.mkdir(parents=True, exist_ok=True)
    return path


def primitive_urdf_path(left_sole_extra: float = 0.0, right_sole_extra: float = 0.0) -> Path:
    """Write (once, content-addressed) and return the primitive-shape URDF."""
    text = primitive_urdf_text(left_sole_extra, right_sole_extra)
    digest = hashlib.sha1(text.encode()).hexdigest()[:12]
    path = cache_dir() / f"nao_primitives_{digest}.urdf"
    if not path.is_file():
        tmp = path.with_suffix(f".tmp{os.getpid()}")
        tmp.write_text(text)
        os.replace(tmp, path)  # atomic: parallel test processes may race
    return path


def _rpy_matrix(rpy: tuple[float, float, float]) -> np.ndarray:
    """URDF ``rpy``: ``Rz(y) Ry(p) Rx(r)`` as the product of the elementary rotations."""
    r, p, y = rpy
    return rot_z(y) @ rot_y(p) @ rot_x(r)


def fixed_frame_offsets(frames: tuple[str, ...]) -> dict[str, tuple[str, np.ndarray]]:
    """For each frame: (moving link it is rigidly attached to, 4×4 pose in that link's frame).

    PyBullet merges fixed links (``URDF_MERGE_FIXED_LINKS``, 3× faster), so sensor frames such
    as the FSRs and the IMU are recovered from the original URDF's fixed-joint chain.
    """
    robot = ET.parse(nao_urdf_path()).getroot()
    parent_joint = {}
    for j in robot.findall("joint"):
        parent_joint[j.find("child").get("link")] = j
    out: dict[str, tuple[str, np.ndarray]] = {}
    for frame in frames:
        T = np.eye(4)
        link = frame
        while link in parent_joint and link != "torso":
            j = parent_joint[link]
            if j.get("type") != "fixed" or j.get("name") == "base_link_fixedjoint":
                break
            o = j.find("origin")
            xyz = tuple(float(v) for v in o.get("xyz", "0 0 0").split())
            rpy = tuple(float(v) for v in o.get("rpy", "0 0 0").split())
            J = np.eye(4)
            J[:3, :3] = _rpy_matrix(rpy)  # type: ignore[arg-type]
            J[:3, 3] = xyz
            T = J @ T
            link = j.find("parent").get("link")
        out[frame] = (link, T)
    return out


def urdf_joint_limits() -> dict[str, tuple[float, float]]:
    """Position limits [rad] of the body joints from the URDF text (no PyBullet needed)."""
    robot = ET.parse(nao_urdf_path()).getroot()
    out: dict[str, tuple[float, float]] = {}
    for j in robot.findall("joint"):
        lim = j.find("limit")
        if j.get("name") in BODY_JOINTS and lim is not None:
            out[j.get("name")] = (float(lim.get("lower")), float(lim.get("upper")))  # type: ignore[index,arg-type]
    return out
