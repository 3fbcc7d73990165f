"""A frame as the sub-pixel pipeline sees it: every pixel's ray, point and neighbourhood.

The paper's pre-processing (``preprocess``) prunes the cloud before fitting.
This one keeps every pixel in place on the grid and only labels it:

- **spikes**: a pixel nearer or farther than all of its eight neighbours by
  ``spike_mm`` sees no surface they see (random PMD outliers); unusable;
- **flying pixels**: a pixel whose distance lies between a clearly nearer and
  a clearly farther neighbour sees two surfaces at once (a face edge and what
  lies behind it). Its point floats in mid-air, so it is kept out of the floor
  fit and the verification; but its distance says how much of the pixel the
  nearer surface covers, which the edge fit uses (:mod:`edge.detection.coverage`).

The floor is a RANSAC plane (scored on a sample of the non-flying points,
refined by least squares on all of them), and the ground frame is the one of
:func:`edge.detection.preprocess.ground_transform`.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from edge.detection.params import PreprocessParams, RefineParams
from edge.detection.preprocess import (
    FrameStats,
    PreprocessFailure,
    fit_floor_plane,
    ground_transform,
)
from edge.frame import OVEREXPOSED, UNDEREXPOSED, Frame
from edge.geometry import FloatArray

_OFFSETS = [(dr, dc) for dr in (-1, 0, 1) for dc in (-1, 0, 1) if (dr, dc) != (0, 0)]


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
    amplitude : (P,) returned light (ones when the frame has none)
    low, high : (P,) lowest and highest height of the non-flying usable pixels of
        the 3×3 neighbourhood, the pixel itself included (nan if none)
    amp_low, amp_high : (P,) amplitude of those two pixels
    saturated : (P,) over-exposed pixels (no point: glossy tape and labels on faces)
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
    saturated: NDArray[np.bool_]  # over-exposed: glossy tape and labels, on faces

    def plane_hits(self, pixels: NDArray[np.intp], h: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Where the rays of ``pixels`` meet the planes ``z = h`` (one per pixel).

        Returns ground xy (K, 2) and the distance from the optical centre (K,).
        """
        g = self.direction[pixels]
        t = (h - self.camera[2]) / np.minimum(g[:, 2], -1e-9)
        xy = self.camera[:2] + t[:, None] * g[:, :2]
        return xy, t * np.linalg.norm(g, axis=1)

    def footprints(self, pixels: NDArray[np.intp], h: FloatArray) -> tuple[FloatArray, FloatArray]:
        """The ground-plane vectors (K, 2) spanned by one column and one row step at ``z = h``.

        A pixel sees the parallelogram ``hit ± e_col / 2 ± e_row / 2`` of the plane.
        """
        g = self.direction[pixels]
        gz = np.minimum(g[:, 2], -1e-9)
        t = (h - self.camera[2]) / gz
        out = []
        for axis in (0, 1):
            col = self.rotation[:, axis] * self.pitch[axis]  # d(direction)/d(col or row)
            e = t[:, None] * (col[None, :2] - (col[2] / gz)[:, None] * g[:, :2])
            out.append(e)
        return out[0], out[1]

    @property
    def ground(self) -> tuple[FloatArray, FloatArray]:
        """(rotation, translation_mm): ``ground = rotation @ camera_point + translation``."""
        return self.rotation, self.camera


