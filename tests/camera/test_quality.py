"""Acquisition quality: temporal mean, invalid shares, exposure hints."""

from __future__ import annotations

import numpy as np
import pytest

from edge.camera import QualityLimits, acquire, average_frames, check_exposure, invalid_share
from edge.frame import Frame, make_frame


def frame_of(z: np.ndarray, amplitude: float | None = 100.0) -> Frame:
    z = z.astype(np.float32)
    x = np.where(z > 0, 0.5 * z, 0.0).astype(np.float32)
    amp = None if amplitude is None else np.full(z.shape, amplitude, np.float32)
    return make_frame(x, -x, z, amp)


def test_shares_and_hint_name_what_to_change() -> None:
    z = np.full((10, 10), 2.0)
    z.flat[:18] = -1.0  # 18 % over-exposed
    z.flat[18:21] = -2.0
    report = check_exposure(frame_of(z))
    assert invalid_share(frame_of(z)) == pytest.approx(0.21)
    assert (report.overexposed, report.underexposed) == (pytest.approx(0.18), pytest.approx(0.03))
    assert not report.ok
    assert report.hints == (
        "integration time too long or surface too shiny: 18 % over-exposed (limit 10 %)",
    )
    assert "valid 79.0 %" in report.summary() and "amplitude 100" in report.summary()


def test_under_exposure_and_plain_invalid_pixels_get_their_own_hints() -> None:
    z = np.full((10, 10), 2.0)
    z.flat[:30] = -2.0
    assert "30 % under-exposed" in check_exposure(frame_of(z)).hints[0]
    z = np.full((10, 10), 2.0)
    z.flat[:30] = 0.0  # invalid, but neither code
    report = check_exposure(frame_of(z), QualityLimits(max_invalid=0.2))
    assert report.hints == ("30 % of the pixels invalid (limit 20 %)",)
    assert check_exposure(frame_of(np.full((10, 10), 2.0))).ok


def test_average_is_the_mean_over_the_frames_where_a_pixel_is_valid() -> None:
    a, b, c = (np.full((6, 6), v) for v in (2.0, 2.2, 2.4))
    b[0, 0] = -1.0  # valid in 2 of 3: kept, mean of the two valid ones
    b[1, 1] = c[1, 1] = -2.0  # valid in 1 of 3: invalid, under-exposed
    a[2, 2] = -2.0
    b[2, 2] = -1.0
    c[2, 2] = 0.0  # invalid everywhere, seen over-exposed once: -1 wins
    mean = average_frames([frame_of(a), frame_of(b, 200.0), frame_of(c, 300.0)])
    assert mean.z[3, 3] == pytest.approx(2.2)
    assert mean.z[0, 0] == pytest.approx(2.2)  # (2.0 + 2.4) / 2
    assert mean.x[0, 0] == pytest.approx(1.1)
    assert (mean.z[1, 1], mean.z[2, 2]) == (-2.0, -1.0)
    assert (mean.x[1, 1], mean.y[2, 2]) == (0.0, 0.0)
    assert mean.amplitude is not None and mean.amplitude[0, 0] == pytest.approx(200.0)
    strict = average_frames([frame_of(a), frame_of(b), frame_of(c)], min_valid=3)
    assert strict.z[0, 0] == -1.0


def test_average_refuses_what_it_cannot_average() -> None:
    with pytest.raises(ValueError, match="at least one frame"):
        average_frames([])
    with pytest.raises(ValueError, match="differ in shape"):
        average_frames([frame_of(np.ones((6, 6))), frame_of(np.ones((6, 7)))])
    with pytest.raises(ValueError, match=r"min_valid must be in \[1, 1\]"):
        average_frames([frame_of(np.ones((6, 6)))], min_valid=2)


class ListCamera:
    """A camera over a list of frames (the Camera protocol, no I/O)."""

    def __init__(self, frames: list[Frame]) -> None:
        self.frames = list(frames)
        self.connected = True

    def open(self) -> None:
        pass

    def grab(self) -> Frame:
        return self.frames.pop(0)

    def close(self) -> None:
        pass


def test_acquire_grabs_count_frames_and_averages_them() -> None:
    frames = [frame_of(np.full((6, 6), v)) for v in (2.0, 2.2, 2.4, 9.0)]
    camera = ListCamera(frames)
    assert acquire(camera, 1) is frames[0]
    assert acquire(camera, 2).z[0, 0] == pytest.approx(2.3)
    assert len(camera.frames) == 1
    with pytest.raises(ValueError, match="at least 1"):
        acquire(camera, 0)
