"""Sub-pixel fit of top faces: rendered face coverage against measured face fractions.

For every level the pixels near a face edge are *rows* of a least-squares
problem: the measured share of the pixel's footprint on a face at that level
(:func:`~edge.detection.subpixel.coverage.face_fraction`, flying pixels
included) against the predicted share, the **sum** of the coverages of all
the model's faces at that level. Summing encodes the model's constraints for
tight layers, where two faces at one height show no edge between them: a gap
between them predicts less than the full face the camera sees, an overlap
more, so neighbours abut without being told to.

Gauss-Newton (:mod:`.gauss_newton`: Levenberg-Marquardt damped,
Cauchy-weighted against pixels the model does not explain) moves either the
whole load rigidly (3 unknowns) or every visible face on its own (3 per
face), all faces at once. The first steps see the edges blurred, which
widens the capture range. Pixels near a seen side wall are left out; the
wall's points give rows of their own (:mod:`.walls`). Large moves and turns
are first caught by the moments of the pixels each face owns
(:func:`~.moments.moment_poses`).
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import numpy as np
from numpy.typing import NDArray

from edge.detection.params import RefineParams
from edge.detection.shared import geometry
from edge.detection.subpixel import kernel
from edge.detection.subpixel.gauss_newton import (
    EdgeRows,
    Unknowns,
    WallRows,
    apply_step,
    damped_step,
    linearise,
    normal_equations,
    normal_equations_rigid,
    pair_products,
    prior_terms,
    robust_weights,
)
from edge.detection.subpixel.levels import Faces, Level
from edge.detection.subpixel.scan import Scan
from edge.detection.subpixel.walls import (
    ABUT_MM,
    MIN_SHADOW_MM,
    PROBE_MM,
    TOUCH_MM,
    WALL_REACH_MM,
    in_wall_band,
    wall_points,
    wall_shadows,
)
from edge.geometry import FloatArray

# Beyond the blur and the largest step, a pixel this far outside a face can still render it.
EDGE_SLACK_MM = 2.0
# Pixels this close to a seen wall's band are left out too (mm beyond the blur).
WALL_SLACK_MM = 5.0
# The blur shrinks to none over all steps but this many.
SHARP_STEPS = 2


def fit_faces(
    scan: Scan,
    levels: list[Level],
    faces: Faces,
    centers: FloatArray,
    yaws: FloatArray,
    present: NDArray[np.bool_],
    moving: NDArray[np.bool_],
    rigid: bool,
    iterations: int,
    params: RefineParams,
    blur_mm: float | None = None,
) -> tuple[FloatArray, FloatArray, int]:
    """Gauss-Newton fit of face poses to the face fractions of all levels.

    The first steps see the edges blurred by ``blur_mm`` (default
    ``params.blur_mm``), the blur shrinking to none for the last two.

    Parameters
    ----------
    centers, yaws : (n, 2), (n,) start poses (ground frame, mm, rad)
    present : (n,) faces that are there (they render into the prediction)
    moving : (n,) faces that the fit moves (the others stay, but still render)
    rigid : move the ``moving`` faces as one body (3 unknowns) instead of each alone

    Returns
    -------
    centers, yaws after the fit, and the number of rows of the last step.
    """
    fast = kernel.compiled()
    if fast is not None:
        return _compiled_fit(
            fast, scan, levels, faces, centers, yaws, present, moving, rigid, iterations, params,
            params.blur_mm if blur_mm is None else blur_mm,
        )  # fmt: skip
    start = np.column_stack([centers, yaws])
    centers, yaws = centers.copy(), yaws.copy()
    mov = np.flatnonzero(moving & present)
    if mov.size == 0 or iterations == 0:
        return centers, yaws, 0
    slot = np.full(len(yaws), -1)
    slot[mov] = np.arange(mov.size)
    unknowns = Unknowns(mov, slot, rigid)
    # Which pixels can matter is decided once, at the start poses: those within reach of a
    # moving face's edge over the steps to come, less those near a seen side wall.
    blur0 = params.blur_mm if blur_mm is None else blur_mm
    shadows, visible = wall_shadows(scan, faces, levels, centers, yaws, present)
    # The surfaces the faces and their walls stand on: the floor, the faces, their feet.
    surfaces = np.unique(
        np.concatenate([[0.0], faces.height[present], (faces.height - faces.wall)[present]])
    )
    edges = edge_rows(levels, faces, centers, yaws, present, moving, shadows, blur0, params)
    if edges.n_rows == 0:
        return centers, yaws, 0
    w_face, w_edge, w_xy, w_pitch = wall_points(
        scan, faces, levels, centers, yaws, shadows, visible, moving & present, params,
        surfaces,
    )  # fmt: skip
    w_half = np.where(w_edge < 2, faces.half[w_face, 0], faces.half[w_face, 1])
    walls = WallRows(w_face, w_edge, w_xy, w_pitch, w_half)
    rows_used = _numpy_steps(
        edges, walls, unknowns, centers, yaws, start, iterations, blur0, params
    )
    return centers, yaws, rows_used


def _compiled_fit(
    fast: Any,
    scan: Scan,
    levels: list[Level],
    faces: Faces,
    centers: FloatArray,
    yaws: FloatArray,
    present: NDArray[np.bool_],
    moving: NDArray[np.bool_],
    rigid: bool,
    iterations: int,
    params: RefineParams,
    blur0: float,
) -> tuple[FloatArray, FloatArray, int]:
    """:func:`fit_faces` in one compiled call (:mod:`.compiled.facefit`)."""
    f, b = kernel.floats, kernel.bools
    centers = np.array(centers, dtype=float, order="C")
    yaws = np.array(yaws, dtype=float, order="C")
    rows = fast.face_fit(
        f(scan.camera), f(scan.xy), f(scan.height), b(scan.usable), f(faces.half),
        kernel.ints(faces.level), f(faces.wall), f(faces.height), *_packed(levels), centers,
        yaws, b(present), b(moving), bool(rigid), int(iterations), float(blur0), SHARP_STEPS,
        _constants(params),
    )  # fmt: skip
    return centers, yaws, int(rows)


def _constants(params: RefineParams) -> FloatArray:
    """The ``consts`` of :mod:`.compiled.facefit`'s kernels."""
    return np.array(
        [
            params.face_tolerance_mm, params.robust_scale, params.prior_mm, params.prior_deg,
            params.max_step_mm, params.max_step_deg, PROBE_MM, ABUT_MM, MIN_SHADOW_MM,
            WALL_REACH_MM, EDGE_SLACK_MM, WALL_SLACK_MM, TOUCH_MM,
        ]
    )  # fmt: skip


