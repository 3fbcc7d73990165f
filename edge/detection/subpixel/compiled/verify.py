"""Verification fused: the points the model leaves unexplained (§3.6), and presence (eq. 18).

:func:`unexplained_points` is the numpy body of
:func:`~..unexplained.unexplained` up to the blobs (the boxes, the raised points
against the surface and its 5x5 maximum, the ROI, their areas) and of its
``_glare``; :func:`presence_level` is one level's pass of
:func:`~..presence.presence` (which pixels see each face, the counts and the
support, and the rim heights of the faces on the level).
"""

from __future__ import annotations

import numba
import numpy as np

from edge.detection.subpixel.compiled.measure import rim_heights
from edge.detection.subpixel.compiled.rays import _ray_over_box, sight_pairs


@numba.njit(cache=True, inline="always")
def _boxes(solid, fitted, centers, half, tops, bases, pallet_center, pallet_half, deck_height,
           camera_z, pitch, margins):  # type: ignore[no-untyped-def]  # fmt: skip
    """The boxes of the ``solid`` parcels and the deck (last): centre, grown and ROI half
    sides, top, base. ``margins``: edge, hidden, deck, ROI margin (mm)."""
    n = solid.size
    idx = np.empty(n + 1, dtype=np.intp)
    b_n = 0
    for i in range(n):
        if solid[i]:
            idx[b_n] = i
            b_n += 1
    idx[b_n] = n  # the deck
    b_n += 1
    idx = idx[:b_n]
    box_c, box_h, roi_h = np.empty((b_n, 2)), np.empty((b_n, 2)), np.empty((b_n, 2))
    box_top, box_base = np.empty(b_n), np.empty(b_n)
    pitch_max = max(abs(pitch[0]), abs(pitch[1]))
    for j in range(b_n - 1):
        i = idx[j]
        # A pixel straddling a fitted face's edge reports up to half a pixel beyond it.
        margin = margins[0] + 0.5 * (camera_z - tops[i]) * pitch_max if fitted[i] else margins[1]
        for a in range(2):
            box_c[j, a] = centers[i, a]
            box_h[j, a] = half[i, a] + margin
            roi_h[j, a] = half[i, a] + margins[3]
        box_top[j], box_base[j] = tops[i], bases[i]
    for a in range(2):
        box_c[b_n - 1, a] = pallet_center[a]
        box_h[b_n - 1, a] = pallet_half[a] + margins[2]
        roi_h[b_n - 1, a] = pallet_half[a] + margins[3]
    box_top[b_n - 1], box_base[b_n - 1] = deck_height, 0.0
    return idx, box_c, box_h, roi_h, box_top, box_base


@numba.njit(cache=True, inline="always")
def _within(x, y, center, cos_yaw, sin_yaw, half, b):  # type: ignore[no-untyped-def]
    """Whether (x, y) lies in box ``b``'s footprint of half sides ``half[b]`` (its own frame)."""
    return _inside(x, y, center[b, 0], center[b, 1], cos_yaw[b], sin_yaw[b], half[b, 0], half[b, 1])


@numba.njit(cache=True, inline="always")
def _inside(x, y, cx, cy, c, s, hx, hy):  # type: ignore[no-untyped-def]
    dx = x - cx
    dy = y - cy
    return abs(c * dx + s * dy) <= hx and abs(-s * dx + c * dy) <= hy


@numba.njit(cache=True, inline="always")
def _surface(xy, p, box_c, cos_b, sin_b, box_h, box_top):  # type: ignore[no-untyped-def]
    """The highest top of the boxes over point ``p`` (the floor, 0, else; nan propagates)."""
    s = 0.0
    for b in range(box_top.size):
        if _within(xy[p, 0], xy[p, 1], box_c, cos_b, sin_b, box_h, b):
            top = box_top[b]
            if top > s or top != top:
                s = top
    return s


@numba.njit(cache=True, inline="always")
def _in_roi(x, y, box_c, cos_b, sin_b, roi_h):  # type: ignore[no-untyped-def]
    inside = False
    for b in range(roi_h.shape[0]):
        if _within(x, y, box_c, cos_b, sin_b, roi_h, b):
            inside = True
            break
    return inside


