"""A level's pixels and what they measure, in one call (:func:`~..levels.make_level`), and
the rest of ``levels.build_levels`` in one (:func:`level_bands`)."""

from __future__ import annotations

import math

import numba
import numpy as np

from edge.detection.subpixel.compiled.coverage import face_fraction
from edge.detection.subpixel.compiled.rays import footprints, plane_hits
from edge.detection.subpixel.compiled.tops import bands, chosen, measured, median, sorted_unique


@numba.njit(cache=True, nogil=True)
def level_pixels(
    candidates, height, lo_band, hi_band, box_lo, box_hi, camera, rotation, pitch, direction,
    saturated, z_px, high, low, sigma, usable_px, range_mm, amp_high, amp_low, nb_height, nb_amp,
    nb_step, dir_z, ray_length, surfaces, noise_sigmas, face_tol, above_tol, modulation_k,
    min_contrast,
):  # type: ignore[no-untyped-def]  # fmt: skip
    """``build_levels``' region and ``make_level``'s arrays for the level at ``height``.

    ``candidates``: the usable pixels; the region is those whose rays meet the
    level inside the box ``box_lo``..``box_hi``. From ``z_px`` to
    ``ray_length`` and from ``noise_sigmas`` on, the arguments of
    :func:`~.fit.face_fraction` (``coverage.fraction_fields`` and
    ``fraction_constants``).
    Returns the region's (pixels, hits, slopes, fractions, usable), the same
    of the usable ones but the last, their (e_col, e_row, on_face, area), the
    pitch, and the holes' (hits, areas).
    """
    region, region_hit, region_slope = _region(candidates, height, box_lo, box_hi, camera,
                                               direction)  # fmt: skip
    h = np.full(region.size, height)
    # A banded level; as a value, not the literal True, which would compile face_fraction
    # once more (for a bool literal) beside the one the Python callers use.
    has_band = hi_band >= lo_band
    fraction, usable = face_fraction(
        region, h, lo_band, hi_band, has_band, z_px, high, low, sigma, usable_px, range_mm,
        amp_high, amp_low, nb_height, nb_amp, nb_step, dir_z, ray_length, camera[2], surfaces,
        noise_sigmas, face_tol, above_tol, modulation_k, min_contrast,
    )  # fmt: skip
    kept = np.flatnonzero(usable)
    pixels = region[kept]
    e_col, e_row = footprints(camera[2], rotation, pitch, direction, pixels, h[: kept.size])
    on_face = np.empty(kept.size, dtype=np.bool_)
    for k in range(kept.size):
        z = z_px[pixels[k]]
        on_face[k] = z >= lo_band - face_tol and z <= hi_band + face_tol
    area = _areas(e_col, e_row)
    side = _longest(e_col, e_row)
    holes = _holes(saturated, high, low, lo_band - face_tol, hi_band + face_tol)
    hh = np.full(holes.size, height)
    holes_hit, _ = plane_hits(camera, direction, ray_length, holes, hh)
    h_col, h_row = footprints(camera[2], rotation, pitch, direction, holes, hh)
    return (
        region, region_hit, region_slope, fraction, usable, pixels, region_hit[kept],
        region_slope[kept], fraction[kept], e_col, e_row, on_face, area, side, holes_hit,
        _areas(h_col, h_row),
    )  # fmt: skip


@numba.njit(cache=True, inline="always")
def _region(candidates, height, box_lo, box_hi, camera, direction):  # type: ignore[no-untyped-def]
    """The candidates whose rays meet ``z = height`` inside the box: pixels, hits, slopes
    (as ``rays.plane_hits`` and ``rays.slopes``, in one pass)."""
    k_n = candidates.size
    pixels = np.empty(k_n, dtype=np.intp)
    hit = np.empty((k_n, 2))
    slope = np.empty((k_n, 2))
    n = 0
    for k in range(k_n):
        p = candidates[k]
        gz = min(direction[p, 2], -1e-9)
        t = (height - camera[2]) / gz
        x = camera[0] + t * direction[p, 0]
        y = camera[1] + t * direction[p, 1]
        if x >= box_lo[0] and x <= box_hi[0] and y >= box_lo[1] and y <= box_hi[1]:
            pixels[n] = p
            hit[n, 0], hit[n, 1] = x, y
            slope[n, 0], slope[n, 1] = direction[p, 0] / gz, direction[p, 1] / gz
            n += 1
    return pixels[:n], hit[:n], slope[:n]


