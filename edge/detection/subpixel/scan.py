"""A frame as the sub-pixel pipeline sees it: every pixel's ray, point and neighbourhood.

The paper's pre-processing prunes the cloud before fitting. This one keeps
every pixel in place on the grid and only labels it:

- **spikes**: a pixel nearer or farther than all of its eight neighbours by
  ``spike_mm`` sees no surface they see (random PMD outliers); unusable;
- **flying pixels**: a pixel whose distance lies between a clearly nearer and
  a clearly farther neighbour sees two surfaces at once (a face edge and what
  lies behind it). Its point floats in mid-air, so it is kept out of the floor
  fit and the verification; but its distance says how much of the pixel the
  nearer surface covers, which the edge fit uses (:mod:`.coverage`).

The floor is a RANSAC plane (scored on a sample of the non-flying points,
refined by least squares on all of them) and the ground frame is the shared
one (:mod:`edge.detection.shared.frame`).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from edge.detection.params import PreprocessParams, RefineParams
from edge.detection.shared.frame import (
    BEYOND_FACTOR,
    MAX_SCORE_POINTS,
    NUMPY_PLANES,
    FrameFailure,
    FrameStats,
    first_stats,
    fit_floor_plane,
    floor_failure,
    frame_counts,
    ground_transform,
    line_fit,
    too_few_valid,
)
from edge.detection.shared.heights import NOISE_SIGMAS
from edge.detection.subpixel import kernel
from edge.frame import OVEREXPOSED, UNDEREXPOSED, Frame
from edge.geometry import FloatArray

_OFFSETS = [(dr, dc) for dr in (-1, 0, 1) for dc in (-1, 0, 1) if (dr, dc) != (0, 0)]
MIN_AMPLITUDE = 1e-9  # amplitudes are floored here (a zero would divide)
MAD_TO_SIGMA = 1.4826  # sigma of a normal distribution from its median absolute deviation
FLOOR_BAND_MM = 30.0  # points this near the floor plane measure the range noise
MIN_NOISE_PIXELS = 20  # fewer floor points than this: NOISE_FALLBACK_MM everywhere
NOISE_FALLBACK_MM = 3.0
MIN_NOISE_MM = 0.5  # no pixel is taken to be more precise than this
_NOISE_CONSTS = np.array(
    [NOISE_SIGMAS, FLOOR_BAND_MM, MIN_NOISE_PIXELS, NOISE_FALLBACK_MM, MAD_TO_SIGMA, MIN_NOISE_MM]
)  # the compiled ground scan's (compiled.ground_scan)


@dataclass(frozen=True)
class Scan:
    """Per-pixel arrays (flat, ``row * cols + col``) in the ground frame, mm.

    Attributes
    ----------
    shape : (rows, cols)
    camera : (3,) optical centre; its z is the camera's height above the floor
    rotation : (3, 3) camera → ground rotation (``ground = rotation @ cam + camera``)
    direction : (P, 3) each pixel's viewing ray, scaled so that its camera-frame
        z component is 1 (a pinhole fit for pixels without a point)
    pitch : (2,) camera-frame tangent step from one column, one row to the next
    usable : (P,) a point that is not a spike
    flying : (P,) usable, but mixing a nearer and a farther surface
    range_mm : (P,) distance from the optical centre (nan where not usable)
    height : (P,) ground z of the point (nan where not usable)
    xy : (P, 2) ground x, y of the point (nan where not usable)
    amplitude : (P,) returned light (ones when the frame has none)
    low, high : (P,) lowest and highest height of the non-flying usable pixels of
        the 3×3 neighbourhood, the pixel itself included (nan if none)
    amp_low, amp_high : (P,) amplitude of those two pixels
    nb_height, nb_amp : (9, P) height and amplitude of each of the 3×3 neighbourhood's
        non-flying usable pixels, the pixel itself included (nan height if none)
    nb_step : (8, P) whether each of the eight neighbours lies on a step (it has a
        neighbour clearly above and one clearly below it: a mixed pixel of an edge
        too shallow to be flying, not a surface of its own)
    ray_length : (P,) length of each ``direction`` (distance per unit of camera z)
    sigma : (P,) the range noise expected at each pixel, mm (see :func:`range_noise`)
    saturated : (P,) over-exposed pixels (no point: glossy tape and labels on faces)
    flying_count : how many pixels are flying
    """

    shape: tuple[int, int]
    camera: FloatArray
    rotation: FloatArray
    direction: FloatArray
    pitch: FloatArray
    usable: NDArray[np.bool_]
    flying: NDArray[np.bool_]
    range_mm: FloatArray
    height: FloatArray
    xy: FloatArray
    amplitude: FloatArray
    low: FloatArray
    high: FloatArray
    amp_low: FloatArray
    amp_high: FloatArray
    nb_height: FloatArray
    nb_amp: FloatArray
    nb_step: NDArray[np.bool_]
    ray_length: FloatArray
    sigma: FloatArray
    saturated: NDArray[np.bool_]
    flying_count: int = 0

    def plane_hits(self, pixels: NDArray[np.intp], h: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Where the rays of ``pixels`` meet the planes ``z = h`` (one per pixel).

        Returns ground xy (K, 2) and the distance from the optical centre (K,).
        """
        fast = kernel.compiled()
        if fast is not None:
            xy: FloatArray
            xy, rng = fast.plane_hits(
                self.camera, self.direction, self.ray_length, kernel.ints(pixels),
                kernel.floats(np.broadcast_to(h, pixels.shape)),
            )  # fmt: skip
            return xy, rng
        g = self.direction[pixels]
        t = (h - self.camera[2]) / np.minimum(g[:, 2], -1e-9)
        xy = self.camera[:2] + t[:, None] * g[:, :2]
        return xy, t * self.ray_length[pixels]

    def ranges_at(self, pixels: NDArray[np.intp], h: FloatArray) -> FloatArray:
        """The distance (K,) from the optical centre to where each ray meets ``z = h``."""
        gz = np.minimum(self.direction[pixels, 2], -1e-9)
        return (h - self.camera[2]) / gz * self.ray_length[pixels]

    def slopes(self, pixels: NDArray[np.intp]) -> FloatArray:
        """How far (K, 2) the hits of ``pixels`` move per mm of plane height (ground xy)."""
        fast = kernel.compiled()
        if fast is not None:
            out: FloatArray = fast.slopes(self.direction, kernel.ints(pixels))
            return out
        g = self.direction[pixels]
        return g[:, :2] / np.minimum(g[:, 2], -1e-9)[:, None]

    def footprints(self, pixels: NDArray[np.intp], h: FloatArray) -> tuple[FloatArray, FloatArray]:
        """The ground-plane vectors (K, 2) spanned by one column and one row step at ``z = h``.

        A pixel sees the parallelogram ``hit ± e_col / 2 ± e_row / 2`` of the plane.
        """
        fast = kernel.compiled()
        if fast is not None:
            e_col: FloatArray
            e_col, e_row = fast.footprints(
                float(self.camera[2]), self.rotation, self.pitch, self.direction,
                kernel.ints(pixels), kernel.floats(np.broadcast_to(h, pixels.shape)),
            )  # fmt: skip
            return e_col, e_row
        g = self.direction[pixels]
        gz = np.minimum(g[:, 2], -1e-9)
        t = (h - self.camera[2]) / gz
        out = []
        for axis in (0, 1):
            col = self.rotation[:, axis] * self.pitch[axis]  # d(direction)/d(col or row)
            e = t[:, None] * (col[None, :2] - (col[2] / gz)[:, None] * g[:, :2])
            out.append(e)
        return out[0], out[1]

    def areas(self, pixels: NDArray[np.intp], h: FloatArray) -> FloatArray:
        """Footprint area (K,) of each pixel on the plane ``z = h``, mm²."""
        e_col, e_row = self.footprints(pixels, h)
        return np.abs(e_col[:, 0] * e_row[:, 1] - e_col[:, 1] * e_row[:, 0])

    @property
    def ground(self) -> tuple[FloatArray, FloatArray]:
        """(rotation, translation_mm): ``ground = rotation @ camera_point + translation``."""
        return self.rotation, self.camera


