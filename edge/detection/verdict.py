"""Verdict and per-parcel results from a fitted load: shared by both pipelines.

Both the paper's pipeline (``pipeline``) and the sub-pixel one (``refined``)
end with where the coarse and fine fits put each parcel and which parcels are
there (:class:`Fit`); the reasons of a NOK and the result entries follow from
that the same way for both.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from edge.detection.coarse import CoarseResult
from edge.detection.fine import Presence
from edge.detection.params import DetectionParams
from edge.detection.preprocess import PreprocessFailure
from edge.detection.support import ModelGeometry
from edge.detection.verify import UnexplainedBlob
from edge.geometry import FloatArray, wrap_full_turn_deg, wrap_half_turn_deg
from edge.model import PalletModel
from edge.result import Detection, ParcelResult, Reason, ReasonCode, Verdict

MAX_OBJECT_REASONS = 5


class Clock:
    def __init__(self) -> None:
        self.start = self.last = time.perf_counter()
        self.laps: dict[str, float] = {}

    def lap(self, name: str) -> None:
        now = time.perf_counter()
        self.laps[name] = (now - self.last) * 1000.0
        self.last = now

    def total(self) -> dict[str, float]:
        return {"total": (time.perf_counter() - self.start) * 1000.0, **self.laps}


@dataclass(frozen=True)
class Fit:
    """Where the coarse (``_c``) and fine (``_f``) fits put the parcels, and who is there."""

    candidates: NDArray[np.intp]  # visible parcels the camera can see at their height
    final: Presence  # eq. 18 for the candidates after the fine fit
    centers_c: FloatArray
    yaws_c: FloatArray
    centers_f: FloatArray
    yaws_f: FloatArray


def fit_reasons(
    model: PalletModel,
    geom: ModelGeometry,
    params: DetectionParams,
    coarse: CoarseResult,
    nominal: FloatArray,
    fit: Fit,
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


def parcel_results(
    model: PalletModel, geom: ModelGeometry, kept: NDArray[np.bool_], fit: Fit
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


def bad_frame(
    model: PalletModel,
    geom: ModelGeometry,
    centers: FloatArray,
    yaws: FloatArray,
    failure: PreprocessFailure,
    clock: Clock,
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


def object_reasons(blobs: list[UnexplainedBlob], params: DetectionParams) -> list[Reason]:
    """UNEXPECTED_OBJECT for the largest unexplained blobs above phi_v (as an area)."""
    big = [b for b in blobs if b.area_mm2 >= params.verify.min_object_area_mm2]
    return [
        Reason(
            ReasonCode.UNEXPECTED_OBJECT,
            detail=f"{blob.area_mm2 / 100:.0f} cm² at ({blob.x_mm:.0f}, {blob.y_mm:.0f}) mm, "
            f"{blob.height_above_mm:.0f} mm above the expected surface",
        )
        for blob in big[:MAX_OBJECT_REASONS]
    ]


def blob_diagnostics(blobs: list[UnexplainedBlob]) -> list[dict[str, float]]:
    return [
        {
            "area_cm2": round(b.area_mm2 / 100, 1),
            "x_mm": round(b.x_mm, 1),
            "y_mm": round(b.y_mm, 1),
            "above_mm": round(b.height_above_mm, 1),
        }
        for b in blobs[:MAX_OBJECT_REASONS]
    ]


def ground_diagnostics(rotation: FloatArray, translation_mm: FloatArray) -> dict[str, list[Any]]:
    """The camera → ground transform: ``ground = rotation @ camera + translation_mm``.

    Both points in mm (the camera point is the frame file's x, y, z × 1000).
    """
    return {
        "rotation": [[round(float(v), 9) for v in row] for row in rotation],
        "translation_mm": [round(float(v), 3) for v in translation_mm],
    }
