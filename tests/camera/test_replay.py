"""The replay camera: recorded frames through the camera interface."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from edge.camera import CameraConfig, ReplayCamera, make_camera
from edge.errors import CameraError, CameraInitError, FrameError
from edge.frame import Frame, save_frame


def test_frames_come_back_in_name_order_and_loop(tmp_path: Path, frames: list[Frame]) -> None:
    for name, frame in zip(("b.npz", "a.npz", "c.npz"), frames, strict=False):
        save_frame(frame, tmp_path / name)
    (tmp_path / "notes.txt").write_text("not a frame")
    with make_camera(CameraConfig(kind="replay", replay_path=str(tmp_path))) as camera:
        assert camera.connected
        got = [camera.grab() for _ in range(4)]
    assert [Path(f.source).name for f in got] == ["a.npz", "b.npz", "c.npz", "a.npz"]
    assert np.array_equal(got[1].z, frames[0].z)
    assert not camera.connected


def test_without_loop_the_end_is_an_error(tmp_path: Path, frames: list[Frame]) -> None:
    save_frame(frames[0], tmp_path / "only.npz")
    camera = ReplayCamera(tmp_path, loop=False)
    info = camera.open()
    assert (info.device, info.address) == ("replay", str(tmp_path))
    camera.grab()
    with pytest.raises(CameraError, match="all 1 frames served"):
        camera.grab()
    camera.close()
    camera.close()
    with pytest.raises(CameraError, match="before open"):
        camera.grab()


def test_empty_or_missing_folders_and_bad_files_are_named(tmp_path: Path) -> None:
    with pytest.raises(CameraInitError, match="no frame files"):
        ReplayCamera(tmp_path).open()
    with pytest.raises(CameraInitError, match="not a folder"):
        ReplayCamera(tmp_path / "missing").open()
    (tmp_path / "broken.npz").write_bytes(b"not a zip")
    camera = ReplayCamera(tmp_path)
    camera.open()
    with pytest.raises(FrameError, match="broken.npz: cannot read frame file"):
        camera.grab()
