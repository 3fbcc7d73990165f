"""Presence (eq. 18) of the fitted faces, and their measured heights.

A face is judged on the pixels whose ray meets it before any other (present
or hidden) box: support is the summed measured face share of those pixels,
so a face placed to sub-pixel accuracy scores its edge pixels by how much of
them it covers. Pixels that see something above the face (an object on it)
are counted as covered, not as missing support. The height is the face's
rim height, fitted to the pixels that see it (its bulge apart).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from edge.detection.params import DetectionParams
from edge.detection.shared import visibility
from edge.detection.shared.geometry import ModelGeometry
from edge.detection.shared.verdict import Presence
from edge.detection.subpixel import kernel
from edge.detection.subpixel.levels import Faces, Level
from edge.detection.subpixel.rim import (
    BULGE_PRIOR_MM,
    MAX_BULGE_MM,
    MIN_SIGMA_MM,
    RIM_TRIM,
    rim_heights,
)
from edge.detection.subpixel.scan import Scan
from edge.detection.subpixel.sight import sight_pairs
from edge.geometry import FloatArray

# The rim fit's constants as :func:`~.compiled.presence_level` takes them.
_RIM_CONSTANTS = np.array([BULGE_PRIOR_MM, MAX_BULGE_MM, RIM_TRIM, MIN_SIGMA_MM])


def presence(
    scan: Scan,
    levels: list[Level],
    faces: Faces,
    geom: ModelGeometry,
    centers: FloatArray,
    yaws: FloatArray,
    which: NDArray[np.intp],
    occluders: NDArray[np.bool_],
    params: DetectionParams,
    initial: bool,
) -> Presence:
    """Eq. 18 for the faces ``which`` at their poses; ``initial``: the lenient first test."""
    phi_c = params.coarse.phi_c_mm
    phi_a = params.fine.phi_a_initial if initial else params.fine.phi_a
    fast = kernel.compiled()
    if fast is not None:
        return _fused(
            fast, scan, levels, faces, geom, centers, yaws, which, occluders, params, phi_a
        )
    n = len(which)
    support = np.zeros(n)
    expected = np.zeros(n, dtype=int)
    covered = np.zeros(n, dtype=int)
    seen: list[tuple[NDArray[np.intp], FloatArray, FloatArray, NDArray[np.intp]]] = []
    for li, lv in enumerate(levels):
        here = np.flatnonzero(faces.level[which] == li)  # slots of this level's faces
        if here.size == 0:
            continue
        mine = which[here]
        pairs = sight_pairs(
            scan, lv.region_hit, lv.region_slope, lv.region, mine, faces.offset(mine, levels),
            faces.half, faces.base, faces.height, centers, yaws, occluders,
        )  # fmt: skip
        k, sel = here[pairs.slot], pairs.index
        top = faces.height[mine][pairs.slot]
        pix = lv.region[sel]
        # A pixel that sees something above the face, not mixed with it, may be a cover;
        # one that only mixes with something higher beside the face says nothing.
        cover = (scan.height[pix] > top + phi_c) & ~scan.flying[pix]
        keep = lv.region_usable[sel] | cover
        k, sel, pix, top = k[keep], sel[keep], pix[keep], top[keep]
        u, v = pairs.u[keep], pairs.v[keep]
        expected += np.bincount(k, minlength=n)
        covered += np.bincount(k[cover[keep]], minlength=n)
        support += np.bincount(k, weights=lv.region_fraction[sel], minlength=n)
        face = (np.abs(scan.height[pix] - top) <= phi_c) & ~scan.flying[pix]
        seen.append((k[face], u[face], v[face], pix[face]))
    height = _heights(scan, seen, geom.half[which], n)
    return Presence.decide(
        np.round(support).astype(int), expected, covered, height, phi_a,
        params.fine.min_expected_pixels,
    )  # fmt: skip


def _fused(
    fast: Any,
    scan: Scan,
    levels: list[Level],
    faces: Faces,
    geom: ModelGeometry,
    centers: FloatArray,
    yaws: FloatArray,
    which: NDArray[np.intp],
    occluders: NDArray[np.bool_],
    params: DetectionParams,
    phi_a: float,
) -> Presence:
    """:func:`presence` with each level's pass, rim heights too, one kernel
    (:func:`~.compiled.presence_level`)."""
    f = kernel.floats
    n = len(which)
    support, expected, covered = np.zeros(n), np.zeros(n, dtype=np.intp), np.zeros(n, dtype=np.intp)
    height = np.full(n, np.nan)
    which, solid, level = kernel.ints(which), kernel.bools(occluders), kernel.ints(faces.level)
    half, bases, tops, centers = f(faces.half), f(faces.base), f(faces.height), f(centers)
    cos_yaw, sin_yaw, camera = f(np.cos(yaws)), f(np.sin(yaws)), f(scan.camera)
    z, flying, sigma = f(scan.height), kernel.bools(scan.flying), f(scan.sigma)
    direction = f(scan.direction)
    for li, lv in enumerate(levels):
        fast.presence_level(
            f(lv.region_hit), f(lv.region_slope), kernel.ints(lv.region),
            kernel.bools(lv.region_usable), f(lv.region_fraction), float(lv.height), li, level,
            which, solid, half, bases, tops, centers, cos_yaw, sin_yaw, camera, direction,
            visibility.OCCLUSION_SHRINK_MM, visibility.HIGHER_MM, z, flying, sigma,
            params.coarse.phi_c_mm, f(geom.half), _RIM_CONSTANTS, support, expected, covered,
            height,
        )  # fmt: skip
    return Presence.decide(
        np.round(support).astype(int), expected, covered, height, phi_a,
        params.fine.min_expected_pixels,
    )  # fmt: skip


def _heights(
    scan: Scan,
    seen: list[tuple[NDArray[np.intp], FloatArray, FloatArray, NDArray[np.intp]]],
    half: FloatArray,
    n: int,
) -> FloatArray:
    """Every face's rim height from the pixels that see it (``seen``: slots, u, v, pixels)."""
    if not seen:
        return np.full(n, np.nan)
    group, u, v, pixels = (np.concatenate(column) for column in zip(*seen, strict=True))
    return rim_heights(group, n, u, v, scan.height[pixels], scan.sigma[pixels], half)
