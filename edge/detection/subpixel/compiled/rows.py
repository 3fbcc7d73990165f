"""The face fit's rows of one level, ready for its steps (``faces.edge_rows``)."""

from __future__ import annotations

import numba
import numpy as np

from edge.detection.subpixel.compiled.fit import edge_candidates


@numba.njit(cache=True, nogil=True)
def level_edge_rows(
    hit, slope, dh, center, cos_yaw, sin_yaw, lo, hi, half, moving, shadows, reach, pitch,
    margin, min_shadow, members, fraction, e_col, e_row, first_row,
):  # type: ignore[no-untyped-def]  # fmt: skip
    """:func:`~.fit.edge_candidates` (its arguments first), then each pair's data.

    ``members``: the faces' own numbers; ``fraction``, ``e_col``, ``e_row``: the level's
    per pixel; ``first_row``: the number of this level's first row. Returns the
    :class:`~..gauss_newton.EdgeRows` fields of this level but ``n_rows``: (pair_row, face,
    hx, hy, ecx, ecy, erx, ery, half, fraction), each pair's point where its pixel's ray
    meets its face's own height.
    """
    rows, pr, pf = edge_candidates(
        hit, slope, dh, center, cos_yaw, sin_yaw, lo, hi, half, moving, shadows, reach, pitch,
        margin, min_shadow,
    )  # fmt: skip
    n = pr.size
    out = (
        np.empty(n, dtype=np.intp), np.empty(n, dtype=np.intp), np.empty(n), np.empty(n),
        np.empty(n), np.empty(n), np.empty(n), np.empty(n), np.empty((n, 2)),
        np.empty(rows.size),
    )  # fmt: skip
    fill_pairs(rows, pr, pf, members, half, dh, hit, slope, fraction, e_col, e_row, 0, 0, 0, out)
    out[0][:] += first_row
    return out


@numba.njit(cache=True, inline="always")
def fill_pairs(
    rows, pr, pf, members, half, dh, hit, slope, fraction, e_col, e_row, first_pixel,
    first_row, first_pair, out,
):  # type: ignore[no-untyped-def]  # fmt: skip
    """One level's rows and pairs (``rows`` index its pixels, which start at ``first_pixel``
    in ``hit`` ... ``e_row``) written into ``out``, the EdgeRows fields but ``n_rows``, from
    row ``first_row`` and pair ``first_pair`` on."""
    pair_row, face, hx, hy, ecx, ecy, erx, ery, pair_half, row_fraction = out
    for q in range(pr.size):
        p = first_pair + q
        px, f = first_pixel + rows[pr[q]], pf[q]
        pair_row[p] = pr[q] + first_row
        face[p] = members[f]
        pair_half[p, 0] = half[f, 0]
        pair_half[p, 1] = half[f, 1]
        hx[p] = hit[px, 0] + dh[f] * slope[px, 0]
        hy[p] = hit[px, 1] + dh[f] * slope[px, 1]
        ecx[p], ecy[p] = e_col[px, 0], e_col[px, 1]
        erx[p], ery[p] = e_row[px, 0], e_row[px, 1]
    for r in range(rows.size):
        row_fraction[first_row + r] = fraction[first_pixel + rows[r]]
