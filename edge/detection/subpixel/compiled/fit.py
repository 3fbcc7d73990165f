"""The face fit: its Gauss-Newton steps and the choice of its edge rows."""

from __future__ import annotations

import math

import numba
import numpy as np

from edge.detection.subpixel.gauss_newton import DAMPING, DAMPING_FLOOR


@numba.njit(cache=True, inline="always")
def _trapezoid(x: float, a: float, b: float) -> tuple[float, float]:
    """CDF and density of the sum of two centred uniforms (see coverage._trapezoid)."""
    p = (a + b) / 2
    q = (a - b) / 2
    xc = min(max(x, -p), p)
    r1 = xc + p
    r2 = max(xc + q, 0.0)
    r3 = max(xc - q, 0.0)
    cdf = 1.0 if x >= p else (r1 * r1 - r2 * r2 - r3 * r3) / (2 * a * b)
    density = 0.0 if abs(x) >= p else (r1 - r2 - r3) / (a * b)
    return cdf, density


@numba.njit(cache=True, inline="always")
def _axis(s: float, h: float, w1: float, w2: float) -> tuple[float, float]:
    """Covered share along one face axis and its derivative by ``s`` (see rect_coverage)."""
    a = max(max(w1, w2), 1e-3)
    b = max(min(w1, w2), 1e-3 * a)
    f1, d1 = _trapezoid(h - s, a, b)
    f2, d2 = _trapezoid(h + s, a, b)
    return f1 + f2 - 1.0, d2 - d1


@numba.njit(cache=True, nogil=True)
def gn_steps(
    n_rows, pair_row, face, hx, hy, ecx, ecy, erx, ery, half, fraction,
    w_face, w_edge, w_xy, w_pitch, w_half,
    mov, slot, rigid, centers, yaws, start, iterations, blur0, sharp_steps,
    robust_scale, prior_mm, prior_deg, max_step_mm, max_step_deg,
):  # type: ignore[no-untyped-def]  # fmt: skip
    """``iterations`` damped Gauss-Newton steps; moves ``centers``, ``yaws`` in place.

    Arguments are :class:`~..gauss_newton.EdgeRows`' and :class:`~..gauss_newton.WallRows`'
    fields, the unknowns, the poses, and the :class:`RefineParams` the steps use.
    Returns the number of rows of the last step.
    """
    m = mov.size
    n = 3 if rigid else 3 * m
    n_walls = w_face.size
    n_res = n_rows + n_walls
    res = np.empty(n_res)
    w = np.empty(n_res)
    d_pair = np.empty((pair_row.size, 3))
    d_wall = np.empty((n_walls, 3))
    jac = np.empty((n_res, 3))
    hess = np.empty((n, n))
    grad = np.empty(n)
    cos_f = np.empty(yaws.size)
    sin_f = np.empty(yaws.size)
    for it in range(iterations):
        blur = blur0 * max(0.0, 1.0 - it / max(iterations - sharp_steps, 1))
        for f in range(yaws.size):  # once per face, not per pixel
            cos_f[f] = math.cos(yaws[f])
            sin_f[f] = math.sin(yaws[f])
        _edge_residuals(
            res, d_pair, n_rows, pair_row, face, hx, hy, ecx, ecy, erx, ery, half, fraction,
            centers, cos_f, sin_f, blur,
        )  # fmt: skip
        _wall_residuals(res, d_wall, n_rows, w_face, w_edge, w_xy, w_pitch, w_half, centers,
                        cos_f, sin_f)  # fmt: skip
        for r in range(n_res):
            t = res[r] / robust_scale
            w[r] = 1.0 / (1.0 + t * t)
        hess[:, :] = 0.0
        grad[:] = 0.0
        if rigid:
            _rigid_normal_equations(
                hess, grad, jac, res, w, d_pair, d_wall, n_rows, pair_row, face, w_face, slot,
                centers,
            )  # fmt: skip
        else:
            _face_normal_equations(hess, grad, res, w, d_pair, d_wall, n_rows, pair_row, face,
                                   w_face, slot)  # fmt: skip
            _prior(hess, grad, mov, centers, yaws, start, prior_mm, prior_deg)
        step = _damped_step(hess, grad, max_step_mm, math.radians(max_step_deg))
        _move(step, rigid, mov, centers, yaws)
    return n_res


