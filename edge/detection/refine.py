"""Sub-pixel fit of top faces: rendered face coverage against measured face fractions.

For every top-face level the pixels near a face edge are *rows* of a
least-squares problem: the measured share of the pixel's footprint on a face
at that level (:func:`edge.detection.coverage.face_fraction`, flying pixels
included) against the predicted share, the **sum** of the coverages of all
the model's faces at that level. Summing encodes the model's constraints for
tight layers, where two faces at one height show no edge between them: a gap
between them predicts less than the full face the camera sees, an overlap
more, so neighbours abut without being told to.

Gauss-Newton (Levenberg-Marquardt damped, Cauchy-weighted against pixels
the model does not explain) moves either the whole load rigidly (3
unknowns) or every visible face on its own (3 per face), all faces at once.
The first steps see the edges blurred, which widens the capture range.

Pixels that say nothing reliable are left out: those seeing something
higher than the level (the face is hidden or the pixel mixes with a higher
surface), and those near a face edge whose side wall the camera sees (there
the depth runs on smoothly down the wall, so the edge leaves no mixed pixel).
Instead, the points on such a wall give rows of their own: their distance to
the wall's plane. A weak pull towards the start pose holds what no edge
decides. Large moves and turns are first caught by the moments of the pixels
each face owns (:func:`moment_poses`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from edge.detection.coverage import face_fraction, rect_coverage
from edge.detection.params import RefineParams
from edge.detection.scan import Scan
from edge.geometry import FloatArray

# Moments turn a face only by more than this (rad); the edge fit corrects smaller turns.
# (Over-exposed tape and labels count as the face's pixels: holes would skew the axes.)
MIN_MOMENT_TURN = np.radians(3.0)
# A face partly out of sight (less than 80 % of it seen) is turned only by more than this.
MIN_PARTIAL_TURN = np.radians(15.0)
# A wall counts as hidden when a face at least as high lies this far beyond its edge.
PROBE_MM = 30.0


@dataclass(frozen=True)
class Level:
    """The pixels that can tell about faces at one height, and what they measure there.

    Pixels that see (or mix with) something higher are left out: there the
    face may be hidden.
    """

    height: float
    pixels: NDArray[np.intp]
    hit: FloatArray  # (K, 2) where each pixel's ray meets the plane z = height
    e_col: FloatArray  # (K, 2) footprint sides on that plane
    e_row: FloatArray
    fraction: FloatArray  # (K,) measured share of the footprint on a face at this height
    on_face: NDArray[np.bool_]  # the pixel sees only a surface at this height
    area: FloatArray  # (K,) footprint area, mm²
    pitch: float  # largest footprint side at this level, mm
    region: NDArray[np.intp]  # every usable pixel near the load, also those left out above
    region_hit: FloatArray
    region_fraction: FloatArray
    holes_hit: FloatArray  # (H, 2) where over-exposed pixels' rays meet the level
    holes_area: FloatArray


def make_level(
    scan: Scan,
    height: float,
    pixels: NDArray[np.intp],
    params: RefineParams,
    surfaces: FloatArray | None = None,
) -> Level:
    """The level at ``height`` as seen by ``pixels`` (the fit keeps those that tell about it).

    ``surfaces``: the sorted heights of the surfaces the model knows (see ``face_fraction``).
    """
    h = np.full(pixels.size, height)
    region_hit, _ = scan.plane_hits(pixels, h)
    region_fraction, usable = face_fraction(scan, pixels, h, params, surfaces)
    sel = np.flatnonzero(usable)
    e_col, e_row = scan.footprints(pixels[sel], h[sel])
    on_face = np.abs(scan.height[pixels[sel]] - height) <= params.face_tolerance_mm
    area = np.abs(e_col[:, 0] * e_row[:, 1] - e_col[:, 1] * e_row[:, 0])
    pitch = float(max(np.hypot(*e_col.T).max(initial=1.0), np.hypot(*e_row.T).max(initial=1.0)))
    # Over-exposed pixels amid pixels that all see this level: tape or labels on its faces.
    with np.errstate(invalid="ignore"):
        amid = (np.abs(scan.high - height) <= params.face_tolerance_mm) & (
            np.abs(scan.low - height) <= params.face_tolerance_mm
        )
    holes = np.flatnonzero(scan.saturated & amid)
    hh = np.full(holes.size, height)
    holes_hit, _ = scan.plane_hits(holes, hh)
    hc, hr = scan.footprints(holes, hh)
    holes_area = np.abs(hc[:, 0] * hr[:, 1] - hc[:, 1] * hr[:, 0])
    return Level(
        height,
        pixels[sel],
        region_hit[sel],
        e_col,
        e_row,
        region_fraction[sel],
        on_face,
        area,
        pitch,
        pixels,
        region_hit,
        region_fraction,
        holes_hit,
        holes_area,
    )


@dataclass(frozen=True)
class Faces:
    """The model's top faces (every parcel that may be there), ground frame."""

    half: FloatArray  # (n, 2)
    level: NDArray[np.intp]  # (n,) index into the list of levels
    wall: FloatArray  # (n,) height of each parcel's side wall, mm


