"""Reading a frame: valid pixels, the pinhole rays, the floor plane and the ground frame.

Both pipelines start here (the paper's §3.2 and the sub-pixel scan): count
the valid pixels (eq. 4: ``z = -1`` over-exposed, ``z = -2`` under-exposed,
any ``z <= 0`` invalid), fit a pinhole model to the valid pixels' directions
(for the rays of pixels without a point), find the floor as a RANSAC plane
(Fischler & Bolles) and express everything in the spec's ground frame: origin
where the optical axis meets the floor, ``z`` the floor normal towards the
camera, ``x`` the camera's ``x`` projected onto the floor. A frame that has
too few valid pixels or no floor is a :class:`FrameFailure` (``BAD_FRAME``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from edge.detection.params import PreprocessParams
from edge.frame import OVEREXPOSED, UNDEREXPOSED, Frame
from edge.geometry import FloatArray

MIN_VALID_PIXELS = 10  # below this no frame is usable, whatever its size
MAX_SCORE_POINTS = 4000  # floor hypotheses are scored on at most this many points
BEYOND_FACTOR = 3.0  # a point this many floor thresholds behind a plane is "beyond" it
REFINE_ROUNDS = 2  # least-squares rounds on the inliers of the best hypothesis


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

    def to_dict(self) -> dict[str, float | None]:
        """The stats as JSON values: not measured (no floor found) is None, never NaN."""
        return {k: float(v) if np.isfinite(v) else None for k, v in self.__dict__.items()}


@dataclass(frozen=True)
class FrameFailure:
    """Why a frame cannot be used (becomes a BAD_FRAME result)."""

    detail: str
    stats: FrameStats


def frame_counts(frame: Frame) -> tuple[NDArray[np.bool_], dict[str, Any]]:
    """Valid pixels (flat) and the first frame statistics."""
    z = frame.z.reshape(-1).astype(np.float64)
    valid = np.isfinite(z) & (z > 0)  # eq. 4: -1 over-, -2 under-exposed, any z <= 0
    stats = first_stats(
        int(z.size),
        int(valid.sum()),
        int((frame.z == OVEREXPOSED).sum()),
        int((frame.z == UNDEREXPOSED).sum()),
    )
    return valid, stats


def first_stats(pixels: int, valid: int, overexposed: int, underexposed: int) -> dict[str, Any]:
    """The statistics :func:`frame_counts` starts with (the rest are filled in later)."""
    return dict(
        pixels=pixels,
        valid=valid,
        overexposed=overexposed,
        underexposed=underexposed,
        filled=0,
        outliers=0,
        floor_inliers=0,
        tilt_deg=float("nan"),
        camera_height_mm=float("nan"),
    )


def too_few_valid(stats: dict[str, Any], params: PreprocessParams) -> FrameFailure | None:
    """A failure when fewer than ``min_valid_fraction`` of the pixels are valid."""
    n, valid = stats["pixels"], stats["valid"]
    if valid >= max(params.min_valid_fraction * n, MIN_VALID_PIXELS):
        return None
    return FrameFailure(
        f"only {valid} of {n} pixels valid (need {params.min_valid_fraction:.0%})",
        FrameStats(**stats),
    )


def floor_failure(
    stats: dict[str, Any],
    plane: tuple[FloatArray, float, int] | None,
    params: PreprocessParams,
) -> FrameFailure | None:
    """A failure when there is no floor, or it covers too little; records tilt and height."""
    if plane is None:
        return FrameFailure("no floor plane found", FrameStats(**stats))
    normal, offset, inliers = plane
    stats["floor_inliers"] = int(inliers)
    stats["tilt_deg"] = float(np.degrees(np.arccos(min(1.0, abs(normal[2])))))
    stats["camera_height_mm"] = float(offset)
    n = stats["pixels"]
    if inliers >= params.min_floor_fraction * n:
        return None
    return FrameFailure(
        f"floor plane covers only {inliers} of {n} pixels (need {params.min_floor_fraction:.0%})",
        FrameStats(**stats),
    )


def line_fit(x: NDArray[np.intp], y: FloatArray) -> tuple[float, float]:
    """Least-squares line ``y = a*x + b`` (a flat line through the mean if x is constant)."""
    xm, ym = float(x.mean()), float(y.mean())
    dx = x - xm
    a = float((dx * (y - ym)).sum() / max(float((dx * dx).sum()), 1e-12))
    return a, ym - a * xm


def pinhole_fit(
    cam_points: FloatArray, valid: NDArray[np.bool_], rows: int, cols: int
) -> tuple[float, float, float, float]:
    """Least-squares pinhole model ``x/z = a*col + b``, ``y/z = c*row + d`` from valid pixels."""
    r, c = np.divmod(np.arange(rows * cols), cols)
    p = cam_points[valid]
    a, b = line_fit(c[valid], p[:, 0] / p[:, 2])
    cc, d = line_fit(r[valid], p[:, 1] / p[:, 2])
    return a, b, cc, d


def model_rays(fit: tuple[float, float, float, float], rows: int, cols: int) -> FloatArray:
    """Pinhole ray of every pixel, scaled to z = 1 (camera frame)."""
    a, b, c, d = fit
    r, col = np.divmod(np.arange(rows * cols), cols)
    return np.stack([a * col + b, c * r + d, np.ones(rows * cols)], axis=1)


@dataclass(frozen=True)
class PlaneMath:
    """The arithmetic of :func:`fit_floor_plane`: numpy (:data:`NUMPY_PLANES`) or compiled
    equals (the sub-pixel pipeline's kernels), each with the signature of the numpy one."""

    through: Callable[[FloatArray, NDArray[np.intp], float], tuple[FloatArray, FloatArray]]
    scores: Callable[
        [FloatArray, FloatArray, FloatArray, float, float], tuple[NDArray[np.intp], FloatArray]
    ]
    refit: Callable[[FloatArray, FloatArray, float, float], tuple[FloatArray, float, int] | None]


def fit_floor_plane(
    points: FloatArray,
    params: PreprocessParams,
    rng: np.random.Generator,
    arithmetic: PlaneMath | None = None,
) -> tuple[FloatArray, float, int] | None:
    """RANSAC floor plane in the camera frame.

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
    camera's height above the floor, mm), or None. ``arithmetic``: how planes are
    drawn, scored and refined (default numpy, :data:`NUMPY_PLANES`).
    """
    arithmetic = arithmetic or NUMPY_PLANES
    n = len(points)
    if n < 3:
        return None
    far = points[points[:, 2] >= np.median(points[:, 2])]
    if len(far) < 3:
        return None
    score = points if n <= MAX_SCORE_POINTS else points[rng.choice(n, MAX_SCORE_POINTS, False)]
    # Planes through random point triples of the far half (drawn here, so that every
    # arithmetic draws the same).
    idx = rng.integers(0, len(far), size=(params.ransac_iterations, 3))
    normals, offsets = arithmetic.through(far, idx, float(np.cos(np.radians(params.max_tilt_deg))))
    if len(normals) == 0:
        return None
    threshold = params.floor_threshold_mm
    inliers, beyond = arithmetic.scores(
        score, normals, offsets, threshold, BEYOND_FACTOR * threshold
    )
    inliers = np.where(beyond <= params.max_beyond_fraction, inliers, -1)
    best = int(np.argmax(inliers))
    if inliers[best] < 3:
        return None
    normal, offset = normals[best], float(offsets[best])
    for _ in range(REFINE_ROUNDS):
        plane = arithmetic.refit(points, normal, offset, params.floor_threshold_mm)
        if plane is None:
            return None
        normal, offset, _ = plane
    count = int((np.abs(points @ normal + offset) <= params.floor_threshold_mm).sum())
    return normal, offset, count


def plane_scores(
    points: FloatArray, normals: FloatArray, offsets: FloatArray, threshold: float, behind: float
) -> tuple[NDArray[np.intp], FloatArray]:
    """Points within ``threshold`` of each plane, and the share more than ``behind`` beyond it."""
    dist = points @ normals.T + offsets  # (K, M): positive = camera side
    return (np.abs(dist) <= threshold).sum(axis=0), (dist < -behind).mean(axis=0)


def planes_through(
    far: FloatArray, idx: NDArray[np.intp], cos_tilt: float
) -> tuple[FloatArray, FloatArray]:
    """Planes through the point triples ``idx`` (M, 3) of ``far``, oriented towards the camera
    (the origin), those whose normal lies within the tilt (``cos_tilt``) of the optical axis."""
    a, b, c = far[idx[:, 0]], far[idx[:, 1]], far[idx[:, 2]]
    normals = np.cross(b - a, c - a)
    norms = np.linalg.norm(normals, axis=1)
    ok = norms > 1e-9
    normals = normals[ok] / norms[ok, None]
    a = a[ok]
    flip = np.einsum("ij,ij->i", normals, -a) < 0  # towards the camera (the origin)
    normals[flip] *= -1
    offsets = -np.einsum("ij,ij->i", normals, a)
    upright = np.abs(normals[:, 2]) >= cos_tilt
    return normals[upright], offsets[upright]


def refine_plane(
    points: FloatArray, normal: FloatArray, offset: float, threshold: float
) -> tuple[FloatArray, float, int] | None:
    """Least-squares plane through the points within ``threshold`` of a plane, or None."""
    sel = np.abs(points @ normal + offset) <= threshold
    if sel.sum() < 3:
        return None
    inl = points[sel]
    centroid = inl.mean(axis=0)
    _, _, vt = np.linalg.svd(inl - centroid, full_matrices=False)
    normal = vt[2] if np.dot(vt[2], -centroid) > 0 else -vt[2]
    return normal, -float(normal @ centroid), int(sel.sum())


NUMPY_PLANES = PlaneMath(planes_through, plane_scores, refine_plane)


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
