"""The load fit's glue fused: the turn from the depth edges, the shift's peak, the pose."""

from __future__ import annotations

import math

import numba
import numpy as np

from edge.detection.subpixel.compiled.measure import level_score


@numba.njit(cache=True, nogil=True)
def edge_turn(height, usable, cols, camera_z, rotation, pitch, direction, nominal_yaw, consts):  # type: ignore[no-untyped-def]
    """:func:`~..load.edge_yaw` and :func:`~..load._dominant_turn` in one pass: nan for None.

    ``consts``: MIN_EDGE_STEP_MM, MIN_EDGE_PIXELS, EDGE_PEAK_DEG, EDGE_AGREEMENT and the
    search's turn (degrees).
    """
    rows = height.shape[0] // cols
    h = np.full(height.shape[0], np.nan)
    for p in range(h.shape[0]):
        if usable[p]:
            h[p] = height[p]
    h2 = h.reshape(rows, cols)
    m = max((rows - 2) * (cols - 2), 0)
    angle, weight = np.empty(m), np.empty(m)
    strong, k_n = 0, 0
    for r in range(1, rows - 1):
        for c in range(1, cols - 1):
            gc, gr = _sobel(h2, r, c)
            if not (math.isfinite(gc) and math.isfinite(gr) and math.hypot(gc, gr) >= consts[0]):
                continue
            strong += 1
            gx, gy = _ground_gradient(r * cols + c, gc, gr, camera_z, rotation, pitch, direction,
                                      height[r * cols + c])  # fmt: skip
            w = math.hypot(gx, gy)
            if math.isfinite(w):
                angle[k_n] = math.degrees(math.atan2(gy, gx)) % 90.0
                weight[k_n] = w
                k_n += 1
    if strong < consts[1]:
        return np.nan
    return _dominant(angle[:k_n], weight[:k_n], nominal_yaw, consts)


@numba.njit(cache=True, inline="always")
def _sobel(h, r, c):  # type: ignore[no-untyped-def]
    """The height steps (column, row) of the Sobel filter at an inner pixel, as numpy sums."""
    gc = (h[r - 1, c + 1] + 2 * h[r, c + 1] + h[r + 1, c + 1] - h[r - 1, c - 1]
          - 2 * h[r, c - 1] - h[r + 1, c - 1]) / 8  # fmt: skip
    gr = (h[r + 1, c - 1] + 2 * h[r + 1, c] + h[r + 1, c + 1] - h[r - 1, c - 1]
          - 2 * h[r - 1, c] - h[r - 1, c + 1]) / 8  # fmt: skip
    return gc, gr


@numba.njit(cache=True, inline="always")
def _ground_gradient(p, dc, dr, camera_z, rotation, pitch, direction, hp):  # type: ignore[no-untyped-def]
    """The ground-frame gradient from the steps per column and row, through the pixel's
    footprint at its height (:meth:`~..scan.Scan.footprints`)."""
    gz = min(direction[p, 2], -1e-9)
    t = (hp - camera_z) / gz
    e = np.empty((2, 2))
    for axis in range(2):
        c0 = rotation[0, axis] * pitch[axis]
        c1 = rotation[1, axis] * pitch[axis]
        c2 = rotation[2, axis] * pitch[axis]
        e[axis, 0] = t * (c0 - (c2 / gz) * direction[p, 0])
        e[axis, 1] = t * (c1 - (c2 / gz) * direction[p, 1])
    det = e[0, 0] * e[1, 1] - e[0, 1] * e[1, 0]
    gx = (e[1, 1] * dc - e[0, 1] * dr) / det
    gy = (-e[1, 0] * dc + e[0, 0] * dr) / det
    return gx, gy


@numba.njit(cache=True, inline="always")
def _mean_direction(turns, weight, near):  # type: ignore[no-untyped-def]
    """The weighted mean direction (degrees, modulo 90) of the votes ``near`` (``turns``:
    each vote's four times its angle on the unit circle, (K, 2))."""
    re, im = 0.0, 0.0
    for k in range(weight.shape[0]):
        if near[k]:
            re += weight[k] * turns[k, 0]
            im += weight[k] * turns[k, 1]
    return math.degrees(math.atan2(im, re)) / 4


@numba.njit(cache=True, inline="always")
def _dominant(angle, weight, nominal_yaw, consts):  # type: ignore[no-untyped-def]
    """:func:`~..load._dominant_turn` (nan for None)."""
    total = weight.sum()
    if total <= 0:
        return np.nan
    near = np.ones(angle.shape[0], dtype=np.bool_)
    turns = np.empty((angle.shape[0], 2))
    for k in range(angle.shape[0]):
        a = 4.0 * math.radians(angle[k])
        turns[k, 0], turns[k, 1] = math.cos(a), math.sin(a)
    mean = _mean_direction(turns, weight, near)
    agree = 0.0
    for k in range(angle.shape[0]):
        near[k] = abs((angle[k] - mean + 45.0) % 90.0 - 45.0) <= consts[2]
        if near[k]:
            agree += weight[k]
    if agree < consts[3] * total:
        return np.nan
    mean = _mean_direction(turns, weight, near)
    turn = math.radians(mean) - nominal_yaw
    turn = (turn + math.pi / 4) % (math.pi / 2) - math.pi / 4
    if abs(turn) > math.radians(consts[4]):
        return np.nan
    return nominal_yaw + turn


