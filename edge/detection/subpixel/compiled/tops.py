"""The faces' heights grouped, in plain loops (``levels.group_heights``, the medians and
unique heights of ``levels.build_levels``).

No ``np.sort``, ``np.unique`` or ``np.median``: numba takes seconds to compile each.
The heights are a few dozen (insertion sort); a median of more is a quickselect.
"""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True)
def sorted_unique(values):  # type: ignore[no-untyped-def]
    """``np.unique(values)`` of a few values: an insertion sort, equal values once."""
    out = values.copy()
    for k in range(1, out.size):
        v, j = out[k], k - 1
        while j >= 0 and out[j] > v:
            out[j + 1] = out[j]
            j -= 1
        out[j + 1] = v
    n = 0
    for k in range(out.size):
        if n == 0 or out[k] != out[n - 1]:
            out[n] = out[k]
            n += 1
    return out[:n]


@numba.njit(cache=True)
def bands(tops, seen, gap):  # type: ignore[no-untyped-def]
    """``levels.group_heights(tops[seen], gap)`` as (m, 2) rows (lowest, highest)."""
    heights = sorted_unique(chosen(tops, seen))
    out = np.empty((heights.size, 2))
    m = 0
    for k in range(heights.size):
        if k == 0 or heights[k] - heights[k - 1] > gap:
            out[m, 0] = heights[k]
            m += 1
        out[m - 1, 1] = heights[k]
    return out[:m]


@numba.njit(cache=True)
def median(values):  # type: ignore[no-untyped-def]
    """``np.median(values)`` (nonempty): the middle value, or the mean of the two middle
    ones, by quickselect on a copy."""
    a = values.copy()
    n = a.size
    k = n // 2
    _select(a, k)
    if n % 2:
        return a[k]
    below = a[0]
    for j in range(1, k):
        below = max(below, a[j])
    return (below + a[k]) / 2


@numba.njit(cache=True)
def _select(a, k):  # type: ignore[no-untyped-def]
    """Reorder ``a`` so that ``a[k]`` is its k-th smallest and nothing before it larger."""
    lo, hi = 0, a.size - 1
    while lo < hi:
        pivot = a[(lo + hi) // 2]
        i, j = lo, hi
        while i <= j:
            while a[i] < pivot:
                i += 1
            while a[j] > pivot:
                j -= 1
            if i <= j:
                a[i], a[j] = a[j], a[i]
                i += 1
                j -= 1
        if k <= j:
            hi = j
        elif k >= i:
            lo = i
        else:
            return


@numba.njit(cache=True)
def chosen(values, which):  # type: ignore[no-untyped-def]
    """``values[which]``."""
    out = np.empty(values.size)
    n = 0
    for k in range(values.size):
        if which[k]:
            out[n] = values[k]
            n += 1
    return out[:n]