def scan_frame(
    frame: Frame, pre: PreprocessParams, params: RefineParams
) -> tuple[Scan | FrameFailure, FrameStats]:
    """Label the pixels of ``frame`` and find the floor."""
    if kernel.compiled() is not None:
        return _compiled_scan(frame, pre, params)
    valid, stats = frame_counts(frame)
    failure = too_few_valid(stats, pre)
    if failure is not None:
        return failure, failure.stats
    rows, cols = frame.shape
    z = frame.z.reshape(-1).astype(np.float64)
    cam = np.stack([frame.x.reshape(-1), frame.y.reshape(-1), z], axis=1).astype(np.float64)
    cam *= 1000.0
    usable, flying, rng_mm = label_pixels(cam, valid, (rows, cols), params)
    stats["outliers"] = int((valid & ~usable).sum())
    solid = usable & ~flying
    plane = floor_plane(cam[solid], pre, params)
    failure = floor_failure(stats, plane, pre)
    if failure is not None or plane is None:
        fail = failure or FrameFailure("no floor plane found", FrameStats(**stats))
        return fail, fail.stats
    scan = _ground_scan(frame, cam, valid, usable, flying, rng_mm, plane[:2], params)
    return scan, FrameStats(**stats)


def _compiled_scan(
    frame: Frame, pre: PreprocessParams, params: RefineParams
) -> tuple[Scan | FrameFailure, FrameStats]:
    """:func:`scan_frame`, compiled: the counts and labels in one kernel, the floor and the
    ground scan in two more."""
    rows, cols = frame.shape
    cam, valid, usable, flying, rng_mm, solid, saturated, counts = kernel.compiled().scan_labels(
        kernel.floats(frame.x.reshape(-1)), kernel.floats(frame.y.reshape(-1)),
        kernel.floats(frame.z.reshape(-1)), rows, cols, float(params.spike_mm),
        float(params.flying_step_mm), float(OVEREXPOSED), float(UNDEREXPOSED),
    )  # fmt: skip
    stats = first_stats(rows * cols, int(counts[0]), int(counts[1]), int(counts[2]))
    failure = too_few_valid(stats, pre)
    if failure is not None:
        return failure, failure.stats
    stats["outliers"] = int(counts[3])
    plane = floor_plane(solid, pre, params)
    failure = floor_failure(stats, plane, pre)
    if failure is not None or plane is None:
        fail = failure or FrameFailure("no floor plane found", FrameStats(**stats))
        return fail, fail.stats
    labels = (valid, usable, flying, saturated)
    return _compiled_ground_scan(frame, cam, labels, rng_mm, plane[:2], params), FrameStats(**stats)


