"""The moments' inputs: each face's visible part, and which face owns each face pixel."""

from __future__ import annotations

import math

import numba
import numpy as np

from edge.detection.subpixel.compiled.levels import _areas
from edge.detection.subpixel.compiled.rays import footprints


@numba.njit(cache=True, nogil=True)
def owned_pixels(
    xy, pixels, on_face, area, holes_hit, holes_area, center, cos_yaw, sin_yaw, half, pitch,
    reach,
):  # type: ignore[no-untyped-def]  # fmt: skip
    """:func:`~..moments._owned_pixels`: the level's face pixels and inner holes, their owners.

    ``xy``: the scan's points; ``pixels``, ``on_face``, ``area``: the level's; ``center``,
    ``cos_yaw``, ``sin_yaw``, ``half`` (F, ...): the member faces. A hole counts when it lies
    ``pitch`` deep inside some face. Returns (hit, area, owner, owned).
    """
    f_n = center.shape[0]
    inner = np.zeros(holes_hit.shape[0], dtype=np.bool_)
    for k in range(inner.size):
        for f in range(f_n):
            gu, gv = _outside(holes_hit[k, 0], holes_hit[k, 1], center, cos_yaw, sin_yaw, half, f)
            if max(gu, gv) <= -pitch:
                inner[k] = True
                break
    faces_k = np.flatnonzero(on_face)
    holes_k = np.flatnonzero(inner)
    n = faces_k.size + holes_k.size
    hit = np.empty((n, 2))
    out_area = np.empty(n)
    for k in range(faces_k.size):
        p = pixels[faces_k[k]]
        hit[k, 0], hit[k, 1] = xy[p, 0], xy[p, 1]
        out_area[k] = area[faces_k[k]]
    for j in range(holes_k.size):
        k = faces_k.size + j
        hit[k, 0], hit[k, 1] = holes_hit[holes_k[j], 0], holes_hit[holes_k[j], 1]
        out_area[k] = holes_area[holes_k[j]]
    owner = np.zeros(n, dtype=np.intp)
    owned = np.zeros(n, dtype=np.bool_)
    for k in range(n):
        best = np.inf
        for f in range(f_n):
            gu, gv = _outside(hit[k, 0], hit[k, 1], center, cos_yaw, sin_yaw, half, f)
            # Euclidean outside a face, depth inside (see moments._owned_pixels).
            d = math.hypot(max(gu, 0.0), max(gv, 0.0)) if gu > 0 or gv > 0 else max(gu, gv)
            if d < best:
                best, owner[k] = d, f
        owned[k] = best <= reach
    return hit, out_area, owner, owned


@numba.njit(cache=True, nogil=True)
def visible_parts(
    slot, index, hit, slope, pixels, dh, height, n, camera_z, rotation, pitch, direction
):  # type: ignore[no-untyped-def]
    """:func:`~..moments._visible_parts`' sums over the (face, pixel) pairs of ``sight_pairs``.

    Each pair's point is its pixel's ray at its face's height (``dh`` above the plane of
    ``hit``), weighted by its footprint's area there. Returns, per face slot (``n``), the
    weighted sums of x and y (n, 2) and the area (n,), summed in pair order.
    """
    k_n = slot.size
    px = np.empty(k_n, dtype=np.intp)
    h = np.empty(k_n)
    for p in range(k_n):
        px[p] = pixels[index[p]]
        h[p] = height[slot[p]]
    e_col, e_row = footprints(camera_z, rotation, pitch, direction, px, h)
    area = _areas(e_col, e_row)
    at = np.zeros((n, 2))
    mass = np.zeros(n)
    for p in range(k_n):
        k, s = slot[p], index[p]
        mass[k] += area[p]
        at[k, 0] += area[p] * (hit[s, 0] + dh[k] * slope[s, 0])
        at[k, 1] += area[p] * (hit[s, 1] + dh[k] * slope[s, 1])
    return at, mass


@numba.njit(cache=True, inline="always")
def _outside(x, y, center, cos_yaw, sin_yaw, half, f):  # type: ignore[no-untyped-def]
    """How far (u, v) the point lies beyond face ``f``'s half sides along its own axes."""
    dx, dy = x - center[f, 0], y - center[f, 1]
    u = cos_yaw[f] * dx + sin_yaw[f] * dy
    v = -sin_yaw[f] * dx + cos_yaw[f] * dy
    return abs(u) - half[f, 0], abs(v) - half[f, 1]
