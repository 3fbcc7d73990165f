"""Which pixels can see each face where it lies: inside its outline, no higher box in the way.

Presence (:mod:`.presence`) and the moments (:func:`~.moments.moment_poses`)
judge each face on these pixels. They come as (face, pixel) pairs, face by
face, so that the sums over every face's pixels are one ``bincount`` each for
all faces of a level rather than a loop of small calls per face.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from edge.detection.shared import geometry, visibility
from edge.detection.subpixel import kernel
from edge.detection.subpixel.scan import Scan
from edge.geometry import FloatArray


@dataclass(frozen=True)
class Pairs:
    """(face, pixel) pairs: ``slot`` indexes the faces asked about, ``index`` the pixels given."""

    slot: NDArray[np.intp]
    index: NDArray[np.intp]
    u: FloatArray  # the pixel in the face's own frame, at the face's height, mm
    v: FloatArray


def sight_pairs(
    scan: Scan,
    hit: FloatArray,
    slope: FloatArray,
    pixels: NDArray[np.intp],
    which: NDArray[np.intp],
    dh: FloatArray,
    half: FloatArray,
    bases: FloatArray,
    tops: FloatArray,
    centers: FloatArray,
    yaws: FloatArray,
    solid: NDArray[np.bool_],
) -> Pairs:
    """The pixels that see each face of ``which``, face by face in pixel order.

    ``hit``, ``slope`` (K, 2): where the rays of ``pixels`` (K,) meet a plane and how
    that point moves per mm of height; face ``which[f]`` lies ``dh[f]`` above the plane.
    A pixel sees a face when its ray meets the face inside its outline and crosses no
    ``solid`` box whose top is higher (:func:`~edge.detection.shared.visibility.blocked_rays`);
    ``half``, ``bases``, ``tops``, ``centers``, ``yaws``: every parcel's box.
    """
    fast = kernel.compiled()
    if fast is not None:
        f = kernel.floats
        slot, index, u, v = fast.sight_pairs(
            f(hit), f(slope), scan.direction, kernel.ints(pixels), kernel.ints(which),
            f(np.broadcast_to(dh, which.shape)), kernel.bools(solid), f(half), f(bases), f(tops),
            f(centers), f(np.cos(yaws)), f(np.sin(yaws)), f(scan.camera),
            visibility.OCCLUSION_SHRINK_MM, visibility.HIGHER_MM,
        )  # fmt: skip
        return Pairs(slot, index, u, v)
    u, v = geometry.local_at(hit, slope, dh, centers[which], yaws[which])
    inside = (np.abs(u) <= half[which, 0]) & (np.abs(v) <= half[which, 1])
    parts = []
    for k, i in enumerate(which):
        sel = np.flatnonzero(inside[:, k])
        blockers = visibility.blockers_of(int(i), solid, tops)
        if sel.size and blockers.size:
            blocked = visibility.blocked_rays(
                scan.camera, scan.direction[pixels[sel]], float(tops[i]), blockers, half, bases,
                tops, centers, yaws,
            )  # fmt: skip
            sel = sel[~blocked]
        parts.append((np.full(sel.size, k, dtype=np.intp), sel, u[sel, k], v[sel, k]))
    if not parts:
        empty = np.zeros(0)
        return Pairs(np.zeros(0, dtype=np.intp), np.zeros(0, dtype=np.intp), empty, empty)
    return Pairs(*(np.concatenate(column) for column in zip(*parts, strict=True)))
