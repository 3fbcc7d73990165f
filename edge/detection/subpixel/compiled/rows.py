"""The face fit's rows of one level, ready for its steps (``facefit.edge_rows``)."""

from __future__ import annotations

import numba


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
