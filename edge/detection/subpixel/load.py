"""The whole load's fit: its turn from the depth edges, its shift by correlation, then edges.

First the load is turned by the directions its depth edges run in
(:func:`edge_yaw`), then shifted to where its top level's faces cover the
most pixels of that level (:func:`load_translation`). Then the faces' edges
move the load as one rigid body (:func:`~.faces.fit_faces`, 3 unknowns), in
rounds that each pick the pixels near the edges anew, until the load no
longer moves.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from edge.detection.params import DetectionParams
from edge.detection.shared.geometry import LoadPose, ModelGeometry, place
from edge.detection.subpixel import kernel
from edge.detection.subpixel.faces import fit_faces
from edge.detection.subpixel.levels import Faces, Level
from edge.detection.subpixel.scan import Scan
from edge.geometry import FloatArray, rect_corners, rotation_2d

# A round of the load's fit that moves it less than this ends the rounds.
ROUND_DONE_MM = 3.0
ROUND_DONE_RAD = np.radians(0.5)
# The levels' face pixels must cover this share of their faces to place the load.
MIN_TOP_SHARE = 0.25
# The ground grid the load's translation is searched on (mm).
CELL_MM = 20.0
# The deck turns the pallet by its axes only when this share of it is seen (else: occluded).
BARE_DECK_SHARE = 0.8
# Depth edges: pixels whose height changes by this much per pixel (Sobel) vote for the turn,
MIN_EDGE_STEP_MM = 40.0
# at least this many of them; the votes within EDGE_PEAK_DEG of their mean direction (at
# least EDGE_AGREEMENT of all) give the turn.
MIN_EDGE_PIXELS = 20
EDGE_PEAK_DEG = 15.0
EDGE_AGREEMENT = 0.4
# Principal axes turn the load only when both spreads are this oblong (eigenvalue ratio).
OBLONG_RATIO = 1.3


def fit_load(
    scan: Scan,
    levels: list[Level],
    faces: Faces,
    geom: ModelGeometry,
    kept: NDArray[np.bool_],
    seen: NDArray[np.bool_],
    nominal: LoadPose,
    params: DetectionParams,
) -> tuple[LoadPose, int]:
    """The load's pose, and the number of edge rows of its last fit step."""
    rp = params.refine
    start = nominal
    yaw = edge_yaw(scan, nominal, params) if rp.edge_turn else None
    if yaw is not None:
        start = LoadPose(nominal.x, nominal.y, yaw)
    pose = load_translation(levels, faces, geom, seen, start, params)
    centers, yaws = (a[0] for a in place(geom, pose.as_array()[None]))
    rows = 0
    for k in range(rp.coarse_rounds):  # each round picks the pixels near the edges anew
        before = pose_from(geom, pose, centers, yaws, seen)
        blur = None if k == 0 else 0.0  # only the first round needs the wide capture range
        centers, yaws, rows = fit_faces(
            scan, levels, faces, centers, yaws, kept, seen, True, rp.coarse_iterations, rp, blur
        )
        after = pose_from(geom, pose, centers, yaws, seen)
        moved = np.hypot(after.x - before.x, after.y - before.y)
        if moved < ROUND_DONE_MM and abs(after.yaw - before.yaw) < ROUND_DONE_RAD:
            break  # the load stays where it is: another round would find the same pixels
    return pose_from(geom, pose, centers, yaws, seen), rows


def edge_yaw(scan: Scan, nominal: LoadPose, params: DetectionParams) -> float | None:
    """The load's turn from the directions of the depth edges in view, or None if unclear.

    A pallet's parcels stand square to it, so the edges of their faces (and of
    the deck's boards) run along two perpendicular directions: the load's
    turn, modulo 90°. Each pixel's height gradient (a Sobel filter, taken in
    the ground frame through the pixel's footprint) votes for its direction
    with its strength; their mean direction (modulo 90°) gives the turn, the
    nearest to the nominal one. A turned parcel or two only add votes elsewhere. None when
    the votes do not agree or the turn lies beyond the search.
    """
    rows, cols = scan.shape
    fast = kernel.compiled()
    if fast is not None:
        turn = fast.edge_turn(
            scan.height, scan.usable, cols, float(scan.camera[2]), scan.rotation, scan.pitch,
            scan.direction, float(nominal.yaw), _edge_consts(params),
        )  # fmt: skip
        return None if np.isnan(turn) else float(turn)
    h = np.where(scan.usable, scan.height, np.nan).reshape(rows, cols)  # flying pixels too
    gc = (
        h[:-2, 2:] + 2 * h[1:-1, 2:] + h[2:, 2:] - h[:-2, :-2] - 2 * h[1:-1, :-2] - h[2:, :-2]
    ) / 8
    gr = (
        h[2:, :-2] + 2 * h[2:, 1:-1] + h[2:, 2:] - h[:-2, :-2] - 2 * h[:-2, 1:-1] - h[:-2, 2:]
    ) / 8
    inner = (np.arange(rows)[1:-1, None] * cols + np.arange(cols)[None, 1:-1]).reshape(-1)
    gc, gr = gc.reshape(-1), gr.reshape(-1)
    strong = np.isfinite(gc) & np.isfinite(gr) & (np.hypot(gc, gr) >= MIN_EDGE_STEP_MM)
    pix = inner[strong]
    if pix.size < MIN_EDGE_PIXELS:
        return None
    e_col, e_row = scan.footprints(pix, scan.height[pix])
    # Solve [e_col; e_row] @ grad = [dz/dcol, dz/drow] for the ground-frame gradient.
    det = e_col[:, 0] * e_row[:, 1] - e_col[:, 1] * e_row[:, 0]
    dc, dr = gc[strong], gr[strong]
    gx = (e_row[:, 1] * dc - e_col[:, 1] * dr) / det
    gy = (-e_row[:, 0] * dc + e_col[:, 0] * dr) / det
    weight = np.hypot(gx, gy)
    ok = np.isfinite(weight)
    angle = np.degrees(np.arctan2(gy[ok], gx[ok])) % 90.0
    return _dominant_turn(angle, weight[ok], nominal, params)


