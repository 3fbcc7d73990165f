"""The Open3D peer of the benchmark: a fair detector gets the easy cases right."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))

from peers import open3d_peer  # noqa: E402

from edge.frame import UNDEREXPOSED, make_frame  # noqa: E402
from edge.result import ReasonCode, Verdict  # noqa: E402

pytestmark = pytest.mark.skipif(
    not open3d_peer.available(), reason="open3d is not installed ('.[bench]')"
)


def test_a_clean_load_is_ok_with_poses_near_the_truth(scene) -> None:  # type: ignore[no-untyped-def]
    s = scene(seed=31)
    result = open3d_peer.detect_open3d(s.frame, s.model)
    assert result.verdict is Verdict.OK, result.reasons
    visible = [p for p in result.parcels if p.visible]
    assert len(visible) == 8 and all(p.present for p in visible)
    for p in visible:
        t = s.truth.parcels[p.id]
        assert np.hypot(p.x_mm - t["x_mm"], p.y_mm - t["y_mm"]) < 40
        assert abs(p.z_mm - t["z_mm"]) < 10
    assert len(result.parcels) == len(s.model) and result.timing_ms["total"] > 0


@pytest.mark.parametrize(
    ("scenario", "code"),
    [("missing", ReasonCode.PARCEL_MISSING), ("extra", ReasonCode.UNEXPECTED_OBJECT)],
)
def test_faulty_loads_are_nok(scene, scenario: str, code: ReasonCode) -> None:  # type: ignore[no-untyped-def]
    s = scene(seed=32, scenario=scenario)
    result = open3d_peer.detect_open3d(s.frame, s.model)
    assert result.verdict is Verdict.NOK and code in {r.code for r in result.reasons}


def test_a_frame_without_a_floor_is_a_bad_frame(scene) -> None:  # type: ignore[no-untyped-def]
    s = scene(seed=31)
    z = np.full(s.frame.shape, UNDEREXPOSED, dtype=np.float32)
    result = open3d_peer.detect_open3d(make_frame(s.frame.x, s.frame.y, z), s.model)
    assert [r.code for r in result.reasons] == [ReasonCode.BAD_FRAME]
