"""The sub-pixel pipeline (``detection.method: edge``, the default): frame + model → verdict.

Beyond the paper, which counts supporting points and so is quantised by the
pixel grid, this pipeline fits the face *edges* to sub-pixel accuracy. A
frame's route, top-down:

1. **scan** (:mod:`.scan`): every pixel's ray and point in the ground frame;
   spikes out, flying pixels labelled (kept away from the floor fit and the
   verification, used by the edge fit);
2. **levels** (:mod:`.levels`): which parcels can be there (eq. 9) and the
   heights their visible faces lie at, each measured where pixels see it;
3. **load fit** (:mod:`.load`): the moments of the top level, then rounds of a
   rigid fit of all face edges (3 unknowns);
4. **face fit** (:mod:`.faces`): every visible face on its own — moments of
   the pixels it owns (large moves and turns), a lenient presence test, then
   the joint sub-pixel edge fit (3 unknowns per face);
5. **presence** (:mod:`.presence`): eq. 18 on the pixels that can see each
   face, and its measured height;
6. **unexplained** (:mod:`.unexplained`): points too far above the fitted
   model form blobs;
7. **verdict** (:mod:`edge.detection.shared.verdict`).

Cost is linear in pixels and faces: each step is a handful of array
operations over the pixels near edges (loops run over levels and faces, never
over points), and the per-level measurements are made once and shared.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from edge.detection.params import DEFAULT_PARAMS, DetectionParams, RefineParams
from edge.detection.shared import heights as height_probe
from edge.detection.shared.blobs import UnexplainedBlob, faces_under
from edge.detection.shared.diagnostics import (
    Clock,
    blob_diagnostics,
    ground_diagnostics,
    pallet_diagnostics,
)
from edge.detection.shared.frame import FrameFailure, FrameStats
from edge.detection.shared.geometry import ModelGeometry, nominal_pose, place
from edge.detection.shared.heights import probe_heights
from edge.detection.shared.verdict import Fit, LoadFit, bad_frame, finish
from edge.detection.shared.visibility import discard_above_cloud
from edge.detection.subpixel import kernel
from edge.detection.subpixel.faces import fit_faces
from edge.detection.subpixel.levels import Faces, Level, build_levels
from edge.detection.subpixel.load import deck_pose, fit_load
from edge.detection.subpixel.moments import moment_poses
from edge.detection.subpixel.presence import presence
from edge.detection.subpixel.scan import Scan, scan_frame
from edge.detection.subpixel.unexplained import unexplained
from edge.frame import Frame
from edge.geometry import FloatArray
from edge.model import PalletModel, visible_among
from edge.result import Detection

# A face that moved this far in the fine fit gets a second round (mm).
ROUND_AGAIN_MM = 15.0
# probe_heights' constants in the order its compiled equal takes them.
_PROBE_CONSTANTS = np.array(
    [
        height_probe.PROBE_INSET_MM, height_probe.MIN_PROBE_POINTS, height_probe.NOISE_SIGMAS,
        height_probe.KEEP_SHARE, height_probe.REMEASURE_MM, height_probe.FLAT_SHARE,
        height_probe.FILL_SHARE, height_probe.RING_GAP_MM, height_probe.RING_WIDTH_MM,
        height_probe.RING_SHARE,
    ],
    dtype=float,
)  # fmt: skip


def detect(frame: Frame, model: PalletModel, params: DetectionParams = DEFAULT_PARAMS) -> Detection:
    """Find every visible parcel of ``model`` in ``frame`` to sub-pixel accuracy; OK / NOK.

    Returns a :class:`Detection` in the ground frame (mm, degrees); never
    raises for a pallet that is not OK. A frame that cannot be used gives
    ``BAD_FRAME``.
    """
    clock = Clock()
    geom = ModelGeometry.from_model(model)
    nominal = nominal_pose(geom, params.placement.center_mm, params.placement.yaw_deg)
    scan, stats = scan_frame(frame, params.preprocess, params.refine)
    clock.lap("preprocess")
    if isinstance(scan, FrameFailure):
        centers, yaws = place(geom, nominal.as_array()[None])
        return bad_frame(model, geom, centers[0], yaws[0], scan, clock)
    solid_px = scan.usable & ~scan.flying
    kept, r_z = discard_above_cloud(geom, scan.height[solid_px], params.coarse.upsilon)
    seen = visible_among(geom.covered_by, kept)
    levels, faces = build_levels(scan, geom, kept, seen, nominal, params)
    if seen.any():
        pose, rows = fit_load(scan, levels, faces, geom, kept, seen, nominal, params)
    else:  # nothing to fit (an emptied pallet, or every parcel gone): the deck places it
        pose, rows = deck_pose(scan, geom, nominal, params), 0
    load = LoadFit(pose, kept, r_z)
    heights = face_heights(scan, geom, faces, load, params)
    if not np.array_equal(heights, faces.height):  # a top elsewhere: faces regrouped by it
        levels, faces = build_levels(scan, geom, kept, seen, nominal, params, heights, levels)
    clock.lap("coarse")
    fit = _fit_faces(scan, levels, faces, geom, load, params)
    clock.lap("fine")
    blobs = _unexplained(scan, geom, faces, load, fit, params)
    under = faces_under(
        blobs, params.verify.min_object_area_mm2, fit.centers_f, fit.yaws_f, geom.half,
        fit.candidates,
    )  # fmt: skip
    fit = replace(fit, final=fit.final.with_objects(under))
    clock.lap("verify")
    diagnostics = _diagnostics(scan, stats, geom, load, levels, rows, blobs)
    return finish(model, geom, params, load, nominal, fit, blobs, clock, diagnostics)


def face_heights(
    scan: Scan, geom: ModelGeometry, faces: Faces, load: LoadFit, params: DetectionParams
) -> FloatArray:
    """Every visible face's height where the load fit puts it (see :func:`probe_heights`)."""
    centers, yaws = (a[0] for a in place(geom, load.pose.as_array()[None]))
    solid = np.flatnonzero(scan.usable & ~scan.flying)
    which = np.flatnonzero(geom.visible & load.kept & (faces.level >= 0))
    tolerance = params.refine.face_tolerance_mm
    fast = kernel.compiled()
    if fast is not None:
        out: FloatArray = fast.probe_heights(
            scan.xy[solid], scan.height[solid], scan.slopes(solid), centers, yaws, geom.half,
            kernel.floats(faces.height), kernel.floats(geom.bases), which, tolerance,
            scan.sigma[solid], _PROBE_CONSTANTS,
        )  # fmt: skip
        return out
    return probe_heights(
        scan.xy[solid], scan.height[solid], scan.slopes(solid), centers, yaws, geom.half,
        faces.height, geom.bases, which, tolerance, scan.sigma[solid], kernel.local,
    )  # fmt: skip