def local(points: FloatArray, center: FloatArray, yaw: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Coordinates (K, F) of points (K, 2) in faces' own frames (F centres, yaws).

    Like :func:`edge.geometry.to_local`, laid out pixels × faces for row-wise reductions.
    """
    c, s = np.cos(yaw), np.sin(yaw)
    dx = points[:, None, 0] - center[None, :, 0]
    dy = points[:, None, 1] - center[None, :, 1]
    return c * dx + s * dy, -s * dx + c * dy


def _wall_shadows(
    scan: Scan,
    faces: Faces,
    levels: list[Level],
    centers: FloatArray,
    yaws: FloatArray,
    present: NDArray[np.bool_],
) -> FloatArray:
    """(n, 4) how far each face's side walls (+u, -u, +v, -v) reach out on its plane; 0: unseen.

    A wall is seen when it faces the camera and no present face at least as
    high abuts it (tested at three points just beyond the edge).
    """
    c, s = np.cos(yaws), np.sin(yaws)
    normals = np.stack(
        [np.stack(n, -1) for n in ((c, s), (-c, -s), (-s, c), (s, -c))], axis=1
    )  # (n, 4, 2) outward normals of the +u, -u, +v, -v edges
    along = normals[:, [2, 3, 1, 0]]  # a direction along each edge
    half = np.stack([faces.half[:, 0], faces.half[:, 0], faces.half[:, 1], faces.half[:, 1]], 1)
    length = np.stack([faces.half[:, 1], faces.half[:, 1], faces.half[:, 0], faces.half[:, 0]], 1)
    mids = centers[:, None, :] + normals * half[..., None]
    toward = np.einsum("nkd,nkd->nk", normals, scan.camera[:2] - mids)
    heights = np.array([lv.height for lv in levels] + [0.0])[faces.level]
    drop = scan.camera[2] - heights[:, None] + faces.wall[:, None]
    shadow = np.maximum(toward, 0.0) * faces.wall[:, None] / np.maximum(drop, 1.0)
    others = np.flatnonzero(present)
    if others.size:
        probes = (
            mids[:, :, None, :]
            + normals[:, :, None, :] * PROBE_MM
            + along[:, :, None, :] * (length[..., None, None] * np.array([-0.5, 0.0, 0.5])[:, None])
        ).reshape(-1, 2)
        u, v = local(probes, centers[others], yaws[others])
        inside = (np.abs(u) <= faces.half[others, 0]) & (np.abs(v) <= faces.half[others, 1])
        tall = heights[others][None, :] >= np.repeat(heights, 12)[:, None] - 1.0
        abutted = (inside & tall).any(axis=1).reshape(-1, 4, 3).all(axis=2)
        shadow = np.where(abutted, 0.0, shadow)
    return shadow


def _in_wall_band(
    u: FloatArray, v: FloatArray, half: FloatArray, shadow: FloatArray, margin: float
) -> NDArray[np.bool_]:
    """(K, F) pixels near a face edge whose side wall is seen (see :func:`_wall_shadows`)."""
    hu, hv = half[None, :, 0], half[None, :, 1]
    bands = [(u - hu, np.abs(v) - hv), (-u - hu, np.abs(v) - hv)]
    bands += [(v - hv, np.abs(u) - hu), (-v - hv, np.abs(u) - hu)]
    out = np.zeros(u.shape, dtype=bool)
    for k, (out_dist, side) in enumerate(bands):
        sh = shadow[None, :, k]
        out |= (sh > 2.0) & (out_dist >= -margin) & (out_dist <= sh + margin) & (side <= margin)
    return out


def _wall_points(
    scan: Scan,
    faces: Faces,
    levels: list[Level],
    centers: FloatArray,
    yaws: FloatArray,
    shadows: FloatArray,
    moving: NDArray[np.bool_],
    params: RefineParams,
) -> tuple[NDArray[np.intp], NDArray[np.intp], FloatArray, FloatArray]:
    """Points on the side walls the camera sees, one row each: (face, edge, xy, pitch).

    Where a wall faces the camera its edge leaves no mixed pixels, but the
    wall's own points lie on the plane through the edge: their ground position
    says where the edge is. So do flying pixels that mix the face with its
    wall, whose point lies between the two, both next to the edge. They are
    points below the face's level (by more than the face tolerance, less than
    the wall's height), within about a pixel of the wall and away from its ends.
    """
    empty = np.zeros(0, dtype=np.intp)
    which = np.flatnonzero(moving & (faces.level >= 0) & (shadows > 2.0).any(axis=1))
    if which.size == 0:
        return empty, empty, np.zeros((0, 2)), np.zeros(0)
    heights = np.array([lv.height for lv in levels])[faces.level[which]]
    pitches = np.array([lv.pitch for lv in levels])[faces.level[which]]
    px = np.flatnonzero(scan.usable)
    z = scan.height[px]
    top = heights[None, :] - params.face_tolerance_mm
    on_wall = (z[:, None] < top) & (
        z[:, None] > top - faces.wall[which][None, :] + 2 * params.face_tolerance_mm
    )
    rows = np.flatnonzero(on_wall.any(axis=1))
    xy = scan.xy[px[rows]]
    u, v = local(xy, centers[which], yaws[which])
    hu, hv = faces.half[which, 0][None, :], faces.half[which, 1][None, :]
    near = pitches[None, :] + 10.0
    out_face, out_edge, out_row = [], [], []
    for e, (across, along, h_across, h_along) in enumerate(
        ((u, v, hu, hv), (-u, v, hu, hv), (v, u, hv, hu), (-v, u, hv, hu))
    ):
        hit = (
            on_wall[rows]
            & (shadows[which, e][None, :] > 2.0)
            & (np.abs(across - h_across) <= near)
            & (np.abs(along) <= h_along - near)
        )
        r, f = np.nonzero(hit)
        out_face.append(which[f])
        out_edge.append(np.full(r.size, e))
        out_row.append(r)
    r = np.concatenate(out_row)
    f = np.concatenate(out_face)
    return f, np.concatenate(out_edge), xy[r], np.array([lv.pitch for lv in levels])[faces.level[f]]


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
    centers, yaws after the fit, and the number of pixel rows of the last step.
    """
    start = np.column_stack([centers, yaws])
    centers, yaws = centers.copy(), yaws.copy()
    mov = np.flatnonzero(moving & present)
    if mov.size == 0 or iterations == 0:
        return centers, yaws, 0
    slot = np.full(len(yaws), -1)
    slot[mov] = np.arange(mov.size)
    max_turn = np.radians(params.max_step_deg)
    rows_used = 0
    # Which pixels can matter is decided once, at the start poses: those within reach of a
    # moving face's edge over the steps to come, less those near a seen side wall.
    shadows = _wall_shadows(scan, faces, levels, centers, yaws, present)
    blur0 = params.blur_mm if blur_mm is None else blur_mm
    parts: list[tuple[NDArray[np.intp], NDArray[np.intp], FloatArray, FloatArray, FloatArray]] = []
    fractions: list[FloatArray] = []
    n_rows = 0
    for li, lv in enumerate(levels):
        members = np.flatnonzero(present & (faces.level == li))
        if members.size == 0 or not moving[members].any() or lv.pixels.size == 0:
            continue
        pitch = lv.pitch
        reach = pitch / 2 + blur0 + 2.0 + params.max_step_mm
        movers = members[moving[members]]
        radius = np.hypot(*faces.half[movers].T)[:, None]
        lo = (centers[movers] - radius).min(axis=0) - reach
        hi = (centers[movers] + radius).max(axis=0) + reach
        box = np.flatnonzero(np.all((lv.hit >= lo) & (lv.hit <= hi), axis=1))
        u, v = local(lv.hit[box], centers[members], yaws[members])
        half = faces.half[members]
        d_out = np.maximum(np.abs(u) - half[None, :, 0], np.abs(v) - half[None, :, 1])
        cand = ((np.abs(d_out) <= reach) & moving[members][None, :]).any(axis=1)
        walls = (shadows[members] > 2.0).any(axis=1)
        if walls.any():
            excluded = _in_wall_band(
                u[:, walls],
                v[:, walls],
                half[walls],
                shadows[members][walls],
                pitch / 2 + blur0 + 5.0,
            ).any(axis=1)
            # Deep inside a neighbour's face a pixel sees that face, wall or not.
            excluded &= ~(d_out <= -pitch / 2).any(axis=1)
            cand &= ~excluded
        rows = np.flatnonzero(cand)
        pr, pf = np.nonzero(d_out[rows] <= reach)  # (row, face) pairs that can render
        px = box[rows[pr]]
        parts.append((pr + n_rows, members[pf], lv.hit[px], lv.e_col[px], lv.e_row[px]))
        fractions.append(lv.fraction[box[rows]])
        n_rows += rows.size
    if n_rows == 0:
        return centers, yaws, 0
    w_face, w_edge, w_xy, w_pitch = _wall_points(
        scan, faces, levels, centers, yaws, shadows, moving & present, params
    )
    w_sign = np.where(w_edge % 2 == 0, 1.0, -1.0)
    w_is_u = w_edge < 2
    w_half = np.where(w_is_u, faces.half[w_face, 0], faces.half[w_face, 1])
    w_slot = slot[w_face]
    w_row = n_rows + np.arange(w_face.size)
    pair_row, face, hit, e_col, e_row = (np.concatenate(x) for x in zip(*parts, strict=True))
    fraction = np.concatenate(fractions)
    half = faces.half[face]
    mine = slot[face] >= 0
    every = bool(mine.all())
    # Contiguous columns: strided views make every operation below slower.
    hx, hy = hit[:, 0].copy(), hit[:, 1].copy()
    ecx, ecy, erx, ery = (
        e_col[:, 0].copy(),
        e_col[:, 1].copy(),
        e_row[:, 0].copy(),
        e_row[:, 1].copy(),
    )
    products = None
    for it in range(iterations):
        blur = blur0 * max(0.0, 1.0 - it / max(iterations - 2, 1))
        cy, sy = np.cos(yaws)[face], np.sin(yaws)[face]
        dx, dy = hx - centers[:, 0][face], hy - centers[:, 1][face]
        uu, vv = cy * dx + sy * dy, cy * dy - sy * dx
        wu = (np.abs(ecx * cy + ecy * sy) + blur, np.abs(erx * cy + ery * sy))
        wv = (np.abs(ecy * cy - ecx * sy) + blur, np.abs(ery * cy - erx * sy))
        cov, dcu, dcv = rect_coverage(uu, vv, half, wu, wv)
        res = np.bincount(pair_row, weights=cov, minlength=n_rows) - fraction
        # d cov / d (cx, cy, yaw) of the face: u = c dx + s dy, v = -s dx + c dy.
        d = np.stack([sy * dcv - cy * dcu, -sy * dcu - cy * dcv, vv * dcu - uu * dcv], 1)
        if not every:
            d = d[mine]
        rm = pair_row if every else pair_row[mine]
        slots = slot[face[mine]] if not every else slot[face]
        if w_face.size:
            # Wall points: signed distance to the wall's plane, in pixels.
            c, s_ = np.cos(yaws[w_face]), np.sin(yaws[w_face])
            wx, wy = w_xy[:, 0] - centers[w_face, 0], w_xy[:, 1] - centers[w_face, 1]
            pu, pv = c * wx + s_ * wy, c * wy - s_ * wx
            across = np.where(w_is_u, pu, pv)
            res = np.concatenate([res, (w_sign * across - w_half) / w_pitch])
            du = np.stack([-c, -s_, pv], 1)
            dv = np.stack([s_, -c, -pu], 1)
            dw = np.where(w_is_u[:, None], du, dv) * (w_sign / w_pitch)[:, None]
            d = np.concatenate([d, dw])
            rm = np.concatenate([rm, w_row])
            slots = np.concatenate([slots, w_slot])
        n_all = res.size
        rows_used = n_all
        w = 1.0 / (1.0 + (res / params.robust_scale) ** 2)
        if rigid:
            # Turning the body about the origin moves a face centre by (-y, x) per radian.
            cxy = centers[np.concatenate([face[mine], w_face])]
            turn = d[:, 2] - d[:, 0] * cxy[:, 1] + d[:, 1] * cxy[:, 0]
            jac = np.stack(
                [np.bincount(rm, weights=col, minlength=n_all) for col in (d[:, 0], d[:, 1], turn)],
                axis=1,
            )
            hess = jac.T @ (jac * w[:, None])
            grad = jac.T @ (w * res)
        else:
            if products is None:  # the pairs are the same in every step
                products = _pair_products(rm, slots, mov.size)
            hess, grad = _normal_equations(rm, slots, d, w, res, mov.size, products)
        if not rigid:
            # A weak pull towards the start holds what no edge decides (faces between gaps
            # too narrow to see into, edges hidden by walls).
            prior = np.tile(
                [params.prior_mm**-2, params.prior_mm**-2, np.radians(params.prior_deg) ** -2],
                mov.size,
            )
            hess += np.diag(prior)
            grad += prior * (np.column_stack([centers, yaws])[mov] - start[mov]).reshape(-1)
        diag = np.diag(hess).copy()
        damp = 0.05 * diag + 1e-9 * (diag.max(initial=0.0) + 1.0)
        step = -np.linalg.solve(hess + np.diag(damp), grad)
        step = step.reshape(-1, 3)
        shift = np.hypot(step[:, 0], step[:, 1])
        scale = np.minimum(1.0, params.max_step_mm / np.maximum(shift, 1e-12))
        step[:, :2] *= scale[:, None]
        step[:, 2] = np.clip(step[:, 2], -max_turn, max_turn)
        if rigid:
            dx, dy, dpsi = step[0]
            c, s = np.cos(dpsi), np.sin(dpsi)
            x, y = centers[mov, 0].copy(), centers[mov, 1].copy()
            centers[mov, 0] = c * x - s * y + dx
            centers[mov, 1] = s * x + c * y + dy
            yaws[mov] += dpsi
        else:
            centers[mov] += step[:, :2]
            yaws[mov] += step[:, 2]
    return centers, yaws, rows_used


def _pair_products(
    row: NDArray[np.intp], slot: NDArray[np.intp], m: int
) -> tuple[NDArray[np.intp], NDArray[np.intp], NDArray[np.intp]]:
    """Which pairs' derivatives multiply into which cells of ``J^T W J``.

    Returns pair indices ``a``, ``b`` (two pairs of one row, both orders) and
    the flat index of each of their 3×3 products in the (m, m, 3, 3) blocks.
    ``row`` is sorted, so the pairs of one row are neighbours.
    """
    firsts, seconds = [np.arange(row.size)], [np.arange(row.size)]
    for k in range(1, row.size):
        i = np.flatnonzero(row[:-k] == row[k:])
        if i.size == 0:
            break
        firsts += [i, i + k]
        seconds += [i + k, i]
    a, b = np.concatenate(firsts), np.concatenate(seconds)
    index = ((slot[a] * m + slot[b]) * 9)[:, None] + np.arange(9)
    return a, b, index.reshape(-1)


def _normal_equations(
    row: NDArray[np.intp],
    slot: NDArray[np.intp],
    d: FloatArray,
    w: FloatArray,
    res: FloatArray,
    m: int,
    products: tuple[NDArray[np.intp], NDArray[np.intp], NDArray[np.intp]],
) -> tuple[FloatArray, FloatArray]:
    """``J^T W J`` and ``J^T W r`` from the sparse Jacobian (row, face slot, 3 derivatives).

    Each row couples only the few faces it renders, so this is a few passes
    over the pairs instead of a dense (rows × 3m) product.
    """
    wr = w[row]
    grad = np.stack(
        [np.bincount(slot, weights=wr * res[row] * d[:, k], minlength=m) for k in range(3)], 1
    ).reshape(-1)
    a, b, index = products
    outer = wr[a, None, None] * d[a, :, None] * d[b, None, :]
    blocks = np.bincount(index, weights=outer.reshape(-1), minlength=m * m * 9)
    hess = blocks.reshape(m, m, 3, 3).transpose(0, 2, 1, 3).reshape(3 * m, 3 * m).astype(float)
    return np.asarray(hess, dtype=float), np.asarray(grad, dtype=float)


def moment_poses(
    levels: list[Level],
    faces: Faces,
    centers: FloatArray,
    yaws: FloatArray,
    present: NDArray[np.bool_],
    which: NDArray[np.intp],
    reach: float,
    max_turn: float,
) -> tuple[FloatArray, FloatArray]:
    """Move each face of ``which`` onto the centroid and main axis of the face pixels it owns.

    A pixel that sees only a surface at a face's level belongs to the nearest
    face at that level (within ``reach`` of its outline). A face whose pixels
    cover at least half its area is put at their centroid, turned to their
    principal axis when the face is clearly oblong (by at most ``max_turn``
    rad). This catches displacements far beyond the edge fit's capture range.
    """
    centers, yaws = centers.copy(), yaws.copy()
    for li, lv in enumerate(levels):
        members = np.flatnonzero(present & (faces.level == li))
        todo = np.intersect1d(members, which)
        pick = lv.on_face
        if todo.size == 0 or not pick.any():
            continue
        half = faces.half[members]
        # Over-exposed pixels well inside a face are tape or labels on it: they count too.
        hu, hv = local(lv.holes_hit, centers[members], yaws[members])
        h_out = np.maximum(np.abs(hu) - half[None, :, 0], np.abs(hv) - half[None, :, 1])
        inner = (h_out <= -lv.pitch).any(axis=1)
        hit = np.concatenate([lv.hit[pick], lv.holes_hit[inner]])
        area = np.concatenate([lv.area[pick], lv.holes_area[inner]])
        u, v = local(hit, centers[members], yaws[members])
        gu, gv = np.abs(u) - half[None, :, 0], np.abs(v) - half[None, :, 1]
        # Euclidean distance outside a face, depth inside: beyond a face's edge a pixel is
        # nearer to it than to the neighbour beside it, which the max-norm would tie.
        d_out = np.where(
            (gu > 0) | (gv > 0),
            np.hypot(np.maximum(gu, 0.0), np.maximum(gv, 0.0)),
            np.maximum(gu, gv),
        )
        owner = np.argmin(d_out, axis=1)
        owned = d_out[np.arange(len(owner)), owner] <= reach
        for i in todo:
            k = int(np.flatnonzero(members == i)[0])
            sel = owned & (owner == k)
            mass = area[sel].sum()
            if mass < 2.0 * half[k, 0] * half[k, 1]:  # less than half the face: occluded
                continue
            p = hit[sel]
            wgt = area[sel] / mass
            mean = wgt @ p
            d = p - mean
            cxx, cyy, cxy = wgt @ (d[:, 0] ** 2), wgt @ (d[:, 1] ** 2), wgt @ (d[:, 0] * d[:, 1])
            # Small corrections are the edge fit's: moments are coarser than edges.
            if np.hypot(*(mean - centers[i])) > lv.pitch / 2:
                centers[i] = mean
            hu, hv = half[k]
            if max(hu, hv) < 1.15 * min(hu, hv):
                continue  # nearly square: the axes say nothing
            ev = np.linalg.eigvalsh(np.array([[cxx, cxy], [cxy, cyy]]))
            if ev[1] < 1.2 * ev[0]:
                continue
            axis = 0.5 * np.arctan2(2 * cxy, cxx - cyy)  # the long axis
            axis += 0.0 if hu >= hv else np.pi / 2  # the face's own x axis
            turn = (axis - yaws[i] + np.pi / 2) % np.pi - np.pi / 2
            # A face partly out of sight has skewed axes: then only a large turn is believed.
            least = MIN_MOMENT_TURN if mass >= 0.8 * 4 * hu * hv else MIN_PARTIAL_TURN
            if least <= abs(turn) <= max_turn:
                yaws[i] += turn
    return centers, yaws
