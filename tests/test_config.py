"""Configuration: one validation at start-up, errors that name file, key and range."""

from __future__ import annotations

from pathlib import Path

import pytest

from edge.cli.detection import load_detection_params
from edge.config import build, describe
from edge.detection import DetectionParams
from edge.errors import ConfigError


def test_defaults_and_overrides() -> None:
    params = build(DetectionParams, {"coarse": {"tau_mm": 30}, "placement": {"center_mm": [10, -5]}},
                   "c.yaml")
    assert params.coarse.tau_mm == 30.0
    assert params.placement.center_mm == (10.0, -5.0)
    assert params.fine == DetectionParams().fine


@pytest.mark.parametrize(
    ("data", "message"),
    [
        ({"coarse": {"tau": 3}}, "c.yaml: coarse: unknown key(s) ['tau']"),
        ({"coarse": {"tau_factor": 1.5}}, "c.yaml: coarse.tau_factor: must be in [0.1, 0.999], got 1.5"),
        ({"fine": {"max_iterations": 2.5}}, "c.yaml: fine.max_iterations: must be a whole number"),
        ({"coarse": {"initialise": "yes"}}, "c.yaml: coarse.initialise: must be true or false"),
        ({"placement": {"center_mm": [1]}}, "c.yaml: placement.center_mm: must be a list of 2 values"),
        ({"limits": "strict"}, "c.yaml: limits: must be a mapping"),
    ],
)
def test_errors_name_file_key_and_allowed(data: dict, message: str) -> None:  # type: ignore[type-arg]
    with pytest.raises(ConfigError) as err:
        build(DetectionParams, data, "c.yaml")
    assert message in str(err.value)


def test_detection_section_of_a_config_file(tmp_path: Path) -> None:
    path = tmp_path / "cell.yaml"
    path.write_text("detection:\n  limits:\n    max_shift_mm: 120\nplc: {}\n")
    assert load_detection_params(path).limits.max_shift_mm == 120.0
    path.write_text("detection: [1, 2]\n")
    with pytest.raises(ConfigError, match="detection: must be a mapping"):
        load_detection_params(path)
    path.write_text("detection: {limits: {max_shift_mm: 120}\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_detection_params(path)


def test_every_setting_is_documented() -> None:
    rows = describe(DetectionParams)
    assert len(rows) > 30
    assert all(doc for _, _, _, doc in rows)
