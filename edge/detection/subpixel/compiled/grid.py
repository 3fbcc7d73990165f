"""The scan's passes over the pixel grid, and the floor plane."""

from __future__ import annotations

import math

import numba
import numpy as np

# The eight neighbours' row and column offsets, in the order of scan._OFFSETS.
_NEIGHBOUR_ROW = np.array([-1, -1, -1, 0, 0, 1, 1, 1])
_NEIGHBOUR_COL = np.array([-1, 0, 1, -1, 1, -1, 0, 1])


@numba.njit(cache=True, nogil=True)
def neighbour_extremes(img):  # type: ignore[no-untyped-def]
    """:func:`~..scan._neighbour_extremes`: the least and greatest of each pixel's eight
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
    """:func:`~..scan._neighbourhood` and :func:`~..scan._height_extremes` in one pass.

    Returns (nb_height, nb_amp) (9, P), the pixel itself first, then its neighbours in
    :data:`~..scan._OFFSETS`' order (nan height, amplitude 1 beyond the border), and the
    lowest and highest height of each neighbourhood with their amplitudes (the first
    such entry; entry 0 where all heights are nan).
    """
    rows, cols = height.shape
    n = rows * cols
    nb_h = _shifted_rows(height, np.nan)
    nb_a = _shifted_rows(amplitude, 1.0)
    low = np.empty(n)
    high = np.empty(n)
    amp_low = np.empty(n)
    amp_high = np.empty(n)
    for p in range(n):
        lo_j, hi_j = 0, 0
        lo_v, hi_v = np.inf, -np.inf
        for j in range(9):
            x = nb_h[j, p]
            if x < lo_v:  # (nan compares False)
                lo_v, lo_j = x, j
            if x > hi_v:
                hi_v, hi_j = x, j
        low[p], amp_low[p] = nb_h[lo_j, p], nb_a[lo_j, p]
        high[p], amp_high[p] = nb_h[hi_j, p], nb_a[hi_j, p]
    return nb_h, nb_a, low, high, amp_low, amp_high


@numba.njit(cache=True, inline="always")
def _shifted_rows(img, fill):  # type: ignore[no-untyped-def]
    """(9, P): the image itself, then shifted to each of the eight neighbours (``fill``
    beyond the border), row by row."""
    rows, cols = img.shape
    out = np.full((9, rows * cols), fill)
    out[0] = img.reshape(-1)
    for j in range(8):
        dr, dc = _NEIGHBOUR_ROW[j], _NEIGHBOUR_COL[j]
        c0, c1 = max(0, -dc), min(cols, cols - dc)
        for r in range(max(0, -dr), min(rows, rows - dr)):
            base = r * cols
            for c in range(c0, c1):
                out[j + 1, base + c] = img[r + dr, c + dc]
    return out


@numba.njit(cache=True, nogil=True)
def neighbour_flags(flags):  # type: ignore[no-untyped-def]
    """:func:`~..scan._shifted` of a boolean image: (8, P) each pixel's neighbours' flags."""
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
def ground_rays(cam, valid, usable, cols, rotation, camera):  # type: ignore[no-untyped-def]
    """:func:`~..scan._ground_scan`'s rays and points: the pinhole fit (two ``line_fit``\\ s)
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