@numba.njit(cache=True, inline="always")
def _edge_residuals(
    res, d_pair, n_rows, pair_row, face, hx, hy, ecx, ecy, erx, ery, half, fraction, centers,
    cos_f, sin_f, blur,
):  # type: ignore[no-untyped-def]  # fmt: skip
    """Edge rows: the summed coverage of the faces rendering into each pixel, less its
    measured share; each pair's derivatives by its face's x, y and yaw."""
    res[:n_rows] = 0.0
    for p in range(pair_row.size):
        f = face[p]
        cy = cos_f[f]
        sy = sin_f[f]
        dx = hx[p] - centers[f, 0]
        dy = hy[p] - centers[f, 1]
        uu = cy * dx + sy * dy
        vv = cy * dy - sy * dx
        wu0 = abs(ecx[p] * cy + ecy[p] * sy) + blur
        wu1 = abs(erx[p] * cy + ery[p] * sy)
        wv0 = abs(ecy[p] * cy - ecx[p] * sy) + blur
        wv1 = abs(ery[p] * cy - erx[p] * sy)
        cu, du = _axis(uu, half[p, 0], wu0, wu1)
        cv, dv = _axis(vv, half[p, 1], wv0, wv1)
        dcu = du * cv
        dcv = cu * dv
        res[pair_row[p]] += cu * cv
        d_pair[p, 0] = sy * dcv - cy * dcu
        d_pair[p, 1] = -sy * dcu - cy * dcv
        d_pair[p, 2] = vv * dcu - uu * dcv
    for r in range(n_rows):
        res[r] -= fraction[r]


@numba.njit(cache=True, inline="always")
def _wall_residuals(
    res, d_wall, n_rows, w_face, w_edge, w_xy, w_pitch, w_half, centers, cos_f, sin_f
):  # type: ignore[no-untyped-def]
    """Wall rows: each point's signed distance to its wall's plane, in pixels."""
    for j in range(w_face.size):
        f = w_face[j]
        c = cos_f[f]
        s = sin_f[f]
        wx = w_xy[j, 0] - centers[f, 0]
        wy = w_xy[j, 1] - centers[f, 1]
        pu = c * wx + s * wy
        pv = c * wy - s * wx
        sign = 1.0 if w_edge[j] % 2 == 0 else -1.0
        k = sign / w_pitch[j]
        if w_edge[j] < 2:
            res[n_rows + j] = (sign * pu - w_half[j]) / w_pitch[j]
            d_wall[j, 0] = -c * k
            d_wall[j, 1] = -s * k
            d_wall[j, 2] = pv * k
        else:
            res[n_rows + j] = (sign * pv - w_half[j]) / w_pitch[j]
            d_wall[j, 0] = s * k
            d_wall[j, 1] = -c * k
            d_wall[j, 2] = -pu * k


@numba.njit(cache=True, inline="always")
def _rigid_normal_equations(
    hess, grad, jac, res, w, d_pair, d_wall, n_rows, pair_row, face, w_face, slot, centers
):  # type: ignore[no-untyped-def]
    """One body turned about the origin: a face centre moves by (-y, x) per radian."""
    jac[:, :] = 0.0
    for p in range(pair_row.size):
        f = face[p]
        if slot[f] < 0:
            continue
        r = pair_row[p]
        fx, fy = centers[f, 0], centers[f, 1]
        jac[r, 0] += d_pair[p, 0]
        jac[r, 1] += d_pair[p, 1]
        jac[r, 2] += d_pair[p, 2] - d_pair[p, 0] * fy + d_pair[p, 1] * fx
    for j in range(w_face.size):
        f = w_face[j]
        r = n_rows + j
        fx, fy = centers[f, 0], centers[f, 1]
        jac[r, 0] += d_wall[j, 0]
        jac[r, 1] += d_wall[j, 1]
        jac[r, 2] += d_wall[j, 2] - d_wall[j, 0] * fy + d_wall[j, 1] * fx
    for r in range(res.size):
        for a in range(3):
            ja = jac[r, a] * w[r]
            grad[a] += ja * res[r]
            for b in range(3):
                hess[a, b] += ja * jac[r, b]


