"""How much of a pixel a top face covers: measured from depth, predicted from a pose.

A PMD pixel integrates its footprint: where it sees a face edge and the
surface behind it, the returns of both mix as phasors and the reported
distance lies in between. With the amplitudes ``A_near``, ``A_far`` of the
two surfaces (from neighbours that see only one of them) and the phases
``0`` (face) and ``Δ`` (background) relative to the face, a share ``f`` of
the footprint on the face gives the phase ``ψ`` with

    f · A_near · sin ψ = (1 - f) · A_far · sin(Δ - ψ)

so the distance tells ``f`` (:func:`face_fraction`). For small phase steps
this is the amplitude-weighted mixing of distances.

The prediction (:func:`rect_coverage`) is the area of the pixel's footprint
parallelogram inside a face rectangle, taken as the product of the covered
shares along the face's two axes; along each axis the footprint's extent is
the sum of two uniform widths (its sides' projections), whose distribution is
a trapezoid. Exact for a footprint aligned with the face, close otherwise.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from edge.detection.params import RefineParams
from edge.detection.shared.heights import NOISE_SIGMAS
from edge.detection.subpixel import kernel
from edge.detection.subpixel.scan import Scan
from edge.geometry import FloatArray

SPEED_OF_LIGHT_MM_S = 299_792_458_000.0


def face_fraction(
    scan: Scan,
    pixels: NDArray[np.intp],
    level: FloatArray,
    params: RefineParams,
    surfaces: FloatArray | None = None,
    band: tuple[float, float] | None = None,
) -> tuple[FloatArray, NDArray[np.bool_]]:
    """Measured share of each pixel's footprint on a face at height ``level`` (one per pixel).

    ``surfaces`` (sorted heights of the surfaces the model knows: tops, deck,
    floor) stand in for the surface behind a pixel none of whose neighbours sees it.
    ``band`` (lowest, highest): the heights of the faces of a level whose faces lie
    at several heights; a pixel seeing any of them sees "a face", and the face a
    mixed pixel sees is the one its highest neighbour sees (default: ``level``).

    Returns
    -------
    fraction : (K,) in [0, 1]
    usable : (K,) the pixel tells something about that level: it has a point, and
        neither it nor a neighbour sees something higher than the level (then the
        face may be hidden, or the pixel mixes with a higher surface)
    """
    fast = kernel.compiled()
    if fast is not None:
        return _compiled_fraction(fast, scan, pixels, level, params, surfaces, band)
    z = scan.height[pixels]
    high = scan.high[pixels]
    # A noisy (dark) pixel is on a face further off its height than a bright one.
    noise = NOISE_SIGMAS * scan.sigma[pixels]
    tol = np.maximum(params.face_tolerance_mm, noise)
    lo, hi = (level, level) if band is None else band
    top = hi + np.maximum(params.above_tolerance_mm, noise)
    with np.errstate(invalid="ignore"):
        usable = scan.usable[pixels] & ~(z > top) & ~(high > top)
        on_face = z >= lo - tol
        high_on_face = (high >= lo - tol) & (high <= hi + tol)
    if band is not None:  # the face next to a mixed pixel: the one its highest neighbour sees
        level = np.where(high_on_face, np.clip(np.nan_to_num(high), lo, hi), level)
    background, a_far, found = _background(scan, pixels, z, lo - tol, tol)
    if surfaces is not None and surfaces.size:
        # A pixel that straddles a gap narrower than a pixel has no neighbour that sees
        # the surface below: take the highest known surface under it.
        under = np.searchsorted(surfaces, z - tol) - 1
        below = np.where(under >= 0, surfaces[np.maximum(under, 0)], np.nan)
        lone = ~found & (np.abs(background - z) <= tol)
        background = np.where(lone & ~np.isnan(below), below, background)
    background = np.where(np.isnan(background), level, background)
    r_face = scan.ranges_at(pixels, level)
    r_back = scan.ranges_at(pixels, np.minimum(background, level))
    r = scan.range_mm[pixels]
    a_near = np.where(high_on_face, scan.amp_high[pixels], a_far)
    contrast = r_back - r_face
    with np.errstate(invalid="ignore", divide="ignore"):
        if params.modulation_hz > 0:
            k = 4 * np.pi * params.modulation_hz / SPEED_OF_LIGHT_MM_S  # phase per mm of range
            psi = np.clip((r - r_face) * k, 0.0, contrast * k)
            near_part = a_near * np.sin(psi)
            far_part = a_far * np.sin(contrast * k - psi)
        else:
            near_part = a_near * np.clip(r - r_face, 0.0, None)
            far_part = a_far * np.clip(r_back - r, 0.0, None)
        mixed = far_part / (near_part + far_part)
    mixed = np.clip(np.nan_to_num(mixed, nan=0.0), 0.0, 1.0)
    fraction = np.where(on_face | (contrast < params.min_contrast_mm), on_face.astype(float), mixed)
    return np.where(usable, fraction, 0.0), usable


def _compiled_fraction(
    fast: Any,
    scan: Scan,
    pixels: NDArray[np.intp],
    level: FloatArray,
    params: RefineParams,
    surfaces: FloatArray | None,
    band: tuple[float, float] | None,
) -> tuple[FloatArray, NDArray[np.bool_]]:
    """:func:`face_fraction` in one compiled pass over the pixels (:mod:`.compiled`)."""
    lo, hi = (0.0, 0.0) if band is None else band
    fraction, usable = fast.face_fraction(
        kernel.ints(pixels), kernel.floats(np.broadcast_to(level, pixels.shape)), float(lo),
        float(hi), band is not None, *fraction_fields(scan), float(scan.camera[2]),
        kernel.floats(np.zeros(0) if surfaces is None else surfaces), *fraction_constants(params),
    )  # fmt: skip
    return fraction, usable


def fraction_fields(scan: Scan) -> tuple[Any, ...]:
    """The scan's fields as the compiled face fraction takes them, in its order."""
    f, b = kernel.floats, kernel.bools
    return (
        f(scan.height), f(scan.high), f(scan.low), f(scan.sigma), b(scan.usable),
        f(scan.range_mm), f(scan.amp_high), f(scan.amp_low), f(scan.nb_height), f(scan.nb_amp),
        b(scan.nb_step), f(scan.direction[:, 2]), f(scan.ray_length),
    )  # fmt: skip


