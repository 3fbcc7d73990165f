"""Reasons, per-parcel results and the verdict: how both pipelines end.

Both the paper's pipeline and the sub-pixel one end with the same facts: the
fitted load (:class:`LoadFit`), where the coarse and fine fits put each parcel
and which parcels are there (:class:`Fit`, with eq. 18's counts in
:class:`Presence`), and the unexplained blobs. The reasons of a NOK, the
result entries and the verdict follow from those the same way for both
(:func:`finish`).

Presence is judged on the pixels that can tell: a pixel that sees something
above a face (an object on it) neither supports nor refutes the face. A face
whose pixels are mostly covered like that is ``PARCEL_UNSEEN``; the object
itself is an ``UNEXPECTED_OBJECT``.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from edge.detection.params import DetectionParams
from edge.detection.shared.blobs import UnexplainedBlob
from edge.detection.shared.diagnostics import MAX_OBJECT_REASONS, Clock
from edge.detection.shared.frame import FrameFailure
from edge.detection.shared.geometry import LoadPose, ModelGeometry
from edge.geometry import FloatArray, wrap_full_turn_deg, wrap_half_turn_deg
from edge.model import PalletModel
from edge.result import Detection, ParcelResult, Reason, ReasonCode, Verdict

# A face is covered (PARCEL_UNSEEN) when at least this share of the pixels that should see
# it see something above it instead: too much of it is out of sight to vouch for it.
COVERED_SHARE = 0.2


@dataclass(frozen=True)
class LoadFit:
    """The whole load: its pose (pivot, turn), the parcels eq. 9 keeps, and eq. 9's r_z."""

    pose: LoadPose
    kept: NDArray[np.bool_]
    upper_bound_mm: float


@dataclass(frozen=True)
class Presence:
    """Eq. 18 per candidate face, on the pixels that can see it.

    ``support`` (p_i): pixels (or shares of pixels) that see the face where
    the fit put it; ``expected`` (A(t_i)·λ): usable pixels whose ray meets the
    face before any higher box; ``covered``: expected pixels that see
    something above the face; ``height``: the face's measured height, mm (nan
    without support).
    """

    support: NDArray[np.int_]
    expected: NDArray[np.int_]
    covered: NDArray[np.int_]
    present: NDArray[np.bool_]  # f_i
    seen: NDArray[np.bool_]  # enough uncovered pixels to decide at all
    height: FloatArray
    under_object: NDArray[np.bool_] | None = None  # an unexpected object lies on the face

    @classmethod
    def decide(
        cls,
        support: NDArray[np.int_],
        expected: NDArray[np.int_],
        covered: NDArray[np.int_],
        height: FloatArray,
        phi_a: float,
        min_expected: int,
    ) -> Presence:
        """Eq. 18 on the uncovered pixels: ``p_i >= phi_a * (expected - covered)``."""
        free = expected - covered
        seen = free >= min_expected
        unseen = covered >= COVERED_SHARE * np.maximum(expected, 1)
        present = seen & ~unseen & (support >= phi_a * free)
        return cls(support, expected, covered, present, seen, height)

    @property
    def ratio(self) -> FloatArray:
        free = np.maximum(self.expected - self.covered, 1)
        return np.minimum(self.support / free, 1.0)

    @property
    def is_covered(self) -> NDArray[np.bool_]:
        """Faces that something lies on (PARCEL_UNSEEN; the face itself is still solid)."""
        hidden = self.covered >= COVERED_SHARE * np.maximum(self.expected, 1)
        if self.under_object is not None:
            hidden = hidden | self.under_object
        return self.seen & hidden

    def with_objects(self, under: NDArray[np.bool_]) -> Presence:
        """The same faces, those with an object on them covered instead of present."""
        return replace(self, present=self.present & ~under, under_object=under)

    @classmethod
    def empty(cls) -> Presence:
        z = np.zeros(0, dtype=int)
        return cls(z, z, z, z.astype(bool), z.astype(bool), z.astype(float))


@dataclass(frozen=True)
class Fit:
    """Where the coarse (``_c``) and fine (``_f``) fits put the parcels, and who is there."""

    candidates: NDArray[np.intp]  # visible parcels the camera can see at their height
    final: Presence  # eq. 18 for the candidates after the fine fit
    centers_c: FloatArray
    yaws_c: FloatArray
    centers_f: FloatArray
    yaws_f: FloatArray


def placement_reasons(params: DetectionParams, pose: LoadPose, nominal: LoadPose) -> list[Reason]:
    """PLACEMENT_LIMIT when the whole load is further off its expected place than allowed."""
    offset_mm = float(np.hypot(pose.x - nominal.x, pose.y - nominal.y))
    turn_deg = float(abs(wrap_full_turn_deg(np.degrees(pose.yaw - nominal.yaw))))
    p = params.placement
    if offset_mm <= p.limit_mm and turn_deg <= p.limit_deg:
        return []
    return [
        Reason(
            ReasonCode.PLACEMENT_LIMIT,
            detail=f"load is {offset_mm:.0f} mm / {turn_deg:.1f}° from its expected placement "
            f"(limits {p.limit_mm:.0f} mm / {p.limit_deg:.0f}°)",
        )
    ]


def discarded_reasons(model: PalletModel, geom: ModelGeometry, load: LoadFit) -> list[Reason]:
    """PARCEL_MISSING for visible parcels above everything the camera sees (eq. 9)."""
    return [
        Reason(
            ReasonCode.PARCEL_MISSING,
            model.parcels[i].id,
            f"its top at {geom.tops[i]:.0f} mm is above everything seen "
            f"({load.upper_bound_mm:.0f} mm)",
        )
        for i in np.flatnonzero(geom.visible & ~load.kept)
    ]


