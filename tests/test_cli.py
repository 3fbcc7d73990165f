"""``edge simulate`` and ``edge detect`` end to end, as a test rig would call them."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from edge.cli import main


@pytest.fixture(scope="module")
def scenes(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("scenes")
    assert main(["simulate", "--scenario", "missing", "--seed", "5", "--count", "2",
                 "--out", str(out)]) == 0
    return out


def test_simulate_writes_frame_model_and_truth(scenes: Path) -> None:
    names = sorted(p.name for p in scenes.iterdir())
    assert names == ["000005-frame.npz", "000005-model.yaml", "000005-truth.json",
                     "000006-frame.npz", "000006-model.yaml", "000006-truth.json"]
    truth = json.loads((scenes / "000005-truth.json").read_text())
    assert truth["expected_verdict"] == "NOK" and truth["target"] in truth["parcels"]
    with np.load(scenes / "000005-frame.npz") as f:
        assert f["z"].shape == (50, 64) and f["z"].dtype == np.float32


def test_detect_json_one_line_per_frame(scenes: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rc = main(["detect", "--model", str(scenes / "000005-model.yaml"),
               "--frame", str(scenes / "000005-frame.npz"),
               "--frame", str(scenes / "000005-frame.npz"), "--json"])
    out = capsys.readouterr().out.strip().splitlines()
    assert rc == 0 and len(out) == 2
    first = json.loads(out[0])
    truth = json.loads((scenes / "000005-truth.json").read_text())
    assert first["verdict"] == "NOK"
    assert first["reasons"][0] == {"code": "PARCEL_MISSING", "parcel": truth["target"],
                                   "detail": first["reasons"][0]["detail"]}
    assert {p["id"] for p in first["parcels"]} == set(truth["parcels"])
    assert set(first["parcels"][0]) >= {"id", "visible", "present", "x_mm", "y_mm", "z_mm",
                                        "yaw_deg", "dx_mm", "dy_mm", "dyaw_deg"}
    assert first["timing_ms"]["total"] > 0
    assert json.loads(out[1])["verdict"] == "NOK"


def test_detect_summary_for_people(scenes: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["detect", "--model", str(scenes / "000006-model.yaml"),
                 "--frame", str(scenes / "000006-frame.npz")]) == 0
    out = capsys.readouterr().out
    assert ": NOK (" in out and "PARCEL_MISSING" in out and "(not found)" in out


def test_unreadable_input_is_one_line_and_exit_2(scenes: Path, tmp_path: Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    bad_model = tmp_path / "bad.yaml"
    bad_model.write_text("pallet_id: X\nparcels:\n  - {id: A, size_mm: [1, -2, 3], center_mm: [0, 0]}\n")
    rc = main(["detect", "--model", str(bad_model), "--frame", str(scenes / "000005-frame.npz")])
    err = capsys.readouterr()
    assert rc == 2 and err.out == ""
    assert err.err.strip().count("\n") == 0
    assert "bad.yaml: parcel A (parcels[0]).size_mm[1]: must be positive" in err.err
    bad_frame = tmp_path / "bad.npz"
    np.savez(bad_frame, x=np.zeros((50, 64), np.float32), y=np.zeros((50, 64), np.float32),
             z=np.zeros((50, 63), np.float32))
    rc = main(["detect", "--model", str(scenes / "000005-model.yaml"),
               "--frame", str(scenes / "000005-frame.npz"), "--frame", str(bad_frame), "--json"])
    err = capsys.readouterr()
    assert rc == 2 and err.out == ""  # nothing printed before the bad frame was found
    assert "'z' shape (50, 63)" in err.err or "differs from 'z' shape" in err.err


def test_console_script_runs(scenes: Path) -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "edge", "detect", "--model", str(scenes / "000005-model.yaml"),
         "--frame", str(scenes / "000005-frame.npz"), "--json"],
        capture_output=True, text=True, timeout=120, check=False,
    )
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["pallet_id"] == "SIM-MISSING-5"