@numba.njit(cache=True, inline="always")
def _areas(e_col, e_row):  # type: ignore[no-untyped-def]
    """Each footprint's area: ``|e_col x e_row|``."""
    out = np.empty(e_col.shape[0])
    for k in range(out.size):
        out[k] = abs(e_col[k, 0] * e_row[k, 1] - e_col[k, 1] * e_row[k, 0])
    return out


@numba.njit(cache=True, inline="always")
def _longest(e_col, e_row):  # type: ignore[no-untyped-def]
    """The longest footprint side (at least 1 mm): the level's pitch."""
    col, row = 1.0, 1.0
    for k in range(e_col.shape[0]):
        col = max(col, math.hypot(e_col[k, 0], e_col[k, 1]))
        row = max(row, math.hypot(e_row[k, 0], e_row[k, 1]))
    return max(col, row)


@numba.njit(cache=True, inline="always")
def _holes(saturated, high, low, lo, hi):  # type: ignore[no-untyped-def]
    """Over-exposed pixels whose whole neighbourhood lies within ``lo``..``hi``."""
    amid = np.empty(saturated.size, dtype=np.bool_)
    for p in range(saturated.size):
        amid[p] = saturated[p] and high[p] >= lo and high[p] <= hi and low[p] >= lo and low[p] <= hi
    return np.flatnonzero(amid)


@numba.njit(cache=True, nogil=True)
def level_bands(
    tops, measure, model_tops, seen, kept, z_px, usable_px, flying, reach, gap, face_tol,
    deck_height, previous, centers, half, yaws, pallet_center, pallet_half, pivot, pose, grow,
):  # type: ignore[no-untyped-def]  # fmt: skip
    """``build_levels`` up to :func:`level_pixels`: the faces' heights (``tops``, measured
    first if ``measure``) grouped into bands, each face's level, each band's plane.

    ``model_tops``: the model's tops (the known surfaces); ``z_px`` to ``flying``: the
    scan's; ``reach``: the offset search's (``phi_c``); ``gap``: heights closer than this
    share a band; ``previous`` (q, 3): the previous levels' (lowest, highest, height);
    ``centers`` to ``pose``: the model and nominal pose (``_load_region``), ``grow`` how
    far the box grows.
    Returns the heights, each face's level (-1: none), the bands (m, 2), their planes,
    which previous level each is (-1: none, to be measured), the box (lo, hi) where the
    load can be, the surfaces the model knows and the usable pixels: the rest of
    :func:`level_pixels`' arguments.
    """
    if measure:
        solid_px = np.empty(z_px.size, dtype=np.bool_)
        for p in range(z_px.size):
            solid_px[p] = usable_px[p] and not flying[p]
        solid = chosen(z_px, solid_px)
        tops = measured(solid, tops, seen, bands(tops, seen, gap), reach)
    groups = bands(tops, seen, gap)
    level, planes = _planes(tops, seen, kept, groups, face_tol)
    reused = np.empty(groups.shape[0], dtype=np.intp)
    for b in range(groups.shape[0]):
        reused[b] = _previous(previous, groups[b, 0], groups[b, 1], planes[b])
    box_lo, box_hi = _load_box(centers, half, yaws, pallet_center, pallet_half, pivot, pose, grow)
    surfaces = _surfaces(model_tops, kept, deck_height)
    usable = np.empty(usable_px.size, dtype=np.intp)
    n = 0
    for p in range(usable_px.size):
        if usable_px[p]:
            usable[n] = p
            n += 1
    return tops, level, groups, planes, reused, box_lo, box_hi, surfaces, usable[:n]