def scan_frame(
    frame: Frame, pre: PreprocessParams, params: RefineParams
) -> tuple[Scan | PreprocessFailure, FrameStats, int]:
    """Label the pixels of ``frame`` and find the floor; also the count of flying pixels."""
    rows, cols = frame.shape
    n = rows * cols
    z = frame.z.reshape(-1).astype(np.float64)
    valid = np.isfinite(z) & (z > 0)
    stats: dict[str, Any] = dict(
        pixels=n,
        valid=int(valid.sum()),
        overexposed=int((frame.z == OVEREXPOSED).sum()),
        underexposed=int((frame.z == UNDEREXPOSED).sum()),
        filled=0,
        outliers=0,
        floor_inliers=0,
        tilt_deg=float("nan"),
        camera_height_mm=float("nan"),
    )
    if stats["valid"] < max(pre.min_valid_fraction * n, 10):
        fail = FrameStats(**stats)
        return (
            PreprocessFailure(
                f"only {stats['valid']} of {n} pixels valid (need {pre.min_valid_fraction:.0%})",
                fail,
            ),
            fail,
            0,
        )
    cam = np.stack([frame.x.reshape(-1), frame.y.reshape(-1), z], axis=1).astype(np.float64)
    cam *= 1000.0
    rng_mm = np.where(valid, np.linalg.norm(cam, axis=1), np.nan)

    near, far = _neighbour_extremes(rng_mm.reshape(rows, cols))
    spike = valid & ~(
        (rng_mm >= near - params.spike_mm) & (rng_mm <= far + params.spike_mm)
    )  # also isolated pixels (no neighbour: nan comparisons are False)
    usable = valid & ~spike
    rng_mm = np.where(usable, rng_mm, np.nan)
    near, far = _neighbour_extremes(rng_mm.reshape(rows, cols))
    with np.errstate(invalid="ignore"):
        nearer, farther = (
            near < rng_mm - params.flying_step_mm,
            far > rng_mm + params.flying_step_mm,
        )
    # On the image border the other side of a step is out of view: one step is enough.
    border = np.ones((rows, cols), dtype=bool)
    border[1:-1, 1:-1] = False
    flying = usable & ((nearer & farther) | (border.reshape(-1) & (nearer | farther)))
    stats["outliers"] = int(spike.sum())

    # Pinhole model from the valid pixels: x/z = a*col + b, y/z = c*row + d.
    r_idx, c_idx = np.divmod(np.arange(n), cols)
    a, b = _line_fit(c_idx[valid], cam[valid, 0] / cam[valid, 2])
    c, d = _line_fit(r_idx[valid], cam[valid, 1] / cam[valid, 2])
    model_dir = np.stack([a * c_idx + b, c * r_idx + d, np.ones(n)], axis=1)
    cam_dir = np.where(valid[:, None], cam / np.where(valid, cam[:, 2], 1.0)[:, None], model_dir)

    solid = usable & ~flying
    pts = cam[solid]
    rng = np.random.default_rng(pre.seed)
    sample = (
        pts
        if len(pts) <= params.ransac_points
        else pts[rng.choice(len(pts), params.ransac_points, replace=False)]
    )
    ransac = replace(pre, ransac_iterations=params.ransac_iterations)
    plane = fit_floor_plane(sample, ransac, rng)
    if plane is not None:
        normal, offset, _ = plane
        sel = np.abs(pts @ normal + offset) <= pre.floor_threshold_mm
        if sel.sum() >= 3:  # least squares on every floor point, not just the sample
            inl = pts[sel]
            centroid = inl.mean(axis=0)
            _, _, vt = np.linalg.svd(inl - centroid, full_matrices=False)
            normal = vt[2] if np.dot(vt[2], -centroid) > 0 else -vt[2]
            offset = -float(normal @ centroid)
            stats["floor_inliers"] = int(
                (np.abs(pts @ normal + offset) <= pre.floor_threshold_mm).sum()
            )
    if plane is None:
        fail = FrameStats(**stats)
        return PreprocessFailure("no floor plane found", fail), fail, int(flying.sum())
    stats["tilt_deg"] = float(np.degrees(np.arccos(min(1.0, abs(normal[2])))))
    stats["camera_height_mm"] = float(offset)
    if stats["floor_inliers"] < pre.min_floor_fraction * n:
        fail = FrameStats(**stats)
        return (
            PreprocessFailure(
                f"floor plane covers only {stats['floor_inliers']} of {n} pixels "
                f"(need {pre.min_floor_fraction:.0%})",
                fail,
            ),
            fail,
            int(flying.sum()),
        )
    rotation, origin = ground_transform(normal, offset)
    camera = -rotation @ origin
    ground = cam @ rotation.T + camera
    height = np.where(usable, ground[:, 2], np.nan)
    xy = np.where(usable[:, None], ground[:, :2], np.nan)
    amplitude = (
        np.ones(n)
        if frame.amplitude is None
        else np.maximum(frame.amplitude.reshape(-1).astype(np.float64), 1e-9)
    )
    low, high, amp_low, amp_high = _height_extremes(
        np.where(solid, height, np.nan).reshape(rows, cols), amplitude.reshape(rows, cols)
    )
    scan = Scan(
        shape=(rows, cols),
        camera=camera,
        rotation=rotation,
        direction=cam_dir @ rotation.T,
        pitch=np.array([a, c]),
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
        saturated=(frame.z == OVEREXPOSED).reshape(-1),
    )
    return scan, FrameStats(**stats), int(flying.sum())


def _line_fit(x: NDArray[np.intp], y: FloatArray) -> tuple[float, float]:
    """Least-squares line ``y = a*x + b``."""
    xm, ym = x.mean(), y.mean()
    dx = x - xm
    a = float((dx * (y - ym)).sum() / max(float((dx * dx).sum()), 1e-12))
    return a, float(ym - a * xm)


def _shifted(img: FloatArray, fill: float) -> FloatArray:
    """(8, rows, cols): each pixel's eight neighbours (``fill`` beyond the border)."""
    rows, cols = img.shape
    padded = np.pad(img, 1, constant_values=fill)
    return np.stack([padded[1 + dr : 1 + dr + rows, 1 + dc : 1 + dc + cols] for dr, dc in _OFFSETS])


def _neighbour_extremes(range_img: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Nearest and farthest neighbour distance of each pixel (nan without neighbours)."""
    nb = _shifted(range_img, np.nan)
    return np.fmin.reduce(nb, axis=0).reshape(-1), np.fmax.reduce(nb, axis=0).reshape(-1)


def _height_extremes(
    height: FloatArray, amplitude: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Lowest and highest height over each 3×3 neighbourhood, and their amplitudes."""
    h = np.concatenate([height[None], _shifted(height, np.nan)]).reshape(9, -1)
    amp = np.concatenate([amplitude[None], _shifted(amplitude, 1.0)]).reshape(9, -1)
    missing = np.isnan(h)
    lo = np.argmin(np.where(missing, np.inf, h), axis=0)
    hi = np.argmax(np.where(missing, -np.inf, h), axis=0)
    cols = np.arange(h.shape[1])
    return h[lo, cols], h[hi, cols], amp[lo, cols], amp[hi, cols]