def label_pixels(
    cam: FloatArray, valid: NDArray[np.bool_], shape: tuple[int, int], params: RefineParams
) -> tuple[NDArray[np.bool_], NDArray[np.bool_], FloatArray]:
    """Usable pixels (valid, not spikes), flying pixels among them, and their ranges (mm)."""
    rows, cols = shape
    rng_mm = np.where(valid, np.linalg.norm(cam, axis=1), np.nan)
    near, far = _neighbour_extremes(rng_mm.reshape(rows, cols))
    # A spike lies outside its neighbours' range (an isolated pixel too: nan compares False).
    spike = valid & ~((rng_mm >= near - params.spike_mm) & (rng_mm <= far + params.spike_mm))
    usable = valid & ~spike
    rng_mm = np.where(usable, rng_mm, np.nan)
    near, far = _neighbour_extremes(rng_mm.reshape(rows, cols))
    with np.errstate(invalid="ignore"):
        nearer = near < rng_mm - params.flying_step_mm
        farther = far > rng_mm + params.flying_step_mm
    # On the image border the other side of a step is out of view: one step is enough.
    border = np.ones((rows, cols), dtype=bool)
    border[1:-1, 1:-1] = False
    flying = usable & ((nearer & farther) | (border.reshape(-1) & (nearer | farther)))
    return usable, flying, rng_mm


def floor_plane(
    points: FloatArray, pre: PreprocessParams, params: RefineParams
) -> tuple[FloatArray, float, int] | None:
    """RANSAC on a sample of the points, then least squares on every floor point."""
    rng = np.random.default_rng(pre.seed)
    sample = (
        points
        if len(points) <= params.ransac_points
        else points[rng.choice(len(points), params.ransac_points, replace=False)]
    )
    if kernel.compiled() is not None:
        return _compiled_floor(points, sample, pre, params, rng)
    arithmetic = NUMPY_PLANES
    hypotheses = replace(pre, ransac_iterations=params.ransac_iterations)
    plane = fit_floor_plane(sample, hypotheses, rng, arithmetic)
    if plane is None:
        return None
    refined = arithmetic.refit(points, plane[0], plane[1], pre.floor_threshold_mm)
    if refined is None:
        return plane[0], plane[1], 0
    normal, offset, _ = refined
    inliers = int((np.abs(points @ normal + offset) <= pre.floor_threshold_mm).sum())
    return normal, offset, inliers