def face_reasons(
    model: PalletModel, geom: ModelGeometry, params: DetectionParams, fit: Fit
) -> list[Reason]:
    """The reasons of each candidate face: unseen, missing, moved too far, at another height."""
    reasons: list[Reason] = []
    final = fit.final
    for k, i in enumerate(fit.candidates):
        pid = model.parcels[i].id
        if not final.seen[k]:
            detail = f"only {final.expected[k] - final.covered[k]} usable pixels see its top face"
            reasons.append(Reason(ReasonCode.PARCEL_UNSEEN, pid, detail))
        elif final.is_covered[k]:
            detail = (
                f"{final.covered[k]} of {final.expected[k]} pixels see something above its top face"
            )
            reasons.append(Reason(ReasonCode.PARCEL_UNSEEN, pid, detail))
        elif not final.present[k]:
            free = final.expected[k] - final.covered[k]
            detail = f"{final.support[k]} of {free} expected points support its top face"
            reasons.append(Reason(ReasonCode.PARCEL_MISSING, pid, detail))
        else:
            reasons += _present_reasons(pid, int(i), float(final.height[k]), geom, params, fit)
    return reasons


def _present_reasons(
    pid: str, i: int, height: float, geom: ModelGeometry, params: DetectionParams, fit: Fit
) -> list[Reason]:
    """DISPLACEMENT_LIMIT and HEIGHT_MISMATCH of a face that is there."""
    limits = params.limits
    out = []
    shift = float(np.hypot(*(fit.centers_f[i] - fit.centers_c[i])))
    turn = float(abs(wrap_half_turn_deg(np.degrees(fit.yaws_f[i] - fit.yaws_c[i]))))
    if shift > limits.max_shift_mm or turn > limits.max_yaw_deg:
        detail = (
            f"moved {shift:.0f} mm / {turn:.1f}° (limits {limits.max_shift_mm:.0f} mm / "
            f"{limits.max_yaw_deg:.0f}°)"
        )
        out.append(Reason(ReasonCode.DISPLACEMENT_LIMIT, pid, detail))
    if abs(height - geom.tops[i]) > limits.height_tolerance_mm:
        detail = (
            f"top face at {height:.0f} mm, model {geom.tops[i]:.0f} mm "
            f"(tolerance {limits.height_tolerance_mm:.0f} mm)"
        )
        out.append(Reason(ReasonCode.HEIGHT_MISMATCH, pid, detail))
    return out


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


def parcel_results(
    model: PalletModel, geom: ModelGeometry, kept: NDArray[np.bool_], fit: Fit
) -> tuple[ParcelResult, ...]:
    """One entry per model parcel: the fine pose of those found, the coarse pose of the rest."""
    final = fit.final
    found = {int(i): k for k, i in enumerate(fit.candidates) if final.present[k]}
    ratio = dict(zip(fit.candidates.tolist(), final.ratio.tolist(), strict=True))
    # Every parcel's numbers at once, as Python floats (one array call, not one per parcel).
    yaw_f = wrap_half_turn_deg(np.degrees(fit.yaws_f)).tolist()
    turn = wrap_half_turn_deg(np.degrees(fit.yaws_f - fit.yaws_c)).tolist()
    yaw_c = wrap_half_turn_deg(np.degrees(fit.yaws_c)).tolist()
    at_f, at_c = fit.centers_f.tolist(), fit.centers_c.tolist()
    moved = (fit.centers_f - fit.centers_c).tolist()
    height = final.height.tolist()
    out = []
    for i, parcel in enumerate(model.parcels):
        if i in found:
            (x, y), (dx, dy) = at_f[i], moved[i]
            out.append(
                ParcelResult(
                    parcel.id,
                    True,
                    True,
                    x,
                    y,
                    height[found[i]],
                    yaw_f[i],
                    dx,
                    dy,
                    turn[i],
                    ratio[i],
                )  # fmt: skip
            )
        else:
            x, y = at_c[i]
            out.append(
                ParcelResult(
                    parcel.id,
                    bool(geom.visible[i]),
                    bool(not geom.visible[i] and kept[i]),
                    x,
                    y,
                    float(geom.tops[i]),
                    yaw_c[i],
                    support=ratio.get(i, 0.0),
                )
            )
    return tuple(out)


def finish(
    model: PalletModel,
    geom: ModelGeometry,
    params: DetectionParams,
    load: LoadFit,
    nominal: LoadPose,
    fit: Fit,
    blobs: list[UnexplainedBlob],
    clock: Clock,
    diagnostics: dict[str, Any],
) -> Detection:
    """The detection: OK only without a single reason."""
    reasons = placement_reasons(params, load.pose, nominal)
    reasons += discarded_reasons(model, geom, load)
    reasons += face_reasons(model, geom, params, fit)
    reasons += object_reasons(blobs, params)
    verdict = Verdict.OK if not reasons else Verdict.NOK
    parcels = parcel_results(model, geom, load.kept, fit)
    return Detection(model.pallet_id, verdict, tuple(reasons), parcels, clock.total(), diagnostics)


def bad_frame(
    model: PalletModel,
    geom: ModelGeometry,
    centers: FloatArray,
    yaws: FloatArray,
    failure: FrameFailure,
    clock: Clock,
) -> Detection:
    """NOK with BAD_FRAME; every parcel at the nominal pose, none present."""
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
