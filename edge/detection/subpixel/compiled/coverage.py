"""How much of a pixel a face covers, measured from its depth (``coverage.face_fraction``)."""

from __future__ import annotations

import math

import numba
import numpy as np


@numba.njit(cache=True, nogil=True)
def face_fraction(
    pixels, level, lo_band, hi_band, has_band, height, high, low, sigma, usable_px, range_mm,
    amp_high, amp_low, nb_height, nb_amp, nb_step, dir_z, ray_length, camera_z, surfaces,
    noise_sigmas, face_tol, above_tol, modulation_k, min_contrast,
):  # type: ignore[no-untyped-def]  # fmt: skip
    """:func:`~..coverage.face_fraction` pixel by pixel (``modulation_k``: phase per mm, or 0).

    ``lo_band``, ``hi_band``: the level's band when ``has_band``, else each pixel's own
    level; ``surfaces``: sorted heights (may be empty). Returns (fraction, usable).
    """
    k_n = pixels.size
    fraction = np.zeros(k_n)
    usable = np.zeros(k_n, dtype=np.bool_)
    for k in range(k_n):
        p = pixels[k]
        z = height[p]
        hg = high[p]
        noise = noise_sigmas * sigma[p]
        tol = max(face_tol, noise)
        lev = level[k]
        lo = lo_band if has_band else lev
        hi = hi_band if has_band else lev
        top = hi + max(above_tol, noise)
        ok = usable_px[p] and not (z > top) and not (hg > top)
        on_face = z >= lo - tol
        usable[k] = ok
        if not ok or on_face:  # no mixing to measure: 0 off the level's pixels, 1 on a face
            fraction[k] = 1.0 if ok else 0.0
            continue
        high_on_face = hg >= lo - tol and hg <= hi + tol
        if has_band and high_on_face:
            hv = 0.0 if math.isnan(hg) else (1.7976931348623157e308 if hg > 1e308 else hg)
            lev = min(max(hv, lo), hi)
        background, a_far = _background(
            p, z, lo - tol, tol, nb_height, nb_amp, nb_step, low, amp_low, surfaces
        )
        if math.isnan(background):
            background = lev
        gz = min(dir_z[p], -1e-9)
        r_face = (lev - camera_z) / gz * ray_length[p]
        r_back = (min(background, lev) - camera_z) / gz * ray_length[p]
        a_near = amp_high[p] if high_on_face else a_far
        contrast = r_back - r_face
        mixed = _mixed_share(range_mm[p], r_face, r_back, a_near, a_far, modulation_k)
        fraction[k] = 0.0 if contrast < min_contrast else mixed
    return fraction, usable


@numba.njit(cache=True, inline="always")
def _background(p, z, below, tol, nb_height, nb_amp, nb_step, low, amp_low, surfaces):  # type: ignore[no-untyped-def]
    """The surface pixel ``p`` mixes with under a face, and its amplitude (see
    ``coverage._background``); a lone pixel over a narrow gap takes the known surface
    under it (``surfaces``)."""
    best = -np.inf
    best_j = -1
    for j in range(8):
        nb = nb_height[j + 1, p]
        fits = nb < below and (nb < z - tol or (nb <= z + tol and not nb_step[j, p]))
        if fits and (best_j < 0 or nb > best):
            best, best_j = nb, j
    found = best_j >= 0
    if found:
        background = nb_height[best_j + 1, p]
        a_far = nb_amp[best_j + 1, p]
    else:
        lw = low[p]
        background = z if math.isnan(lw) else (lw if math.isnan(z) else min(lw, z))
        a_far = amp_low[p]
    n_surf = surfaces.size
    if n_surf > 0:
        x = z - tol
        idx = n_surf
        if not math.isnan(x):
            idx = 0
            while idx < n_surf and surfaces[idx] < x:
                idx += 1
        under = idx - 1
        below_s = surfaces[max(under, 0)] if under >= 0 else np.nan
        lone = not found and abs(background - z) <= tol
        if lone and not math.isnan(below_s):
            background = below_s
    return background, a_far


@numba.njit(cache=True, inline="always")
def _mixed_share(r, r_face, r_back, a_near, a_far, modulation_k):  # type: ignore[no-untyped-def]
    """The share of the footprint on the far surface that puts the measured range at ``r``:
    phasors of the two returns (``modulation_k`` > 0), or their ranges mixed by amplitude."""
    contrast = r_back - r_face
    if modulation_k > 0:
        psi = min(max((r - r_face) * modulation_k, 0.0), contrast * modulation_k)
        near_part = a_near * math.sin(psi)
        far_part = a_far * math.sin(contrast * modulation_k - psi)
    else:
        near_part = a_near * max(r - r_face, 0.0)
        far_part = a_far * max(r_back - r, 0.0)
    total = near_part + far_part
    if total == 0.0:
        mixed = np.nan if far_part == 0.0 else math.copysign(np.inf, far_part)
    else:
        mixed = far_part / total
    if math.isnan(mixed):
        mixed = 0.0
    return min(max(mixed, 0.0), 1.0)