def _edge_consts(params: DetectionParams) -> FloatArray:
    """The compiled :func:`edge_yaw`'s constants (``compiled.edge_turn``)."""
    consts = [MIN_EDGE_STEP_MM, MIN_EDGE_PIXELS, EDGE_PEAK_DEG, EDGE_AGREEMENT]
    return np.array([*consts, params.placement.search_deg], dtype=float)


def _dominant_turn(
    angle: FloatArray, weight: FloatArray, nominal: LoadPose, params: DetectionParams
) -> float | None:
    """The mean edge direction (degrees, modulo 90) as a turn near the nominal one.

    Each vote is four times its angle on the unit circle, so that directions
    90° apart agree; the weighted mean, taken again over the votes within
    :data:`EDGE_PEAK_DEG` of the first, gives the turn (a mean, unlike a
    histogram's peak, is not drawn to the pixel grid's own directions). None
    when fewer than :data:`EDGE_AGREEMENT` of the votes are near it.
    """
    total = float(weight.sum())
    if total <= 0:
        return None
    mean = float(np.degrees(np.angle(weight @ np.exp(4j * np.radians(angle)))) / 4)
    near = np.abs((angle - mean + 45.0) % 90.0 - 45.0) <= EDGE_PEAK_DEG
    if weight[near].sum() < EDGE_AGREEMENT * total:
        return None
    mean = float(np.degrees(np.angle(weight[near] @ np.exp(4j * np.radians(angle[near])))) / 4)
    turn = np.radians(mean) - nominal.yaw
    turn = (turn + np.pi / 4) % (np.pi / 2) - np.pi / 4
    if abs(turn) > np.radians(params.placement.search_deg):
        return None
    return float(nominal.yaw + turn)


def deck_pose(
    scan: Scan, geom: ModelGeometry, nominal: LoadPose, params: DetectionParams
) -> LoadPose:
    """Where the bare pallet deck is: the moments of the points at deck height near it.

    For a load with no face to fit (an emptied pallet, or one whose parcels are
    all gone), the deck alone places the pallet, so that the verification
    checks the deck where it is. Nominal when too little of the deck is seen.
    """
    with np.errstate(invalid="ignore"):
        deck = (
            scan.usable
            & ~scan.flying
            & (np.abs(scan.height - geom.deck_height) <= params.refine.face_tolerance_mm)
        )
    pix = np.flatnonzero(deck)
    center0, _ = place(geom, nominal.as_array()[None], geom.pallet_center[None])
    u, v = kernel.local(scan.xy[pix], center0[0], np.array([nominal.yaw]))
    reach = geom.pallet_half + params.placement.search_mm
    near = (np.abs(u[:, 0]) <= reach[0]) & (np.abs(v[:, 0]) <= reach[1])
    pix = pix[near]
    area = scan.areas(pix, np.full(pix.size, geom.deck_height))
    if area.sum() < MIN_TOP_SHARE * 4 * float(np.prod(geom.pallet_half)):
        return nominal
    wgt = area / area.sum()
    mean = wgt @ scan.xy[pix]
    d = scan.xy[pix] - mean
    cov = np.array([[wgt @ (d[:, 0] ** 2), wgt @ (d[:, 0] * d[:, 1])], [0.0, wgt @ (d[:, 1] ** 2)]])
    cov[1, 0] = cov[0, 1]
    _, _, own = rect_moments(geom.pallet_center[None], geom.pallet_half[None], np.zeros(1))
    # Something left on the deck skews its axes: only a (nearly) bare deck is turned by them.
    bare = area.sum() >= BARE_DECK_SHARE * 4 * float(np.prod(geom.pallet_half))
    yaw = _axes_turn(cov, own, nominal, params) if bare else nominal.yaw
    pivot = mean + rotation_2d(yaw) @ (geom.pivot - geom.pallet_center)
    return LoadPose(float(pivot[0]), float(pivot[1]), float(yaw))