@numba.njit(cache=True, inline="always")
def _surfaces(model_tops, kept, deck_height):  # type: ignore[no-untyped-def]
    """The heights of the surfaces the model knows, sorted: floor, deck, the kept tops."""
    known = np.empty(model_tops.size + 2)
    known[0], known[1] = 0.0, deck_height
    n = 2
    for j in range(model_tops.size):  # (no slice assignments: slow to compile)
        if kept[j]:
            known[n] = model_tops[j]
            n += 1
    return sorted_unique(known[:n])


@numba.njit(cache=True, inline="always")
def _planes(tops, seen, kept, groups, face_tol):  # type: ignore[no-untyped-def]
    """Each face's band (the last whose band it lies in, -1: none) and each band's plane:
    the median of its seen faces' heights."""
    level = np.empty(tops.size, dtype=np.intp)
    level[:] = -1
    planes = np.empty(groups.shape[0])
    in_band = np.empty(tops.size, dtype=np.bool_)
    for b in range(groups.shape[0]):
        lo, hi = groups[b, 0], groups[b, 1]
        for j in range(tops.size):
            # Hidden parcels whose top lies in a level's band render into it.
            if kept[j] and tops[j] >= lo - face_tol and tops[j] <= hi + face_tol:
                level[j] = b
            in_band[j] = seen[j] and tops[j] >= lo and tops[j] <= hi
        planes[b] = median(chosen(tops, in_band))
    return level, planes


@numba.njit(cache=True, inline="always")
def _previous(previous, lo, hi, height):  # type: ignore[no-untyped-def]
    """The first previous level (row of lowest, highest, height) that is this one, or -1."""
    for q in range(previous.shape[0]):
        if previous[q, 0] == lo and previous[q, 1] == hi and previous[q, 2] == height:
            return q
    return -1


@numba.njit(cache=True, inline="always")
def _load_box(centers, half, yaws, pallet_center, pallet_half, pivot, pose, grow):  # type: ignore[no-untyped-def]  # fmt: skip
    """``levels._load_region``: the box (lo, hi) of the parcels' corners placed at ``pose``
    (the deck's without parcels), grown by ``grow``."""
    c, s = math.cos(pose[2]), math.sin(pose[2])
    lo, hi = np.empty(2), np.empty(2)
    lo[0] = lo[1] = math.inf
    hi[0] = hi[1] = -math.inf
    deck = centers.shape[0] == 0
    for f in range(1 if deck else centers.shape[0]):
        cx, cy = (pallet_center[0], pallet_center[1]) if deck else (centers[f, 0], centers[f, 1])
        wx, wy = (pallet_half[0], pallet_half[1]) if deck else (half[f, 0], half[f, 1])
        yaw = 0.0 if deck else yaws[f]
        cf, sf = math.cos(yaw), math.sin(yaw)
        for k in range(4):  # counter-clockwise from (-0.5, -0.5), as rect_corners
            a = (0.5 if k == 1 or k == 2 else -0.5) * (2 * wx)
            b = (0.5 if k >= 2 else -0.5) * (2 * wy)
            dx = cx + (cf * a + -sf * b) - pivot[0]
            dy = cy + (sf * a + cf * b) - pivot[1]
            x, y = (c * dx + -s * dy) + pose[0], (s * dx + c * dy) + pose[1]
            lo[0], lo[1] = min(lo[0], x), min(lo[1], y)
            hi[0], hi[1] = max(hi[0], x), max(hi[1], y)
    lo[0], lo[1], hi[0], hi[1] = lo[0] - grow, lo[1] - grow, hi[0] + grow, hi[1] + grow
    return lo, hi
