"""The configuration files shipped in configs/ are valid and up to date."""

from __future__ import annotations

from pathlib import Path

from edge.cli.detection import load_detection_params
from edge.config import defaults_yaml
from edge.detection import DetectionParams

CONFIGS = Path(__file__).resolve().parents[1] / "configs"


def test_detection_defaults_file_is_current() -> None:
    path = CONFIGS / "detection.yaml"
    text = path.read_text()
    assert defaults_yaml(DetectionParams, "detection") in text, (
        "configs/detection.yaml is stale: regenerate it with edge.config.defaults_yaml"
    )
    assert load_detection_params(path) == DetectionParams()
