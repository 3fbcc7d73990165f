"""A top face's height at its rim: the height its walls hold it at, its bulge apart.

A carton's top bulges (or sags) a few mm between its walls, most in the
middle; the model's size describes the rim. The points that see a face are
fitted as

    z = h + b · (1 - (u/hu)²) · (1 - (v/hv)²)

(face coordinates ``u, v``, half sizes ``hu, hv``), weighted by each point's
range noise, with a normal prior of :data:`BULGE_PRIOR_MM` on the bulge ``b``;
then refitted without the points beyond :data:`RIM_TRIM` of their noise sigmas
(an edge's mixed pixel, a label's glint). The median of the points would read
part of the bulge as height. All faces are fitted at once: per face, five
weighted sums and a 2×2 solve.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from edge.detection.subpixel import kernel
from edge.geometry import FloatArray

BULGE_PRIOR_MM = 3.0  # the few mm a carton's top bulges or sags
MAX_BULGE_MM = 20.0  # a fitted bulge is held within this
RIM_TRIM = 3.0  # points beyond this many noise sigmas of the first fit are left out
MIN_SIGMA_MM = 0.5  # a point's noise is taken as at least this


def rim_heights(
    group: NDArray[np.intp],
    n: int,
    u: FloatArray,
    v: FloatArray,
    z: FloatArray,
    sigma: FloatArray,
    half: FloatArray,
) -> FloatArray:
    """Rim height of ``n`` faces from their points.

    Parameters
    ----------
    group : (K,) the face (0 .. n-1) each point sees
    u, v : (K,) the points in their face's frame, mm; z : (K,) their heights, mm
    sigma : (K,) each point's range noise, mm
    half : (n, 2) the faces' half sizes, mm

    Returns
    -------
    (n,) heights, mm (nan for a face without points)
    """
    fast = kernel.compiled()
    if fast is not None:
        f = kernel.floats
        out: FloatArray = fast.rim_heights(
            kernel.ints(group), n, f(u), f(v), f(z), f(sigma), f(half), BULGE_PRIOR_MM,
            MAX_BULGE_MM, RIM_TRIM, MIN_SIGMA_MM,
        )  # fmt: skip
        return out
    du = np.clip(1 - (u / half[group, 0]) ** 2, 0.0, 1.0)
    dome = du * np.clip(1 - (v / half[group, 1]) ** 2, 0.0, 1.0)
    weight = 1.0 / np.maximum(sigma, MIN_SIGMA_MM) ** 2
    h, b = _dome_fit(group, n, dome, z, weight)
    residual = z - h[group] - b[group] * dome
    keep = np.abs(residual) * np.sqrt(weight) <= RIM_TRIM
    h2, _ = _dome_fit(group, n, dome, z, weight * keep)
    # A face whose points all lie beyond the trim keeps the first fit.
    return np.where(np.isnan(h2), h, h2)


def _dome_fit(
    group: NDArray[np.intp], n: int, dome: FloatArray, z: FloatArray, weight: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Weighted least squares ``z = h + b dome`` per face with the bulge prior: (h, b), (n,)."""
    s0, s1, s2, y0, y1 = (
        np.bincount(group, weights=w, minlength=n).astype(np.float64)
        for w in (weight, weight * dome, weight * dome * dome, weight * z, weight * dome * z)
    )
    det = s0 * (s2 + 1.0 / BULGE_PRIOR_MM**2) - s1 * s1
    with np.errstate(invalid="ignore", divide="ignore"):
        b = np.clip((s0 * y1 - s1 * y0) / det, -MAX_BULGE_MM, MAX_BULGE_MM)
        h = (y0 - b * s1) / s0  # the rim for that bulge (also where the bulge was held)
    return np.where(s0 > 0, h, np.nan), np.where(s0 > 0, b, 0.0)