def _fit_faces(
    scan: Scan,
    levels: list[Level],
    faces: Faces,
    geom: ModelGeometry,
    load: LoadFit,
    params: DetectionParams,
) -> Fit:
    """Every visible face: moments, a lenient presence test, the joint edge fit, presence."""
    rp = params.refine
    kept = load.kept
    centers_c, yaws_c = (a[0] for a in place(geom, load.pose.as_array()[None]))
    candidates = np.flatnonzero(geom.visible & kept)
    hidden = ~geom.visible & kept
    centers_m, yaws_m = moment_poses(
        scan, levels, faces, centers_c, yaws_c, kept, candidates, rp.reach_mm,
        np.radians(rp.max_turn_deg),
    )  # fmt: skip
    first = presence(scan, levels, faces, geom, centers_m, yaws_m, candidates, kept, params, True)
    detected = np.zeros(len(geom.tops), dtype=bool)
    detected[candidates] = first.present
    centers_f, yaws_f = fine_rounds(scan, levels, faces, centers_m, yaws_m, hidden, detected, rp)
    centers_f, yaws_f = limit_travel(centers_f, yaws_f, centers_c, yaws_c, detected, params)
    final = presence(
        scan, levels, faces, geom, centers_f, yaws_f, candidates, hidden | detected, params, False
    )
    return Fit(candidates, final, centers_c, yaws_c, centers_f, yaws_f)


