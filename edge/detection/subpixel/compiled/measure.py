"""What the stages measure of faces: the load's shift, moments, walls, heights."""

from __future__ import annotations

import math

import numba
import numpy as np


@numba.njit(cache=True, nogil=True)
def level_score(centers, half, yaws, lo, n0, n1, hit, area, margin, cell):  # type: ignore[no-untyped-def]
    """One level's term of :func:`~..load.load_translation`: faces drawn, pixels binned, correlated.

    The faces are drawn as :func:`~..load._raster` draws them and the pixels binned as
    :func:`~..load._observed` bins them; the correlation (``fftconvolve`` of the observed
    grid with the flipped template, 'valid') is summed along the template's runs of
    cells with row-wise prefix sums (the same to rounding). Returns the (2 margin + 1)²
    scores, the binned area and the template's cell count.
    """
    template = np.zeros((n0, n1))
    for f in range(centers.shape[0]):
        cx, cy, h0, h1 = centers[f, 0], centers[f, 1], half[f, 0], half[f, 1]
        c, s = math.cos(yaws[f]), math.sin(yaws[f])
        ext0 = abs(c) * h0 + abs(s) * h1  # the face's bounding box: half extents
        ext1 = abs(s) * h0 + abs(c) * h1
        a0 = min(max(int(math.floor((cx - ext0 - lo[0]) / cell)), 0), n0)
        b0 = min(max(int(math.ceil((cx + ext0 - lo[0]) / cell)) + 1, 0), n0)
        a1 = min(max(int(math.floor((cy - ext1 - lo[1]) / cell)), 0), n1)
        b1 = min(max(int(math.ceil((cy + ext1 - lo[1]) / cell)) + 1, 0), n1)
        for ix in range(a0, b0):
            gx = lo[0] + (ix + 0.5) * cell - cx
            for iy in range(a1, b1):
                gy = lo[1] + (iy + 0.5) * cell - cy
                if abs(c * gx + s * gy) <= h0 and abs(-s * gx + c * gy) <= h1:
                    template[ix, iy] = 1.0
    m0, m1 = n0 + 2 * margin, n1 + 2 * margin
    o0, o1 = lo[0] - margin * cell, lo[1] - margin * cell
    observed = np.zeros((m0, m1 + 1))  # column 0 of the prefix sums below is 0
    covered = 0.0
    for k in range(hit.shape[0]):
        i = int(math.floor((hit[k, 0] - o0) / cell))
        j = int(math.floor((hit[k, 1] - o1) / cell))
        if 0 <= i < m0 and 0 <= j < m1:
            observed[i, j + 1] += area[k]
            covered += area[k]
    for i in range(m0):  # prefix sums along each row
        for j in range(1, m1 + 1):
            observed[i, j] += observed[i, j - 1]
    side = 2 * margin + 1
    score = np.zeros((side, side))
    cells = 0.0
    for a in range(n0):
        b = 0
        while b < n1:
            if template[a, b] == 0.0:
                b += 1
                continue
            start = b
            while b < n1 and template[a, b] != 0.0:
                b += 1
            cells += b - start
            for i in range(side):
                row = observed[i + a]
                for j in range(side):
                    score[i, j] += row[j + b] - row[j + start]
    return score, covered, cells