def rect_moments(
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


def load_translation(
    levels: list[Level],
    faces: Faces,
    geom: ModelGeometry,
    seen: NDArray[np.bool_],
    start: LoadPose,
    params: DetectionParams,
) -> LoadPose:
    """Shift the load (at its start turn) to where its faces cover the most of their pixels.

    Level by level, the model's faces and the pixels that see that level are
    drawn on a ground grid of :data:`CELL_MM`; their cross-correlation (eq.
    11's point count for every shift at once), summed over the levels, peaks
    at the shift that lays the faces over the most of their pixels, within
    the search range. A missing parcel lowers every shift's count alike, and
    one shifted parcel is outvoted by the others, so neither pulls the load.
    """
    members = np.flatnonzero(seen & (faces.level >= 0))
    if members.size == 0:
        return start
    if kernel.compiled() is not None:
        return _compiled_translation(levels, faces, geom, members, start, params)
    centers, yaws = (a[0] for a in place(geom, start.as_array()[None]))
    corners = rect_corners(centers[members], 2 * geom.half[members], yaws[members])
    lo = corners.reshape(-1, 2).min(axis=0)
    shape = np.ceil((corners.reshape(-1, 2).max(axis=0) - lo) / CELL_MM).astype(int) + 1
    margin = int(np.ceil(params.placement.search_mm / CELL_MM))
    score, covered, total = np.zeros((2 * margin + 1, 2 * margin + 1)), 0.0, 0.0
    for li, lv in enumerate(levels):
        mine = members[faces.level[members] == li]
        if mine.size == 0 or not lv.on_face.any():
            continue
        template = _raster(centers[mine], geom.half[mine], yaws[mine], lo, shape)
        observed = _observed(lv, lo - margin * CELL_MM, shape + 2 * margin)
        term = _correlate(observed, template)
        seen_area, cells = observed.sum(), template.sum()
        score += term
        covered += seen_area
        total += cells * CELL_MM**2
    if covered < MIN_TOP_SHARE * total:
        return start
    dx, dy = best_shift(score, margin, CELL_MM, params.placement.search_mm)
    return LoadPose(start.x + dx, start.y + dy, start.yaw)


def best_shift(
    score: FloatArray, margin: int, cell: float, search_mm: float
) -> tuple[float, float]:
    """The shift (mm) of the highest ``score`` within ``search_mm``; ``score[i, j]`` is the
    shift ``((i - margin) * cell, (j - margin) * cell)``.

    Scores count to a thousandth of a mm², so that rounding never picks among equal ones;
    of equally good shifts (a plateau: faces larger than what is seen of them), the least,
    and of equally far ones the first in row order (``compiled.load.best_shift`` does the same).
    """
    shift = (np.indices(score.shape).reshape(2, -1).T - margin) * cell
    distance = np.hypot(*shift.T)
    flat = np.where(distance <= search_mm, np.round(score.reshape(-1), 3), -np.inf)
    best = np.flatnonzero(flat == flat.max())
    dx, dy = shift[best[np.argmin(distance[best])]]
    return float(dx), float(dy)


def _compiled_translation(
    levels: list[Level],
    faces: Faces,
    geom: ModelGeometry,
    members: NDArray[np.intp],
    start: LoadPose,
    params: DetectionParams,
) -> LoadPose:
    """:func:`load_translation` after its members, in one kernel (the levels' pixels one
    after another)."""
    sizes = [lv.on_face.size for lv in levels]
    starts = np.concatenate([[0], np.cumsum(sizes)]).astype(np.intp)
    dx, dy, moved = kernel.compiled().load_shift(
        kernel.floats(geom.centers), kernel.floats(geom.pivot), kernel.floats(geom.yaws),
        kernel.floats(geom.half), kernel.ints(members), kernel.ints(faces.level),
        float(start.x), float(start.y), float(start.yaw),
        kernel.floats(np.concatenate([lv.hit for lv in levels]).reshape(-1, 2)),
        kernel.floats(np.concatenate([lv.area for lv in levels])),
        kernel.bools(np.concatenate([lv.on_face for lv in levels])), starts,
        int(np.ceil(params.placement.search_mm / CELL_MM)), CELL_MM,
        float(params.placement.search_mm), MIN_TOP_SHARE,
    )  # fmt: skip
    if not moved:
        return start
    return LoadPose(start.x + float(dx), start.y + float(dy), start.yaw)


def _correlate(observed: FloatArray, template: FloatArray) -> FloatArray:
    """``observed`` summed under ``template`` at every shift that keeps it inside ('valid').

    numpy's FFT: scipy.signal's fftconvolve would cost a one-frame ``edge detect`` the
    import of scipy.signal (more than the rest of the detection's imports together).
    """
    (o0, o1), (t0, t1) = observed.shape, template.shape
    size = (o0 + t0 - 1, o1 + t1 - 1)
    spectrum = np.fft.rfft2(observed, size) * np.fft.rfft2(template[::-1, ::-1], size)
    full: FloatArray = np.fft.irfft2(spectrum, size)
    return full[t0 - 1 : o0, t1 - 1 : o1]


def _raster(
    centers: FloatArray, half: FloatArray, yaws: FloatArray, lo: FloatArray, shape: NDArray[np.int_]
) -> FloatArray:
    """Faces drawn on a grid of :data:`CELL_MM` from ``lo`` (1 inside), each in its own box."""
    out = np.zeros(tuple(shape))
    corners = rect_corners(centers, 2 * half, yaws)
    for c, h, y, box in zip(centers, half, yaws, corners, strict=True):
        a = np.clip(np.floor((box.min(axis=0) - lo) / CELL_MM).astype(int), 0, shape)
        b = np.clip(np.ceil((box.max(axis=0) - lo) / CELL_MM).astype(int) + 1, 0, shape)
        gx = lo[0] + (np.arange(a[0], b[0]) + 0.5) * CELL_MM - c[0]
        gy = lo[1] + (np.arange(a[1], b[1]) + 0.5) * CELL_MM - c[1]
        cy, sy = np.cos(y), np.sin(y)
        u = cy * gx[:, None] + sy * gy[None, :]
        v = -sy * gx[:, None] + cy * gy[None, :]
        out[a[0] : b[0], a[1] : b[1]] += (np.abs(u) <= h[0]) & (np.abs(v) <= h[1])
    return np.minimum(out, 1.0)


def _observed(lv: Level, origin: FloatArray, size: NDArray[np.int_]) -> FloatArray:
    """The area of the level's face pixels on a grid of :data:`CELL_MM` from ``origin``."""
    cells = np.floor((lv.hit[lv.on_face] - origin) / CELL_MM).astype(int)
    ok = np.all((cells >= 0) & (cells < size), axis=1)
    observed = np.zeros(tuple(size))
    np.add.at(observed, tuple(cells[ok].T), lv.area[lv.on_face][ok])
    return observed


def _axes_turn(
    obs: FloatArray, m_cov: FloatArray, nominal: LoadPose, params: DetectionParams
) -> float:
    """The load's turn from the principal axes of the observed and the model's moments."""
    ev_o, ev_m = np.linalg.eigvalsh(obs), np.linalg.eigvalsh(m_cov)
    if not (ev_m[1] > OBLONG_RATIO * ev_m[0] and ev_o[1] > OBLONG_RATIO * ev_o[0]):
        return nominal.yaw
    axis_o = 0.5 * np.arctan2(2 * obs[0, 1], obs[0, 0] - obs[1, 1])
    axis_m = 0.5 * np.arctan2(2 * m_cov[0, 1], m_cov[0, 0] - m_cov[1, 1])
    turn = (axis_o - axis_m - nominal.yaw + np.pi / 2) % np.pi - np.pi / 2
    if abs(turn) <= np.radians(params.placement.search_deg):
        return float(nominal.yaw + turn)
    return nominal.yaw


def pose_from(
    geom: ModelGeometry,
    start: LoadPose,
    centers: FloatArray,
    yaws: FloatArray,
    kept: NDArray[np.bool_],
) -> LoadPose:
    """The load pose after a rigid move of the kept faces from ``start``."""
    fast = kernel.compiled()
    if fast is not None:
        x, y, yaw, moved = fast.pose_move(
            kernel.floats(geom.centers), kernel.floats(geom.pivot), kernel.floats(geom.yaws),
            kernel.floats(centers), kernel.floats(yaws), kernel.bools(kept), float(start.x),
            float(start.y), float(start.yaw),
        )  # fmt: skip
        return LoadPose(float(x), float(y), float(yaw)) if moved else start
    idx = np.flatnonzero(kept)
    if idx.size == 0:
        return start
    c0, y0 = (a[0] for a in place(geom, start.as_array()[None]))
    turn = float(np.mean(yaws[idx] - y0[idx]))
    move = centers[idx[0]] - rotation_2d(turn) @ c0[idx[0]]
    pivot = rotation_2d(turn) @ start.as_array()[:2] + move
    return LoadPose(float(pivot[0]), float(pivot[1]), start.yaw + turn)
