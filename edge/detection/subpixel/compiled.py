"""The sub-pixel pipeline's inner loops compiled (numba): the face fit's steps, and more.

:func:`gn_steps` is :func:`~.faces.fit_faces`' Gauss-Newton loop — the same
arithmetic as :mod:`.gauss_newton` (linearise, Cauchy weights, normal
equations, prior, damped and clipped step, the move), entry by entry instead
of array by array: a step is a few hundred pixels' worth of multiply-adds,
and as a sequence of numpy calls it cost the overhead of several dozen calls.
:func:`face_fraction` and :func:`edge_candidates` are the numpy bodies of
:func:`~.coverage.face_fraction` and :func:`~.faces._level_rows` pixel by
pixel; :func:`sight_pairs` (presence's and the moments' pixels of each face),
:func:`level_score` (the load's translation search), the scan's grid passes
(:func:`neighbour_extremes`, :func:`neighbourhood`, :func:`neighbour_flags`),
its ray methods (:func:`plane_hits`, :func:`slopes`, :func:`footprints`) and
:func:`local` are their numpy originals in one pass over pixels (×
faces), without the temporaries. Sums run in another order than numpy's, so
results agree with the numpy path to rounding, not bit for bit
(``tests/detection/test_kernel.py`` checks each kernel, and 0.01 mm on whole
detections).

Every kernel releases the interpreter lock while it runs (``nogil``): the
appliance's PLC server threads answer polls meanwhile instead of waiting for
the detection.

Importing this module imports numba; :mod:`.kernel` decides whether it is
used. The functions are cached on disk (``cache=True``): numba keeps them in
``__pycache__`` beside this file, or where ``NUMBA_CACHE_DIR`` points.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from edge.detection.subpixel.gauss_newton import DAMPING, DAMPING_FLOOR

# The eight neighbours' row and column offsets, in the order of scan._OFFSETS.
_NEIGHBOUR_ROW = np.array([-1, -1, -1, 0, 0, 1, 1, 1])
_NEIGHBOUR_COL = np.array([-1, 0, 1, -1, 1, -1, 0, 1])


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

    Arguments are :class:`~.gauss_newton.EdgeRows`' and :class:`~.gauss_newton.WallRows`'
    fields, the unknowns, the poses, and the :class:`RefineParams` the steps use.
    Returns the number of rows of the last step.
    """
    m = mov.size
    n = 3 if rigid else 3 * m
    n_pairs = pair_row.size
    n_walls = w_face.size
    n_res = n_rows + n_walls
    res = np.empty(n_res)
    w = np.empty(n_res)
    d_pair = np.empty((n_pairs, 3))
    d_wall = np.empty((n_walls, 3))
    jac = np.empty((n_res, 3))
    hess = np.empty((n, n))
    grad = np.empty(n)
    pm = prior_mm**-2
    pd = math.radians(prior_deg) ** -2
    max_turn = math.radians(max_step_deg)
    for it in range(iterations):
        blur = blur0 * max(0.0, 1.0 - it / max(iterations - sharp_steps, 1))
        # Edge rows: the summed coverage of the faces rendering into each pixel.
        res[:n_rows] = 0.0
        for p in range(n_pairs):
            f = face[p]
            cy = math.cos(yaws[f])
            sy = math.sin(yaws[f])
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
        # Wall rows: each point's signed distance to its wall's plane, in pixels.
        for j in range(n_walls):
            f = w_face[j]
            c = math.cos(yaws[f])
            s = math.sin(yaws[f])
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
        for r in range(n_res):
            t = res[r] / robust_scale
            w[r] = 1.0 / (1.0 + t * t)
        hess[:, :] = 0.0
        grad[:] = 0.0
        if rigid:
            # One body turned about the origin: a face centre moves by (-y, x) per radian.
            jac[:, :] = 0.0
            for p in range(n_pairs):
                f = face[p]
                if slot[f] < 0:
                    continue
                r = pair_row[p]
                fx, fy = centers[f, 0], centers[f, 1]
                jac[r, 0] += d_pair[p, 0]
                jac[r, 1] += d_pair[p, 1]
                jac[r, 2] += d_pair[p, 2] - d_pair[p, 0] * fy + d_pair[p, 1] * fx
            for j in range(n_walls):
                f = w_face[j]
                r = n_rows + j
                fx, fy = centers[f, 0], centers[f, 1]
                jac[r, 0] += d_wall[j, 0]
                jac[r, 1] += d_wall[j, 1]
                jac[r, 2] += d_wall[j, 2] - d_wall[j, 0] * fy + d_wall[j, 1] * fx
            for r in range(n_res):
                for a in range(3):
                    ja = jac[r, a] * w[r]
                    grad[a] += ja * res[r]
                    for b in range(3):
                        hess[a, b] += ja * jac[r, b]
        else:
            # The entries of one row are neighbours (pair_row is sorted): each pair of them
            # multiplies into the block of their two faces.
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
            for j in range(n_walls):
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
            # Each face's weak pull towards its start pose.
            for i in range(m):
                f = mov[i]
                hess[3 * i, 3 * i] += pm
                hess[3 * i + 1, 3 * i + 1] += pm
                hess[3 * i + 2, 3 * i + 2] += pd
                grad[3 * i] += pm * (centers[f, 0] - start[f, 0])
                grad[3 * i + 1] += pm * (centers[f, 1] - start[f, 1])
                grad[3 * i + 2] += pd * (yaws[f] - start[f, 2])
        # Levenberg-Marquardt: a share of the diagonal, a tiny floor; each move clipped.
        top = 0.0
        for i in range(n):
            top = max(top, hess[i, i])
        for i in range(n):
            hess[i, i] += DAMPING * hess[i, i] + DAMPING_FLOOR * (top + 1.0)
        step = -np.linalg.solve(hess, grad)
        for i in range(n // 3):
            shift = math.hypot(step[3 * i], step[3 * i + 1])
            scale = min(1.0, max_step_mm / max(shift, 1e-12))
            step[3 * i] *= scale
            step[3 * i + 1] *= scale
            step[3 * i + 2] = min(max(step[3 * i + 2], -max_turn), max_turn)
        if rigid:
            c = math.cos(step[2])
            s = math.sin(step[2])
            for i in range(m):
                f = mov[i]
                x = centers[f, 0]
                y = centers[f, 1]
                centers[f, 0] = c * x - s * y + step[0]
                centers[f, 1] = s * x + c * y + step[1]
                yaws[f] += step[2]
        else:
            for i in range(m):
                f = mov[i]
                centers[f, 0] += step[3 * i]
                centers[f, 1] += step[3 * i + 1]
                yaws[f] += step[3 * i + 2]
    return n_res


@numba.njit(cache=True, inline="always")
def _ray_over_box(camera, dx, dy, dz, lo, hi, cx, cy, hx, hy, c, s):  # type: ignore[no-untyped-def]
    """Whether the ray along (dx, dy, dz) crosses the box's footprint between heights lo and hi.

    ``hx``, ``hy``: the footprint's half sides, already shrunk; ``c``, ``s``: cos, sin of its yaw.
    """
    if not (hx > 0 and hy > 0):
        return False
    gz = min(dz, -1e-9)
    t_hi = (hi - camera[2]) / gz
    t_lo = (lo - camera[2]) / gz
    ax = camera[0] + t_hi * dx - cx
    ay = camera[1] + t_hi * dy - cy
    bx = camera[0] + t_lo * dx - cx
    by = camera[1] + t_lo * dy - cy
    enter, leave = 0.0, 1.0
    for axis in range(2):
        if axis == 0:
            p0 = c * ax + s * ay
            p1 = c * bx + s * by
            h = hx
        else:
            p0 = -s * ax + c * ay
            p1 = -s * bx + c * by
            h = hy
        d = p1 - p0
        if d == 0:
            if abs(p0) <= h:
                continue  # inside this slab all along
            return False  # never inside it
        t1 = (-h - p0) / d
        t2 = (h - p0) / d
        enter = max(enter, min(t1, t2))
        leave = min(leave, max(t1, t2))
    return enter <= leave


@numba.njit(cache=True, nogil=True)
def rays_over_boxes(camera, dirs, lo, hi, center, half, cos_yaw, sin_yaw):  # type: ignore[no-untyped-def]
    """Which rays (K, 3) cross one of ``B`` boxes' footprints (``half`` (B, 2)) between the
    heights ``lo`` and ``hi`` (B,): ``segments_hit_rect`` of their plane hits, ray by ray."""
    k_n, b_n = dirs.shape[0], lo.shape[0]
    out = np.zeros(k_n, dtype=np.bool_)
    for k in range(k_n):
        for b in range(b_n):
            if _ray_over_box(
                camera, dirs[k, 0], dirs[k, 1], dirs[k, 2], lo[b], hi[b], center[b, 0],
                center[b, 1], half[b, 0], half[b, 1], cos_yaw[b], sin_yaw[b],
            ):  # fmt: skip
                out[k] = True
                break
    return out


@numba.njit(cache=True, nogil=True)
def sight_pairs(
    hit, slope, dirs, pixels, which, dh, solid, half, bases, tops, centers, cos_yaw, sin_yaw,
    camera, shrink, higher,
):  # type: ignore[no-untyped-def]  # fmt: skip
    """:func:`~.sight.sight_pairs` in one pass: face by face, pixel by pixel.

    ``hit``, ``slope`` (K, 2): the ``pixels`` (K,), whose rays are ``dirs[pixels]``;
    ``which`` (F,) the faces and
    ``dh`` (F,) their heights above the pixels' plane; ``solid`` (n,) the parcels that may
    hide a face; ``half``, ``bases``, ``tops``, ``centers``, cos, sin: every parcel's box.
    Returns (slot, index, u, v) of the pairs.
    """
    k_n, f_n, n = hit.shape[0], which.size, tops.size
    cap = k_n * f_n
    slot = np.empty(cap, dtype=np.intp)
    index = np.empty(cap, dtype=np.intp)
    out_u = np.empty(cap)
    out_v = np.empty(cap)
    blockers = np.empty(n, dtype=np.intp)
    m = 0
    for f in range(f_n):
        i = which[f]
        top = tops[i]
        n_b = 0
        for b in range(n):
            if solid[b] and tops[b] > top + higher:
                blockers[n_b] = b
                n_b += 1
        c, s = cos_yaw[i], sin_yaw[i]
        for k in range(k_n):
            dx = hit[k, 0] + slope[k, 0] * dh[f] - centers[i, 0]
            dy = hit[k, 1] + slope[k, 1] * dh[f] - centers[i, 1]
            u = c * dx + s * dy
            v = -s * dx + c * dy
            if not (abs(u) <= half[i, 0] and abs(v) <= half[i, 1]):
                continue
            hidden = False
            for j in range(n_b):
                b = blockers[j]
                p = pixels[k]
                if _ray_over_box(
                    camera, dirs[p, 0], dirs[p, 1], dirs[p, 2], max(bases[b], top), tops[b],
                    centers[b, 0], centers[b, 1], half[b, 0] - shrink, half[b, 1] - shrink,
                    cos_yaw[b], sin_yaw[b],
                ):  # fmt: skip
                    hidden = True
                    break
            if hidden:
                continue
            slot[m] = f
            index[m] = k
            out_u[m] = u
            out_v[m] = v
            m += 1
    return slot[:m], index[:m], out_u[:m], out_v[:m]


@numba.njit(cache=True, nogil=True)
def edge_candidates(
    hit, slope, dh, center, cos_yaw, sin_yaw, lo, hi, half, moving, shadows, reach, pitch,
    margin, min_shadow,
):  # type: ignore[no-untyped-def]  # fmt: skip
    """:func:`~.faces._level_rows`' choice of rows and pairs among a level's pixels.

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


@numba.njit(cache=True, nogil=True)
def face_fraction(
    pixels, level, lo_band, hi_band, has_band, height, high, low, sigma, usable_px, range_mm,
    amp_high, amp_low, nb_height, nb_amp, nb_step, dir_z, ray_length, camera_z, surfaces,
    noise_sigmas, face_tol, above_tol, modulation_k, min_contrast,
):  # type: ignore[no-untyped-def]  # fmt: skip
    """:func:`~.coverage.face_fraction` pixel by pixel (``modulation_k``: phase per mm, or 0).

    ``lo_band``, ``hi_band``: the level's band when ``has_band``, else each pixel's own
    level; ``surfaces``: sorted heights (may be empty). Returns (fraction, usable).
    """
    k_n = pixels.size
    n_surf = surfaces.size
    fraction = np.zeros(k_n)
    usable = np.zeros(k_n, dtype=np.bool_)
    for k in range(k_n):
        p = pixels[k]
        z = height[p]
        hg = high[p]
        noise = noise_sigmas * sigma[p]
        tol = max(face_tol, noise)
        lev = level[k]
        lo = lo_band if has_band else lev
        hi = hi_band if has_band else lev
        top = hi + max(above_tol, noise)
        ok = usable_px[p] and not (z > top) and not (hg > top)
        on_face = z >= lo - tol
        high_on_face = hg >= lo - tol and hg <= hi + tol
        if has_band and high_on_face:
            hv = 0.0 if math.isnan(hg) else (1.7976931348623157e308 if hg > 1e308 else hg)
            lev = min(max(hv, lo), hi)
        # The surface it mixes with: the highest neighbour below the face (see _background).
        below = lo - tol
        best = -np.inf
        best_j = -1
        for j in range(8):
            nb = nb_height[j + 1, p]
            fits = nb < below and (nb < z - tol or (nb <= z + tol and not nb_step[j, p]))
            if fits and (best_j < 0 or nb > best):
                best, best_j = nb, j
        found = best_j >= 0
        if found:
            background = nb_height[best_j + 1, p]
            a_far = nb_amp[best_j + 1, p]
        else:
            lw = low[p]
            background = z if math.isnan(lw) else (lw if math.isnan(z) else min(lw, z))
            a_far = amp_low[p]
        if n_surf > 0:
            x = z - tol
            idx = n_surf
            if not math.isnan(x):
                idx = 0
                while idx < n_surf and surfaces[idx] < x:
                    idx += 1
            under = idx - 1
            below_s = surfaces[max(under, 0)] if under >= 0 else np.nan
            lone = not found and abs(background - z) <= tol
            if lone and not math.isnan(below_s):
                background = below_s
        if math.isnan(background):
            background = lev
        gz = min(dir_z[p], -1e-9)
        r_face = (lev - camera_z) / gz * ray_length[p]
        r_back = (min(background, lev) - camera_z) / gz * ray_length[p]
        r = range_mm[p]
        a_near = amp_high[p] if high_on_face else a_far
        contrast = r_back - r_face
        if modulation_k > 0:
            psi = min(max((r - r_face) * modulation_k, 0.0), contrast * modulation_k)
            near_part = a_near * math.sin(psi)
            far_part = a_far * math.sin(contrast * modulation_k - psi)
        else:
            near_part = a_near * max(r - r_face, 0.0)
            far_part = a_far * max(r_back - r, 0.0)
        total = near_part + far_part
        if total == 0.0:
            mixed = np.nan if far_part == 0.0 else math.copysign(np.inf, far_part)
        else:
            mixed = far_part / total
        if math.isnan(mixed):
            mixed = 0.0
        mixed = min(max(mixed, 0.0), 1.0)
        if on_face:
            value = 1.0
        elif contrast < min_contrast:
            value = 0.0
        else:
            value = mixed
        usable[k] = ok
        fraction[k] = value if ok else 0.0
    return fraction, usable


@numba.njit(cache=True, nogil=True)
def local(points, center, cos_yaw, sin_yaw):  # type: ignore[no-untyped-def]
    """:func:`edge.detection.shared.geometry.local` in one pass (cos, sin given)."""
    k_n, f_n = points.shape[0], center.shape[0]
    u = np.empty((k_n, f_n))
    v = np.empty((k_n, f_n))
    for k in range(k_n):
        for f in range(f_n):
            dx = points[k, 0] - center[f, 0]
            dy = points[k, 1] - center[f, 1]
            c, s = cos_yaw[f], sin_yaw[f]
            u[k, f] = c * dx + s * dy
            v[k, f] = -s * dx + c * dy
    return u, v


@numba.njit(cache=True, nogil=True)
def level_score(centers, half, yaws, lo, n0, n1, hit, area, margin, cell):  # type: ignore[no-untyped-def]
    """One level's term of :func:`~.load.load_translation`: faces drawn, pixels binned, correlated.

    The faces are drawn as :func:`~.load._raster` draws them and the pixels binned as
    :func:`~.load._observed` bins them; the correlation (``fftconvolve`` of the observed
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
def neighbour_extremes(img):  # type: ignore[no-untyped-def]
    """:func:`~.scan._neighbour_extremes`: the least and greatest of each pixel's eight
    neighbours (nan ones and those beyond the border left out; nan if none), flat."""
    rows, cols = img.shape
    near = np.full(rows * cols, np.nan)
    far = np.full(rows * cols, np.nan)
    for r in range(rows):
        for c in range(cols):
            lo, hi = np.nan, np.nan
            for j in range(8):
                rr, cc = r + _NEIGHBOUR_ROW[j], c + _NEIGHBOUR_COL[j]
                if not (0 <= rr < rows and 0 <= cc < cols):
                    continue
                x = img[rr, cc]
                if math.isnan(x):
                    continue
                lo = x if math.isnan(lo) else min(lo, x)
                hi = x if math.isnan(hi) else max(hi, x)
            near[r * cols + c] = lo
            far[r * cols + c] = hi
    return near, far


@numba.njit(cache=True, nogil=True)
def neighbourhood(height, amplitude):  # type: ignore[no-untyped-def]
    """:func:`~.scan._neighbourhood` and :func:`~.scan._height_extremes` in one pass.

    Returns (nb_height, nb_amp) (9, P), the pixel itself first, then its neighbours in
    :data:`~.scan._OFFSETS`' order (nan height, amplitude 1 beyond the border), and the
    lowest and highest height of each neighbourhood with their amplitudes (the first
    such entry; entry 0 where all heights are nan).
    """
    rows, cols = height.shape
    n = rows * cols
    nb_h = np.empty((9, n))
    nb_a = np.empty((9, n))
    low = np.empty(n)
    high = np.empty(n)
    amp_low = np.empty(n)
    amp_high = np.empty(n)
    for r in range(rows):
        for c in range(cols):
            p = r * cols + c
            nb_h[0, p] = height[r, c]
            nb_a[0, p] = amplitude[r, c]
            for j in range(8):
                rr, cc = r + _NEIGHBOUR_ROW[j], c + _NEIGHBOUR_COL[j]
                inside = 0 <= rr < rows and 0 <= cc < cols
                nb_h[j + 1, p] = height[rr, cc] if inside else np.nan
                nb_a[j + 1, p] = amplitude[rr, cc] if inside else 1.0
            lo_j, hi_j = 0, 0
            lo_v, hi_v = np.inf, -np.inf
            for j in range(9):
                x = nb_h[j, p]
                if math.isnan(x):
                    continue
                if x < lo_v:
                    lo_v, lo_j = x, j
                if x > hi_v:
                    hi_v, hi_j = x, j
            low[p], amp_low[p] = nb_h[lo_j, p], nb_a[lo_j, p]
            high[p], amp_high[p] = nb_h[hi_j, p], nb_a[hi_j, p]
    return nb_h, nb_a, low, high, amp_low, amp_high


@numba.njit(cache=True, nogil=True)
def neighbour_flags(flags):  # type: ignore[no-untyped-def]
    """:func:`~.scan._shifted` of a boolean image: (8, P) each pixel's neighbours' flags."""
    rows, cols = flags.shape
    out = np.zeros((8, rows * cols), dtype=np.bool_)
    for r in range(rows):
        for c in range(cols):
            for j in range(8):
                rr, cc = r + _NEIGHBOUR_ROW[j], c + _NEIGHBOUR_COL[j]
                if 0 <= rr < rows and 0 <= cc < cols:
                    out[j, r * cols + c] = flags[rr, cc]
    return out


@numba.njit(cache=True, nogil=True)
def plane_hits(camera, direction, ray_length, pixels, h):  # type: ignore[no-untyped-def]
    """:meth:`~.scan.Scan.plane_hits`: where the rays of ``pixels`` meet ``z = h`` (xy, range)."""
    k_n = pixels.size
    xy = np.empty((k_n, 2))
    rng = np.empty(k_n)
    for k in range(k_n):
        p = pixels[k]
        t = (h[k] - camera[2]) / min(direction[p, 2], -1e-9)
        xy[k, 0] = camera[0] + t * direction[p, 0]
        xy[k, 1] = camera[1] + t * direction[p, 1]
        rng[k] = t * ray_length[p]
    return xy, rng


@numba.njit(cache=True, nogil=True)
def slopes(direction, pixels):  # type: ignore[no-untyped-def]
    """:meth:`~.scan.Scan.slopes`: how far the hits of ``pixels`` move per mm of height."""
    out = np.empty((pixels.size, 2))
    for k in range(pixels.size):
        p = pixels[k]
        gz = min(direction[p, 2], -1e-9)
        out[k, 0] = direction[p, 0] / gz
        out[k, 1] = direction[p, 1] / gz
    return out


@numba.njit(cache=True, nogil=True)
def footprints(camera_z, rotation, pitch, direction, pixels, h):  # type: ignore[no-untyped-def]
    """:meth:`~.scan.Scan.footprints`: the footprint's sides (K, 2) each, at ``z = h``."""
    k_n = pixels.size
    e_col = np.empty((k_n, 2))
    e_row = np.empty((k_n, 2))
    for k in range(k_n):
        p = pixels[k]
        gz = min(direction[p, 2], -1e-9)
        t = (h[k] - camera_z) / gz
        for axis in range(2):
            out = e_col if axis == 0 else e_row
            c0 = rotation[0, axis] * pitch[axis]
            c1 = rotation[1, axis] * pitch[axis]
            c2 = rotation[2, axis] * pitch[axis]
            out[k, 0] = t * (c0 - (c2 / gz) * direction[p, 0])
            out[k, 1] = t * (c1 - (c2 / gz) * direction[p, 1])
    return e_col, e_row


@numba.njit(cache=True, nogil=True)
def plane_scores(points, normals, offsets, threshold, behind):  # type: ignore[no-untyped-def]
    """:func:`~edge.detection.shared.frame.plane_scores` plane by plane."""
    k_n, m_n = points.shape[0], normals.shape[0]
    inliers = np.zeros(m_n, dtype=np.intp)
    beyond = np.zeros(m_n)
    for m in range(m_n):
        nx, ny, nz, off = normals[m, 0], normals[m, 1], normals[m, 2], offsets[m]
        count, back = 0, 0
        for k in range(k_n):
            d = points[k, 0] * nx + points[k, 1] * ny + points[k, 2] * nz + off
            if abs(d) <= threshold:
                count += 1
            if d < -behind:
                back += 1
        inliers[m] = count
        beyond[m] = back / k_n
    return inliers, beyond


@numba.njit(cache=True, nogil=True)
def refine_plane(points, normal, offset, threshold):  # type: ignore[no-untyped-def]
    """:func:`~edge.detection.shared.frame.refine_plane`: (normal, offset, count); count < 3
    when too few points lie near the plane (then normal and offset are the given ones)."""
    k_n = points.shape[0]
    near = np.empty(k_n, dtype=np.intp)
    count = 0
    for k in range(k_n):
        d = points[k, 0] * normal[0] + points[k, 1] * normal[1] + points[k, 2] * normal[2]
        if abs(d + offset) <= threshold:
            near[count] = k
            count += 1
    if count < 3:
        return normal.copy(), offset, count
    centroid = np.zeros(3)
    for j in range(count):
        for a in range(3):
            centroid[a] += points[near[j], a]
    centroid /= count
    centred = np.empty((count, 3))
    for j in range(count):
        for a in range(3):
            centred[j, a] = points[near[j], a] - centroid[a]
    _, _, vt = np.linalg.svd(centred, full_matrices=False)
    out = vt[2].copy()
    if out[0] * -centroid[0] + out[1] * -centroid[1] + out[2] * -centroid[2] <= 0:
        out = -out
    return out, -(out[0] * centroid[0] + out[1] * centroid[1] + out[2] * centroid[2]), count


@numba.njit(cache=True, nogil=True)
def wall_points(
    xy, z, which, heights, foot, pitches, cos_yaw, sin_yaw, centers, half, shadows, surfaces,
    tol, reach, min_shadow,
):  # type: ignore[no-untyped-def]  # fmt: skip
    """:func:`~.walls.wall_points`' rows over the usable points ``xy``, ``z`` (K, ...).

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


@numba.njit(cache=True, nogil=True)
def wall_shadows(camera, centers, cos_yaw, sin_yaw, half, heights, wall, others, probe, abut):  # type: ignore[no-untyped-def]
    """:func:`~.walls.wall_shadows` face by face, edge by edge: (shadow, visible) (n, 4).

    ``heights`` (n,): each face's height (0 where it has no level); ``wall`` (n,) its side
    walls' height; ``others``: the present faces that may abut or hold up a wall.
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
                        if not (abs(u) <= half[j, 0] and abs(v) <= half[j, 1]):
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
def face_moments(
    hit, area, owner, owned, todo, slots, seen_at, seen_area, half, centers, yaws, pitch,
    max_turn, consts,
):  # type: ignore[no-untyped-def]  # fmt: skip
    """:func:`~.faces._face_moments` (and ``_holds_more``) for the faces ``todo``, in place.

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


@numba.njit(cache=True, inline="always")
def _dome_sums(group, n, dome, z, weight, keep):  # type: ignore[no-untyped-def]
    """Per face: the five weighted sums of :func:`~.rim._dome_fit` over the kept points."""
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
    """(h, b) of :func:`~.rim._dome_fit` from the sums (nan, 0 for a face without points)."""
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
    """:func:`~.rim.rim_heights`: the dome fit, then again without the points beyond the trim."""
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
def ground_rays(cam, valid, usable, cols, rotation, camera):  # type: ignore[no-untyped-def]
    """:func:`~.scan._ground_scan`'s rays and points: the pinhole fit (two ``line_fit``\\ s)
    for pixels without a point, every ray and point turned into the ground frame.

    Returns (pitch (2,), direction (P, 3), ray_length (P,), xy (P, 2), height (P,)); xy and
    height nan where the pixel is not ``usable``.
    """
    n = cam.shape[0]
    m, s_col, s_x, s_row, s_y = 0, 0.0, 0.0, 0.0, 0.0
    for p in range(n):
        if valid[p]:
            m += 1
            s_col += p % cols
            s_row += p // cols
            s_x += cam[p, 0] / cam[p, 2]
            s_y += cam[p, 1] / cam[p, 2]
    col_m, x_m, row_m, y_m = s_col / m, s_x / m, s_row / m, s_y / m
    sxy, sxx, syy, srr = 0.0, 0.0, 0.0, 0.0
    for p in range(n):
        if valid[p]:
            dc, dr = p % cols - col_m, p // cols - row_m
            sxy += dc * (cam[p, 0] / cam[p, 2] - x_m)
            sxx += dc * dc
            syy += dr * (cam[p, 1] / cam[p, 2] - y_m)
            srr += dr * dr
    a = sxy / max(sxx, 1e-12)
    c = syy / max(srr, 1e-12)
    b, d = x_m - a * col_m, y_m - c * row_m
    direction = np.empty((n, 3))
    ray_length = np.empty(n)
    xy = np.full((n, 2), np.nan)
    height = np.full(n, np.nan)
    ray = np.empty(3)
    for p in range(n):
        if valid[p]:
            ray[0], ray[1], ray[2] = cam[p, 0] / cam[p, 2], cam[p, 1] / cam[p, 2], 1.0
        else:
            ray[0], ray[1], ray[2] = a * (p % cols) + b, c * (p // cols) + d, 1.0
        length = 0.0
        for i in range(3):
            g = rotation[i, 0] * ray[0] + rotation[i, 1] * ray[1] + rotation[i, 2] * ray[2]
            direction[p, i] = g
            length += g * g
        ray_length[p] = math.sqrt(length)
        if usable[p]:
            for i in range(3):
                g = (
                    rotation[i, 0] * cam[p, 0] + rotation[i, 1] * cam[p, 1]
                    + rotation[i, 2] * cam[p, 2] + camera[i]
                )  # fmt: skip
                if i < 2:
                    xy[p, i] = g
                else:
                    height[p] = g
    return np.array([a, c]), direction, ray_length, xy, height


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


@numba.njit(cache=True, nogil=True)
def plane_hypotheses(far, idx, cos_tilt):  # type: ignore[no-untyped-def]
    """:func:`~edge.detection.shared.frame.planes_through` for the drawn triples ``idx`` (M, 3):
    planes through them, towards the camera (the origin), not tilted beyond ``cos_tilt``."""
    m_n = idx.shape[0]
    normals = np.empty((m_n, 3))
    offsets = np.empty(m_n)
    m = 0
    for h in range(m_n):
        a, b, c = far[idx[h, 0]], far[idx[h, 1]], far[idx[h, 2]]
        u0, u1, u2 = b[0] - a[0], b[1] - a[1], b[2] - a[2]
        v0, v1, v2 = c[0] - a[0], c[1] - a[1], c[2] - a[2]
        n0, n1, n2 = u1 * v2 - u2 * v1, u2 * v0 - u0 * v2, u0 * v1 - u1 * v0
        norm = math.sqrt(n0 * n0 + n1 * n1 + n2 * n2)
        if not norm > 1e-9:
            continue
        n0, n1, n2 = n0 / norm, n1 / norm, n2 / norm
        if n0 * -a[0] + n1 * -a[1] + n2 * -a[2] < 0:
            n0, n1, n2 = -n0, -n1, -n2
        if not abs(n2) >= cos_tilt:
            continue
        normals[m, 0], normals[m, 1], normals[m, 2] = n0, n1, n2
        offsets[m] = -(n0 * a[0] + n1 * a[1] + n2 * a[2])
        m += 1
    return normals[:m].copy(), offsets[:m].copy()
