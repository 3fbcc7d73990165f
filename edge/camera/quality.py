"""Acquisition quality: temporal averaging, invalid-pixel shares, an exposure check.

These work on :class:`~edge.frame.Frame` objects from any camera (driver,
replay, emulator), so the cell cycle can call them whatever the source.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from edge.camera.base import Camera
from edge.config import setting
from edge.frame import OVEREXPOSED, UNDEREXPOSED, Frame, make_frame


@dataclass(frozen=True)
class QualityLimits:
    """When a frame's exposure is worth a warning (shares of all pixels, 0..1)."""

    max_overexposed: float = setting(
        0.10, lo=0.0, hi=1.0, doc="over-exposed share (z = -1) above which to warn"
    )
    max_underexposed: float = setting(
        0.10, lo=0.0, hi=1.0, doc="under-exposed share (z = -2) above which to warn"
    )
    max_invalid: float = setting(
        0.25, lo=0.0, hi=1.0, doc="share of all invalid pixels above which to warn"
    )


@dataclass(frozen=True)
class ExposureReport:
    """Shares of invalid pixels in one frame and, when a limit is passed, a hint why."""

    invalid: float
    overexposed: float
    underexposed: float
    median_amplitude: float | None  # of the valid pixels; None without an amplitude image
    hints: tuple[str, ...]

    @property
    def ok(self) -> bool:
        return not self.hints

    def summary(self) -> str:
        amp = "" if self.median_amplitude is None else f", amplitude {self.median_amplitude:.0f}"
        text = (
            f"valid {100 * (1 - self.invalid):.1f} %, over-exposed "
            f"{100 * self.overexposed:.1f} %, under-exposed "
            f"{100 * self.underexposed:.1f} %{amp}"
        )
        return "; ".join((text, *self.hints))


def invalid_share(frame: Frame) -> float:
    """Share of the frame's pixels that are invalid (``z <= 0``), 0..1."""
    return float(1.0 - frame.valid.mean())


def check_exposure(frame: Frame, limits: QualityLimits | None = None) -> ExposureReport:
    """Count over- and under-exposed pixels and say what to change when there are too many."""
    limits = limits or QualityLimits()
    over = float((frame.z == OVEREXPOSED).mean())
    under = float((frame.z == UNDEREXPOSED).mean())
    invalid = invalid_share(frame)
    hints: list[str] = []
    if over > limits.max_overexposed:
        hints.append(
            f"integration time too long or surface too shiny: {100 * over:.0f} % "
            f"over-exposed (limit {100 * limits.max_overexposed:.0f} %)"
        )
    if under > limits.max_underexposed:
        hints.append(
            f"integration time too short or scene too dark or far: {100 * under:.0f} % "
            f"under-exposed (limit {100 * limits.max_underexposed:.0f} %)"
        )
    if invalid > limits.max_invalid and not hints:
        hints.append(
            f"{100 * invalid:.0f} % of the pixels invalid (limit {100 * limits.max_invalid:.0f} %)"
        )
    valid = frame.valid
    amplitude = None
    if frame.amplitude is not None and valid.any():
        amplitude = float(np.median(frame.amplitude[valid]))
    return ExposureReport(invalid, over, under, amplitude, tuple(hints))


def average_frames(frames: Sequence[Frame], min_valid: int | None = None) -> Frame:
    """Temporal filter: per-pixel mean of several frames of a still scene.

    Parameters
    ----------
    frames
        Frames of one shape, camera frame, metres.
    min_valid
        A pixel is valid in the result when it is valid in at least this many
        frames (default: more than half of them); its x, y, z (and amplitude)
        are the mean over the frames where it is valid.

    Returns
    -------
    Frame
        An invalid pixel's ``z`` is -1 when any frame saw it over-exposed,
        else -2 when any saw it under-exposed, else the lowest code seen; the
        amplitude is the mean over all frames.
    """
    if not frames:
        raise ValueError("average_frames needs at least one frame")
    shape = frames[0].shape
    if any(f.shape != shape for f in frames):
        raise ValueError(f"frames differ in shape: {sorted({f.shape for f in frames})}")
    need = len(frames) // 2 + 1 if min_valid is None else min_valid
    if not 1 <= need <= len(frames):
        raise ValueError(f"min_valid must be in [1, {len(frames)}], got {need}")
    valid = np.stack([f.valid for f in frames])
    count = valid.sum(axis=0)

    def mean(images: list[np.ndarray]) -> np.ndarray:
        total = np.where(valid, np.stack(images), 0.0).sum(axis=0, dtype=np.float64)
        return (total / np.maximum(count, 1)).astype(np.float32)

    z_stack = np.stack([f.z for f in frames])
    other = np.where(valid, np.inf, z_stack).min(axis=0)  # some frame's own invalid code
    code = np.where(
        (z_stack == OVEREXPOSED).any(axis=0),
        OVEREXPOSED,
        np.where((z_stack == UNDEREXPOSED).any(axis=0), UNDEREXPOSED, other),
    )
    keep = count >= need
    x, y = mean([f.x for f in frames]), mean([f.y for f in frames])
    z = np.where(keep, mean([f.z for f in frames]), code).astype(np.float32)
    amplitudes = [f.amplitude for f in frames if f.amplitude is not None]
    amplitude = None
    if len(amplitudes) == len(frames):
        amplitude = np.mean(amplitudes, axis=0, dtype=np.float64).astype(np.float32)
    return make_frame(
        np.where(keep, x, 0.0).astype(np.float32),
        np.where(keep, y, 0.0).astype(np.float32),
        z,
        amplitude,
        source=f"<mean of {len(frames)} frames from {frames[0].source}>",
    )


def acquire(camera: Camera, count: int = 1) -> Frame:
    """One frame, or the temporal mean of ``count`` consecutive frames (``average_count``)."""
    if count < 1:
        raise ValueError(f"count must be at least 1, got {count}")
    frames = [camera.grab() for _ in range(count)]
    return frames[0] if count == 1 else average_frames(frames)
