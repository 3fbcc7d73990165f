"""The sub-pixel pipeline (``detection.method: edge``): frame + model → poses and a verdict.

Beyond the paper, which counts supporting points and so is quantised by the
pixel grid, this pipeline fits the face *edges* to sub-pixel accuracy:

1. ``scan``: every pixel's ray and point in the ground frame; spikes out,
   flying pixels labelled (kept away from the floor fit and verification);
2. which parcels can be there (eq. 9) and their top levels, each measured;
3. the whole load: the centroid of the top level's pixels (at the nominal
   turn), then rounds of a rigid fit of all face edges (``refine.fit_faces``,
   3 unknowns);
4. every visible face: moments of the pixels it owns (large moves and turns),
   a presence test, then the joint sub-pixel edge fit (3 unknowns per face);
5. presence (eq. 18), height, and verification: points too far above the
   fitted model form blobs (flying pixels excluded).

Cost is linear in pixels and faces: each step is a handful of array
operations over the pixels near edges (loops run over levels and faces, never
over points), and the per-level measurements are made once and shared by
every step.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from edge.detection import pipeline as paper
from edge.detection.coarse import CoarseResult, discard_above_cloud
from edge.detection.fine import Presence
from edge.detection.params import DetectionParams
from edge.detection.preprocess import PreprocessFailure
from edge.detection.refine import Faces, Level, fit_faces, local, make_level, moment_poses
from edge.detection.scan import Scan, scan_frame
from edge.detection.support import LoadPose, ModelGeometry, nominal_pose, place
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
from edge.detection.verify import UnexplainedBlob
from edge.frame import Frame
from edge.geometry import FloatArray, rect_corners, rotation_2d, segments_hit_rect
from edge.model import PalletModel, visible_among
from edge.result import Detection, Verdict

DEFAULT_PARAMS = DetectionParams()
# Rays must cross an occluding box by this much to count as blocked (mm).
OCCLUSION_SHRINK_MM = 2.0
# A round of the load's fit that moves it less than this ends the rounds.
ROUND_DONE_MM = 3.0
ROUND_DONE_RAD = np.radians(0.5)
# A level is measured from at least this many pixels, else the model's height is used.
MIN_LEVEL_PIXELS = 10


def detect(frame: Frame, model: PalletModel, params: DetectionParams = DEFAULT_PARAMS) -> Detection:
    """Find every visible parcel of ``model`` in ``frame`` to sub-pixel accuracy; OK / NOK.

    Returns a :class:`Detection` in the ground frame (mm, degrees); never
    raises for a pallet that is not OK. A frame that cannot be used gives
    ``BAD_FRAME``.
    """
    if not len(model):
        # Nothing to fit: whether the deck is empty is the paper pipeline's check.
        return paper.detect(frame, model, params)
    clock = Clock()
    rp = params.refine
    geom = ModelGeometry.from_model(model)
    nominal = nominal_pose(geom, params.placement.center_mm, params.placement.yaw_deg)
    scan, stats, n_flying = scan_frame(frame, params.preprocess, rp)
    clock.lap("preprocess")
    if isinstance(scan, PreprocessFailure):
        centers, yaws = place(geom, nominal.as_array()[None])
        return bad_frame(model, geom, centers[0], yaws[0], scan, clock)

    solid_px = scan.usable & ~scan.flying
    kept, r_z = discard_above_cloud(geom, scan.height[solid_px], params.coarse.upsilon)
    seen_faces = visible_among(geom.covered_by, kept)
    levels, faces = _levels(scan, geom, kept, seen_faces, nominal, params)

    pose = _load_moments(levels, faces, geom, seen_faces, nominal, params)
    centers, yaws = (a[0] for a in place(geom, pose.as_array()[None]))
    rows = 0
    for k in range(rp.coarse_rounds):  # each round picks the pixels near the edges anew
        before = _pose_from(geom, pose, centers, yaws, seen_faces)
        centers, yaws, rows = fit_faces(
            scan,
            levels,
            faces,
            centers,
            yaws,
            kept,
            seen_faces,
            True,
            rp.coarse_iterations,
            rp,
            None if k == 0 else 0.0,  # only the first round needs the wide capture range
        )
        after = _pose_from(geom, pose, centers, yaws, seen_faces)
        if (
            np.hypot(after.x - before.x, after.y - before.y) < ROUND_DONE_MM
            and abs(after.yaw - before.yaw) < ROUND_DONE_RAD
        ):
            break  # the load stays where it is: another round would find the same pixels
    pose = _pose_from(geom, pose, centers, yaws, seen_faces)
    centers_c, yaws_c = (a[0] for a in place(geom, pose.as_array()[None]))
    coarse = CoarseResult(pose, kept, r_z, rp.coarse_iterations, rows)
    clock.lap("coarse")

    candidates = np.flatnonzero(geom.visible & kept)
    hidden = ~geom.visible & kept
    top = faces.level == len(levels) - 1
    centers_m, yaws_m = moment_poses(
        levels,
        faces,
        centers_c,
        yaws_c,
        kept,
        np.flatnonzero(geom.visible & kept & top),
        rp.reach_mm,
        np.radians(params.fine.max_turn_deg),
    )
    first = _presence(scan, levels, faces, geom, centers_m, yaws_m, candidates, kept, params, True)
    detected = np.zeros(len(model), dtype=bool)
    detected[candidates] = first.present
    centers_f, yaws_f, _ = fit_faces(
        scan,
        levels,
        faces,
        centers_m,
        yaws_m,
        hidden | detected,
        detected,
        False,
        rp.fine_iterations,
        rp,
    )
    centers_f, yaws_f = _limit_travel(centers_f, yaws_f, centers_c, yaws_c, detected, params)
    final = _presence(
        scan, levels, faces, geom, centers_f, yaws_f, candidates, hidden | detected, params, False
    )
    present = np.zeros(len(model), dtype=bool)
    present[candidates] = final.present
    clock.lap("fine")

    pallet_xy, _ = place(geom, pose.as_array()[None], geom.pallet_center[None])
    pallet_center = pallet_xy[0, 0]
    blobs = _unexplained(
        scan, geom, centers_f, yaws_f, hidden | present, present, pallet_center, pose.yaw, params
    )
    clock.lap("verify")

    fit = Fit(candidates, final, centers_c, yaws_c, centers_f, yaws_f)
    reasons = fit_reasons(model, geom, params, coarse, nominal.as_array(), fit)
    reasons.extend(object_reasons(blobs, params))
    parcels = parcel_results(model, geom, kept, fit)
    verdict = Verdict.OK if not reasons else Verdict.NOK
    diagnostics: dict[str, Any] = {
        "frame": {**stats.to_dict(), "flying": float(n_flying)},
        "ground": ground_diagnostics(*scan.ground),
        "pallet": {
            "x_mm": round(float(pallet_center[0]), 1),
            "y_mm": round(float(pallet_center[1]), 1),
            "yaw_deg": round(float(np.degrees(pose.yaw)), 2),
        },
        "levels_mm": [round(lv.height, 1) for lv in levels],
        "coarse": {"edge_pixels": rows, "upper_bound_mm": round(r_z, 1)},
        "unexplained": blob_diagnostics(blobs),
    }
    return Detection(model.pallet_id, verdict, tuple(reasons), parcels, clock.total(), diagnostics)


def _levels(
    scan: Scan,
    geom: ModelGeometry,
    kept: NDArray[np.bool_],
    seen: NDArray[np.bool_],
    nominal: LoadPose,
    params: DetectionParams,
) -> tuple[list[Level], Faces]:
    """The distinct top heights of the faces the camera can see, each measured where pixels see it.

    A level keeps only the pixels whose rays meet it near where the load can be
    (the nominal placement grown by the search range and the fit's reach).
    Hidden parcels at such a level render into it; other hidden ones have no level.
    """
    tops = np.round(geom.tops * 2) / 2
    heights = np.unique(tops[seen])
    usable = np.flatnonzero(scan.usable)
    solid = scan.height[scan.usable & ~scan.flying]
    corners = rect_corners(geom.centers, 2 * geom.half, geom.yaws).reshape(-1, 2)
    placed, _ = place(geom, nominal.as_array()[None], corners)
    grow = params.placement.search_mm + params.refine.reach_mm
    lo, hi = placed[0].min(axis=0) - grow, placed[0].max(axis=0) + grow
    surfaces = np.unique(np.concatenate([[0.0, geom.deck_height], geom.tops[kept]]))
    levels = []
    for h in heights:
        near = solid[np.abs(solid - h) <= params.coarse.phi_c_mm]
        measured = float(np.median(near)) if near.size >= MIN_LEVEL_PIXELS else float(h)
        hit, _ = scan.plane_hits(usable, np.full(usable.size, measured))
        inside = np.all((hit >= lo) & (hit <= hi), axis=1)
        levels.append(make_level(scan, measured, usable[inside], params.refine, surfaces))
    level = np.searchsorted(heights, tops)
    level = np.where(kept & (level < heights.size), level, -1)
    level = np.where(
        (level >= 0) & (heights[np.minimum(level, heights.size - 1)] == tops), level, -1
    )
    return levels, Faces(geom.half, level, geom.tops - geom.bases)


def _rect_moments(
    centers: FloatArray, half: FloatArray, yaws: FloatArray
) -> tuple[float, FloatArray, FloatArray]:
    """Area, centroid (2,) and second central moment (2, 2) of non-overlapping rectangles."""
    area = 4 * half[:, 0] * half[:, 1]
    total = float(area.sum())
    mean = (area[:, None] * centers).sum(0) / total
    rot = rotation_2d(yaws)
    own = np.einsum("nij,nj,nkj->nik", rot, half**2 / 3, rot)
    d = centers - mean
    cov = (area[:, None, None] * (own + d[:, :, None] * d[:, None, :])).sum(0) / total
    return total, mean, cov


def _load_moments(
    levels: list[Level],
    faces: Faces,
    geom: ModelGeometry,
    seen: NDArray[np.bool_],
    nominal: LoadPose,
    params: DetectionParams,
) -> LoadPose:
    """Place the load so that its top level's faces match the moments of the pixels there.

    Only pixels near where the nominal placement puts those faces (within the
    search range) count. The turn comes from the principal axes when the
    level is clearly oblong, else the nominal turn stays.
    """
    if not levels:
        return nominal
    top = len(levels) - 1
    members = np.flatnonzero(seen & (faces.level == top))
    lv = levels[top]
    if members.size == 0 or not lv.on_face.any():
        return nominal
    c0, y0 = (a[0] for a in place(geom, nominal.as_array()[None]))
    hit, area = lv.hit[lv.on_face], lv.area[lv.on_face]
    u, v = local(hit, c0[members], y0[members])
    half = geom.half[members]
    d_out = np.maximum(np.abs(u) - half[None, :, 0], np.abs(v) - half[None, :, 1])
    near = (d_out <= params.placement.search_mm).any(axis=1)
    if area[near].sum() < 0.25 * 4 * (half[:, 0] * half[:, 1]).sum():
        return nominal
    wgt = area[near] / area[near].sum()
    mean = wgt @ hit[near]
    d = hit[near] - mean
    obs = np.array([[wgt @ (d[:, 0] ** 2), wgt @ (d[:, 0] * d[:, 1])], [0.0, wgt @ (d[:, 1] ** 2)]])
    obs[1, 0] = obs[0, 1]
    _, m_mean, m_cov = _rect_moments(geom.centers[members], half, geom.yaws[members])
    rp_axes = params.refine.load_axes
    yaw = nominal.yaw
    ev_o, ev_m = np.linalg.eigvalsh(obs), np.linalg.eigvalsh(m_cov)
    if rp_axes and ev_m[1] > 1.3 * ev_m[0] and ev_o[1] > 1.3 * ev_o[0]:
        axis_o = 0.5 * np.arctan2(2 * obs[0, 1], obs[0, 0] - obs[1, 1])
        axis_m = 0.5 * np.arctan2(2 * m_cov[0, 1], m_cov[0, 0] - m_cov[1, 1])
        turn = (axis_o - axis_m - nominal.yaw + np.pi / 2) % np.pi - np.pi / 2
        if abs(turn) <= np.radians(params.placement.search_deg):
            yaw = nominal.yaw + turn
    # The pivot goes where the observed centroid is, less the model centroid's offset.
    pivot = mean - rotation_2d(yaw) @ (m_mean - geom.pivot)
    shift = np.hypot(*(pivot - nominal.as_array()[:2]))
    if shift > params.placement.search_mm:
        pivot = nominal.as_array()[:2] + (pivot - nominal.as_array()[:2]) * (
            params.placement.search_mm / shift
        )
    return LoadPose(float(pivot[0]), float(pivot[1]), float(yaw))


def _pose_from(
    geom: ModelGeometry,
    start: LoadPose,
    centers: FloatArray,
    yaws: FloatArray,
    kept: NDArray[np.bool_],
) -> LoadPose:
    """The load pose after a rigid move of the kept faces from ``start``."""
    idx = np.flatnonzero(kept)
    if idx.size == 0:
        return start
    c0, y0 = (a[0] for a in place(geom, start.as_array()[None]))
    turn = float(np.mean(yaws[idx] - y0[idx]))
    move = centers[idx[0]] - rotation_2d(turn) @ c0[idx[0]]
    pivot = rotation_2d(turn) @ start.as_array()[:2] + move
    return LoadPose(float(pivot[0]), float(pivot[1]), start.yaw + turn)


def _limit_travel(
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
        (travel > params.fine.max_travel_mm) | (turn > np.radians(params.fine.max_turn_deg))
    )
    return np.where(far[:, None], centers_c, centers), np.where(far, yaws_c, yaws)


def _presence(
    scan: Scan,
    levels: list[Level],
    faces: Faces,
    geom: ModelGeometry,
    centers: FloatArray,
    yaws: FloatArray,
    which: NDArray[np.intp],
    occluders: NDArray[np.bool_],
    params: DetectionParams,
    initial: bool,
) -> Presence:
    """Eq. 18 on the pixels whose ray meets each face before any other (present) box.

    Support is the summed measured face share of those pixels, so a face
    placed to sub-pixel accuracy scores its edge pixels by how much of them
    it covers. The height is the median of the pixels that see the face.
    """
    phi_c = params.coarse.phi_c_mm
    n = len(which)
    support = np.zeros(n, dtype=int)
    expected = np.zeros(n, dtype=int)
    covered = np.zeros(n, dtype=int)
    height = np.full(n, np.nan)
    slot = {int(i): k for k, i in enumerate(which)}
    for li, lv in enumerate(levels):
        mine = which[faces.level[which] == li]
        if mine.size == 0:
            continue
        u, v = local(lv.region_hit, centers[mine], yaws[mine])
        inside = (np.abs(u) <= geom.half[mine, 0]) & (np.abs(v) <= geom.half[mine, 1])
        for m, i in enumerate(mine):
            sel = np.flatnonzero(inside[:, m])
            blockers = np.flatnonzero(occluders & (geom.tops > geom.tops[i] + 1.0))
            if sel.size and blockers.size:
                sel = sel[~_blocked(scan, geom, lv.region[sel], i, blockers, centers, yaws)]
            _face_presence(
                slot[int(i)],
                scan.height[lv.region[sel]],
                lv.region_fraction[sel],
                lv.height,
                phi_c,
                support,
                expected,
                covered,
                height,
            )
    seen = expected >= params.fine.min_expected_pixels
    phi_a = params.fine.phi_a_initial if initial else params.fine.phi_a
    present = seen & (support >= phi_a * expected)
    return Presence(support, expected, covered, present, seen, height)


def _blocked(
    scan: Scan,
    geom: ModelGeometry,
    pix: NDArray[np.intp],
    i: int,
    blockers: NDArray[np.intp],
    centers: FloatArray,
    yaws: FloatArray,
) -> NDArray[np.bool_]:
    """Which of the rays of ``pix`` cross a higher box before they reach face ``i``."""
    p_hi = np.stack([scan.plane_hits(pix, np.full(pix.size, geom.tops[j]))[0] for j in blockers])
    p_lo = np.stack(
        [
            scan.plane_hits(pix, np.full(pix.size, max(geom.bases[j], geom.tops[i])))[0]
            for j in blockers
        ]
    )
    return np.asarray(
        segments_hit_rect(
            p_hi,
            p_lo,
            centers[blockers][:, None],
            2 * geom.half[blockers][:, None],
            yaws[blockers][:, None],
            shrink=OCCLUSION_SHRINK_MM,
        ).any(axis=0)
    )


def _face_presence(
    k: int,
    z: FloatArray,
    fraction: FloatArray,
    level: float,
    phi_c: float,
    support: NDArray[np.int_],
    expected: NDArray[np.int_],
    covered: NDArray[np.int_],
    height: FloatArray,
) -> None:
    """Eq. 18's counts for one face from the pixels that should see it (in place)."""
    expected[k] = z.size
    covered[k] = int((z > level + phi_c).sum())
    support[k] = int(round(float(fraction.sum())))
    face = np.abs(z - level) <= phi_c
    if face.any():
        height[k] = float(np.median(z[face]))


def _unexplained(
    scan: Scan,
    geom: ModelGeometry,
    centers: FloatArray,
    yaws: FloatArray,
    solid: NDArray[np.bool_],
    fitted: NDArray[np.bool_],
    pallet_center: FloatArray,
    pallet_yaw: float,
    params: DetectionParams,
) -> list[UnexplainedBlob]:
    """§3.6: blobs of points more than phi_f above the fitted model's top surface.

    The model's surface under a point is the highest top of the boxes (fitted
    parcels grown by the edge margin, unfitted ones by the hidden margin, the
    deck by the deck margin) whose footprint holds the point's ground position,
    or the floor. Flying pixels float beside edges and are left out.
    """
    vp = params.verify
    idx = np.flatnonzero(solid)
    box_c = np.vstack([centers[idx], pallet_center[None]])
    margin = np.where(fitted[idx], vp.edge_margin_mm, vp.hidden_margin_mm)
    box_h = np.vstack(
        [geom.half[idx] + margin[:, None], geom.pallet_half[None] + vp.deck_margin_mm]
    )
    box_y = np.append(yaws[idx], pallet_yaw)
    box_top = np.append(geom.tops[idx], geom.deck_height)
    with np.errstate(invalid="ignore"):  # nothing is that far above the floor
        pts = np.flatnonzero(scan.usable & ~scan.flying & (scan.height > vp.phi_f_mm))
    xy, z = scan.xy[pts], scan.height[pts]
    u, v = local(xy, box_c, box_y)
    inside = (np.abs(u) <= box_h[None, :, 0]) & (np.abs(v) <= box_h[None, :, 1])
    surface = np.where(inside, box_top[None, :], 0.0).max(axis=1)
    roi_h = np.vstack([geom.half[idx], geom.pallet_half[None]]) + vp.roi_margin_mm
    in_roi = ((np.abs(u) <= roi_h[None, :, 0]) & (np.abs(v) <= roi_h[None, :, 1])).any(axis=1)
    above = z - surface
    bad = in_roi & (above > vp.phi_f_mm)
    if not bad.any():
        return []
    rows, cols = scan.shape
    grid = np.zeros(rows * cols, dtype=bool)
    grid[pts[bad]] = True
    labels, count = ndimage.label(grid.reshape(rows, cols), structure=np.ones((3, 3)))
    member = labels.reshape(-1)[pts[bad]]
    area = scan.range_mm[pts[bad]] ** 2 * abs(scan.pitch[0] * scan.pitch[1])
    areas = np.bincount(member, weights=area, minlength=count + 1)
    blobs = []
    for label in np.flatnonzero(areas >= vp.min_object_area_mm2 / 4):
        sel = member == label
        p = xy[bad][sel]
        blobs.append(
            UnexplainedBlob(
                area_mm2=float(areas[label]),
                pixels=int(sel.sum()),
                height_above_mm=float(np.median(above[bad][sel])),
                x_mm=float(p[:, 0].mean()),
                y_mm=float(p[:, 1].mean()),
            )
        )
    return sorted(blobs, key=lambda b: -b.area_mm2)
