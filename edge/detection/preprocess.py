"""§3.2 Pre-processing: invalid pixels, outliers (eq. 5), floor plane and ground frame.

The result is the pruned point cloud ``Z`` of eq. 7 expressed in the ground
frame (mm): origin where the optical axis meets the floor, ``z`` the floor
normal towards the camera, ``x`` the camera's ``x`` projected onto the floor.
Besides the points it keeps each pixel's viewing ray in the ground frame, so
that later stages can tell how many pixels *should* see a given face.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from edge.detection.params import PreprocessParams
from edge.frame import OVEREXPOSED, UNDEREXPOSED, Frame
from edge.geometry import FloatArray

MAD_TO_SIGMA = 1.4826  # sigma of a normal distribution from its median absolute deviation

# The eight neighbours of a pixel on the grid.
_NEIGHBOURS = [(-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1)]


@dataclass(frozen=True)
class GroundCloud:
    """The pre-processed frame.

    Attributes
    ----------
    points : (N, 3) float
        Kept points (eq. 7) in the ground frame, mm.
    pixel : (N,) int
        Flat pixel index (``row * cols + col``) of each kept point.
    shape : (rows, cols)
    rays : (rows * cols, 3) float
        Unit viewing ray of every pixel in the ground frame (invalid ones from
        a pinhole fit of the valid ones).
    camera : (3,) float
        Optical centre in the ground frame, mm (its z is the camera height).
    usable : (rows * cols,) bool
        Pixels that delivered a point (valid and not an outlier).
    pixel_height : (rows * cols,) float
        Ground-frame height of each pixel's point, mm (nan where not usable).
    mixed : (rows * cols,) bool
        Usable pixels that look like a mix of a nearer and a farther surface
        ("flying" pixels at edges, see :func:`mixed_pixels`).
    rotation : (3, 3) float
        Camera frame to ground frame rotation (rows are the ground axes).
    pixel_area_mm2_per_mm2 : float
        Footprint of one pixel on a plane facing the camera at 1 mm distance
        (mm²); multiply by distance² for the footprint at that distance.
    """

    points: FloatArray
    pixel: NDArray[np.intp]
    shape: tuple[int, int]
    rays: FloatArray
    camera: FloatArray
    usable: NDArray[np.bool_]
    pixel_height: FloatArray
    mixed: NDArray[np.bool_]
    rotation: FloatArray
    pixel_area_mm2_per_mm2: float


@dataclass(frozen=True)
class FrameStats:
    pixels: int
    valid: int
    overexposed: int
    underexposed: int
    filled: int
    outliers: int
    floor_inliers: int
    tilt_deg: float
    camera_height_mm: float

    def to_dict(self) -> dict[str, float]:
        return {k: float(v) for k, v in self.__dict__.items()}


@dataclass(frozen=True)
class PreprocessFailure:
    """Why a frame cannot be used (becomes a BAD_FRAME result)."""

    detail: str
    stats: FrameStats


def preprocess(
    frame: Frame, params: PreprocessParams
) -> tuple[GroundCloud | PreprocessFailure, FrameStats]:
    """Run §3.2 on one frame.

    Returns the ground cloud, or a :class:`PreprocessFailure` when the frame
    has too few valid pixels or no floor plane; in both cases the stats.
    """
    rows, cols = frame.shape
    z_img = frame.z.astype(np.float64)
    valid = np.isfinite(z_img) & (z_img > 0)  # eq. 4: -1 over-, -2 under-exposed, any z <= 0
    n_pixels = rows * cols
    n_valid = int(valid.sum())
    stats: dict[str, Any] = dict(
        pixels=n_pixels,
        valid=n_valid,
        overexposed=int((frame.z == OVEREXPOSED).sum()),
        underexposed=int((frame.z == UNDEREXPOSED).sum()),
        filled=0,
        outliers=0,
        floor_inliers=0,
        tilt_deg=float("nan"),
        camera_height_mm=float("nan"),
    )
    if n_valid < max(params.min_valid_fraction * n_pixels, 10):
        fail = FrameStats(**stats)
        return PreprocessFailure(
            f"only {n_valid} of {n_pixels} pixels valid (need {params.min_valid_fraction:.0%})",
            fail,
        ), fail

    cam_points = frame.points().reshape(-1, 3) * 1000.0  # mm, camera frame
    fit = pinhole_fit(cam_points, valid.reshape(-1), rows, cols)
    z_mm = np.where(valid, z_img * 1000.0, np.nan)
    if params.fill_passes:
        z_mm, filled = fill_holes(z_mm, valid, params)
        if filled.any():
            model_rays = _model_rays(fit, rows, cols)[filled.reshape(-1)]
            cam_points[filled.reshape(-1)] = model_rays * (z_mm[filled] / model_rays[:, 2])[:, None]
        valid = valid | filled
        stats["filled"] = int(filled.sum())
    outlier = significance_outliers(np.nan_to_num(z_mm, nan=-1.0), valid, params)
    usable = valid & ~outlier
    stats["outliers"] = int(outlier.sum())

    flat_usable = usable.reshape(-1)
    pts = cam_points[flat_usable]
    rng = np.random.default_rng(params.seed)
    plane = fit_floor_plane(pts, params, rng)
    if plane is None:
        fail = FrameStats(**stats)
        return PreprocessFailure("no floor plane found", fail), fail
    normal, offset, inliers = plane
    stats["floor_inliers"] = int(inliers)
    stats["tilt_deg"] = float(np.degrees(np.arccos(min(1.0, abs(normal[2])))))
    stats["camera_height_mm"] = float(offset)
    if inliers < params.min_floor_fraction * n_pixels:
        fail = FrameStats(**stats)
        return PreprocessFailure(
            f"floor plane covers only {inliers} of {n_pixels} pixels "
            f"(need {params.min_floor_fraction:.0%})",
            fail,
        ), fail

    rotation, origin = ground_transform(normal, offset)
    ground = (pts - origin) @ rotation.T
    rays_cam = pixel_rays(cam_points, valid.reshape(-1), rows, cols, fit)
    pixel_height = np.full(n_pixels, np.nan)
    pixel_height[flat_usable] = ground[:, 2]
    cloud = GroundCloud(
        points=ground,
        pixel=np.flatnonzero(flat_usable),
        shape=(rows, cols),
        rays=rays_cam @ rotation.T,
        camera=(-origin) @ rotation.T,
        usable=flat_usable,
        pixel_height=pixel_height,
        mixed=mixed_pixels(
            np.where(usable, np.linalg.norm(cam_points, axis=1).reshape(rows, cols), np.nan),
            params.mixed_step_mm,
        ).reshape(-1),
        rotation=rotation,
        pixel_area_mm2_per_mm2=abs(fit[0] * fit[2]),
    )
    return cloud, FrameStats(**stats)


def significance_outliers(
    z_mm: FloatArray, valid: NDArray[np.bool_], params: PreprocessParams
) -> NDArray[np.bool_]:
    """Eq. 5 with robust statistics, applied to each pixel's nearest-neighbour residual.

    The paper compares each z with the mean and standard deviation of all z.
    A pallet scene is multi-modal (floor, deck, layers), so global statistics
    either flag whole layers (median/MAD) or nothing (mean/std). Instead the
    residual of a pixel is its signed difference to the most similar of its
    eight neighbours: a point on any surface, corners included, has a
    neighbour on the same surface, an isolated spike has none. The residuals
    are scaled by their robust sigma (1.4826 * MAD) and the signed bounds
    delta_max (too far) and delta_min (too near) of eq. 5 are applied.

    Parameters
    ----------
    z_mm : (rows, cols) distances along the optical axis, mm
    valid : (rows, cols) pixels with a measurement

    Returns
    -------
    (rows, cols) bool, True for outliers (only ever for valid pixels).
    """
    rows, cols = z_mm.shape
    padded = np.full((rows + 2, cols + 2), np.nan)
    padded[1:-1, 1:-1] = np.where(valid, z_mm, np.nan)
    diffs = np.stack(
        [z_mm - padded[1 + dr : 1 + dr + rows, 1 + dc : 1 + dc + cols] for dr, dc in _NEIGHBOURS]
    )
    magnitude = np.where(np.isnan(diffs), np.inf, np.abs(diffs))
    best = np.argmin(magnitude, axis=0)
    residual = np.take_along_axis(diffs, best[None], axis=0)[0]
    isolated = valid & ~np.isfinite(np.take_along_axis(magnitude, best[None], 0)[0])
    res_valid = residual[valid & ~isolated]
    if res_valid.size == 0:
        return valid.copy()
    sigma = max(MAD_TO_SIGMA * float(np.median(np.abs(res_valid))), params.outlier_min_sigma_mm)
    score = np.where(valid & ~isolated, residual / sigma, 0.0)
    return valid & (
        isolated | (score >= params.outlier_delta_max) | (score <= params.outlier_delta_min)
    )


def fill_holes(
    z_mm: FloatArray, valid: NDArray[np.bool_], params: PreprocessParams
) -> tuple[FloatArray, NDArray[np.bool_]]:
    """Fill small holes of invalid pixels inside a surface (tape, labels: over-exposure).

    An invalid pixel is filled with the median of the valid pixels in its 5×5
    window when there are enough of them, they agree within
    ``fill_spread_mm`` and they lie on both sides of it (left and right, or
    above and below), so that a hole inside a face is closed but nothing is
    extrapolated beyond an edge. Holes wider than the window close over
    ``fill_passes`` passes. Without this, a tape strip is a 50 mm gap in the
    supporting points that a fit stepping across it cannot pass.

    Returns the filled image and the mask of filled pixels.
    """
    rows, cols = z_mm.shape
    z = z_mm.copy()
    known = valid.copy()
    filled = np.zeros_like(valid)
    r = 2
    for _ in range(params.fill_passes):
        holes = np.argwhere(~known)
        if holes.size == 0:
            break
        padded = np.pad(np.where(known, z, np.nan), r, constant_values=np.nan)
        windows = np.lib.stride_tricks.sliding_window_view(padded, (2 * r + 1, 2 * r + 1))
        win = windows[holes[:, 0], holes[:, 1]]  # (K, 5, 5)
        ok = np.isfinite(win)
        count = ok.sum(axis=(1, 2))
        left, right = ok[:, :, :r].any(axis=(1, 2)), ok[:, :, r + 1 :].any(axis=(1, 2))
        above, below = ok[:, :r, :].any(axis=(1, 2)), ok[:, r + 1 :, :].any(axis=(1, 2))
        with np.errstate(invalid="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN windows are rejected below
            spread = np.nanmax(win, axis=(1, 2)) - np.nanmin(win, axis=(1, 2))
            value = np.nanmedian(win.reshape(len(win), -1), axis=1)
        take = (count >= 8) & ((left & right) | (above & below)) & (spread <= params.fill_spread_mm)
        if not take.any():
            break
        hr, hc = holes[take, 0], holes[take, 1]
        z[hr, hc] = value[take]
        known[hr, hc] = True
        filled[hr, hc] = True
    return z, filled


def mixed_pixels(range_mm: FloatArray, step_mm: float) -> NDArray[np.bool_]:
    """Pixels whose distance lies between a clearly nearer and a clearly farther neighbour.

    A PMD pixel that sees two surfaces (an edge and the floor behind it)
    reports a distance in between: its point floats in mid-air beyond the
    edge. Such a pixel has, among its eight neighbours, one nearer and one
    farther by more than ``step_mm`` while its own distance lies between
    them. The inside of a real object has no such neighbours.

    Parameters
    ----------
    range_mm : (rows, cols) radial distances, nan where there is no point
    """
    rows, cols = range_mm.shape
    padded = np.pad(range_mm, 1, constant_values=np.nan)
    near = np.zeros((rows, cols), dtype=bool)
    far = np.zeros((rows, cols), dtype=bool)
    with np.errstate(invalid="ignore"):
        for dr, dc in _NEIGHBOURS:
            other = padded[1 + dr : 1 + dr + rows, 1 + dc : 1 + dc + cols]
            near |= other < range_mm - step_mm
            far |= other > range_mm + step_mm
    return near & far


def fit_floor_plane(
    points: FloatArray, params: PreprocessParams, rng: np.random.Generator
) -> tuple[FloatArray, float, int] | None:
    """RANSAC floor plane (Fischler & Bolles) in the camera frame.

    The floor is not always the largest plane: the top of a full load can hold
    more pixels. It is the plane with (almost) nothing behind it, so a
    hypothesis is accepted only when at most ``max_beyond_fraction`` of the
    points lie further from the camera, and its normal is within
    ``max_tilt_deg`` of the optical axis. Hypotheses are drawn from the far
    half of the points, all at once (vectorised), and the best one is refined
    by least squares on its inliers.

    Returns
    -------
    (normal, offset, inlier count) with ``normal . p + offset = 0`` for floor
    points and the normal pointing towards the camera (so ``offset`` is the
    camera's height above the floor, mm), or None.
    """
    n = len(points)
    if n < 3:
        return None
    far = points[points[:, 2] >= np.median(points[:, 2])]
    if len(far) < 3:
        return None
    score_pts = points if n <= 4000 else points[rng.choice(n, 4000, replace=False)]
    k = params.ransac_iterations
    idx = rng.integers(0, len(far), size=(k, 3))
    a, b, c = far[idx[:, 0]], far[idx[:, 1]], far[idx[:, 2]]
    normals = np.cross(b - a, c - a)
    norms = np.linalg.norm(normals, axis=1)
    ok = norms > 1e-9
    normals = normals[ok] / norms[ok, None]
    a = a[ok]
    # Orient towards the camera (origin): n . (0 - a) > 0.
    flip = np.einsum("ij,ij->i", normals, -a) < 0
    normals[flip] *= -1
    offsets = -np.einsum("ij,ij->i", normals, a)
    cos_tilt = np.abs(normals[:, 2])
    ok = cos_tilt >= np.cos(np.radians(params.max_tilt_deg))
    normals, offsets = normals[ok], offsets[ok]
    if len(normals) == 0:
        return None
    dist = score_pts @ normals.T + offsets  # (M, K): positive = camera side
    inliers = (np.abs(dist) <= params.floor_threshold_mm).sum(axis=0)
    beyond = (dist < -3 * params.floor_threshold_mm).mean(axis=0)
    inliers = np.where(beyond <= params.max_beyond_fraction, inliers, -1)
    best = int(np.argmax(inliers))
    if inliers[best] < 3:
        return None
    normal, offset = normals[best], offsets[best]
    for _ in range(2):  # least-squares refinement on the inliers of the whole cloud
        d = points @ normal + offset
        sel = np.abs(d) <= params.floor_threshold_mm
        if sel.sum() < 3:
            return None
        inl = points[sel]
        centroid = inl.mean(axis=0)
        _, _, vt = np.linalg.svd(inl - centroid, full_matrices=False)
        normal = vt[2] if np.dot(vt[2], -centroid) > 0 else -vt[2]
        offset = -float(normal @ centroid)
    count = int((np.abs(points @ normal + offset) <= params.floor_threshold_mm).sum())
    return normal, float(offset), count


def ground_transform(normal: FloatArray, offset: float) -> tuple[FloatArray, FloatArray]:
    """Rotation (camera → ground) and the ground origin in camera coordinates.

    Origin: where the optical axis ``(0, 0, s)`` meets the floor. Axes: ``z``
    the floor normal towards the camera, ``x`` the camera ``x`` axis projected
    onto the floor, ``y = z × x``.
    """
    origin = np.array([0.0, 0.0, -offset / normal[2]])
    ex = np.array([1.0, 0.0, 0.0]) - normal[0] * normal
    ex /= np.linalg.norm(ex)
    ey = np.cross(normal, ex)
    return np.stack([ex, ey, normal]), origin


def pinhole_fit(
    cam_points: FloatArray, valid: NDArray[np.bool_], rows: int, cols: int
) -> tuple[float, float, float, float]:
    """Least-squares pinhole model x/z = a*col + b, y/z = c*row + d from valid pixels."""
    r, c = np.divmod(np.arange(rows * cols), cols)
    p = cam_points[valid]
    u, v = p[:, 0] / p[:, 2], p[:, 1] / p[:, 2]
    a, b = np.polyfit(c[valid], u, 1)
    cc, d = np.polyfit(r[valid], v, 1)
    return float(a), float(b), float(cc), float(d)


def pixel_rays(
    cam_points: FloatArray,
    valid: NDArray[np.bool_],
    rows: int,
    cols: int,
    fit: tuple[float, float, float, float],
) -> FloatArray:
    """Unit viewing ray of each pixel in the camera frame.

    Valid pixels use their own measured direction; invalid ones (whose x, y
    mean nothing) get the direction of a pinhole model fitted to the valid
    ones (``fit`` from :func:`pinhole_fit`).
    """
    rays = np.where(valid[:, None], cam_points, _model_rays(fit, rows, cols))
    return rays / np.linalg.norm(rays, axis=1, keepdims=True)


def _model_rays(fit: tuple[float, float, float, float], rows: int, cols: int) -> FloatArray:
    """Pinhole ray of every pixel, scaled to z = 1 (camera frame)."""
    a, b, c, d = fit
    r, col = np.divmod(np.arange(rows * cols), cols)
    return np.stack([a * col + b, c * r + d, np.ones(rows * cols)], axis=1)