def _packed(levels: list[Level]) -> tuple[Any, ...]:
    """The levels as :mod:`.compiled.facefit` takes them: their pixels' hit, slope, fraction,
    e_col, e_row one level after the other, where each level starts, its pitch and height."""
    sizes = [lv.pixels.size for lv in levels]
    starts = np.zeros(len(levels) + 1, dtype=np.intp)
    np.cumsum(sizes, out=starts[1:])
    two, one = [np.zeros((0, 2))], [np.zeros(0)]
    return (
        np.concatenate(two + [lv.hit for lv in levels]),
        np.concatenate(two + [lv.slope for lv in levels]),
        np.concatenate(one + [lv.fraction for lv in levels]),
        np.concatenate(two + [lv.e_col for lv in levels]),
        np.concatenate(two + [lv.e_row for lv in levels]),
        starts,
        np.array([lv.pitch for lv in levels], dtype=float),
        np.array([lv.height for lv in levels], dtype=float),
    )


def _numpy_steps(
    edges: EdgeRows,
    walls: WallRows,
    unknowns: Unknowns,
    centers: FloatArray,
    yaws: FloatArray,
    start: FloatArray,
    iterations: int,
    blur0: float,
    params: RefineParams,
) -> int:
    """The Gauss-Newton steps as numpy calls (:mod:`.gauss_newton`); poses move in place."""
    products = None
    rows_used = 0
    m = unknowns.mov.size
    for it in range(iterations):
        blur = blur0 * max(0.0, 1.0 - it / max(iterations - SHARP_STEPS, 1))
        lin = linearise(edges, walls, unknowns, centers, yaws, blur)
        rows_used = lin.res.size
        w = robust_weights(lin.res, params)
        if unknowns.rigid:
            hess, grad = normal_equations_rigid(lin, centers, w)
        else:
            if products is None:  # the pairs are the same in every step
                products = pair_products(lin.row, lin.slot, m)
            hess, grad = normal_equations(lin.row, lin.slot, lin.d, w, lin.res, m, products)
            prior_terms(hess, grad, centers, yaws, start, unknowns, params)
        apply_step(damped_step(hess, grad, params), centers, yaws, unknowns)
    return rows_used


def edge_rows(
    levels: list[Level],
    faces: Faces,
    centers: FloatArray,
    yaws: FloatArray,
    present: NDArray[np.bool_],
    moving: NDArray[np.bool_],
    shadows: FloatArray,
    blur: float,
    params: RefineParams,
) -> EdgeRows:
    """The pixels within reach of a moving face's edge, level by level, and their pairs."""
    fast = kernel.compiled()
    if fast is not None:
        return _compiled_edge_rows(
            fast, levels, faces, centers, yaws, present, moving, shadows, blur, params
        )
    parts: list[tuple[NDArray[np.intp], NDArray[np.intp], NDArray[np.intp], int]] = []
    fractions: list[FloatArray] = []
    n_rows = 0
    for li, lv, members, dh in _row_levels(levels, faces, present, moving):
        rows, pr, pf = _level_rows(
            lv, faces, members, dh, centers, yaws, moving, shadows, blur, params
        )
        parts.append((pr + n_rows, members[pf], rows[pr], li))
        fractions.append(lv.fraction[rows])
        n_rows += rows.size
    if not parts:
        return _no_rows()
    # Each pair's point: where the pixel's ray meets its face's own height.
    hit = np.concatenate(
        [
            levels[li].hit[px] + faces.offset(f, levels)[:, None] * levels[li].slope[px]
            for _, f, px, li in parts
        ]
    )
    e_col = np.concatenate([levels[li].e_col[px] for _, _, px, li in parts])
    e_row = np.concatenate([levels[li].e_row[px] for _, _, px, li in parts])
    face = np.concatenate([f for _, f, _, _ in parts])
    # Contiguous columns: strided views make every operation of the steps slower.
    return EdgeRows(
        n_rows,
        np.concatenate([r for r, _, _, _ in parts]),
        face,
        hit[:, 0].copy(),
        hit[:, 1].copy(),
        e_col[:, 0].copy(),
        e_col[:, 1].copy(),
        e_row[:, 0].copy(),
        e_row[:, 1].copy(),
        faces.half[face],
        np.concatenate(fractions),
    )


