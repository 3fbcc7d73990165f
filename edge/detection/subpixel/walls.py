"""Side walls the camera sees: where an edge leaves no mixed pixels, the wall's points fix it.

Where a face's side wall faces the camera and no face at least as high abuts
it, the depth runs on smoothly from the face down the wall, so the edge leaves
no mixed pixel there and its coverage says little (:func:`in_wall_band` marks
those pixels, the edge fit leaves them out). Instead the points on such a
wall lie on the plane through the edge: their ground position says where the
edge is (:func:`wall_points`), one row of the fit each.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from edge.detection.params import RefineParams
from edge.detection.subpixel import kernel
from edge.detection.subpixel.levels import Faces, Level
from edge.detection.subpixel.scan import Scan
from edge.geometry import FloatArray

# A wall counts as hidden when a face at least as high lies this far beyond its edge.
PROBE_MM = 30.0
# A wall whose shadow on its face's plane is narrower than this is not seen (mm).
MIN_SHADOW_MM = 2.0
# Wall points lie within a footprint and this much of the wall's plane.
WALL_REACH_MM = 10.0
# A present face abuts another when its top is no more than this lower (mm).
ABUT_MM = 1.0
# A probe this close outside a face's outline is on it (mm): on parcels packed edge to edge
# the probes meet a neighbour's edge exactly, where rounding would decide.
TOUCH_MM = 0.5


def wall_shadows(
    scan: Scan,
    faces: Faces,
    levels: list[Level],
    centers: FloatArray,
    yaws: FloatArray,
    present: NDArray[np.bool_],
) -> tuple[FloatArray, FloatArray]:
    """How far each face's side walls (+u, -u, +v, -v) reach out on its plane, and how tall.

    A wall is seen when it faces the camera and no present face at least as
    high abuts it (tested at three points just beyond the edge; a point within
    :data:`TOUCH_MM` of a face's outline is on it). It reaches
    down to the highest present face beyond its middle (a lower neighbour),
    else to the parcel's foot.

    Returns
    -------
    shadow : (n, 4) width of the wall on the face's plane, mm (0: unseen)
    visible : (n, 4) height of the wall the camera can see, mm
    """
    c, s = np.cos(yaws), np.sin(yaws)
    heights = np.where(faces.level >= 0, faces.height, 0.0)
    others = np.flatnonzero(present)
    fast = kernel.compiled()
    if fast is not None:
        f = kernel.floats
        shadow: FloatArray
        shadow, visible = fast.wall_shadows(
            f(scan.camera), f(centers), f(c), f(s), f(faces.half), heights, f(faces.wall),
            kernel.ints(others), PROBE_MM, ABUT_MM, TOUCH_MM,
        )  # fmt: skip
        return shadow, visible
    normals = np.stack(
        [np.stack(n, -1) for n in ((c, s), (-c, -s), (-s, c), (s, -c))], axis=1
    )  # (n, 4, 2) outward normals of the +u, -u, +v, -v edges
    along = normals[:, [2, 3, 1, 0]]  # a direction along each edge
    half = np.stack([faces.half[:, 0], faces.half[:, 0], faces.half[:, 1], faces.half[:, 1]], 1)
    length = np.stack([faces.half[:, 1], faces.half[:, 1], faces.half[:, 0], faces.half[:, 0]], 1)
    mids = centers[:, None, :] + normals * half[..., None]
    toward = np.einsum("nkd,nkd->nk", normals, scan.camera[:2] - mids)
    visible = np.repeat(faces.wall[:, None], 4, axis=1)
    if others.size:
        probes = (
            mids[:, :, None, :]
            + normals[:, :, None, :] * PROBE_MM
            + along[:, :, None, :] * (length[..., None, None] * np.array([-0.5, 0.0, 0.5])[:, None])
        ).reshape(-1, 2)
        u, v = kernel.local(probes, centers[others], yaws[others])
        inside = (np.abs(u) <= faces.half[others, 0] + TOUCH_MM) & (
            np.abs(v) <= faces.half[others, 1] + TOUCH_MM
        )
        edge_height = np.repeat(heights, 12)[:, None]
        tall = heights[others][None, :] >= edge_height - ABUT_MM
        abutted = (inside & tall).any(axis=1).reshape(-1, 4, 3).all(axis=2)
        # The highest lower face beyond each edge's middle: the wall stands on it.
        lower = np.where(inside & ~tall, heights[others][None, :], -np.inf).max(axis=1)
        beyond = lower.reshape(-1, 4, 3)[:, :, 1]
        visible = np.where(
            np.isfinite(beyond), np.minimum(visible, heights[:, None] - beyond), visible
        )
        visible = np.where(abutted, 0.0, visible)
    drop = scan.camera[2] - heights[:, None] + visible
    shadow = np.maximum(toward, 0.0) * visible / np.maximum(drop, 1.0)
    return shadow, visible


def in_wall_band(
    u: FloatArray, v: FloatArray, half: FloatArray, shadow: FloatArray, margin: float
) -> NDArray[np.bool_]:
    """(K, F) pixels near a face edge whose side wall is seen (see :func:`wall_shadows`)."""
    hu, hv = half[None, :, 0], half[None, :, 1]
    bands = [(u - hu, np.abs(v) - hv), (-u - hu, np.abs(v) - hv)]
    bands += [(v - hv, np.abs(u) - hu), (-v - hv, np.abs(u) - hu)]
    out = np.zeros(u.shape, dtype=bool)
    for k, (out_dist, side) in enumerate(bands):
        sh = shadow[None, :, k]
        seen = sh > MIN_SHADOW_MM
        out |= seen & (out_dist >= -margin) & (out_dist <= sh + margin) & (side <= margin)
    return out


def wall_points(
    scan: Scan,
    faces: Faces,
    levels: list[Level],
    centers: FloatArray,
    yaws: FloatArray,
    shadows: FloatArray,
    visible: FloatArray,
    moving: NDArray[np.bool_],
    params: RefineParams,
    surfaces: FloatArray | None = None,
) -> tuple[NDArray[np.intp], NDArray[np.intp], FloatArray, FloatArray]:
    """Points on the side walls the camera sees, one row each: (face, edge, xy, pitch).

    Where a wall faces the camera its edge leaves no mixed pixels, but the
    wall's own points lie on the plane through the edge: their ground position
    says where the edge is. So do flying pixels that mix the face with its
    wall, whose point lies between the two, both next to the edge. They are
    points below the face's level by more than the face tolerance and less
    than the wall's visible height, within about a pixel of the wall and away
    from its ends; not those at the height of a known surface (``surfaces``:
    the top of the lower neighbour the wall stands on, say).
    """
    empty = np.zeros(0, dtype=np.intp)
    which = np.flatnonzero(moving & (faces.level >= 0) & (shadows > MIN_SHADOW_MM).any(axis=1))
    if which.size == 0:
        return empty, empty, np.zeros((0, 2)), np.zeros(0)
    heights = faces.height[which]
    level_pitch = np.array([lv.pitch for lv in levels])  # each row's pitch: its face's level's
    pitches = level_pitch[faces.level[which]]
    tol = params.face_tolerance_mm
    foot = heights - visible[which].max(axis=1) + tol
    fast = kernel.compiled()
    if fast is not None:
        fl = kernel.floats
        face, edge, point = fast.wall_points(
            fl(scan.xy), fl(scan.height), kernel.bools(scan.usable), kernel.ints(which),
            fl(heights), fl(foot), fl(pitches), fl(np.cos(yaws)), fl(np.sin(yaws)), fl(centers),
            fl(faces.half), fl(shadows), fl(np.zeros(0) if surfaces is None else surfaces),
            float(tol), WALL_REACH_MM, MIN_SHADOW_MM,
        )  # fmt: skip
        return face, edge, scan.xy[point], level_pitch[faces.level[face]]
    px = np.flatnonzero(scan.usable)
    z = scan.height[px]
    if surfaces is not None and surfaces.size:  # points on a known surface are not on a wall
        gap = np.abs(z[:, None] - surfaces[None, :]).min(axis=1)
        px, z = px[gap > tol], z[gap > tol]
    top = heights[None, :] - tol
    on_wall = (z[:, None] < top) & (z[:, None] > foot[None, :])
    rows = np.flatnonzero(on_wall.any(axis=1))
    xy = scan.xy[px[rows]]
    u, v = kernel.local(xy, centers[which], yaws[which])
    hu, hv = faces.half[which, 0][None, :], faces.half[which, 1][None, :]
    near = pitches[None, :] + WALL_REACH_MM
    out_face, out_edge, out_row = [], [], []
    for e, (across, along, h_across, h_along) in enumerate(
        ((u, v, hu, hv), (-u, v, hu, hv), (v, u, hv, hu), (-v, u, hv, hu))
    ):
        hit = (
            on_wall[rows]
            & (shadows[which, e][None, :] > MIN_SHADOW_MM)
            & (np.abs(across - h_across) <= near)
            & (np.abs(along) <= h_along - near)
        )
        r, f = np.nonzero(hit)
        out_face.append(which[f])
        out_edge.append(np.full(r.size, e))
        out_row.append(r)
    r = np.concatenate(out_row)
    f = np.concatenate(out_face)
    return f, np.concatenate(out_edge), xy[r], level_pitch[faces.level[f]]
