"""Where a face really lies: the height the points inside its footprint show.

The model says how high each parcel's top is; a taller or shorter article, or
a parcel lying on its side, puts it elsewhere. :func:`probe_heights` looks at
the points whose ground position lies well inside each face's footprint: when
most of them are at the face's height, it stays (measured by them); when instead they form one
flat surface at another height — not the height of what the parcel stands on,
which is what a missing parcel shows — the face lies there
(``HEIGHT_MISMATCH``). Something lying on part of the face (a foreign object)
forms no surface over the whole footprint, so the face keeps its height and
the object shows as a cover (``PARCEL_UNSEEN``, ``UNEXPECTED_OBJECT``).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from edge.detection.shared.geometry import local
from edge.geometry import FloatArray

# A point lies on a height within this many of its noise sigmas (if more than the tolerance).
NOISE_SIGMAS = 2.5
# A face's probe uses the points this far inside its outline (mm): edges mix with neighbours.
PROBE_INSET_MM = 30.0
# Fewer points than this inside a footprint say nothing about its height.
MIN_PROBE_POINTS = 8
# The face stays at its height when this share of its points lie there ...
KEEP_SHARE = 0.5
# (then its own points' median replaces its height if they differ by more than this, mm)
REMEASURE_MM = 5.0
# ... and moves to another height only when this share of them lie on one surface there,
FLAT_SHARE = 0.75
# and that surface fills this share of the footprint (points against the pixels that would
# see the footprint from the camera, at that height),
FILL_SHARE = 0.6
# and ends at its outline: of the points in a ring around it (from RING_GAP_MM to
# RING_WIDTH_MM beyond the outline), at most this share lie on that surface (a parcel lying
# on the face and beyond it is an object, not the face; a neighbour at that height on one
# side is a quarter of the ring).
RING_GAP_MM = 20.0
RING_WIDTH_MM = 80.0
RING_SHARE = 0.35


def probe_heights(
    xy: FloatArray,
    z: FloatArray,
    slopes: FloatArray,
    centers: FloatArray,
    yaws: FloatArray,
    half: FloatArray,
    heights: FloatArray,
    bases: FloatArray,
    which: NDArray[np.intp],
    tolerance: float,
    sigma: FloatArray | None = None,
    coordinates: Callable[
        [FloatArray, FloatArray, FloatArray], tuple[FloatArray, FloatArray]
    ] = local,
) -> FloatArray:
    """The faces' heights, those of ``which`` moved where their points show another flat top.

    Parameters
    ----------
    xy, z : (P, 2), (P,) the usable, non-flying points (ground frame, mm)
    slopes : (P, 2) how far each point's ray moves in xy per mm of height (to count the
        pixels that would see a footprint at another height)
    centers, yaws, half : the faces' poses and half sizes (n, ...)
    heights : (n,) the faces' current heights; bases : (n,) the heights they stand on
    which : the faces to probe
    tolerance : a point within this of a height lies on it (mm) ...
    sigma : (P,) ... or within NOISE_SIGMAS of its range noise, if larger (a dark face)
    coordinates : how points are put in the faces' frames (:func:`~.geometry.local`, or a
        compiled equal)
    """
    out = np.asarray(heights, dtype=float).copy()
    if which.size == 0 or z.size == 0:
        return out
    inset = np.maximum(half[which] - PROBE_INSET_MM, 0.0)
    u, v = coordinates(xy, centers[which], yaws[which])
    inside = (np.abs(u) <= inset[None, :, 0]) & (np.abs(v) <= inset[None, :, 1])
    for k, i in enumerate(which):
        pts = np.flatnonzero(inside[:, k])
        if pts.size < MIN_PROBE_POINTS:
            continue
        zi = z[pts]
        tol = (
            tolerance
            if sigma is None
            else max(tolerance, NOISE_SIGMAS * float(np.median(sigma[pts])))
        )
        on = np.abs(zi - heights[i]) <= tol
        if np.mean(on) >= KEEP_SHARE:
            # The face is where it was thought: its own points measure it better than its
            # level's (a few dark or out-of-the-way faces can be outvoted there).
            measured = float(np.median(zi[on]))
            if abs(measured - heights[i]) > REMEASURE_MM:
                out[i] = measured
            continue
        top = float(np.median(zi))
        flat = np.abs(zi - top) <= tol
        if np.mean(flat) < FLAT_SHARE or top <= bases[i] + tol:
            continue  # no single surface, or what the parcel stands on: it is not there
        # The pixels that would see the footprint if it were at that height.
        hits = xy + (top - z)[:, None] * slopes
        hu, hv = coordinates(hits, centers[i : i + 1], yaws[i : i + 1])
        would = (np.abs(hu[:, 0]) <= inset[k, 0]) & (np.abs(hv[:, 0]) <= inset[k, 1])
        if flat.sum() < FILL_SHARE * max(int(would.sum()), 1):
            continue
        if _beyond_outline(xy, z, centers[i], yaws[i], half[i], top, tol, coordinates) > RING_SHARE:
            continue
        out[i] = float(np.median(zi[flat]))
    return out


def _beyond_outline(
    xy: FloatArray,
    z: FloatArray,
    center: FloatArray,
    yaw: float,
    half: FloatArray,
    top: float,
    tolerance: float,
    coordinates: Callable[[FloatArray, FloatArray, FloatArray], tuple[FloatArray, FloatArray]],
) -> float:
    """Share of the points in a ring around a face that lie at the height ``top``."""
    u, v = coordinates(xy, center[None], np.array([yaw]))
    gap = np.maximum(np.abs(u[:, 0]) - half[0], np.abs(v[:, 0]) - half[1])
    ring = (gap >= RING_GAP_MM) & (gap <= RING_WIDTH_MM)
    if not ring.any():
        return 0.0
    return float(np.mean(np.abs(z[ring] - top) <= tolerance))