def _compiled_edge_rows(
    fast: Any,
    levels: list[Level],
    faces: Faces,
    centers: FloatArray,
    yaws: FloatArray,
    present: NDArray[np.bool_],
    moving: NDArray[np.bool_],
    shadows: FloatArray,
    blur: float,
    params: RefineParams,
) -> EdgeRows:
    """:func:`edge_rows` in one compiled call (:mod:`.compiled.facefit`)."""
    f = kernel.floats
    yaws = f(yaws)
    out = fast.edge_rows(
        *_packed(levels), f(faces.half), kernel.ints(faces.level), f(faces.height), f(centers),
        np.cos(yaws), np.sin(yaws), kernel.bools(present), kernel.bools(moving), f(shadows),
        float(blur), _constants(params),
    )  # fmt: skip
    return EdgeRows(out[-1].size, *out)


def _row_levels(
    levels: list[Level], faces: Faces, present: NDArray[np.bool_], moving: NDArray[np.bool_]
) -> Iterator[tuple[int, Level, NDArray[np.intp], FloatArray]]:
    """The levels with a moving face and pixels: (index, level, its present faces, their
    heights above it)."""
    for li, lv in enumerate(levels):
        members = np.flatnonzero(present & (faces.level == li))
        if members.size == 0 or not moving[members].any() or lv.pixels.size == 0:
            continue
        yield li, lv, members, faces.offset(members, levels)


def _no_rows() -> EdgeRows:
    empty = np.zeros(0)
    e = np.zeros(0, dtype=np.intp)
    return EdgeRows(0, e, e, empty, empty, empty, empty, empty, empty, np.zeros((0, 2)), empty)


def _reach_box(
    pitch: float,
    faces: Faces,
    members: NDArray[np.intp],
    centers: FloatArray,
    moving: NDArray[np.bool_],
    blur: float,
    params: RefineParams,
) -> tuple[float, FloatArray, FloatArray]:
    """How far outside a moving face a pixel can still render it, and the box (lo, hi) of
    the pixels that can: the moving faces' circumcircles grown by that."""
    reach = pitch / 2 + blur + EDGE_SLACK_MM + params.max_step_mm
    movers = members[moving[members]]
    radius = np.hypot(*faces.half[movers].T)[:, None]
    lo = (centers[movers] - radius).min(axis=0) - reach
    hi = (centers[movers] + radius).max(axis=0) + reach
    return reach, lo, hi


def _level_rows(
    lv: Level,
    faces: Faces,
    members: NDArray[np.intp],
    dh: FloatArray,
    centers: FloatArray,
    yaws: FloatArray,
    moving: NDArray[np.bool_],
    shadows: FloatArray,
    blur: float,
    params: RefineParams,
) -> tuple[NDArray[np.intp], NDArray[np.intp], NDArray[np.intp]]:
    """One level's rows (indices into its pixels) and their (row, member) pairs (numpy path)."""
    pitch = lv.pitch
    reach, lo, hi = _reach_box(pitch, faces, members, centers, moving, blur, params)
    half = faces.half[members]
    box = np.flatnonzero(np.all((lv.hit >= lo) & (lv.hit <= hi), axis=1))
    u, v = geometry.local_at(lv.hit[box], lv.slope[box], dh, centers[members], yaws[members])
    d_out = np.maximum(np.abs(u) - half[None, :, 0], np.abs(v) - half[None, :, 1])
    cand = ((np.abs(d_out) <= reach) & moving[members][None, :]).any(axis=1)
    walls = (shadows[members] > MIN_SHADOW_MM).any(axis=1)
    if walls.any():
        excluded = in_wall_band(
            u[:, walls], v[:, walls], half[walls], shadows[members][walls],
            pitch / 2 + WALL_SLACK_MM,
        ).any(axis=1)  # fmt: skip
        # Deep inside a neighbour's face a pixel sees that face, wall or not.
        excluded &= ~(d_out <= -pitch / 2).any(axis=1)
        cand &= ~excluded
    rows = np.flatnonzero(cand)
    pr, pf = np.nonzero(d_out[rows] <= reach)  # (row, face) pairs that can render
    return box[rows], pr, pf
