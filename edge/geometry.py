"""Planar rectangle geometry shared by the model, the fit and the simulator.

A rectangle is given by its centre ``(cx, cy)``, its full size ``(sx, sy)``
along its own axes and its yaw (radians, counter-clockwise). All functions
broadcast over leading dimensions and are pure numpy.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]

# Unit corners in a fixed counter-clockwise order.
_UNIT_CORNERS = np.array([[-0.5, -0.5], [0.5, -0.5], [0.5, 0.5], [-0.5, 0.5]])


def rotation_2d(yaw: ArrayLike) -> FloatArray:
    """Rotation matrices, shape ``(..., 2, 2)``, for yaw angles in radians."""
    yaw = np.asarray(yaw, dtype=float)
    c, s = np.cos(yaw), np.sin(yaw)
    out = np.empty((*yaw.shape, 2, 2))  # filled in place: four times faster than np.stack
    out[..., 0, 0], out[..., 0, 1], out[..., 1, 0], out[..., 1, 1] = c, -s, s, c
    return out


def rect_corners(center: ArrayLike, size: ArrayLike, yaw: ArrayLike) -> FloatArray:
    """Corners of rectangles, shape ``(..., 4, 2)``, counter-clockwise."""
    center = np.asarray(center, dtype=float)
    size = np.asarray(size, dtype=float)
    local = _UNIT_CORNERS * size[..., None, :]
    rot = rotation_2d(yaw)
    return center[..., None, :] + np.einsum("...ij,...kj->...ki", rot, local)


def to_local(points: ArrayLike, center: ArrayLike, yaw: ArrayLike) -> FloatArray:
    """Express points in rectangles' own frames.

    Parameters
    ----------
    points : (N, 2)
    center : (K, 2)
    yaw : (K,)

    Returns
    -------
    (K, N, 2) coordinates along each rectangle's own x and y axes.
    """
    points = np.asarray(points, dtype=float)
    center = np.asarray(center, dtype=float)
    yaw = np.asarray(yaw, dtype=float)
    c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
    dx = points[None, :, 0] - center[:, None, 0]
    dy = points[None, :, 1] - center[:, None, 1]
    return np.stack([c * dx + s * dy, -s * dx + c * dy], -1)


def points_in_rects(
    points: ArrayLike, center: ArrayLike, size: ArrayLike, yaw: ArrayLike, margin: float = 0.0
) -> NDArray[np.bool_]:
    """Point-in-rectangle test (the paper's ``inrect``, eq. 12).

    Returns a ``(K, N)`` boolean array: point ``n`` lies in rectangle ``k``
    grown by ``margin`` on every side (a negative margin shrinks it).
    """
    local = to_local(points, center, yaw)
    half = np.asarray(size, dtype=float)[:, None, :] / 2 + margin
    return np.all(np.abs(local) <= half, axis=-1)


def rect_penetration(
    center_a: ArrayLike,
    size_a: ArrayLike,
    yaw_a: ArrayLike,
    center_b: ArrayLike,
    size_b: ArrayLike,
    yaw_b: ArrayLike,
) -> FloatArray:
    """Penetration depth of rectangle pairs by the separating-axis theorem.

    For two convex polygons the projections onto the four edge normals all
    overlap if and only if the polygons intersect; the smallest overlap is the
    distance one must move them apart. This covers every case of the paper's
    Fig. 11: edge or corner contact (a, b) gives 0; overlaps with corners
    inside (c, d), containment without crossing edges (e) and the cross
    without any corner inside (f) all give a positive depth. Separated
    rectangles give a negative value (minus the gap along the best axis).

    Inputs broadcast (centres and sizes end in a dimension of 2); returns
    the depth in the units of the inputs.
    """
    ca, cb = np.asarray(center_a, dtype=float), np.asarray(center_b, dtype=float)
    ha, hb = np.asarray(size_a, dtype=float) / 2, np.asarray(size_b, dtype=float) / 2
    ya, yb = np.asarray(yaw_a, dtype=float), np.asarray(yaw_b, dtype=float)
    ax, ay = np.cos(ya), np.sin(ya)  # A's x axis; its y axis is (-ay, ax)
    bx, by = np.cos(yb), np.sin(yb)
    dx, dy = cb[..., 0] - ca[..., 0], cb[..., 1] - ca[..., 1]
    # Cosines between the axes of A and B: |a_x.b_x| = |a_y.b_y|, |a_x.b_y| = |a_y.b_x|.
    cos_ab = np.abs(ax * bx + ay * by)
    sin_ab = np.abs(ax * by - ay * bx)
    hax, hay, hbx, hby = ha[..., 0], ha[..., 1], hb[..., 0], hb[..., 1]
    overlaps = [
        hax + hbx * cos_ab + hby * sin_ab - np.abs(dx * ax + dy * ay),  # A's x axis
        hay + hbx * sin_ab + hby * cos_ab - np.abs(-dx * ay + dy * ax),  # A's y axis
        hbx + hax * cos_ab + hay * sin_ab - np.abs(dx * bx + dy * by),  # B's x axis
        hby + hax * sin_ab + hay * cos_ab - np.abs(-dx * by + dy * bx),  # B's y axis
    ]
    return np.minimum(np.minimum(overlaps[0], overlaps[1]), np.minimum(overlaps[2], overlaps[3]))


def wrap_half_turn_deg(angle_deg: ArrayLike) -> FloatArray:
    """Wrap angles to (-90, 90] degrees: a rectangle looks the same turned by 180°."""
    a = np.asarray(angle_deg, dtype=float)
    wrapped = -(np.mod(-a + 90.0, 180.0) - 90.0)
    return wrapped


def wrap_full_turn_deg(angle_deg: ArrayLike) -> FloatArray:
    """Wrap angles to (-180, 180] degrees."""
    a = np.asarray(angle_deg, dtype=float)
    return -(np.mod(-a + 180.0, 360.0) - 180.0)


def segments_hit_rect(
    start: ArrayLike,
    end: ArrayLike,
    center: ArrayLike,
    size: ArrayLike,
    yaw: ArrayLike,
    shrink: float = 0.0,
) -> NDArray[np.bool_]:
    """Whether 2-D segments ``start → end`` cross rectangles (Liang–Barsky clipping).

    Inputs broadcast: ``start``, ``end`` and ``center`` end in a dimension of
    2, ``size`` too, ``yaw`` has none. The rectangle is shrunk by ``shrink``
    on every side, so that grazing an edge does not count.
    """
    start, end, center = (np.asarray(a, dtype=float) for a in (start, end, center))
    half = np.asarray(size, dtype=float) / 2 - shrink
    yaw = np.asarray(yaw, dtype=float)
    c, s = np.cos(yaw)[..., None], np.sin(yaw)[..., None]

    def local(p: FloatArray) -> FloatArray:
        d = p - center
        return np.concatenate(
            [c * d[..., :1] + s * d[..., 1:], -s * d[..., :1] + c * d[..., 1:]], -1
        )

    p0, p1 = local(start), local(end)
    d = p1 - p0
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        t1 = (-half - p0) / d
        t2 = (half - p0) / d
    parallel = d == 0
    inside_slab = np.abs(p0) <= half
    t_in = np.where(parallel, np.where(inside_slab, -np.inf, np.inf), np.minimum(t1, t2))
    t_out = np.where(parallel, np.where(inside_slab, np.inf, -np.inf), np.maximum(t1, t2))
    enter = np.maximum(t_in.max(-1), 0.0)
    leave = np.minimum(t_out.min(-1), 1.0)
    return np.asarray((enter <= leave) & np.all(half > 0, axis=-1))


def ray_boxes(
    origin: ArrayLike,
    dirs: ArrayLike,
    center: ArrayLike,
    half: ArrayLike,
    yaw: ArrayLike,
    z_lo: ArrayLike,
    z_hi: ArrayLike,
    with_axis: bool = True,
) -> tuple[FloatArray, NDArray[np.intp] | None]:
    """Entry distance of rays into upright boxes (slab method).

    Parameters
    ----------
    origin : (3,) start of every ray
    dirs : (M, 3) unit directions
    center, half : (B, 2) footprint centre and half size of each box
    yaw : (B,) rad; z_lo, z_hi : (B,) bottom and top heights

    Returns
    -------
    t : (B, M) distance to where each ray enters each box (inf: it misses,
        or starts inside); axis : (B, M) which face it enters through
        (0, 1: the box's x or y sides, 2: top or bottom); None unless
        ``with_axis``.
    """
    o = np.asarray(origin, dtype=float)
    d = np.asarray(dirs, dtype=float)
    center = np.asarray(center, dtype=float)
    half = np.asarray(half, dtype=float)
    yaw = np.asarray(yaw, dtype=float)
    c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
    rx, ry = o[0] - center[:, 0:1], o[1] - center[:, 1:2]
    o_local = [c * rx + s * ry, -s * rx + c * ry, np.full_like(rx, o[2])]
    d_local = [
        c * d[:, 0] + s * d[:, 1],
        -s * d[:, 0] + c * d[:, 1],
        np.broadcast_to(d[:, 2], (len(center), len(d))),
    ]
    lows = [-half[:, 0:1], -half[:, 1:2], np.asarray(z_lo, dtype=float)[:, None]]
    highs = [half[:, 0:1], half[:, 1:2], np.asarray(z_hi, dtype=float)[:, None]]
    near, far = [], []
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        for oa, da, lo, hi in zip(o_local, d_local, lows, highs, strict=True):
            t1, t2 = (lo - oa) / da, (hi - oa) / da
            inside = (oa >= lo) & (oa <= hi)
            near.append(np.where(da == 0, np.where(inside, -np.inf, np.inf), np.minimum(t1, t2)))
            far.append(np.where(da == 0, np.where(inside, np.inf, -np.inf), np.maximum(t1, t2)))
    t_near = np.maximum(np.maximum(near[0], near[1]), near[2])
    t_far = np.minimum(np.minimum(far[0], far[1]), far[2])
    hit = (t_near <= t_far) & (t_near > 0)
    axis = np.argmax(np.stack(near), axis=0) if with_axis else None
    return np.where(hit, t_near, np.inf), axis
