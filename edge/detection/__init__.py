"""Detection of a pallet load in a depth frame: pure numpy/scipy, no I/O.

``detect(frame, model, params) -> Detection`` is the entry point. It runs the
pipeline that ``params.method`` names:

- ``edge`` (default): the sub-pixel pipeline of ``refined`` — flying pixels
  labelled in ``scan``, face coverage measured and rendered in ``coverage``,
  edges fitted in ``refine``;
- ``paper``: the paper's algorithm as published, kept as the baseline —
  ``preprocess`` (§3.2), ``coarse`` (§3.3–3.4), ``fine`` (§3.5) and ``verify``
  (§3.6), sequenced by ``pipeline``.

Both end in ``verdict`` (reasons and per-parcel results).
"""

from edge.detection import pipeline, refined
from edge.detection.params import DetectionParams
from edge.frame import Frame
from edge.model import PalletModel
from edge.result import Detection

DEFAULT_PARAMS = DetectionParams()


def detect(frame: Frame, model: PalletModel, params: DetectionParams = DEFAULT_PARAMS) -> Detection:
    """Find every visible parcel of ``model`` in ``frame`` and decide OK / NOK.

    Returns a :class:`Detection` in the ground frame (mm, degrees); a frame
    that cannot be used gives verdict NOK with reason ``BAD_FRAME``.
    """
    if params.method == "paper":
        return pipeline.detect(frame, model, params)
    return refined.detect(frame, model, params)


__all__ = ["DEFAULT_PARAMS", "DetectionParams", "detect"]