@numba.njit(cache=True, inline="always")
def _around(surface, p, cols, rows, reach):  # type: ignore[no-untyped-def]
    """The highest ``surface`` in the ``reach`` x ``reach`` neighbourhood of pixel ``p`` (the
    window clipped at the border, as scipy's maximum filter in its 'reflect' mode sees it)."""
    r0, c0, h = p // cols, p % cols, reach // 2
    out = -np.inf
    for r in range(max(r0 - h, 0), min(r0 + h + 1, rows)):
        for c in range(max(c0 - h, 0), min(c0 + h + 1, cols)):
            v = surface[r * cols + c]
            if v > out or v != v:
                out = v
    return out


@numba.njit(cache=True, inline="always")
def _raised(height, usable, flying, xy, range_mm, rows, cols, box_c, cos_b, sin_b, box_h, roi_h,
            box_top, pixel_area, phi_f, share, reach):  # type: ignore[no-untyped-def]  # fmt: skip
    """Points more than ``phi_f`` above what the model explains there, in the ROI: pixels,
    how far above, their xy, heights and areas."""
    p_n = height.size
    surface = np.zeros(p_n)
    pts = np.empty(p_n, dtype=np.intp)
    m = 0
    for p in range(p_n):
        if usable[p] and height[p] > phi_f:
            surface[p] = _surface(xy, p, box_c, cos_b, sin_b, box_h, box_top)
            pts[m] = p
            m += 1
    raised, above, area = np.empty(m, dtype=np.intp), np.empty(m), np.empty(m)
    k = 0
    for j in range(m):
        p = pts[j]
        explained = _around(surface, p, cols, rows, reach) if flying[p] else surface[p]
        up = height[p] - explained
        if not (up > phi_f and _in_roi(xy[p, 0], xy[p, 1], box_c, cos_b, sin_b, roi_h)):
            continue
        raised[k], above[k] = p, up
        area[k] = (share if flying[p] else 1.0) * range_mm[p] ** 2 * pixel_area
        k += 1
    raised = raised[:k]
    out_xy, out_z = np.empty((k, 2)), np.empty(k)
    for j in range(k):
        out_xy[j, 0], out_xy[j, 1], out_z[j] = xy[raised[j], 0], xy[raised[j], 1], height[raised[j]]
    return raised, above[:k], out_xy, out_z, area[:k]


@numba.njit(cache=True, inline="always")
def _glare(saturated, low, direction, ray_length, camera, box_c, cos_b, sin_b, box_h, roi_h,
           box_top, box_base, pallet_half, pixel_area, h):  # type: ignore[no-untyped-def]  # fmt: skip
    """``_glare``: over-exposed pixels at most ``h`` high whose ray, taken to ``h``, lands on
    the deck in the ROI and crosses no box but the deck (the last): pixels, xy, areas."""
    p_n, b_n = saturated.size, box_top.size
    pixels, out_xy, area = np.empty(p_n, dtype=np.intp), np.empty((p_n, 2)), np.empty(p_n)
    m = 0
    for p in range(p_n):
        if not (saturated[p] and low[p] <= h):
            continue
        t = (h - camera[2]) / min(direction[p, 2], -1e-9)
        x = camera[0] + t * direction[p, 0]
        y = camera[1] + t * direction[p, 1]
        d = b_n - 1  # the deck
        on_deck = _inside(x, y, box_c[d, 0], box_c[d, 1], cos_b[d], sin_b[d], pallet_half[0],
                          pallet_half[1])  # fmt: skip
        if not (on_deck and _in_roi(x, y, box_c, cos_b, sin_b, roi_h)):
            continue
        meets = False
        for b in range(b_n - 1):
            if _ray_over_box(
                camera, direction[p, 0], direction[p, 1], direction[p, 2], box_base[b],
                box_top[b], box_c[b, 0], box_c[b, 1], box_h[b, 0], box_h[b, 1], cos_b[b],
                sin_b[b],
            ):  # fmt: skip
                meets = True
                break
        if meets:
            continue
        pixels[m], out_xy[m, 0], out_xy[m, 1] = p, x, y
        area[m] = (t * ray_length[p]) ** 2 * pixel_area
        m += 1
    return pixels[:m], out_xy[:m], area[:m]


