"""A level's pixels and what they measure, in one call (:func:`~..levels.make_level`)."""

from __future__ import annotations

import math

import numba
import numpy as np

from edge.detection.subpixel.compiled.coverage import face_fraction
from edge.detection.subpixel.compiled.rays import footprints, plane_hits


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