@numba.njit(cache=True, nogil=True)
def face_moments(
    hit, area, owner, owned, todo, slots, seen_at, seen_area, half, centers, yaws, pitch,
    max_turn, consts,
):  # type: ignore[no-untyped-def]  # fmt: skip
    """:func:`~..moments._face_moments` (and ``_holds_more``) for the faces ``todo``, in place.

    ``hit``, ``area``, ``owner``, ``owned`` (K, ...): the level's face pixels and the member
    slot that owns each; ``slots`` (T,): each todo face's member slot; ``seen_at``,
    ``seen_area`` (T, ...): its visible part. ``consts``: MIN_OWNED_SHARE, MOMENT_SHIFT_MM,
    SQUARE_RATIO, ROUND_RATIO, MIN_MOMENT_TURN, MIN_PARTIAL_TURN, SEEN_WHOLE, TURN_GAIN.
    """
    min_owned, shift_mm, square, round_ratio = consts[0], consts[1], consts[2], consts[3]
    min_turn, partial_turn, seen_whole, gain = consts[4], consts[5], consts[6], consts[7]
    k_n = area.size
    for t in range(todo.size):
        i, slot = todo[t], slots[t]
        mass = 0.0
        for k in range(k_n):
            if owned[k] and owner[k] == slot:
                mass += area[k]
        if seen_area[t] <= 0 or mass < min_owned * seen_area[t]:
            continue
        mx, my = 0.0, 0.0
        for k in range(k_n):
            if owned[k] and owner[k] == slot:
                mx += area[k] / mass * hit[k, 0]
                my += area[k] / mass * hit[k, 1]
        cxx, cyy, cxy = 0.0, 0.0, 0.0
        for k in range(k_n):
            if owned[k] and owner[k] == slot:
                w = area[k] / mass
                dx, dy = hit[k, 0] - mx, hit[k, 1] - my
                cxx += w * dx * dx
                cyy += w * dy * dy
                cxy += w * dx * dy
        cx, cy = centers[i, 0], centers[i, 1]
        if math.hypot(mx - seen_at[t, 0], my - seen_at[t, 1]) > max(pitch, shift_mm):
            cx, cy = cx + (mx - seen_at[t, 0]), cy + (my - seen_at[t, 1])
            centers[i, 0], centers[i, 1] = cx, cy
        hu, hv = half[i, 0], half[i, 1]
        if max(hu, hv) < square * min(hu, hv):
            continue  # nearly square: the axes say nothing
        mid, spread = (cxx + cyy) / 2, math.hypot((cxx - cyy) / 2, cxy)
        if mid + spread < round_ratio * (mid - spread):
            continue
        axis = 0.5 * math.atan2(2 * cxy, cxx - cyy)
        axis += 0.0 if hu >= hv else np.pi / 2
        turn = (axis - yaws[i] + np.pi / 2) % np.pi - np.pi / 2
        least = min_turn if seen_area[t] >= seen_whole * 4 * hu * hv else partial_turn
        if not (least <= abs(turn) <= max_turn):
            continue
        held = np.zeros(2)
        for h in range(2):
            y = yaws[i] + (turn if h == 1 else 0.0)
            c, s = math.cos(y), math.sin(y)
            for k in range(k_n):
                if owned[k] and owner[k] == slot:
                    dx, dy = hit[k, 0] - cx, hit[k, 1] - cy
                    if abs(c * dx + s * dy) <= hu and abs(-s * dx + c * dy) <= hv:
                        held[h] += area[k]
        if held[1] > held[0] + gain * 4 * hu * hv:
            yaws[i] = yaws[i] + turn


@numba.njit(cache=True, nogil=True)
def wall_shadows(
    camera, centers, cos_yaw, sin_yaw, half, heights, wall, others, probe, abut, touch
):  # type: ignore[no-untyped-def]
    """:func:`~..walls.wall_shadows` face by face, edge by edge: (shadow, visible) (n, 4).

    ``heights`` (n,): each face's height (0 where it has no level); ``wall`` (n,) its side
    walls' height; ``others``: the present faces that may abut or hold up a wall; a probe
    within ``touch`` of a face's outline is on it.
    """
    n = heights.size
    shadow = np.zeros((n, 4))
    visible = np.empty((n, 4))
    for i in range(n):
        c, s = cos_yaw[i], sin_yaw[i]
        for e in range(4):
            if e == 0:
                nx, ny, ax, ay, h, length = c, s, -s, c, half[i, 0], half[i, 1]
            elif e == 1:
                nx, ny, ax, ay, h, length = -c, -s, s, -c, half[i, 0], half[i, 1]
            elif e == 2:
                nx, ny, ax, ay, h, length = -s, c, -c, -s, half[i, 1], half[i, 0]
            else:
                nx, ny, ax, ay, h, length = s, -c, c, s, half[i, 1], half[i, 0]
            mx = centers[i, 0] + nx * h
            my = centers[i, 1] + ny * h
            toward = nx * (camera[0] - mx) + ny * (camera[1] - my)
            seen = wall[i]
            if others.size:
                abutted = True
                lower = -np.inf
                for t in range(3):
                    step = length * (t * 0.5 - 0.5)
                    px = mx + nx * probe + ax * step
                    py = my + ny * probe + ay * step
                    held = False
                    for j in others:
                        dx = px - centers[j, 0]
                        dy = py - centers[j, 1]
                        u = cos_yaw[j] * dx + sin_yaw[j] * dy
                        v = -sin_yaw[j] * dx + cos_yaw[j] * dy
                        if not (abs(u) <= half[j, 0] + touch and abs(v) <= half[j, 1] + touch):
                            continue
                        if heights[j] >= heights[i] - abut:
                            held = True
                        elif t == 1:
                            lower = max(lower, heights[j])
                    abutted = abutted and held
                if math.isfinite(lower):
                    seen = min(seen, heights[i] - lower)
                if abutted:
                    seen = 0.0
            visible[i, e] = seen
            drop = camera[2] - heights[i] + seen
            shadow[i, e] = max(toward, 0.0) * seen / max(drop, 1.0)
    return shadow, visible


