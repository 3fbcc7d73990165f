"""The paper's pipeline end to end: frame + nominal model → poses and a verdict.

Stages (paper section → module): §3.2 ``preprocess``, §3.3–3.4 ``coarse``,
§3.5 ``fine``, §3.6 ``verify``. This module only sequences them and turns
their outcome into a :class:`edge.result.Detection`; it never raises for a
pallet that is not OK. It is kept as the literal-paper baseline beside the
sub-pixel pipeline of ``refined`` (``detection.method: paper``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from edge.detection.coarse import coarse_fit
from edge.detection.fine import fine_fit, presence
from edge.detection.params import DetectionParams
from edge.detection.preprocess import PreprocessFailure, preprocess
from edge.detection.support import ModelGeometry, nominal_pose, place
from edge.detection.verdict import (
    Clock,
    Fit,
    bad_frame,
    blob_diagnostics,
    fit_reasons,
    ground_diagnostics,
    object_reasons,
    parcel_results,
)
from edge.detection.verify import height_above_model, unexplained_blobs
from edge.frame import Frame
from edge.model import PalletModel
from edge.result import Detection, Verdict

DEFAULT_PARAMS = DetectionParams()


def detect(frame: Frame, model: PalletModel, params: DetectionParams = DEFAULT_PARAMS) -> Detection:
    """Find every visible parcel of ``model`` in ``frame`` and decide OK / NOK.

    Returns a :class:`Detection` in the ground frame (mm, degrees). A frame
    that cannot be used gives verdict NOK with reason ``BAD_FRAME``.
    """
    clock = Clock()
    geom = ModelGeometry.from_model(model)
    nominal = nominal_pose(geom, params.placement.center_mm, params.placement.yaw_deg)
    cloud, stats = preprocess(frame, params.preprocess)
    clock.lap("preprocess")
    if isinstance(cloud, PreprocessFailure):
        centers, yaws = place(geom, nominal.as_array()[None])
        return bad_frame(model, geom, centers[0], yaws[0], cloud, clock)

    coarse = coarse_fit(geom, cloud.points, nominal, params.coarse, params.placement)
    centers_c, yaws_c = (a[0] for a in place(geom, coarse.pose.as_array()[None]))
    clock.lap("coarse")

    phi_c = params.coarse.phi_c_mm
    visible = geom.visible
    candidates = np.flatnonzero(visible & coarse.kept)
    hidden = ~visible & coarse.kept
    first = presence(
        cloud,
        geom,
        centers_c,
        yaws_c,
        candidates,
        coarse.kept,  # every parcel that can be there may block the view
        phi_c,
        params.fine.phi_a_initial,
        params.fine,
    )
    detected = np.zeros(len(model), dtype=bool)
    detected[candidates] = first.present
    centers_f, yaws_f, fine_iterations = fine_fit(
        cloud, geom, centers_c, yaws_c, detected, hidden | detected, phi_c, params.fine
    )
    final = presence(
        cloud,
        geom,
        centers_f,
        yaws_f,
        candidates,
        hidden | detected,
        phi_c,
        params.fine.phi_a,
        params.fine,
    )
    present = np.zeros(len(model), dtype=bool)
    present[candidates] = final.present
    clock.lap("fine")

    solid = hidden | present
    pallet_xy, _ = place(geom, coarse.pose.as_array()[None], geom.pallet_center[None])
    pallet_center = pallet_xy[0, 0]
    above, in_roi = height_above_model(
        cloud, geom, centers_f, yaws_f, solid, pallet_center, coarse.pose.yaw, params.verify
    )
    blobs = unexplained_blobs(cloud, above, in_roi, params.verify)
    clock.lap("verify")

    fit = Fit(candidates, final, centers_c, yaws_c, centers_f, yaws_f)
    reasons = fit_reasons(model, geom, params, coarse, nominal.as_array(), fit)
    reasons.extend(object_reasons(blobs, params))
    parcels = parcel_results(model, geom, coarse.kept, fit)
    verdict = Verdict.OK if not reasons else Verdict.NOK
    diagnostics: dict[str, Any] = {
        "frame": stats.to_dict(),
        "ground": ground_diagnostics(cloud.rotation, cloud.camera),
        "pallet": {
            "x_mm": round(float(pallet_center[0]), 1),
            "y_mm": round(float(pallet_center[1]), 1),
            "yaw_deg": round(float(np.degrees(coarse.pose.yaw)), 2),
        },
        "coarse": {
            "iterations": coarse.iterations,
            "support": coarse.support,
            "upper_bound_mm": round(coarse.upper_bound_mm, 1),
        },
        "fine": {"iterations": fine_iterations},
        "unexplained": blob_diagnostics(blobs),
    }
    return Detection(model.pallet_id, verdict, tuple(reasons), parcels, clock.total(), diagnostics)
