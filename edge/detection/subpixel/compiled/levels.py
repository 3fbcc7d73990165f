"""A level's pixels and what they measure, in one call (:func:`~..levels.make_level`)."""

from __future__ import annotations

import math

import numba
import numpy as np

from edge.detection.subpixel.compiled.coverage import face_fraction
from edge.detection.subpixel.compiled.rays import footprints, plane_hits, slopes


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
    every = np.full(candidates.size, height)
    hit_all, _ = plane_hits(camera, direction, ray_length, candidates, every)
    inside = np.empty(candidates.size, dtype=np.bool_)
    for k in range(candidates.size):
        x, y = hit_all[k, 0], hit_all[k, 1]
        inside[k] = x >= box_lo[0] and x <= box_hi[0] and y >= box_lo[1] and y <= box_hi[1]
    region = candidates[inside]
    region_hit = hit_all[inside]
    region_slope = slopes(direction, region)
    h = np.full(region.size, height)
    fraction, usable = face_fraction(
        region, h, lo_band, hi_band, True, z_px, high, low, sigma, usable_px, range_mm,
        amp_high, amp_low, nb_height, nb_amp, nb_step, dir_z, ray_length, camera[2], surfaces,
        noise_sigmas, face_tol, above_tol, modulation_k, min_contrast,
    )  # fmt: skip
    kept = np.flatnonzero(usable)
    e_col, e_row = footprints(camera[2], rotation, pitch, direction, region[kept], h[kept])
    on_face = np.empty(kept.size, dtype=np.bool_)
    for k in range(kept.size):
        z = z_px[region[kept[k]]]
        on_face[k] = z >= lo_band - face_tol and z <= hi_band + face_tol
    area = _areas(e_col, e_row)
    side = _longest(e_col, e_row)
    holes = _holes(saturated, high, low, lo_band - face_tol, hi_band + face_tol)
    hh = np.full(holes.size, height)
    holes_hit, _ = plane_hits(camera, direction, ray_length, holes, hh)
    h_col, h_row = footprints(camera[2], rotation, pitch, direction, holes, hh)
    return (
        region, region_hit, region_slope, fraction, usable, region[kept], region_hit[kept],
        region_slope[kept], fraction[kept], e_col, e_row, on_face, area, side, holes_hit,
        _areas(h_col, h_row),
    )  # fmt: skip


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
