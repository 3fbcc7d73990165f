"""The paper's pipeline end to end: frame + nominal model → poses and a verdict.

Stages (paper section → module): §3.2 ``preprocess``, §3.3–3.4 ``coarse``,
§3.5 ``fine``, §3.6 ``verify``. This module only sequences them and turns
their outcome into a :class:`edge.result.Detection`; it never raises for a
pallet that is not OK.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from edge.detection.coarse import CoarseResult, coarse_fit
from edge.detection.fine import Presence, fine_fit, presence
from edge.detection.params import DetectionParams
from edge.detection.preprocess import PreprocessFailure, preprocess
from edge.detection.support import ModelGeometry, nominal_pose, place
from edge.detection.verify import height_above_model, unexplained_blobs
from edge.frame import Frame
from edge.geometry import FloatArray, wrap_full_turn_deg, wrap_half_turn_deg
from edge.model import PalletModel
from edge.result import Detection, ParcelResult, Reason, ReasonCode, Verdict

DEFAULT_PARAMS = DetectionParams()
MAX_OBJECT_REASONS = 5


class _Clock:
    def __init__(self) -> None:
        self.start = self.last = time.perf_counter()
        self.laps: dict[str, float] = {}

    def lap(self, name: str) -> None:
        now = time.perf_counter()
        self.laps[name] = (now - self.last) * 1000.0
        self.last = now

    def total(self) -> dict[str, float]:
        return {"total": (time.perf_counter() - self.start) * 1000.0, **self.laps}


def detect(frame: Frame, model: PalletModel, params: DetectionParams = DEFAULT_PARAMS) -> Detection:
    """Find every visible parcel of ``model`` in ``frame`` and decide OK / NOK.

    Returns a :class:`Detection` in the ground frame (mm, degrees). A frame
    that cannot be used gives verdict NOK with reason ``BAD_FRAME``.
    """
    clock = _Clock()
    geom = ModelGeometry.from_model(model)
    nominal = nominal_pose(geom, params.placement.center_mm, params.placement.yaw_deg)
    cloud, stats = preprocess(frame, params.preprocess)
    clock.lap("preprocess")
    if isinstance(cloud, PreprocessFailure):
        centers, yaws = place(geom, nominal.as_array()[None])
        return _bad_frame(model, geom, centers[0], yaws[0], cloud, clock)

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

    fit = _Fit(candidates, final, centers_c, yaws_c, centers_f, yaws_f)
    reasons = _reasons(model, geom, params, coarse, nominal.as_array(), fit)
    for blob in [b for b in blobs if b.area_mm2 >= params.verify.min_object_area_mm2][
        :MAX_OBJECT_REASONS
    ]:
        reasons.append(
            Reason(
                ReasonCode.UNEXPECTED_OBJECT,
                detail=f"{blob.area_mm2 / 100:.0f} cm² at ({blob.x_mm:.0f}, {blob.y_mm:.0f}) mm, "
                f"{blob.height_above_mm:.0f} mm above the expected surface",
            )
        )
    parcels = _parcel_results(model, geom, coarse.kept, fit)
    verdict = Verdict.OK if not reasons else Verdict.NOK
    diagnostics: dict[str, Any] = {
        "frame": stats.to_dict(),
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
        # Camera → ground transform (ground = R @ camera + t, mm) for the cycle picture.
        "ground": {
            "rotation": np.round(cloud.rotation, 9).tolist(),
            "translation_mm": np.round(cloud.camera, 3).tolist(),
        },
        "unexplained": [
            {
                "area_cm2": round(b.area_mm2 / 100, 1),
                "x_mm": round(b.x_mm, 1),
                "y_mm": round(b.y_mm, 1),
                "above_mm": round(b.height_above_mm, 1),
            }
            for b in blobs[:MAX_OBJECT_REASONS]
        ],
    }
    return Detection(model.pallet_id, verdict, tuple(reasons), parcels, clock.total(), diagnostics)


@dataclass(frozen=True)
class _Fit:
    """Where the coarse (``_c``) and fine (``_f``) fits put the parcels, and who is there."""

    candidates: NDArray[np.intp]  # visible parcels the camera can see at their height
    final: Presence  # eq. 18 for the candidates after the fine fit
    centers_c: FloatArray
    yaws_c: FloatArray
    centers_f: FloatArray
    yaws_f: FloatArray


def _reasons(
    model: PalletModel,
    geom: ModelGeometry,
    params: DetectionParams,
    coarse: CoarseResult,
    nominal: FloatArray,
    fit: _Fit,
) -> list[Reason]:
    reasons: list[Reason] = []
    final, centers_c, yaws_c, centers_f, yaws_f = (
        fit.final,
        fit.centers_c,
        fit.yaws_c,
        fit.centers_f,
        fit.yaws_f,
    )
    limits = params.limits
    pose = coarse.pose.as_array()
    offset_mm = float(np.hypot(*(pose[:2] - nominal[:2])))
    turn_deg = float(abs(wrap_full_turn_deg(np.degrees(pose[2] - nominal[2]))))
    if offset_mm > params.placement.limit_mm or turn_deg > params.placement.limit_deg:
        reasons.append(
            Reason(
                ReasonCode.PLACEMENT_LIMIT,
                detail=f"load is {offset_mm:.0f} mm / {turn_deg:.1f}° from its expected placement "
                f"(limits {params.placement.limit_mm:.0f} mm / {params.placement.limit_deg:.0f}°)",
            )
        )
    for i in np.flatnonzero(geom.visible & ~coarse.kept):
        reasons.append(
            Reason(
                ReasonCode.PARCEL_MISSING,
                model.parcels[i].id,
                f"its top at {geom.tops[i]:.0f} mm is above everything seen "
                f"({coarse.upper_bound_mm:.0f} mm)",
            )
        )
    for k, i in enumerate(fit.candidates):
        pid = model.parcels[i].id
        if not final.seen[k]:
            reasons.append(
                Reason(
                    ReasonCode.PARCEL_UNSEEN,
                    pid,
                    f"only {final.expected[k]} usable pixels see its top face",
                )
            )
            continue
        if not final.present[k] and final.covered[k] * 2 >= final.expected[k]:
            reasons.append(
                Reason(
                    ReasonCode.PARCEL_UNSEEN,
                    pid,
                    f"{final.covered[k]} of {final.expected[k]} pixels see something above "
                    "its top face",
                )
            )
            continue
        if not final.present[k]:
            reasons.append(
                Reason(
                    ReasonCode.PARCEL_MISSING,
                    pid,
                    f"{final.support[k]} of {final.expected[k]} expected points support "
                    "its top face",
                )
            )
            continue
        shift = float(np.hypot(*(centers_f[i] - centers_c[i])))
        turn = float(abs(wrap_half_turn_deg(np.degrees(yaws_f[i] - yaws_c[i]))))
        if shift > limits.max_shift_mm or turn > limits.max_yaw_deg:
            reasons.append(
                Reason(
                    ReasonCode.DISPLACEMENT_LIMIT,
                    pid,
                    f"moved {shift:.0f} mm / {turn:.1f}° (limits {limits.max_shift_mm:.0f} mm / "
                    f"{limits.max_yaw_deg:.0f}°)",
                )
            )
        dz = float(final.height[k] - geom.tops[i])
        if abs(dz) > limits.height_tolerance_mm:
            reasons.append(
                Reason(
                    ReasonCode.HEIGHT_MISMATCH,
                    pid,
                    f"top face at {final.height[k]:.0f} mm, model {geom.tops[i]:.0f} mm "
                    f"(tolerance {limits.height_tolerance_mm:.0f} mm)",
                )
            )
    return reasons


def _parcel_results(
    model: PalletModel, geom: ModelGeometry, kept: NDArray[np.bool_], fit: _Fit
) -> tuple[ParcelResult, ...]:
    visible, candidates, final = geom.visible, fit.candidates, fit.final
    centers_c, yaws_c, centers_f, yaws_f = fit.centers_c, fit.yaws_c, fit.centers_f, fit.yaws_f
    found = {int(i): k for k, i in enumerate(candidates) if final.present[k]}
    ratio = {int(i): float(final.ratio[k]) for k, i in enumerate(candidates)}
    out = []
    for i, parcel in enumerate(model.parcels):
        if i in found:
            k = found[i]
            dyaw = float(wrap_half_turn_deg(np.degrees(yaws_f[i] - yaws_c[i])))
            out.append(
                ParcelResult(
                    parcel.id,
                    True,
                    True,
                    float(centers_f[i, 0]),
                    float(centers_f[i, 1]),
                    float(final.height[k]),
                    float(wrap_half_turn_deg(np.degrees(yaws_f[i]))),
                    float(centers_f[i, 0] - centers_c[i, 0]),
                    float(centers_f[i, 1] - centers_c[i, 1]),
                    dyaw,
                    ratio[i],
                )
            )
        else:
            out.append(
                ParcelResult(
                    parcel.id,
                    bool(visible[i]),
                    bool(not visible[i] and kept[i]),
                    float(centers_c[i, 0]),
                    float(centers_c[i, 1]),
                    float(geom.tops[i]),
                    float(wrap_half_turn_deg(np.degrees(yaws_c[i]))),
                    support=ratio.get(i, 0.0),
                )
            )
    return tuple(out)


def _bad_frame(
    model: PalletModel,
    geom: ModelGeometry,
    centers: FloatArray,
    yaws: FloatArray,
    failure: PreprocessFailure,
    clock: _Clock,
) -> Detection:
    parcels = tuple(
        ParcelResult(
            p.id,
            bool(geom.visible[i]),
            False,
            float(centers[i, 0]),
            float(centers[i, 1]),
            float(geom.tops[i]),
            float(wrap_half_turn_deg(np.degrees(yaws[i]))),
        )
        for i, p in enumerate(model.parcels)
    )
    return Detection(
        model.pallet_id,
        Verdict.NOK,
        (Reason(ReasonCode.BAD_FRAME, detail=failure.detail),),
        parcels,
        clock.total(),
        {"frame": failure.stats.to_dict()},
    )