@numba.njit(cache=True, inline="always")
def _face_normal_equations(
    hess, grad, res, w, d_pair, d_wall, n_rows, pair_row, face, w_face, slot
):  # type: ignore[no-untyped-def]
    """Each face alone. The entries of one row are neighbours (pair_row is sorted): each pair
    of them multiplies into the block of their two faces."""
    n_pairs = pair_row.size
    p0 = 0
    while p0 < n_pairs:
        r = pair_row[p0]
        p1 = p0
        while p1 < n_pairs and pair_row[p1] == r:
            p1 += 1
        wr = w[r]
        for a in range(p0, p1):
            sa = slot[face[a]]
            if sa < 0:
                continue
            for k in range(3):
                grad[3 * sa + k] += wr * res[r] * d_pair[a, k]
            for b in range(p0, p1):
                sb = slot[face[b]]
                if sb < 0:
                    continue
                for k in range(3):
                    wk = wr * d_pair[a, k]
                    for ll in range(3):
                        hess[3 * sa + k, 3 * sb + ll] += wk * d_pair[b, ll]
        p0 = p1
    for j in range(w_face.size):
        sa = slot[w_face[j]]
        if sa < 0:
            continue
        r = n_rows + j
        wr = w[r]
        for k in range(3):
            grad[3 * sa + k] += wr * res[r] * d_wall[j, k]
            wk = wr * d_wall[j, k]
            for ll in range(3):
                hess[3 * sa + k, 3 * sa + ll] += wk * d_wall[j, ll]


@numba.njit(cache=True, inline="always")
def _prior(hess, grad, mov, centers, yaws, start, prior_mm, prior_deg):  # type: ignore[no-untyped-def]
    """Each face's weak pull towards its start pose."""
    pm = prior_mm**-2
    pd = math.radians(prior_deg) ** -2
    for i in range(mov.size):
        f = mov[i]
        hess[3 * i, 3 * i] += pm
        hess[3 * i + 1, 3 * i + 1] += pm
        hess[3 * i + 2, 3 * i + 2] += pd
        grad[3 * i] += pm * (centers[f, 0] - start[f, 0])
        grad[3 * i + 1] += pm * (centers[f, 1] - start[f, 1])
        grad[3 * i + 2] += pd * (yaws[f] - start[f, 2])


