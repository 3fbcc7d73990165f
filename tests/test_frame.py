"""Frame files: the spec's .npz layout, and clear errors for anything else."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from edge.errors import FrameError
from edge.frame import load_frame, make_frame, save_frame


def arrays(shape=(50, 64)):  # type: ignore[no-untyped-def]
    z = np.full(shape, 3.1, np.float32)
    return {"x": np.zeros(shape, np.float32), "y": np.zeros(shape, np.float32), "z": z}


def test_round_trip_keeps_invalid_codes_and_ignores_extra_keys(tmp_path: Path) -> None:
    a = arrays()
    a["z"][0, 0], a["z"][1, 1] = -1.0, -2.0
    a["x"][0, 0] = np.nan  # x, y of invalid pixels mean nothing
    np.savez(tmp_path / "f.npz", **a, amplitude=np.ones((50, 64), np.float32), note=np.array([1]))
    frame = load_frame(tmp_path / "f.npz")
    assert frame.shape == (50, 64) and frame.amplitude is not None
    assert frame.z[0, 0] == -1.0 and frame.z[1, 1] == -2.0
    assert frame.valid.sum() == 50 * 64 - 2
    save_frame(frame, tmp_path / "g.npz")
    again = load_frame(tmp_path / "g.npz")
    assert np.array_equal(again.z, frame.z)


def test_other_resolutions_are_frames() -> None:
    assert make_frame(**arrays((264, 352))).shape == (264, 352)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda a: a.pop("y"), "missing array(s) ['y']"),
        (lambda a: a.update(z=a["z"].astype(np.int32)), "'z': dtype must be float32, got int32"),
        (lambda a: a.update(x=np.zeros((50, 63), np.float32)), "'x': shape (50, 63) differs"),
        (lambda a: a.update(z=np.zeros((3200,), np.float32)), "'z': must be 2-D"),
        (lambda a: a["z"].__setitem__((4, 5), np.nan), "'z': 1 non-finite value(s), first at row 4, col 5"),
        (lambda a: a["y"].__setitem__((2, 3), np.inf), "'y': 1 non-finite value(s), first at row 2, col 3"),
    ],
)
def test_malformed_frames_name_the_problem(tmp_path: Path, change, message: str) -> None:  # type: ignore[no-untyped-def]
    a = arrays()
    change(a)
    path = tmp_path / "bad.npz"
    np.savez(path, **a)
    with pytest.raises(FrameError) as err:
        load_frame(path)
    assert str(err.value).startswith(str(path))
    assert message in str(err.value)


def test_not_an_npz(tmp_path: Path) -> None:
    path = tmp_path / "junk.npz"
    path.write_bytes(b"this is not a zip file")
    with pytest.raises(FrameError, match="cannot read frame file"):
        load_frame(path)
    with pytest.raises(FrameError, match="cannot read frame file"):
        load_frame(tmp_path / "absent.npz")
