"""Rays and face frames: where rays meet planes, footprints, occlusion, face coordinates."""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True, nogil=True)
def plane_hits(camera, direction, ray_length, pixels, h):  # type: ignore[no-untyped-def]
    """:meth:`~..scan.Scan.plane_hits`: where the rays of ``pixels`` meet ``z = h`` (xy, range)."""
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
    """:meth:`~..scan.Scan.slopes`: how far the hits of ``pixels`` move per mm of height."""
    out = np.empty((pixels.size, 2))
    for k in range(pixels.size):
        p = pixels[k]
        gz = min(direction[p, 2], -1e-9)
        out[k, 0] = direction[p, 0] / gz
        out[k, 1] = direction[p, 1] / gz
    return out


@numba.njit(cache=True, nogil=True)
def footprints(camera_z, rotation, pitch, direction, pixels, h):  # type: ignore[no-untyped-def]
    """:meth:`~..scan.Scan.footprints`: the footprint's sides (K, 2) each, at ``z = h``."""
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
    """:func:`~..sight.sight_pairs` in one pass: face by face, pixel by pixel.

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
