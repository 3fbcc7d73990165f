"""The paper's detection pipeline: pure numpy/scipy, no I/O.

``detect(frame, model, params) -> Detection`` is the entry point; the stages
live in ``preprocess`` (§3.2), ``coarse`` (§3.3–3.4), ``fine`` (§3.5) and
``verify`` (§3.6).
"""

from edge.detection.params import DetectionParams
from edge.detection.pipeline import DEFAULT_PARAMS, detect

__all__ = ["DEFAULT_PARAMS", "DetectionParams", "detect"]
