"""The scan's preprocess stage fused: labels, the floor's least squares, the ground scan.

Each kernel is the numpy body of a function of :mod:`edge.detection.subpixel.scan`
(and of :mod:`edge.detection.shared.frame` where it calls them), built on the
grid passes of :mod:`.grid`. The RANSAC's random draws stay in Python
(:func:`~..scan.floor_plane`), so both paths draw the same.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from edge.detection.subpixel.compiled.grid import (
    ground_rays,
    neighbour_extremes,
    neighbour_flags,
    neighbourhood,
    plane_hypotheses,
    plane_scores,
)


@numba.njit(cache=True, nogil=True)
def scan_labels(x, y, z, rows, cols, spike_mm, flying_step_mm, overexposed, underexposed):  # type: ignore[no-untyped-def]
    """:func:`~edge.detection.shared.frame.frame_counts`, :func:`~..scan.scan_frame`'s camera
    points and :func:`~..scan.label_pixels`.

    ``x``, ``y``, ``z`` (P,): the frame's coordinates (m). Returns the camera points
    (P, 3) mm, valid, usable, flying, the ranges (nan where not usable), the solid (usable,
    not flying) points in pixel order, the saturated (``z == overexposed``) pixels and the
    counts of valid, over-exposed and under-exposed pixels and of spikes (valid, not usable).
    """
    n = rows * cols
    cam = np.empty((n, 3))
    rng = np.empty(n)
    valid = np.zeros(n, dtype=np.bool_)
    saturated = np.zeros(n, dtype=np.bool_)
    counts = np.zeros(4, dtype=np.intp)
    for p in range(n):
        valid[p] = math.isfinite(z[p]) and z[p] > 0
        saturated[p] = z[p] == overexposed
        counts[0] += valid[p]
        counts[1] += saturated[p]
        counts[2] += z[p] == underexposed
        cam[p, 0], cam[p, 1], cam[p, 2] = x[p] * 1000.0, y[p] * 1000.0, z[p] * 1000.0
        a, b, c = cam[p, 0], cam[p, 1], cam[p, 2]
        rng[p] = math.sqrt(a * a + b * b + c * c) if valid[p] else np.nan
    near, far = neighbour_extremes(rng.reshape(rows, cols))
    usable = np.zeros(n, dtype=np.bool_)
    for p in range(n):
        if valid[p]:
            usable[p] = rng[p] >= near[p] - spike_mm and rng[p] <= far[p] + spike_mm
            counts[3] += not usable[p]
        if not usable[p]:
            rng[p] = np.nan
    near, far = neighbour_extremes(rng.reshape(rows, cols))
    flying, solid = _flying(rng, near, far, usable, rows, cols, flying_step_mm)
    return cam, valid, usable, flying, rng, cam[solid], saturated, counts


@numba.njit(cache=True, inline="always")
def _flying(rng, near, far, usable, rows, cols, step):  # type: ignore[no-untyped-def]
    """Usable pixels between a nearer and a farther neighbour (one is enough on the border)."""
    n = rows * cols
    flying = np.zeros(n, dtype=np.bool_)
    solid = np.zeros(n, dtype=np.bool_)
    for p in range(n):
        if not usable[p]:
            continue
        r, c = p // cols, p % cols
        nearer = near[p] < rng[p] - step
        farther = far[p] > rng[p] + step
        border = r == 0 or c == 0 or r == rows - 1 or c == cols - 1
        flying[p] = (nearer and farther) or (border and (nearer or farther))
        solid[p] = not flying[p]
    return flying, solid


@numba.njit(cache=True, nogil=True)
def floor_far(points):  # type: ignore[no-untyped-def]
    """:func:`~edge.detection.shared.frame.fit_floor_plane`'s far half: the points (in order)
    at or beyond the median camera z."""
    median = np.median(points[:, 2])
    return points[points[:, 2] >= median]


@numba.njit(cache=True, nogil=True)
def floor_fit(points, sample, far, score, idx, cos_tilt, threshold, behind, max_beyond):  # type: ignore[no-untyped-def]
    """:func:`~..scan.floor_plane` after its draws (``score``, ``idx``): the hypotheses
    through ``far``, the best one scored on ``score``, refined on ``sample`` twice, then on
    all the ``points``.

    Returns (normal, offset, inliers, found); ``found`` False: no floor (None); inliers 0:
    the last least squares found too few points (the plane of the sample is kept).
    """
    normal, offset, found = _best_hypothesis(far, score, idx, cos_tilt, threshold, behind,
                                             max_beyond)  # fmt: skip
    if not found:
        return normal, offset, 0, False
    for _ in range(2):  # frame.REFINE_ROUNDS
        normal, offset, count = _refit(sample, normal, offset, threshold)
        if count < 3:
            return normal, offset, 0, False
    refined, off, count = _refit(points, normal, offset, threshold)
    if count < 3:
        return normal, offset, 0, True
    inliers = 0
    for k in range(points.shape[0]):
        d = points[k, 0] * refined[0] + points[k, 1] * refined[1] + points[k, 2] * refined[2]
        inliers += abs(d + off) <= threshold
    return refined, off, inliers, True


@numba.njit(cache=True, inline="always")
def _best_hypothesis(far, score, idx, cos_tilt, threshold, behind, max_beyond):  # type: ignore[no-untyped-def]
    """The hypothesis with the most inliers of those with few points beyond it (the first
    of equals), and whether there is one with at least 3 inliers."""
    normals, offsets = plane_hypotheses(far, idx, cos_tilt)
    if normals.shape[0] == 0:
        return np.zeros(3), 0.0, False
    inliers, beyond = plane_scores(score, normals, offsets, threshold, behind)
    best, most = 0, -2
    for m in range(normals.shape[0]):
        count = inliers[m] if beyond[m] <= max_beyond else -1
        if count > most:
            best, most = m, count
    return normals[best].copy(), offsets[best], most >= 3


@numba.njit(cache=True, inline="always")
def _refit(points, normal, offset, threshold):  # type: ignore[no-untyped-def]
    """:func:`~.grid.refine_plane`'s least squares through the points near the plane, from
    the smallest eigenvector of their 3 × 3 scatter (the SVD's last right singular vector,
    to rounding: the floor's two spreads lie far above its noise)."""
    k_n = points.shape[0]
    count = 0
    centroid = np.zeros(3)
    near = np.empty(k_n, dtype=np.bool_)
    for k in range(k_n):
        d = points[k, 0] * normal[0] + points[k, 1] * normal[1] + points[k, 2] * normal[2]
        near[k] = abs(d + offset) <= threshold
        if near[k]:
            count += 1
            for a in range(3):
                centroid[a] += points[k, a]
    if count < 3:
        return normal.copy(), offset, count
    centroid /= count
    scatter = np.zeros((3, 3))
    for k in range(k_n):
        if near[k]:
            d0, d1, d2 = (points[k, 0] - centroid[0], points[k, 1] - centroid[1],
                          points[k, 2] - centroid[2])  # fmt: skip
            scatter[0, 0] += d0 * d0
            scatter[0, 1] += d0 * d1
            scatter[0, 2] += d0 * d2
            scatter[1, 1] += d1 * d1
            scatter[1, 2] += d1 * d2
            scatter[2, 2] += d2 * d2
    scatter[1, 0], scatter[2, 0], scatter[2, 1] = scatter[0, 1], scatter[0, 2], scatter[1, 2]
    _, vectors = np.linalg.eigh(scatter)
    out = vectors[:, 0].copy()
    if out[0] * -centroid[0] + out[1] * -centroid[1] + out[2] * -centroid[2] <= 0:
        out = -out
    return out, -(out[0] * centroid[0] + out[1] * centroid[1] + out[2] * centroid[2]), count


@numba.njit(cache=True, nogil=True)
def ground_scan(cam, valid, usable, flying, amplitude, normal, offset, cols, face_tol, consts):  # type: ignore[no-untyped-def]
    """:func:`~..scan._ground_scan` after the floor: the ground frame
    (:func:`~edge.detection.shared.frame.ground_transform`), the rays and points, the
    neighbourhoods, :func:`~..scan.range_noise` and the step flags.

    ``amplitude`` (P,): floored already. ``consts``: NOISE_SIGMAS, FLOOR_BAND_MM,
    MIN_NOISE_PIXELS, NOISE_FALLBACK_MM, MAD_TO_SIGMA, MIN_NOISE_MM. Returns rotation,
    camera, pitch, direction, ray_length, xy, height, nb_height, nb_amp, low, high,
    amp_low, amp_high, sigma, nb_step and the flying count.
    """
    n = cam.shape[0]
    rows = n // cols
    rotation, camera = _ground_frame(normal, offset)
    pitch, direction, ray_length, xy, height = ground_rays(cam, valid, usable, cols, rotation,
                                                           camera)  # fmt: skip
    solid = usable & ~flying
    solid_h = np.full(n, np.nan)
    for p in range(n):
        if solid[p]:
            solid_h[p] = height[p]
    nb_h, nb_a, low, high, amp_low, amp_high = neighbourhood(
        solid_h.reshape(rows, cols), amplitude.reshape(rows, cols)
    )
    sigma = _range_noise(height, amplitude, solid, consts)
    step = np.zeros(n, dtype=np.bool_)
    for p in range(n):
        tol = max(face_tol, consts[0] * sigma[p])
        step[p] = solid[p] and high[p] > height[p] + tol and low[p] < height[p] - tol
    nb_step = neighbour_flags(step.reshape(rows, cols))
    return (rotation, camera, pitch, direction, ray_length, xy, height, nb_h, nb_a, low, high,
            amp_low, amp_high, sigma, nb_step, int(flying.sum()))  # fmt: skip


@numba.njit(cache=True, inline="always")
def _ground_frame(normal, offset):  # type: ignore[no-untyped-def]
    """:func:`~edge.detection.shared.frame.ground_transform` and the optical centre in the
    ground frame (``-rotation @ origin``)."""
    rotation = np.empty((3, 3))
    ex = np.array([1.0, 0.0, 0.0]) - normal[0] * normal
    ex /= math.sqrt(ex[0] * ex[0] + ex[1] * ex[1] + ex[2] * ex[2])
    rotation[0] = ex
    rotation[1, 0] = normal[1] * ex[2] - normal[2] * ex[1]
    rotation[1, 1] = normal[2] * ex[0] - normal[0] * ex[2]
    rotation[1, 2] = normal[0] * ex[1] - normal[1] * ex[0]
    rotation[2] = normal
    oz = -offset / normal[2]
    camera = np.empty(3)
    for i in range(3):
        camera[i] = -rotation[i, 2] * oz
    return rotation, camera


@numba.njit(cache=True, inline="always")
def _range_noise(height, amplitude, solid, consts):  # type: ignore[no-untyped-def]
    """:func:`~..scan.range_noise` (``consts`` as :func:`ground_scan`'s)."""
    n = height.shape[0]
    scaled = np.empty(n)
    m = 0
    for p in range(n):
        if solid[p] and abs(height[p]) <= consts[1]:
            scaled[m] = abs(height[p]) * math.sqrt(amplitude[p])
            m += 1
    if m < consts[2]:
        return np.full(n, consts[3])
    k = consts[4] * np.median(scaled[:m])
    sigma = np.empty(n)
    for p in range(n):
        sigma[p] = max(k / math.sqrt(amplitude[p]), consts[5])
    return sigma