@numba.njit(cache=True, inline="always")
def _place(pts, pivot, own_yaws, x, y, yaw):  # type: ignore[no-untyped-def]
    """:func:`edge.detection.shared.geometry.place` of one pose: centres (n, 2), yaws (n,)."""
    c, s = math.cos(yaw), math.sin(yaw)
    n = pts.shape[0]
    centers = np.empty((n, 2))
    yaws = np.empty(n)
    for f in range(n):
        dx, dy = pts[f, 0] - pivot[0], pts[f, 1] - pivot[1]
        centers[f, 0] = c * dx + -s * dy + x
        centers[f, 1] = s * dx + c * dy + y
        yaws[f] = own_yaws[f] + yaw
    return centers, yaws


@numba.njit(cache=True, nogil=True)
def pose_move(pts, pivot, own_yaws, centers, yaws, kept, x, y, yaw):  # type: ignore[no-untyped-def]
    """:func:`~..load.pose_from`: the pose (x, y, yaw) after a rigid move of the kept faces
    from (x, y, yaw), and whether any face is kept (else the pose is the start)."""
    c0, y0 = _place(pts, pivot, own_yaws, x, y, yaw)
    first, count, turn = -1, 0, 0.0
    for f in range(kept.shape[0]):
        if kept[f]:
            first = f if first < 0 else first
            count += 1
            turn += yaws[f] - y0[f]
    if count == 0:
        return x, y, yaw, False
    turn /= count
    c, s = math.cos(turn), math.sin(turn)
    mx = centers[first, 0] - (c * c0[first, 0] + -s * c0[first, 1])
    my = centers[first, 1] - (s * c0[first, 0] + c * c0[first, 1])
    return (c * x + -s * y) + mx, (s * x + c * y) + my, yaw + turn, True


@numba.njit(cache=True, nogil=True)
def load_shift(
    pts, pivot, own_yaws, half, members, face_level, x, y, yaw, hit, area, on_face, starts,
    margin, cell, search_mm, min_share,
):  # type: ignore[no-untyped-def]  # fmt: skip
    """:func:`~..load.load_translation` after its members: the faces placed at the start
    pose, the grid around them, each level's :func:`~.measure.level_score` summed and the
    best shift's peak.

    ``hit``, ``area``, ``on_face``: the levels' pixels one after another, level ``l``'s at
    ``starts[l]:starts[l + 1]``. Returns the shift (dx, dy) and whether the faces' pixels
    cover enough to place the load (else the start stays).
    """
    centers, yaws = _place(pts, pivot, own_yaws, x, y, yaw)
    lo, n0, n1 = _grid(centers, half, yaws, members, cell)
    side = 2 * margin + 1
    score = np.zeros((side, side))
    covered, total = 0.0, 0.0
    for li in range(starts.shape[0] - 1):
        mine = members[face_level[members] == li]
        face = np.flatnonzero(on_face[starts[li] : starts[li + 1]]) + starts[li]
        if mine.size == 0 or face.size == 0:
            continue
        term, seen_area, cells = level_score(
            centers[mine], half[mine], yaws[mine], lo, n0, n1, hit[face], area[face], margin, cell
        )
        score += term
        covered += seen_area
        total += cells * cell**2
    if covered < min_share * total:
        return 0.0, 0.0, False
    dx, dy = best_shift(score, margin, cell, search_mm)
    return dx, dy, True


@numba.njit(cache=True, inline="always")
def _grid(centers, half, yaws, members, cell):  # type: ignore[no-untyped-def]
    """The lowest corner of the members' faces (``rect_corners``) and the grid's shape."""
    lo = np.full(2, np.inf)
    hi = np.full(2, -np.inf)
    for f in members:
        c, s = math.cos(yaws[f]), math.sin(yaws[f])
        for k in range(4):
            u = (-0.5 if k == 0 or k == 3 else 0.5) * (2 * half[f, 0])
            v = (-0.5 if k < 2 else 0.5) * (2 * half[f, 1])
            px = centers[f, 0] + (c * u + -s * v)
            py = centers[f, 1] + (s * u + c * v)
            lo[0], lo[1] = min(lo[0], px), min(lo[1], py)
            hi[0], hi[1] = max(hi[0], px), max(hi[1], py)
    n0 = int(math.ceil((hi[0] - lo[0]) / cell)) + 1
    n1 = int(math.ceil((hi[1] - lo[1]) / cell)) + 1
    return lo, n0, n1


@numba.njit(cache=True, inline="always")
def best_shift(score, margin, cell, search_mm):  # type: ignore[no-untyped-def]
    """The shift of the highest score (to a thousandth) within the search, the least of
    equals (the first in row order)."""
    side = score.shape[0]
    top = -np.inf
    for i in range(side):
        for j in range(side):
            if math.hypot((i - margin) * cell, (j - margin) * cell) <= search_mm:
                top = max(top, np.rint(score[i, j] * 1000.0) / 1000.0)
    best, best_d = (0, 0), np.inf
    for i in range(side):
        for j in range(side):
            d = math.hypot((i - margin) * cell, (j - margin) * cell)
            if d <= search_mm and np.rint(score[i, j] * 1000.0) / 1000.0 == top and d < best_d:
                best, best_d = (i, j), d
    return (best[0] - margin) * cell, (best[1] - margin) * cell
