"""``/walk/zmp_reference`` (``sensor_msgs/PointCloud2``): the reference ZMP window of tick k.

``height`` 1, ``width`` N+1, point j = p_ref of sample k+j (z = 0), x/y/z float64
little-endian at offsets 0/8/16, frame ``odom``, ``header.stamp`` = t_k: an exact float64
round trip, ~30x cheaper than a ``nav_msgs/Path`` of N+1 poses.
"""

from __future__ import annotations

import array

import numpy as np
from builtin_interfaces.msg import Time
from sensor_msgs.msg import PointCloud2, PointField

from walk_control.nodes.wire.frames import ODOM_FRAME
from walk_control.nodes.wire.ranges import MAX_ZMP_SAMPLE_STEP, WORLD_EXTENT

__all__ = ["ZMP_CLOUD_FIELDS", "zmp_reference_from_cloud", "zmp_reference_to_cloud"]

#: ``/walk/zmp_reference`` point layout: x, y, z float64 at offsets 0/8/16, little-endian.
ZMP_CLOUD_FIELDS = ("x", "y", "z")
ZMP_CLOUD_POINT_STEP = 24


_ZMP_CLOUD_LAYOUT = (("x", 0), ("y", 8), ("z", 16))
_ZMP_CLOUD_FIELDS = tuple((n, o, PointField.FLOAT64, 1) for n, o in _ZMP_CLOUD_LAYOUT)


def _zmp_cloud_fields() -> list[PointField]:
    return [
        PointField(name=n, offset=8 * i, datatype=PointField.FLOAT64, count=1)
        for i, n in enumerate(ZMP_CLOUD_FIELDS)
    ]


def zmp_reference_to_cloud(ref: np.ndarray, stamp: Time) -> PointCloud2:
    """``/walk/zmp_reference``: ``height`` 1, ``width`` N+1, point j = p_ref of sample k+j
    (z = 0), float64 little-endian, frame ``odom``, ``header.stamp`` = t_k. Exact float64
    round trip; ~30x cheaper than the former ``nav_msgs/Path`` of N+1 poses."""
    ref = np.asarray(ref, dtype=float)
    if ref.ndim != 2 or ref.shape[1] != 2:
        raise ValueError(f"zmp reference must be (N+1, 2), got shape {ref.shape}")
    pts = np.zeros((ref.shape[0], 3), dtype="<f8")
    pts[:, :2] = ref
    msg = PointCloud2()
    msg.header.stamp = stamp
    msg.header.frame_id = ODOM_FRAME
    msg.height = 1
    msg.width = ref.shape[0]
    msg.fields = _zmp_cloud_fields()
    msg.is_bigendian = False
    msg.point_step = ZMP_CLOUD_POINT_STEP
    msg.row_step = ZMP_CLOUD_POINT_STEP * ref.shape[0]
    msg.data = array.array("B", pts.tobytes())  # an array skips the setter's per-byte check
    msg.is_dense = True
    return msg


def zmp_reference_from_cloud(msg: PointCloud2, expected: int) -> np.ndarray:
    """``(N+1, 2)`` reference window from ``/walk/zmp_reference`` (PointCloud2, see
    :func:`zmp_reference_to_cloud`); ``ValueError`` unless the
    layout is x/y/z float64 at 0/8/16, little-endian, point_step 24, height 1, width
    ``expected``, the data size matches and every value is finite."""
    fields = tuple((f.name, f.offset, f.datatype, f.count) for f in msg.fields)
    if fields != _ZMP_CLOUD_FIELDS:
        raise ValueError(f"zmp_reference: fields {fields} are not x/y/z float64 at 0/8/16")
    if msg.is_bigendian:
        raise ValueError("zmp_reference: big-endian data is not supported")
    if msg.height != 1 or msg.width != expected:
        raise ValueError(
            f"zmp_reference has {msg.height}x{msg.width} points, expected 1x{expected} (N+1)"
        )
    if msg.point_step != 24 or msg.row_step != 24 * msg.width:
        raise ValueError(f"zmp_reference: point_step {msg.point_step} / row_step {msg.row_step}")
    data = msg.data
    if len(data) != 24 * expected:
        raise ValueError(f"zmp_reference: {len(data)} data bytes, expected {24 * expected}")
    pts = np.frombuffer(data, dtype="<f8").reshape(expected, 3)
    ref = pts[:, :2].astype(float)  # a writable native copy
    if not (np.abs(ref) <= WORLD_EXTENT).all():  # NaN fails too
        raise ValueError(f"zmp_reference: a value non-finite or beyond ±{WORLD_EXTENT} m")
    if len(ref) > 1 and not (np.abs(np.diff(ref, axis=0)) <= MAX_ZMP_SAMPLE_STEP).all():
        raise ValueError(f"zmp_reference jumps by more than {MAX_ZMP_SAMPLE_STEP} m per sample")
    return ref
