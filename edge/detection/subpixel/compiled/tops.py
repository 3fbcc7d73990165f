"""The faces' heights grouped and measured, in plain loops (``levels.group_heights``,
``levels.measured_tops``, the medians and unique heights of ``levels.build_levels``).

No ``np.sort``, ``np.unique``, ``np.median`` or ``np.searchsorted``: numba takes
seconds to compile each. The heights are a few dozen (insertion sort); the
offset vote counts each vote on the run of grid points it covers (a difference array),
and a median of many values is a quickselect.
"""

from __future__ import annotations

import math

import numba
import numpy as np

# As levels.py: MIN_LEVEL_PIXELS, OFFSET_WINDOW_MM, OFFSET_STEP_MM (test_kernel checks them).
MIN_PIXELS = 10
WINDOW_MM = 8.0
STEP_MM = 1.0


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
def measured(solid, tops, seen, groups, reach):  # type: ignore[no-untyped-def]
    """``levels.measured_tops(solid, tops, seen, groups, reach)``, ``groups`` as :func:`bands`."""
    out = tops.copy()
    m = groups.shape[0]
    for k in range(m):
        lo, hi = groups[k, 0], groups[k, 1]
        below = groups[k - 1, 1] if k > 0 else -math.inf
        above = groups[k + 1, 0] if k + 1 < m else math.inf
        room = min(reach, (lo - below) / 2, (above - hi) / 2) - WINDOW_MM
        seen_here = np.empty(tops.size, dtype=np.bool_)
        for j in range(tops.size):
            seen_here[j] = seen[j] and tops[j] >= lo and tops[j] <= hi
        offset = level_offset(solid, sorted_unique(chosen(tops, seen_here)), room)
        for j in range(tops.size):
            if tops[j] >= lo and tops[j] <= hi:
                out[j] = tops[j] + offset
    return out


@numba.njit(cache=True)
def level_offset(solid, heights, reach):  # type: ignore[no-untyped-def]
    """``levels._level_offset``: the offset (within ``reach``) that puts the most pixels
    on the (sorted, unique) ``heights``, refined to those pixels' median offset."""
    if reach <= 0:
        return 0.0
    lo, hi = heights[0] - reach - WINDOW_MM, heights[-1] + reach + WINDOW_MM
    near = np.empty(solid.size)
    n_near = 0
    for i in range(solid.size):
        if solid[i] >= lo and solid[i] <= hi:
            near[n_near] = solid[i]
            n_near += 1
    near = near[:n_near]
    if near.size < MIN_PIXELS:
        return 0.0
    # The grid: np.arange(-reach, reach + STEP_MM / 2, STEP_MM) value for value as numpy
    # fills it; each (pixel, height) vote adds one to the run of grid points whose window
    # [g - WINDOW_MM, g + WINDOW_MM] holds it (a difference array).
    n = max(int(math.ceil((reach + STEP_MM / 2 + reach) / STEP_MM)), 1)
    delta = (-reach + STEP_MM) - -reach
    grid = np.empty(n)
    for k in range(n):
        grid[k] = -reach if k == 0 else (-reach + STEP_MM if k == 1 else -reach + k * delta)
    runs = np.zeros(n + 1, dtype=np.intp)
    for i in range(near.size):
        for j in range(heights.size):
            v = near[i] - heights[j]
            first = min(max(int((v - WINDOW_MM + reach) / delta) - 1, 0), n)  # at or below
            while first < n and grid[first] + WINDOW_MM < v:
                first += 1
            last = min(max(int((v + WINDOW_MM + reach) / delta) + 2, -1), n - 1)  # at or above
            while last >= 0 and grid[last] - WINDOW_MM > v:
                last -= 1
            if first <= last:
                runs[first] += 1
                runs[last + 1] -= 1
    best_k, run, most = 0, 0, -1
    for k in range(n):
        run += runs[k]
        if run > most:
            best_k, most = k, run
    best = grid[best_k]
    rest = np.empty(near.size)
    n = 0
    for i in range(near.size):
        shifted = near[i] - best
        d = shifted - heights[0]
        for j in range(1, heights.size):
            e = shifted - heights[j]
            if abs(e) < abs(d):
                d = e
        if abs(d) <= WINDOW_MM:
            rest[n] = d
            n += 1
    return best + (median(rest[:n]) if n > 0 else 0.0)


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
