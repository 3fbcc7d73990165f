"""Range calibration of a PMD camera: the offset and the wiggling error against distance.

A PMD camera measures each pixel's distance along its viewing ray from the
phase of the returned light. Besides noise, the measured range ``r`` carries a
systematic error that depends on ``r`` itself: a constant offset and the
*wiggling* error, harmonics of the modulation signal that the four-phase
demodulation folds into an error periodic in range (Lange 2000; Kolb et al.
2010; the paper §4.2.1 names its calibration as future work). Model::

    e(r) = offset + sum_k a_k sin(2 pi k r / P) + b_k cos(2 pi k r / P),   k = 1..K

with ``P`` a quarter of the unambiguous range (``c / (8 f_mod)``, 1837 mm at
the O3D201's 20.4 MHz). The correction moves every valid pixel's point along
its own ray from ``r`` to ``r - e(r)``.

It is learned (:func:`fit_calibration`) from frames of a flat, matte target
that fills the view (the empty floor, a large board) at known distances ``D``
from the optical centre along the target's normal. The target need not face
the camera squarely: each frame's plane orientation is fitted, so the true
range of pixel ray ``u`` is ``D / (u . n)``; orientation and error model are
refined in turn.

Outside the ranges it saw, the model is not known. The correction is
therefore evaluated at ranges clamped to the calibrated interval widened by
``margin_mm`` (beyond it the correction stays at its edge value) and
:meth:`RangeCalibration.apply` logs a warning when pixels lie beyond that.

Not modelled: per-pixel fixed-pattern offsets and amplitude-dependent errors.
The file is YAML, one section ``range_calibration:`` (see :func:`save_calibration`).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from numpy.typing import NDArray

from edge.config import build, read_yaml, setting
from edge.errors import CalibrationError, ConfigError
from edge.frame import UNDEREXPOSED, Frame
from edge.geometry import FloatArray

logger = logging.getLogger(__name__)

SPEED_OF_LIGHT = 299_792_458.0
O3D201_MODULATION_HZ = 20.4e6
SECTION = "range_calibration"
MIN_VALID_SHARE = 0.5  # a target that fills the view gives (almost) every pixel
FLAT_TOLERANCE_MM = 50.0  # a pixel this far from the frame's plane is not on the target
MIN_FLAT_SHARE = 0.9  # share of valid pixels that must lie on the plane
MAX_DISTANCE_MISMATCH_MM = 300.0  # plane vs stated distance: far beyond any range offset
RIDGE = 1.0  # keeps harmonics that the seen ranges cannot tell apart small (mm^2 per mm^2)
ITERATIONS = 6  # plane orientation <-> error model alternations (converges in 2-3)
OUTLIER_SIGMAS = 4.0
WARN_SHARE = 0.01  # stray outliers beyond the ranges are no reason to warn; a scene beyond them is


def wiggling_period_mm(modulation_hz: float) -> float:
    """Base period of the wiggling error in range: a quarter of the unambiguous range, mm."""
    return SPEED_OF_LIGHT / (2.0 * modulation_hz) / 4.0 * 1000.0


@dataclass(frozen=True)
class RangeCalibration:
    """Range error model ``e(r)`` (mm) of one camera; the default changes nothing.

    Built by :func:`fit_calibration` or read by :func:`load_calibration`.
    """

    period_mm: float = setting(
        wiggling_period_mm(O3D201_MODULATION_HZ),
        lo=10.0,
        hi=1e6,
        doc="base period P of the wiggling error: c / (8 f_mod)",
    )
    offset_mm: float = setting(0.0, lo=-1000.0, hi=1000.0, doc="constant range error")
    sin_mm: tuple[float, ...] = setting(
        (), lo=-1000.0, hi=1000.0, doc="a_k: amplitude of sin(2 pi k r / P), k = 1, 2, ..."
    )
    cos_mm: tuple[float, ...] = setting(
        (), lo=-1000.0, hi=1000.0, doc="b_k: amplitude of cos(2 pi k r / P), k = 1, 2, ..."
    )
    range_mm: tuple[float, float] = setting(
        (0.0, 1e6), lo=0.0, hi=1e6, doc="measured ranges the calibration saw (lowest, highest)"
    )
    margin_mm: float = setting(
        100.0,
        lo=0.0,
        hi=1e6,
        doc="the correction is clamped this far beyond range_mm; pixels further off are warned",
    )
    target_distances_mm: tuple[float, ...] = setting(
        (), lo=0.0, hi=1e6, doc="informative: the target distances it was learned from"
    )
    residual_mm: float = setting(
        0.0, lo=0.0, hi=1e6, doc="informative: rms range error on the targets after correction"
    )
    raw_error_mm: float = setting(
        0.0, lo=0.0, hi=1e6, doc="informative: rms range error on the targets before correction"
    )

    def __post_init__(self) -> None:
        if len(self.sin_mm) != len(self.cos_mm):
            raise ValueError(
                f"sin_mm has {len(self.sin_mm)} values but cos_mm {len(self.cos_mm)}: "
                "one of each per harmonic"
            )
        lo, hi = self.range_mm
        if not lo < hi:
            raise ValueError(f"range_mm: lowest {lo} must be below highest {hi}")

    @property
    def harmonics(self) -> int:
        return len(self.sin_mm)

    @property
    def limits_mm(self) -> tuple[float, float]:
        """Ranges beyond which the correction is held at its edge value."""
        lo, hi = self.range_mm
        return max(lo - self.margin_mm, 0.0), hi + self.margin_mm

    def error_mm(self, r_mm: FloatArray) -> FloatArray:
        """Systematic range error ``e(r)`` (mm) at measured ranges ``r_mm`` (mm), clamped."""
        r = np.clip(np.asarray(r_mm, dtype=float), *self.limits_mm)
        return _design(r, self.period_mm, self.harmonics) @ self.coefficients

    @property
    def coefficients(self) -> FloatArray:
        """(1 + 2K,) offset, then a_k and b_k interleaved (the columns of ``_design``)."""
        pairs = np.column_stack([self.sin_mm, self.cos_mm]).reshape(-1)
        return np.concatenate([[self.offset_mm], pairs])

    def apply(self, frame: Frame) -> Frame:
        """The frame with each valid pixel's point moved along its ray by ``-e(r)``.

        Invalid pixels (``z <= 0``: -1 over-, -2 under-exposed) stay as they are.
        A pixel the correction would put at or behind the optical centre becomes
        under-exposed (it cannot be measured). Logs a warning when pixels lie
        beyond the calibrated ranges by more than ``margin_mm`` (their
        correction is that of the nearest edge) and they are more than 1 % of the
        valid pixels (random outliers alone do not warn).
        """
        valid = frame.z > 0
        pts = np.stack([frame.x[valid], frame.y[valid], frame.z[valid]], axis=1).astype(float)
        r = np.linalg.norm(pts, axis=1) * 1000.0
        lo, hi = self.limits_mm
        outside = int(((r < lo) | (r > hi)).sum())
        if outside > WARN_SHARE * len(r):
            logger.warning(
                "%s: %d of %d valid pixels lie outside the calibrated ranges %.0f-%.0f mm "
                "(+- %.0f mm); their range correction is held at the nearest edge",
                frame.source,
                outside,
                len(r),
                *self.range_mm,
                self.margin_mm,
            )
        corrected = r - self.error_mm(r)
        scale = np.where(corrected > 0, corrected / np.maximum(r, 1e-9), 0.0)
        x, y, z = frame.x.copy(), frame.y.copy(), frame.z.copy()
        x[valid] = (pts[:, 0] * scale).astype(np.float32)
        y[valid] = (pts[:, 1] * scale).astype(np.float32)
        z[valid] = np.where(scale > 0, pts[:, 2] * scale, UNDEREXPOSED).astype(np.float32)
        return replace(frame, x=x, y=y, z=z)

    def to_dict(self) -> dict[str, Any]:
        out = asdict(self)
        for key, value in out.items():
            if isinstance(value, tuple):
                out[key] = [_round(v) for v in value]
            elif isinstance(value, float):
                out[key] = _round(value)
        return out


def _round(v: float) -> float:
    return float(round(v, 4)) if math.isfinite(v) else v


def _design(r_mm: FloatArray, period_mm: float, harmonics: int) -> FloatArray:
    """(N, 1 + 2K) columns: 1, sin(2 pi r / P), cos(2 pi r / P), sin(4 pi r / P), ..."""
    cols = [np.ones_like(r_mm)]
    for k in range(1, harmonics + 1):
        w = 2.0 * np.pi * k * r_mm / period_mm
        cols += [np.sin(w), np.cos(w)]
    return np.stack(cols, axis=-1)


# --------------------------------------------------------------------------- learning


@dataclass(frozen=True)
class _Target:
    """One calibration frame's valid pixels and the current estimate of its plane.

    ``rays`` (N, 3) unit viewing rays, ``r_mm`` (N,) measured ranges, ``normal``
    the plane's unit normal pointing away from the camera, ``keep`` the pixels
    not rejected as outliers (both refined in place while fitting).
    """

    source: str
    distance_mm: float
    rays: FloatArray
    r_mm: FloatArray
    normal: FloatArray
    keep: NDArray[np.bool_]

    def error_mm(self) -> FloatArray:
        """Measured minus true range of each pixel for the current plane."""
        return self.r_mm - self.distance_mm / (self.rays @ self.normal)


def fit_calibration(
    frames: Sequence[Frame],
    distances_mm: Sequence[float],
    *,
    modulation_hz: float = O3D201_MODULATION_HZ,
    harmonics: int = 2,
    margin_mm: float = 100.0,
) -> RangeCalibration:
    """Learn the range error model from frames of a flat target at known distances.

    Parameters
    ----------
    frames : one or more frames, camera frame (metres), each of a flat, matte
        target that fills the view (at least 90 % of the valid pixels on one plane)
    distances_mm : per frame, the distance from the optical centre to the
        target plane along its normal, mm
    modulation_hz : the camera's modulation frequency (sets the period ``P``)
    harmonics : ``K``, the number of wiggling harmonics; frames at several
        distances spread over at least one period ``P`` pin them down, a single
        frame mostly the offset
    margin_mm : how far beyond the ranges seen the model is still used

    Raises
    ------
    CalibrationError
        Naming the frame: counts that differ, a frame with too few valid pixels,
        one that is not flat, or a distance far from where the plane is.
    """
    if len(frames) != len(distances_mm):
        raise CalibrationError(
            f"{len(frames)} frame(s) but {len(distances_mm)} target distance(s): "
            "give one --target-distance-mm per --frame"
        )
    if not frames:
        raise CalibrationError("no calibration frames given")
    if not 0 <= harmonics <= 8:
        raise CalibrationError(f"harmonics must be in [0, 8], got {harmonics}")
    if not (math.isfinite(margin_mm) and margin_mm >= 0):
        raise CalibrationError(f"margin must be zero or more, got {margin_mm} mm")
    if not (math.isfinite(modulation_hz) and modulation_hz > 0):
        raise CalibrationError(f"modulation frequency must be positive, got {modulation_hz}")
    targets = [_target(f, d) for f, d in zip(frames, distances_mm, strict=True)]
    period = wiggling_period_mm(modulation_hz)
    for t in targets:
        t.normal[:] = _plane_normal(t.rays * t.r_mm[:, None])
    coef = np.zeros(1 + 2 * harmonics)
    for _ in range(ITERATIONS):
        # Error model from the planes, then the planes from the corrected points.
        r_all = np.concatenate([t.r_mm[t.keep] for t in targets])
        e_all = np.concatenate([t.error_mm()[t.keep] for t in targets])
        coef = _ridge_fit(_design(r_all, period, harmonics), e_all)
        residuals = [t.error_mm() - _design(t.r_mm, period, harmonics) @ coef for t in targets]
        sigma = _robust_sigma(np.concatenate(residuals))
        for t, res in zip(targets, residuals, strict=True):
            t.keep[:] = np.abs(res) <= max(OUTLIER_SIGMAS * sigma, 5.0)
            corrected = t.rays * (t.r_mm - _design(t.r_mm, period, harmonics) @ coef)[:, None]
            t.normal[:] = _plane_normal(corrected[t.keep])
    raw = np.concatenate([t.error_mm()[t.keep] for t in targets])
    after = np.concatenate([res[t.keep] for t, res in zip(targets, residuals, strict=True)])
    seen = np.concatenate([t.r_mm[t.keep] for t in targets])
    cal = RangeCalibration(
        period_mm=period,
        offset_mm=float(coef[0]),
        sin_mm=tuple(float(v) for v in coef[1::2]),
        cos_mm=tuple(float(v) for v in coef[2::2]),
        range_mm=(float(seen.min()), float(seen.max())),
        margin_mm=float(margin_mm),
        target_distances_mm=tuple(float(d) for d in distances_mm),
        residual_mm=float(np.sqrt(np.mean(after**2))),
        raw_error_mm=float(np.sqrt(np.mean(raw**2))),
    )
    logger.info(
        "range calibration from %d frame(s): rms error %.1f -> %.1f mm over %.0f-%.0f mm",
        len(frames),
        cal.raw_error_mm,
        cal.residual_mm,
        *cal.range_mm,
    )
    return cal


def _target(frame: Frame, distance_mm: float) -> _Target:
    src = frame.source
    if not (math.isfinite(distance_mm) and distance_mm > 0):
        raise CalibrationError(f"{src}: target distance must be positive, got {distance_mm} mm")
    valid = frame.z > 0
    n_valid, n_pix = int(valid.sum()), valid.size
    if n_valid < max(MIN_VALID_SHARE * n_pix, 16):
        raise CalibrationError(
            f"{src}: only {n_valid} of {n_pix} pixels are valid (need {MIN_VALID_SHARE:.0%}): "
            "the target must fill the view, matte, neither over- nor under-exposed"
        )
    pts = np.stack([frame.x[valid], frame.y[valid], frame.z[valid]], axis=1).astype(float) * 1000.0
    r = np.linalg.norm(pts, axis=1)
    rays = pts / r[:, None]
    normal = _plane_normal(pts)
    dist = pts @ normal
    plane_d = float(np.median(dist))
    on = np.abs(dist - plane_d) <= FLAT_TOLERANCE_MM
    if on.mean() < MIN_FLAT_SHARE:
        raise CalibrationError(
            f"{src}: not a flat target filling the view: only {on.mean():.0%} of its valid "
            f"pixels lie within {FLAT_TOLERANCE_MM:.0f} mm of one plane "
            f"(need {MIN_FLAT_SHARE:.0%})"
        )
    if abs(plane_d - distance_mm) > MAX_DISTANCE_MISMATCH_MM:
        raise CalibrationError(
            f"{src}: the target plane is {plane_d:.0f} mm away but its target distance is "
            f"{distance_mm:.0f} mm (frames and distances in the wrong order?)"
        )
    return _Target(src, float(distance_mm), rays, r, normal, np.ones(len(r), dtype=bool))


def _plane_normal(points: FloatArray) -> FloatArray:
    """Unit normal (pointing away from the camera) of the plane through most of ``points``.

    Least squares with two rounds of trimming (gross outliers, stray pixels).
    """
    sel = np.ones(len(points), dtype=bool)
    normal = np.array([0.0, 0.0, 1.0])
    for _ in range(3):
        p = points[sel]
        centroid = p.mean(axis=0)
        _, _, vt = np.linalg.svd(p - centroid, full_matrices=False)
        normal = vt[2] if vt[2] @ centroid > 0 else -vt[2]
        res = (points - centroid) @ normal
        sel = np.abs(res) <= max(OUTLIER_SIGMAS * _robust_sigma(res), 5.0)
        if sel.sum() < 3:
            break
    return np.asarray(normal, dtype=float)


def _ridge_fit(design: FloatArray, values: FloatArray) -> FloatArray:
    """Least squares with a small ridge on the harmonic terms (not on the offset)."""
    penalty = np.full(design.shape[1], np.sqrt(RIDGE))
    penalty[0] = 0.0
    a = np.vstack([design, np.diag(penalty)])
    b = np.concatenate([values, np.zeros(design.shape[1])])
    coef, *_ = np.linalg.lstsq(a, b, rcond=None)
    return np.asarray(coef, dtype=float)


def _robust_sigma(values: NDArray[np.float64]) -> float:
    return float(1.4826 * np.median(np.abs(values - np.median(values))))


# --------------------------------------------------------------------------- files


def calibration_from_dict(data: Any, source: str) -> RangeCalibration:
    """Build a calibration from a file's parsed YAML; errors name ``source`` and the field."""
    if not isinstance(data, dict) or SECTION not in data:
        raise CalibrationError(
            f"{source}: no '{SECTION}' section (is this a file written by edge calibrate?)"
        )
    unknown = sorted(set(data) - {SECTION})
    if unknown:
        raise CalibrationError(f"{source}: unknown key(s) {unknown}; allowed: ['{SECTION}']")
    try:
        return build(RangeCalibration, data[SECTION], source, SECTION)
    except CalibrationError:
        raise
    except ConfigError as err:
        raise CalibrationError(str(err)) from err


def load_calibration(path: str | Path) -> RangeCalibration:
    """Read a calibration file written by :func:`save_calibration` (``edge calibrate``).

    Raises :class:`CalibrationError` naming the file and the field.
    """
    return calibration_from_dict(read_yaml(path), str(path))


def save_calibration(cal: RangeCalibration, path: str | Path) -> None:
    """Write ``cal`` as YAML: ``range_calibration: {period_mm: ..., offset_mm: ..., ...}``."""
    header = (
        "# Range calibration of a PMD camera (edge calibrate): measured range r (mm) has the\n"
        "# error e(r) = offset_mm + sum_k sin_mm[k-1] sin(2 pi k r / period_mm)\n"
        "#                        + cos_mm[k-1] cos(2 pi k r / period_mm);\n"
        "# edge moves each pixel along its ray to r - e(r), r clamped to range_mm +- margin_mm.\n"
    )
    body = yaml.safe_dump({SECTION: cal.to_dict()}, sort_keys=False, default_flow_style=None)
    Path(path).write_text(header + body, encoding="utf-8")