@numba.njit(cache=True, nogil=True)
def wall_points(
    xy, z, usable, which, heights, foot, pitches, cos_yaw, sin_yaw, centers, half, shadows,
    surfaces, tol, reach, min_shadow,
):  # type: ignore[no-untyped-def]  # fmt: skip
    """:func:`~..walls.wall_points`' rows over the ``usable`` points ``xy``, ``z`` (P, ...).

    ``which`` (F,) the faces with a seen wall, their ``heights``, ``foot`` (lowest height a
    wall point may have), level ``pitches``; cos, sin, ``centers``, ``half``, ``shadows``
    (n, ...) every face's. Returns (face, edge, point index) of the rows, edge by edge,
    then point by point, then face by face (numpy's order).
    """
    k_n, f_n, n_s = z.size, which.size, surfaces.size
    on_wall = np.zeros((k_n, f_n), dtype=np.bool_)
    rows = np.empty(k_n, dtype=np.intp)
    n_rows = 0
    for k in range(k_n):
        if not usable[k]:
            continue
        if n_s > 0:
            gap = np.inf
            for j in range(n_s):
                gap = min(gap, abs(z[k] - surfaces[j]))
            if not gap > tol:
                continue
        hit = False
        for f in range(f_n):
            if z[k] < heights[f] - tol and z[k] > foot[f]:
                on_wall[k, f] = True
                hit = True
        if hit:
            rows[n_rows] = k
            n_rows += 1
    u = np.empty((n_rows, f_n))
    v = np.empty((n_rows, f_n))
    for r in range(n_rows):
        k = rows[r]
        for f in range(f_n):
            i = which[f]
            dx = xy[k, 0] - centers[i, 0]
            dy = xy[k, 1] - centers[i, 1]
            u[r, f] = cos_yaw[i] * dx + sin_yaw[i] * dy
            v[r, f] = -sin_yaw[i] * dx + cos_yaw[i] * dy
    cap = 4 * n_rows * f_n
    out_face = np.empty(cap, dtype=np.intp)
    out_edge = np.empty(cap, dtype=np.intp)
    out_point = np.empty(cap, dtype=np.intp)
    m = 0
    for e in range(4):
        for r in range(n_rows):
            for f in range(f_n):
                i = which[f]
                if not (on_wall[rows[r], f] and shadows[i, e] > min_shadow):
                    continue
                if e == 0:
                    across, along, h_across, h_along = u[r, f], v[r, f], half[i, 0], half[i, 1]
                elif e == 1:
                    across, along, h_across, h_along = -u[r, f], v[r, f], half[i, 0], half[i, 1]
                elif e == 2:
                    across, along, h_across, h_along = v[r, f], u[r, f], half[i, 1], half[i, 0]
                else:
                    across, along, h_across, h_along = -v[r, f], u[r, f], half[i, 1], half[i, 0]
                near = pitches[f] + reach
                if abs(across - h_across) <= near and abs(along) <= h_along - near:
                    out_face[m] = i
                    out_edge[m] = e
                    out_point[m] = rows[r]
                    m += 1
    return out_face[:m], out_edge[:m], out_point[:m]


@numba.njit(cache=True, inline="always")
def _dome_sums(group, n, dome, z, weight, keep):  # type: ignore[no-untyped-def]
    """Per face: the five weighted sums of :func:`~..rim._dome_fit` over the kept points."""
    sums = np.zeros((5, n))
    for k in range(z.size):
        if not keep[k]:
            continue
        g, w, d = group[k], weight[k], dome[k]
        sums[0, g] += w
        sums[1, g] += w * d
        sums[2, g] += w * d * d
        sums[3, g] += w * z[k]
        sums[4, g] += w * d * z[k]
    return sums


@numba.njit(cache=True, inline="always")
def _dome_solve(sums, n, prior_mm, max_bulge):  # type: ignore[no-untyped-def]
    """(h, b) of :func:`~..rim._dome_fit` from the sums (nan, 0 for a face without points)."""
    h = np.full(n, np.nan)
    b = np.zeros(n)
    for g in range(n):
        s0, s1, s2, y0, y1 = sums[0, g], sums[1, g], sums[2, g], sums[3, g], sums[4, g]
        if not s0 > 0:
            continue
        det = s0 * (s2 + 1.0 / prior_mm**2) - s1 * s1
        bulge = (s0 * y1 - s1 * y0) / det
        bulge = min(max(bulge, -max_bulge), max_bulge)
        b[g] = bulge
        h[g] = (y0 - bulge * s1) / s0
    return h, b