def fine_rounds(
    scan: Scan,
    levels: list[Level],
    faces: Faces,
    centers: FloatArray,
    yaws: FloatArray,
    hidden: NDArray[np.bool_],
    detected: NDArray[np.bool_],
    rp: RefineParams,
) -> tuple[FloatArray, FloatArray]:
    """The joint edge fit of the detected faces, again from where it ended if a face went far.

    The pixels near the edges are picked at the start poses; a face that moved
    more than :data:`ROUND_AGAIN_MM` may have left some of its edges' pixels
    behind, so a second round picks them anew (sharp edges, half the steps).
    """
    present = hidden | detected
    new_c, new_y, _ = fit_faces(
        scan, levels, faces, centers, yaws, present, detected, False, rp.fine_iterations, rp
    )
    moved = np.hypot(*(new_c - centers).T)[detected]
    if moved.size and moved.max() > ROUND_AGAIN_MM:
        far = detected & (np.hypot(*(new_c - centers).T) > ROUND_AGAIN_MM)
        new_c, new_y, _ = fit_faces(
            scan, levels, faces, new_c, new_y, present, far, False,
            max(rp.fine_iterations // 2, 1), rp, 0.0,
        )  # fmt: skip
    return new_c, new_y


def limit_travel(
    centers: FloatArray,
    yaws: FloatArray,
    centers_c: FloatArray,
    yaws_c: FloatArray,
    moved: NDArray[np.bool_],
    params: DetectionParams,
) -> tuple[FloatArray, FloatArray]:
    """Faces that ran beyond the fine fit's travel limits go back to the coarse pose."""
    travel = np.hypot(*(centers - centers_c).T)
    turn = np.abs(yaws - yaws_c)
    far = moved & (
        (travel > params.refine.max_travel_mm) | (turn > np.radians(params.refine.max_turn_deg))
    )
    return np.where(far[:, None], centers_c, centers), np.where(far, yaws_c, yaws)


def _unexplained(
    scan: Scan,
    geom: ModelGeometry,
    faces: Faces,
    load: LoadFit,
    fit: Fit,
    params: DetectionParams,
) -> list[UnexplainedBlob]:
    """The blobs above the fitted faces, the hidden parcels and the deck."""
    present = np.zeros(len(geom.tops), dtype=bool)
    present[fit.candidates] = fit.final.present | fit.final.is_covered
    solid = (~geom.visible & load.kept) | present
    pallet_xy, _ = place(geom, load.pose.as_array()[None], geom.pallet_center[None])
    return unexplained(
        scan, geom, fit.centers_f, fit.yaws_f, solid, present, pallet_xy[0, 0], load.pose.yaw,
        params, faces.height,
    )  # fmt: skip


def _diagnostics(
    scan: Scan,
    stats: FrameStats,
    geom: ModelGeometry,
    load: LoadFit,
    levels: list[Level],
    rows: int,
    blobs: list[UnexplainedBlob],
) -> dict[str, Any]:
    pallet_xy, _ = place(geom, load.pose.as_array()[None], geom.pallet_center[None])
    return {
        "frame": {**stats.to_dict(), "flying": float(scan.flying_count)},
        "ground": ground_diagnostics(*scan.ground),
        "pallet": pallet_diagnostics(pallet_xy[0, 0], load.pose.yaw),
        "levels_mm": [round(lv.height, 1) for lv in levels],
        "coarse": {"edge_pixels": rows, "upper_bound_mm": round(load.upper_bound_mm, 1)},
        "unexplained": blob_diagnostics(blobs),
    }