def fraction_constants(params: RefineParams) -> tuple[float, float, float, float, float]:
    """The compiled face fraction's constants: noise sigmas, tolerances, phase per mm, contrast."""
    k = 4 * np.pi * params.modulation_hz / SPEED_OF_LIGHT_MM_S if params.modulation_hz > 0 else 0.0
    return (
        NOISE_SIGMAS, float(params.face_tolerance_mm), float(params.above_tolerance_mm), float(k),
        float(params.min_contrast_mm),
    )  # fmt: skip


def _background(
    scan: Scan,
    pixels: NDArray[np.intp],
    z: FloatArray,
    below: FloatArray | float,
    tol: FloatArray | float,
) -> tuple[FloatArray, FloatArray, NDArray[np.bool_]]:
    """The surface each pixel mixes with beneath a face, its amplitude, and whether one was seen.

    It is the highest surface a neighbour sees that lies below the face (under
    ``below``) and not above the pixel's own point: a pixel on a lower face
    beside a deep gap sees that face, not a mix of the face above and the gap.
    A neighbour at about the pixel's own height counts only if it is no step
    pixel itself: along a face's edge, mixed pixels side by side are no surface.
    Without such a neighbour: the lowest of the neighbourhood (the pixel
    itself included) and its amplitude.
    """
    nb = scan.nb_height[1:, pixels]  # the eight neighbours, not the pixel itself
    with np.errstate(invalid="ignore"):
        fits = (nb < below) & ((nb < z - tol) | ((nb <= z + tol) & ~scan.nb_step[:, pixels]))
    best = np.argmax(np.where(fits, nb, -np.inf), axis=0)
    cols = np.arange(pixels.size)
    found = np.asarray(fits.any(axis=0), dtype=bool)
    background = np.where(found, nb[best, cols], np.fmin(scan.low[pixels], z))
    amp = np.where(found, scan.nb_amp[1:, pixels][best, cols], scan.amp_low[pixels])
    return background, amp, found


def _trapezoid(x: FloatArray, a: FloatArray, b: FloatArray) -> tuple[FloatArray, FloatArray]:
    """CDF and density at ``x`` of the sum of two centred uniforms of widths ``a >= b > 0``."""
    p, q = (a + b) / 2, (a - b) / 2
    xc = np.clip(x, -p, p)
    r1, r2, r3 = xc + p, np.maximum(xc + q, 0.0), np.maximum(xc - q, 0.0)
    # x - p <= 0 after clipping, so its ramp vanishes.
    cdf = (r1 * r1 - r2 * r2 - r3 * r3) / (2 * a * b)
    density = (r1 - r2 - r3) / (a * b)
    return np.where(x >= p, 1.0, cdf), np.where(np.abs(x) >= p, 0.0, density)


def rect_coverage(
    u: FloatArray,
    v: FloatArray,
    half: FloatArray,
    widths_u: tuple[FloatArray, FloatArray],
    widths_v: tuple[FloatArray, FloatArray],
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Predicted share of footprints centred at ``(u, v)`` (face frame) inside the face.

    Parameters
    ----------
    u, v : (K,) footprint centres in the face's own frame, mm
    half : (K, 2) half sizes of the face
    widths_u, widths_v : the footprint's two side projections onto each face axis

    Returns
    -------
    coverage, d coverage / du, d coverage / dv : (K,)
    """
    # Both axes and both sides of each at once: few array operations on long arrays.
    w1 = np.stack([widths_u[0], widths_v[0]])
    w2 = np.stack([widths_u[1], widths_v[1]])
    a = np.maximum(np.maximum(w1, w2), 1e-3)
    b = np.maximum(np.minimum(w1, w2), 1e-3 * a)
    s = np.stack([u, v])
    h = half.T
    a2, b2 = np.concatenate([a, a]), np.concatenate([b, b])
    f, d = _trapezoid(np.concatenate([h - s, h + s]), a2, b2)
    cov = f[:2] + f[2:] - 1.0  # (2, K): share within the face along u and along v
    dcov = d[2:] - d[:2]
    return cov[0] * cov[1], dcov[0] * cov[1], cov[0] * dcov[1]