def _compiled_floor(
    points: FloatArray,
    sample: FloatArray,
    pre: PreprocessParams,
    params: RefineParams,
    rng: np.random.Generator,
) -> tuple[FloatArray, float, int] | None:
    """:func:`floor_plane` after its sample, compiled: the draws of
    :func:`~edge.detection.shared.frame.fit_floor_plane` (the same calls in the same order)
    here, its arithmetic and the last least squares in a kernel."""
    fast = kernel.compiled()
    n = len(sample)
    if n < 3:
        return None
    far = fast.floor_far(sample)
    if len(far) < 3:
        return None
    score = sample if n <= MAX_SCORE_POINTS else sample[rng.choice(n, MAX_SCORE_POINTS, False)]
    idx = rng.integers(0, len(far), size=(params.ransac_iterations, 3))
    threshold = float(pre.floor_threshold_mm)
    normal, offset, inliers, found = fast.floor_fit(
        points, kernel.floats(sample), far, kernel.floats(score), kernel.ints(idx),
        float(np.cos(np.radians(pre.max_tilt_deg))), threshold, BEYOND_FACTOR * threshold,
        float(pre.max_beyond_fraction),
    )  # fmt: skip
    return (normal, float(offset), int(inliers)) if found else None


def _ground_scan(
    frame: Frame,
    cam: FloatArray,
    valid: NDArray[np.bool_],
    usable: NDArray[np.bool_],
    flying: NDArray[np.bool_],
    rng_mm: FloatArray,
    plane: tuple[FloatArray, float],
    params: RefineParams,
) -> Scan:
    """Every pixel's ray and point in the ground frame, with its neighbourhood's extremes
    (the numpy path; :func:`_compiled_ground_scan` is the compiled one)."""
    rows, cols = frame.shape
    n = rows * cols
    rotation, origin = ground_transform(*plane)
    camera = -rotation @ origin
    r_idx, c_idx = np.divmod(np.arange(n), cols)
    a, b = line_fit(c_idx[valid], cam[valid, 0] / cam[valid, 2])
    c, d = line_fit(r_idx[valid], cam[valid, 1] / cam[valid, 2])
    model_dir = np.stack([a * c_idx + b, c * r_idx + d, np.ones(n)], axis=1)
    valid_dir = cam / np.where(valid, cam[:, 2], 1.0)[:, None]
    direction = np.where(valid[:, None], valid_dir, model_dir) @ rotation.T
    ray_length = np.linalg.norm(direction, axis=1)
    pitch = np.array([a, c])
    ground = cam @ rotation.T + camera
    height = np.where(usable, ground[:, 2], np.nan)
    xy = np.where(usable[:, None], ground[:, :2], np.nan)
    amplitude = _amplitude(frame)
    solid = usable & ~flying
    solid_img = np.where(solid, height, np.nan).reshape(rows, cols)
    nb_height, nb_amp = _neighbourhood(solid_img, amplitude.reshape(rows, cols))
    low, high, amp_low, amp_high = _height_extremes(nb_height, nb_amp)
    sigma = range_noise(height, amplitude, solid)
    tol = np.maximum(params.face_tolerance_mm, NOISE_SIGMAS * sigma)
    with np.errstate(invalid="ignore"):
        step = solid & (high > height + tol) & (low < height - tol)
    nb_step = _shifted(step.reshape(rows, cols), False).reshape(8, -1)
    return Scan(
        shape=(rows, cols),
        camera=camera,
        rotation=rotation,
        direction=direction,
        pitch=pitch,
        usable=usable,
        flying=flying,
        range_mm=rng_mm,
        height=height,
        xy=xy,
        amplitude=amplitude,
        low=low,
        high=high,
        amp_low=amp_low,
        amp_high=amp_high,
        nb_height=nb_height,
        nb_amp=nb_amp,
        nb_step=nb_step,
        ray_length=ray_length,
        sigma=sigma,
        saturated=(frame.z == OVEREXPOSED).reshape(-1),
        flying_count=int(flying.sum()),
    )