@numba.njit(cache=True, inline="always")
def _damped_step(hess, grad, max_step_mm, max_turn):  # type: ignore[no-untyped-def]
    """Levenberg-Marquardt: a share of the diagonal, a tiny floor; each move clipped."""
    n = grad.size
    top = 0.0
    for i in range(n):
        top = max(top, hess[i, i])
    for i in range(n):
        hess[i, i] += DAMPING * hess[i, i] + DAMPING_FLOOR * (top + 1.0)
    step = -_solve(hess, grad)
    for i in range(n // 3):
        shift = math.hypot(step[3 * i], step[3 * i + 1])
        scale = min(1.0, max_step_mm / max(shift, 1e-12))
        step[3 * i] *= scale
        step[3 * i + 1] *= scale
        step[3 * i + 2] = min(max(step[3 * i + 2], -max_turn), max_turn)
    return step


@numba.njit(cache=True, inline="always")
def _solve(a, b):  # type: ignore[no-untyped-def]
    """``np.linalg.solve(a, b)`` of a small system, ``a`` overwritten: LU with partial pivoting
    as LAPACK's gesv does it. numba's LAPACK binding alone took 4.5 s to compile."""
    n = b.size
    x = b.copy()
    for k in range(n):
        p = k
        for i in range(k + 1, n):
            if abs(a[i, k]) > abs(a[p, k]):
                p = i
        if p != k:
            for j in range(n):
                a[k, j], a[p, j] = a[p, j], a[k, j]
            x[k], x[p] = x[p], x[k]
        for i in range(k + 1, n):
            m = a[i, k] / a[k, k]
            for j in range(k + 1, n):
                a[i, j] -= m * a[k, j]
            x[i] -= m * x[k]
    for i in range(n - 1, -1, -1):
        t = x[i]
        for j in range(i + 1, n):
            t -= a[i, j] * x[j]
        x[i] = t / a[i, i]
    return x


@numba.njit(cache=True, inline="always")
def _move(step, rigid, mov, centers, yaws):  # type: ignore[no-untyped-def]
    """The step applied: to the body about the origin, or to each face."""
    if rigid:
        c = math.cos(step[2])
        s = math.sin(step[2])
        for i in range(mov.size):
            f = mov[i]
            x = centers[f, 0]
            y = centers[f, 1]
            centers[f, 0] = c * x - s * y + step[0]
            centers[f, 1] = s * x + c * y + step[1]
            yaws[f] += step[2]
    else:
        for i in range(mov.size):
            f = mov[i]
            centers[f, 0] += step[3 * i]
            centers[f, 1] += step[3 * i + 1]
            yaws[f] += step[3 * i + 2]


@numba.njit(cache=True, nogil=True)
def edge_candidates(
    hit, slope, dh, center, cos_yaw, sin_yaw, lo, hi, half, moving, shadows, reach, pitch,
    margin, min_shadow,
):  # type: ignore[no-untyped-def]  # fmt: skip
    """:func:`~..faces._level_rows`' choice of rows and pairs among a level's pixels.

    The pixels ``hit``, ``slope`` (K, 2) within the box ``lo``–``hi`` are taken in each
    face's frame at its height (as ``geometry.local_at``). A pixel is a row when it lies within
    ``reach`` of a moving face's outline, unless it lies in a seen wall's band (``shadows``
    (F, 4) wider than ``min_shadow``, ``margin``) and not deep (half a ``pitch``) inside
    some face. Returns the rows (indices into K) and, row-major, the (row number, face)
    pairs within ``reach`` outside a face.
    """
    k_n, f_n = hit.shape[0], center.shape[0]
    rows = np.empty(k_n, dtype=np.intp)
    pair_row = np.empty(k_n * f_n, dtype=np.intp)
    pair_face = np.empty(k_n * f_n, dtype=np.intp)
    u = np.empty(f_n)
    v = np.empty(f_n)
    n_rows = 0
    n_pairs = 0
    deep_mm = -pitch / 2
    for k in range(k_n):
        px, py = hit[k, 0], hit[k, 1]
        if not (px >= lo[0] and px <= hi[0] and py >= lo[1] and py <= hi[1]):
            continue
        near = False
        deep = False
        banned = False
        for f in range(f_n):
            dx = px + slope[k, 0] * dh[f] - center[f, 0]
            dy = py + slope[k, 1] * dh[f] - center[f, 1]
            u[f] = cos_yaw[f] * dx + sin_yaw[f] * dy
            v[f] = -sin_yaw[f] * dx + cos_yaw[f] * dy
            au = abs(u[f]) - half[f, 0]
            av = abs(v[f]) - half[f, 1]
            d = max(au, av)
            if moving[f] and abs(d) <= reach:
                near = True
            if d <= deep_mm:
                deep = True
            for e in range(4):
                sh = shadows[f, e]
                if not sh > min_shadow:
                    continue
                if e == 0:
                    out, side = u[f] - half[f, 0], av
                elif e == 1:
                    out, side = -u[f] - half[f, 0], av
                elif e == 2:
                    out, side = v[f] - half[f, 1], au
                else:
                    out, side = -v[f] - half[f, 1], au
                if out >= -margin and out <= sh + margin and side <= margin:
                    banned = True
        if not near or (banned and not deep):
            continue
        for f in range(f_n):
            if max(abs(u[f]) - half[f, 0], abs(v[f]) - half[f, 1]) <= reach:
                pair_row[n_pairs] = n_rows
                pair_face[n_pairs] = f
                n_pairs += 1
        rows[n_rows] = k
        n_rows += 1
    return rows[:n_rows].copy(), pair_row[:n_pairs].copy(), pair_face[:n_pairs].copy()