@numba.njit(cache=True, nogil=True)
def unexplained_points(
    solid, fitted, centers, cos_yaw, sin_yaw, half, tops, bases, pallet_center, pallet_half,
    deck_height, camera, pitch, height, usable, flying, xy, range_mm, saturated, low, direction,
    ray_length, rows, cols, margins, phi_f, share, reach,
):  # type: ignore[no-untyped-def]  # fmt: skip
    """:func:`~..unexplained.unexplained` before the dazzled pixels and the blobs.

    ``solid``, ``fitted`` (n,), ``centers`` (n, 2), ``half`` (n, 2), ``tops``, ``bases`` (n,):
    the parcels; ``cos_yaw``, ``sin_yaw`` (n + 1,): their turns and the pallet's (last);
    the scan's arrays, flat (rows x cols pixels); ``margins``: edge, hidden, deck, ROI
    margin (mm). Returns the raised points (pixels, how far above, xy, heights, areas)
    and the glare (pixels, xy, areas).
    """
    idx, box_c, box_h, roi_h, box_top, box_base = _boxes(
        solid, fitted, centers, half, tops, bases, pallet_center, pallet_half, deck_height,
        camera[2], pitch, margins,
    )  # fmt: skip
    cos_b, sin_b = cos_yaw[idx], sin_yaw[idx]
    pixel_area = abs(pitch[0] * pitch[1])
    raised, above, r_xy, r_z, r_area = _raised(
        height, usable, flying, xy, range_mm, rows, cols, box_c, cos_b, sin_b, box_h, roi_h,
        box_top, pixel_area, phi_f, share, reach,
    )  # fmt: skip
    glare, g_xy, g_area = _glare(
        saturated, low, direction, ray_length, camera, box_c, cos_b, sin_b, box_h, roi_h,
        box_top, box_base, pallet_half, pixel_area, deck_height + phi_f,
    )  # fmt: skip
    return raised, above, r_xy, r_z, r_area, glare, g_xy, g_area


@numba.njit(cache=True, nogil=True)
def presence_level(
    hit, slope, region, usable, fraction, level_height, level, face_level, which, solid, half,
    bases, tops, centers, cos_yaw, sin_yaw, camera, direction, shrink, higher, height, flying,
    sigma, phi_c, model_half, rim, support, expected, covered, rim_height,
):  # type: ignore[no-untyped-def]  # fmt: skip
    """One level's pass of :func:`~..presence.presence` for the faces ``which`` on it.

    ``hit``, ``slope``, ``region``, ``usable``, ``fraction``: the level's region pixels;
    ``face_level`` (n,): every face's level; ``model_half`` (n, 2): the parcels' half
    sizes for the rim fit, ``rim`` its constants (bulge prior, largest bulge, trim, least
    sigma). Adds each face's pixels to ``expected``, ``covered`` and ``support`` (slots
    of ``which``) and writes the rim height of each face on the level to ``rim_height``.
    """
    here = _on_level(face_level, which, level)
    mine = which[here]
    dh = np.empty(here.size)
    for f in range(here.size):
        dh[f] = tops[mine[f]] - level_height
    slot, index, u, v = sight_pairs(
        hit, slope, direction, region, mine, dh, solid, half, bases, tops, centers, cos_yaw,
        sin_yaw, camera, shrink, higher,
    )  # fmt: skip
    group, z, s = np.empty(slot.size, dtype=np.intp), np.empty(slot.size), np.empty(slot.size)
    m = 0
    for j in range(slot.size):
        k, top, pix = here[slot[j]], tops[mine[slot[j]]], region[index[j]]
        # Something above the face, not mixed with it, may be a cover.
        cover = height[pix] > top + phi_c and not flying[pix]
        if not (usable[index[j]] or cover):
            continue
        expected[k] += 1
        covered[k] += cover
        support[k] += fraction[index[j]]
        if abs(height[pix] - top) <= phi_c and not flying[pix]:
            group[m], u[m], v[m], z[m], s[m] = k, u[j], v[j], height[pix], sigma[pix]
            m += 1
    # Each face lies on one level: its rim fit takes only this level's points.
    face_half = np.empty((which.size, 2))
    for k in range(which.size):
        face_half[k, 0], face_half[k, 1] = model_half[which[k], 0], model_half[which[k], 1]
    got = rim_heights(
        group[:m], which.size, u[:m], v[:m], z[:m], s[:m], face_half, rim[0], rim[1], rim[2],
        rim[3],
    )  # fmt: skip
    for k in here:
        rim_height[k] = got[k]


@numba.njit(cache=True, inline="always")
def _on_level(face_level, which, level):  # type: ignore[no-untyped-def]
    """The slots of ``which`` whose face lies on ``level``."""
    here = np.empty(which.size, dtype=np.intp)
    f_n = 0
    for k in range(which.size):
        if face_level[which[k]] == level:
            here[f_n] = k
            f_n += 1
    return here[:f_n]