def _compiled_ground_scan(
    frame: Frame,
    cam: FloatArray,
    labels: tuple[NDArray[np.bool_], NDArray[np.bool_], NDArray[np.bool_], NDArray[np.bool_]],
    rng_mm: FloatArray,
    plane: tuple[FloatArray, float],
    params: RefineParams,
) -> Scan:
    """:func:`_ground_scan` in one kernel (the ground frame, rays, neighbourhoods, noise);
    ``labels``: valid, usable, flying and saturated pixels."""
    valid, usable, flying, saturated = labels
    rows, cols = frame.shape
    amplitude = _amplitude(frame)
    out = kernel.compiled().ground_scan(
        cam, valid, usable, flying, amplitude, kernel.floats(plane[0]),
        float(plane[1]), cols, float(params.face_tolerance_mm), _NOISE_CONSTS,
    )  # fmt: skip
    rotation, camera, pitch, direction, ray_length, xy, height = out[:7]
    nb_height, nb_amp, low, high, amp_low, amp_high, sigma, nb_step, flying_count = out[7:]
    return Scan(
        shape=(rows, cols),
        camera=camera,
        rotation=rotation,
        direction=direction,
        pitch=pitch,
        usable=usable,
        flying=flying,
        range_mm=rng_mm,
        height=height,
        xy=xy,
        amplitude=amplitude,
        low=low,
        high=high,
        amp_low=amp_low,
        amp_high=amp_high,
        nb_height=nb_height,
        nb_amp=nb_amp,
        nb_step=nb_step,
        ray_length=ray_length,
        sigma=sigma,
        saturated=saturated,
        flying_count=int(flying_count),
    )


def _amplitude(frame: Frame) -> FloatArray:
    """Each pixel's returned light, at least MIN_AMPLITUDE (ones for a frame without it)."""
    if frame.amplitude is None:
        return np.ones(frame.shape[0] * frame.shape[1])
    return np.maximum(frame.amplitude.reshape(-1).astype(np.float64), MIN_AMPLITUDE)


def range_noise(height: FloatArray, amplitude: FloatArray, solid: NDArray[np.bool_]) -> FloatArray:
    """Each pixel's expected range noise (mm), learned from the floor of this very frame.

    A PMD pixel's range noise falls with the light it collects, as
    ``sigma = k / sqrt(amplitude)`` (shot noise). The floor is flat, so its
    points' scatter about the plane, each scaled by the square root of its
    amplitude, gives ``k`` (robustly: 1.4826 times the median absolute
    value); a dark parcel's pixels then get the larger tolerance they need.
    """
    with np.errstate(invalid="ignore"):
        floor = solid & (np.abs(height) <= FLOOR_BAND_MM)
    if floor.sum() < MIN_NOISE_PIXELS:
        return np.full(height.shape, NOISE_FALLBACK_MM)
    k = MAD_TO_SIGMA * float(np.median(np.abs(height[floor]) * np.sqrt(amplitude[floor])))
    return np.maximum(k / np.sqrt(amplitude), MIN_NOISE_MM)


def _shifted(img: NDArray[Any], fill: float | bool) -> NDArray[Any]:
    """(8, rows, cols): each pixel's eight neighbours (``fill`` beyond the border)."""
    rows, cols = img.shape
    padded = np.pad(img, 1, constant_values=fill)
    return np.stack([padded[1 + dr : 1 + dr + rows, 1 + dc : 1 + dc + cols] for dr, dc in _OFFSETS])


def _neighbour_extremes(range_img: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Nearest and farthest neighbour distance of each pixel (nan without neighbours)."""
    nb = _shifted(range_img, np.nan)
    return np.fmin.reduce(nb, axis=0).reshape(-1), np.fmax.reduce(nb, axis=0).reshape(-1)


def _neighbourhood(height: FloatArray, amplitude: FloatArray) -> tuple[FloatArray, FloatArray]:
    """(9, P) heights and amplitudes of each pixel's 3×3 neighbourhood, itself first."""
    h = np.concatenate([height[None], _shifted(height, np.nan)]).reshape(9, -1)
    amp = np.concatenate([amplitude[None], _shifted(amplitude, 1.0)]).reshape(9, -1)
    return h, amp


def _height_extremes(
    h: FloatArray, amp: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Lowest and highest height over each 3×3 neighbourhood, and their amplitudes."""
    missing = np.isnan(h)
    lo = np.argmin(np.where(missing, np.inf, h), axis=0)
    hi = np.argmax(np.where(missing, -np.inf, h), axis=0)
    cols = np.arange(h.shape[1])
    return h[lo, cols], h[hi, cols], amp[lo, cols], amp[hi, cols]