@numba.njit(cache=True, nogil=True)
def rim_heights(group, n, u, v, z, sigma, half, prior_mm, max_bulge, trim, min_sigma):  # type: ignore[no-untyped-def]
    """:func:`~..rim.rim_heights`: the dome fit, then again without the points beyond the trim."""
    k_n = z.size
    dome = np.empty(k_n)
    weight = np.empty(k_n)
    for k in range(k_n):
        g = group[k]
        du = min(max(1 - (u[k] / half[g, 0]) ** 2, 0.0), 1.0)
        dome[k] = du * min(max(1 - (v[k] / half[g, 1]) ** 2, 0.0), 1.0)
        weight[k] = 1.0 / max(sigma[k], min_sigma) ** 2
    keep = np.ones(k_n, dtype=np.bool_)
    h, b = _dome_solve(_dome_sums(group, n, dome, z, weight, keep), n, prior_mm, max_bulge)
    for k in range(k_n):
        g = group[k]
        keep[k] = abs(z[k] - h[g] - b[g] * dome[k]) * math.sqrt(weight[k]) <= trim
    h2, _ = _dome_solve(_dome_sums(group, n, dome, z, weight, keep), n, prior_mm, max_bulge)
    for g in range(n):
        if math.isnan(h2[g]):
            h2[g] = h[g]  # its points all lie beyond the trim: the first fit
    return h2


@numba.njit(cache=True, nogil=True)
def probe_heights(
    xy, z, slopes, centers, yaws, half, heights, bases, which, tolerance, sigma, consts
):  # type: ignore[no-untyped-def]  # fmt: skip
    """:func:`edge.detection.shared.heights.probe_heights` face by face (``sigma`` given).

    ``consts``: PROBE_INSET_MM, MIN_PROBE_POINTS, NOISE_SIGMAS, KEEP_SHARE, REMEASURE_MM,
    FLAT_SHARE, FILL_SHARE, RING_GAP_MM, RING_WIDTH_MM, RING_SHARE.
    """
    inset_mm, min_points, noise_sigmas, keep_share = consts[0], consts[1], consts[2], consts[3]
    remeasure, flat_share, fill_share = consts[4], consts[5], consts[6]
    ring_gap, ring_width, ring_share = consts[7], consts[8], consts[9]
    out = heights.copy()
    p_n = z.size
    if which.size == 0 or p_n == 0:
        return out
    pts = np.empty(p_n, dtype=np.intp)
    for i in which:
        c, s = math.cos(yaws[i]), math.sin(yaws[i])
        iu, iv = max(half[i, 0] - inset_mm, 0.0), max(half[i, 1] - inset_mm, 0.0)
        m = 0
        for p in range(p_n):
            dx, dy = xy[p, 0] - centers[i, 0], xy[p, 1] - centers[i, 1]
            if abs(c * dx + s * dy) <= iu and abs(-s * dx + c * dy) <= iv:
                pts[m] = p
                m += 1
        if m < min_points:
            continue
        zi = z[pts[:m]]
        tol = max(tolerance, noise_sigmas * np.median(sigma[pts[:m]]))
        on = np.abs(zi - heights[i]) <= tol
        if on.mean() >= keep_share:
            measured = np.median(zi[on])
            if abs(measured - heights[i]) > remeasure:
                out[i] = measured
            continue
        top = np.median(zi)
        flat = np.abs(zi - top) <= tol
        if flat.mean() < flat_share or top <= bases[i] + tol:
            continue
        would = 0
        ring, ring_on = 0, 0
        for p in range(p_n):
            hx = xy[p, 0] + (top - z[p]) * slopes[p, 0] - centers[i, 0]
            hy = xy[p, 1] + (top - z[p]) * slopes[p, 1] - centers[i, 1]
            if abs(c * hx + s * hy) <= iu and abs(-s * hx + c * hy) <= iv:
                would += 1
            dx, dy = xy[p, 0] - centers[i, 0], xy[p, 1] - centers[i, 1]
            gap = max(abs(c * dx + s * dy) - half[i, 0], abs(-s * dx + c * dy) - half[i, 1])
            if ring_gap <= gap <= ring_width:
                ring += 1
                ring_on += abs(z[p] - top) <= tol
        if flat.sum() < fill_share * max(would, 1):
            continue
        if ring > 0 and ring_on / ring > ring_share:
            continue
        out[i] = np.median(zi[flat])
    return out
