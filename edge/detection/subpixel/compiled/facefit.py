"""The face fit in one call: seen walls, edge rows, wall points and steps (``faces.fit_faces``).

:func:`edge_rows` is its edge rows alone (``faces.edge_rows``). The levels come packed
(``faces._packed``): their pixels' ``hit``, ``slope``, ``fraction``, ``e_col``, ``e_row``
one level after the other, level ``l``'s from ``starts[l]`` to ``starts[l + 1]``, and per
level its ``pitch`` and ``plane`` height. Plain loops rather than numpy calls (fancy
indexing, ``np.concatenate``, ...): each of those would add to the time these kernels take
to compile.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from edge.detection.subpixel.compiled.fit import edge_candidates, gn_steps
from edge.detection.subpixel.compiled.measure import wall_points, wall_shadows
from edge.detection.subpixel.compiled.rows import fill_pairs


@numba.njit(cache=True, nogil=True)
def face_fit(
    camera, xy, z, usable, half, level, wall, height,
    hit, slope, fraction, e_col, e_row, starts, pitch, plane,
    centers, yaws, present, moving, rigid, iterations, blur0, sharp_steps, consts,
):  # type: ignore[no-untyped-def]  # fmt: skip
    """:func:`~..faces.fit_faces` after its arguments: moves ``centers``, ``yaws`` in place.

    The scan's ``camera``, ``xy``, ``z`` (height) and ``usable``; the faces' ``half``,
    ``level``, ``wall``, ``height``; the levels packed (see the module); the fit's poses and
    choices. ``consts``: face_tolerance_mm, robust_scale, prior_mm, prior_deg, max_step_mm,
    max_step_deg, PROBE_MM, ABUT_MM, MIN_SHADOW_MM, WALL_REACH_MM, EDGE_SLACK_MM,
    WALL_SLACK_MM, TOUCH_MM. Returns the number of rows of the last step (0: no step made).
    """
    n = yaws.size
    start = np.empty((n, 3))
    cos_y, sin_y, heights = np.empty(n), np.empty(n), np.empty(n)
    for f in range(n):
        start[f, 0], start[f, 1], start[f, 2] = centers[f, 0], centers[f, 1], yaws[f]
        cos_y[f], sin_y[f] = math.cos(yaws[f]), math.sin(yaws[f])
        heights[f] = height[f] if level[f] >= 0 else 0.0
    mov = _which(moving & present)
    if mov.size == 0 or iterations == 0:
        return 0
    slot = np.full(n, -1, dtype=np.intp)
    for i in range(mov.size):
        slot[mov[i]] = i
    shadows, visible = wall_shadows(
        camera, centers, cos_y, sin_y, half, heights, wall, _which(present), consts[6],
        consts[7], consts[12],
    )  # fmt: skip
    edges = edge_rows(
        hit, slope, fraction, e_col, e_row, starts, pitch, plane, half, level, height,
        centers, cos_y, sin_y, present, moving, shadows, blur0, consts,
    )  # fmt: skip
    pair_row, face, hx, hy, ecx, ecy, erx, ery, pair_half, row_fraction = edges
    if row_fraction.size == 0:
        return 0
    w_face, w_edge, w_xy, w_pitch, w_half = _wall_rows(
        xy, z, usable, half, level, wall, height, pitch, centers, cos_y, sin_y, present, moving,
        shadows, visible, consts,
    )  # fmt: skip
    return gn_steps(
        row_fraction.size, pair_row, face, hx, hy, ecx, ecy, erx, ery, pair_half, row_fraction,
        w_face, w_edge, w_xy, w_pitch, w_half, mov, slot, rigid, centers, yaws, start,
        iterations, blur0, sharp_steps, consts[1], consts[2], consts[3], consts[4], consts[5],
    )  # fmt: skip


@numba.njit(cache=True)
def _which(mask):  # type: ignore[no-untyped-def]
    """np.flatnonzero(mask)."""
    out = np.empty(mask.size, dtype=np.intp)
    m = 0
    for k in range(mask.size):
        if mask[k]:
            out[m] = k
            m += 1
    return out[:m].copy()


@numba.njit(cache=True, nogil=True)
def edge_rows(
    hit, slope, fraction, e_col, e_row, starts, pitch, plane, half, level, height, centers,
    cos_y, sin_y, present, moving, shadows, blur, consts,
):  # type: ignore[no-untyped-def]  # fmt: skip
    """``faces.edge_rows``: each level's candidates and pairs, all levels in one set of arrays.

    The levels packed (see the module), the faces' ``half``, ``level``, ``height``, poses
    (``cos_y``, ``sin_y``), ``shadows`` and ``consts`` as :func:`face_fit`'s. Returns the
    :class:`~..gauss_newton.EdgeRows` fields but ``n_rows``: (pair_row, face, hx, hy, ecx,
    ecy, erx, ery, half, fraction), each pair's point where its pixel's ray meets its face's
    own height.
    """
    n_levels = pitch.size
    size = np.zeros(n_levels, dtype=np.intp)  # present faces per level
    for f in range(level.size):
        if present[f] and level[f] >= 0:
            size[level[f]] += 1
    out = _pair_arrays(0, 0)
    n_rows, n_pairs = 0, 0
    for li in range(n_levels):
        a, b = starts[li], starts[li + 1]
        f_n = size[li]
        if f_n == 0 or b == a:
            continue
        members = np.empty(f_n, dtype=np.intp)
        m_center, m_half, m_shadows = np.empty((f_n, 2)), np.empty((f_n, 2)), np.empty((f_n, 4))
        m_cos, m_sin, dh = np.empty(f_n), np.empty(f_n), np.empty(f_n)
        m_moving = np.empty(f_n, dtype=np.bool_)
        j = 0
        for f in range(level.size):
            if not (present[f] and level[f] == li):
                continue
            members[j] = f
            for d in range(2):
                m_center[j, d], m_half[j, d] = centers[f, d], half[f, d]
            for e in range(4):
                m_shadows[j, e] = shadows[f, e]
            m_cos[j], m_sin[j], m_moving[j] = cos_y[f], sin_y[f], moving[f]
            dh[j] = height[f] - plane[li]
            j += 1
        if not m_moving.any():
            continue
        reach, lo, hi = _reach_box(pitch[li], m_half, m_center, m_moving, blur, consts)
        rows, pr, pf = edge_candidates(
            hit[a:b].copy(), slope[a:b].copy(), dh, m_center, m_cos, m_sin, lo, hi, m_half,
            m_moving, m_shadows, reach, pitch[li], pitch[li] / 2 + consts[11], consts[8],
        )  # fmt: skip
        out = _grown(out, n_pairs, n_rows, n_pairs + pr.size, n_rows + rows.size)
        fill_pairs(rows, pr, pf, members, m_half, dh, hit, slope, fraction, e_col, e_row, a,
                   n_rows, n_pairs, out)  # fmt: skip
        n_rows += rows.size
        n_pairs += pr.size
    return out


@numba.njit(cache=True, inline="always")
def _pair_arrays(n_pairs, n_rows):  # type: ignore[no-untyped-def]
    """Room for the EdgeRows fields but ``n_rows``."""
    return (
        np.empty(n_pairs, dtype=np.intp), np.empty(n_pairs, dtype=np.intp), np.empty(n_pairs),
        np.empty(n_pairs), np.empty(n_pairs), np.empty(n_pairs), np.empty(n_pairs),
        np.empty(n_pairs), np.empty((n_pairs, 2)), np.empty(n_rows),
    )  # fmt: skip


@numba.njit(cache=True, inline="always")
def _grown(out, n_pairs, n_rows, to_pairs, to_rows):  # type: ignore[no-untyped-def]
    """``out`` grown to ``to_pairs`` pairs and ``to_rows`` rows, its first ``n_pairs``,
    ``n_rows`` kept (exact sizes: a level's worst case of pixels × faces would be megabytes
    to allocate)."""
    grown = _pair_arrays(to_pairs, to_rows)
    for p in range(n_pairs):
        grown[0][p], grown[1][p] = out[0][p], out[1][p]
        grown[2][p], grown[3][p], grown[4][p] = out[2][p], out[3][p], out[4][p]
        grown[5][p], grown[6][p], grown[7][p] = out[5][p], out[6][p], out[7][p]
        grown[8][p, 0], grown[8][p, 1] = out[8][p, 0], out[8][p, 1]
    for r in range(n_rows):
        grown[9][r] = out[9][r]
    return grown


@numba.njit(cache=True, inline="always")
def _reach_box(pitch, half, center, moving, blur, consts):  # type: ignore[no-untyped-def]
    """``faces._reach_box``: the reach beyond a moving face and the box (lo, hi) within it."""
    reach = pitch / 2 + blur + consts[10] + consts[4]
    lo = np.full(2, np.inf)
    hi = np.full(2, -np.inf)
    for f in range(moving.size):
        if not moving[f]:
            continue
        radius = math.hypot(half[f, 0], half[f, 1])
        for d in range(2):
            lo[d] = min(lo[d], center[f, d] - radius)
            hi[d] = max(hi[d], center[f, d] + radius)
    for d in range(2):
        lo[d] -= reach
        hi[d] += reach
    return reach, lo, hi


@numba.njit(cache=True, inline="always")
def _wall_rows(
    xy, z, usable, half, level, wall, height, pitch, centers, cos_y, sin_y, present, moving,
    shadows, visible, consts,
):  # type: ignore[no-untyped-def]  # fmt: skip
    """``walls.wall_points`` and the WallRows fields: (face, edge, xy, pitch, half)."""
    n = height.size
    seen = np.zeros(n, dtype=np.bool_)
    for f in range(n):
        if moving[f] and present[f] and level[f] >= 0:
            for e in range(4):
                seen[f] = seen[f] or shadows[f, e] > consts[8]
    which = _which(seen)
    f_n = which.size
    if f_n == 0:
        empty = np.zeros(0, dtype=np.intp)
        return empty, empty, np.zeros((0, 2)), np.zeros(0), np.zeros(0)
    surfaces = np.zeros(2 * n + 1)  # the floor, the faces, their feet (as faces.fit_faces)
    s_n = 1
    for f in range(n):
        if present[f]:
            surfaces[s_n], surfaces[s_n + 1] = height[f], height[f] - wall[f]
            s_n += 2
    tol = consts[0]
    w_height, foot, pitches = np.empty(f_n), np.empty(f_n), np.empty(f_n)
    for k in range(f_n):
        f = which[k]
        w_height[k] = height[f]
        foot[k] = height[f] - max(visible[f, 0], visible[f, 1], visible[f, 2], visible[f, 3]) + tol
        pitches[k] = pitch[level[f]]
    face, edge, point = wall_points(
        xy, z, usable, which, w_height, foot, pitches, cos_y, sin_y, centers, half, shadows,
        surfaces[:s_n].copy(), tol, consts[9], consts[8],
    )  # fmt: skip
    m = face.size
    w_xy, w_pitch, w_half = np.empty((m, 2)), np.empty(m), np.empty(m)
    for j in range(m):
        f = face[j]
        w_xy[j, 0], w_xy[j, 1] = xy[point[j], 0], xy[point[j], 1]
        w_pitch[j] = pitch[level[f]]
        w_half[j] = half[f, 0] if edge[j] < 2 else half[f, 1]
    return face, edge, w_xy, w_pitch, w_half
