"""Moments: each face moved to the face pixels it owns, before the edge fit.

A pixel that sees only a surface at a face's level belongs to the nearest
face at that level; a face whose pixels' centroid lies clearly off the
centroid of the part of it the camera would see moves by the difference,
and an oblong one turns to their principal axis when that explains them
better. This catches displacements and turns far beyond the edge fit's
capture range (:mod:`.faces`).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from edge.detection.subpixel import kernel
from edge.detection.subpixel.levels import Faces, Level
from edge.detection.subpixel.scan import Scan
from edge.detection.subpixel.sight import sight_pairs
from edge.geometry import FloatArray

# Moments turn a face only by more than this (rad); the edge fit corrects smaller turns.
# (Over-exposed tape and labels count as the face's pixels: holes would skew the axes.)
MIN_MOMENT_TURN = np.radians(3.0)
# Moments move a face only further than this (or a pixel): nearer, the edge fit does better.
MOMENT_SHIFT_MM = 35.0
# A face partly out of sight (less than this share of it visible) is turned only by more than
# MIN_PARTIAL_TURN: its axes are skewed.
SEEN_WHOLE = 0.8
MIN_PARTIAL_TURN = np.radians(15.0)
# Moments move a face only when it owns pixels over this share of its visible part.
MIN_OWNED_SHARE = 0.5
# A face this close to square (longer side / shorter) has no axes to turn it by ...
SQUARE_RATIO = 1.15
# ... nor do pixels whose spread is this close to round (eigenvalue ratio).
ROUND_RATIO = 1.2
# A turn by the moments must make the face hold this share of its area more of its pixels.
TURN_GAIN = 0.02
# The constants above in the order the compiled moments take them.
_MOMENT_CONSTANTS = np.array(
    [
        MIN_OWNED_SHARE, MOMENT_SHIFT_MM, SQUARE_RATIO, ROUND_RATIO, MIN_MOMENT_TURN,
        MIN_PARTIAL_TURN, SEEN_WHOLE, TURN_GAIN,
    ]
)  # fmt: skip


def moment_poses(
    scan: Scan,
    levels: list[Level],
    faces: Faces,
    centers: FloatArray,
    yaws: FloatArray,
    present: NDArray[np.bool_],
    which: NDArray[np.intp],
    reach: float,
    max_turn: float,
) -> tuple[FloatArray, FloatArray]:
    """Move each face of ``which`` so that the face pixels it owns sit where it shows them.

    A pixel that sees only a surface at a face's level belongs to the nearest
    face at that level (within ``reach`` of its outline). Where a face lies
    now, the camera would see a part of it (taller neighbours hide some, the
    image border may cut it): when the face owns pixels over at least
    :data:`MIN_OWNED_SHARE` of that part, it moves by the offset of their
    centroid from that part's, and turns to their principal axis when it is
    clearly oblong (by at most ``max_turn`` rad). This catches displacements
    far beyond the edge fit's capture range.
    """
    centers, yaws = centers.copy(), yaws.copy()
    for li, lv in enumerate(levels):
        members = np.flatnonzero(present & (faces.level == li))
        todo = np.intersect1d(members, which)
        if todo.size == 0 or not lv.on_face.any():
            continue
        hit, area, owner, owned = _owned_pixels(scan, lv, faces, members, centers, yaws, reach)
        parts = _visible_parts(scan, lv, faces, todo, centers, yaws, present)
        fast = kernel.compiled()
        if fast is not None:
            fl = kernel.floats
            fast.face_moments(
                fl(hit), fl(area), kernel.ints(owner), kernel.bools(owned), kernel.ints(todo),
                kernel.ints(np.searchsorted(members, todo)), fl([p[0] for p in parts]),
                fl([p[1] for p in parts]), fl(faces.half), centers, yaws, float(lv.pitch),
                float(max_turn), _MOMENT_CONSTANTS,
            )  # fmt: skip
            continue
        for i, (seen_at, seen_area) in zip(todo, parts, strict=True):
            k = int(np.flatnonzero(members == i)[0])
            sel = owned & (owner == k)
            centers[i], yaws[i] = _face_moments(
                hit[sel], area[sel], faces.half[i], centers[i], yaws[i], lv.pitch, max_turn,
                seen_at, seen_area,
            )  # fmt: skip
    return centers, yaws


def _visible_parts(
    scan: Scan,
    lv: Level,
    faces: Faces,
    which: NDArray[np.intp],
    centers: FloatArray,
    yaws: FloatArray,
    present: NDArray[np.bool_],
) -> list[tuple[FloatArray, float]]:
    """Centroid and area of the part of each face the camera would see where it lies now.

    Only pixels that tell about the level can be a face's own: its visible
    part is made of those too, less the ones a higher box hides.
    """
    hit0, slope, pixels = lv.hit, lv.slope, lv.pixels  # the region's usable pixels
    dh = faces.height[which] - lv.height
    pairs = sight_pairs(
        scan, hit0, slope, pixels, which, dh, faces.half, faces.base, faces.height, centers,
        yaws, present,
    )  # fmt: skip
    k, sel = pairs.slot, pairs.index
    n = len(which)
    fast = kernel.compiled()
    if fast is not None:
        f = kernel.floats
        at, mass = fast.visible_parts(
            k, sel, f(hit0), f(slope), kernel.ints(pixels), f(dh), f(faces.height[which]), n,
            float(scan.camera[2]), scan.rotation, scan.pitch, scan.direction,
        )  # fmt: skip
    else:
        hit = hit0[sel] + dh[k][:, None] * slope[sel]
        area = scan.areas(pixels[sel], faces.height[which][k])
        mass = np.bincount(k, weights=area, minlength=n)
        at = np.stack([np.bincount(k, weights=area * hit[:, d], minlength=n) for d in (0, 1)], 1)
    return [
        ((at[f] / mass[f], float(mass[f])) if mass[f] > 0 else (centers[i], 0.0))
        for f, i in enumerate(which)
    ]


def _owned_pixels(
    scan: Scan,
    lv: Level,
    faces: Faces,
    members: NDArray[np.intp],
    centers: FloatArray,
    yaws: FloatArray,
    reach: float,
) -> tuple[FloatArray, FloatArray, NDArray[np.intp], NDArray[np.bool_]]:
    """The level's face pixels (and tape holes inside faces): where, how large, whose.

    A face pixel is where its point is (on whichever face height it sees); a
    hole has no point and is taken where its ray meets the level.
    """
    half = faces.half[members]
    fast = kernel.compiled()
    if fast is not None:
        f, yaw = kernel.floats, yaws[members]
        return fast.owned_pixels(  # type: ignore[no-any-return]
            f(scan.xy), kernel.ints(lv.pixels), kernel.bools(lv.on_face), f(lv.area),
            f(lv.holes_hit), f(lv.holes_area), f(centers[members]), f(np.cos(yaw)),
            f(np.sin(yaw)), f(half), float(lv.pitch), float(reach),
        )  # fmt: skip
    # Over-exposed pixels well inside a face are tape or labels on it: they count too.
    hu, hv = kernel.local(lv.holes_hit, centers[members], yaws[members])
    h_out = np.maximum(np.abs(hu) - half[None, :, 0], np.abs(hv) - half[None, :, 1])
    inner = (h_out <= -lv.pitch).any(axis=1)
    hit = np.concatenate([scan.xy[lv.pixels[lv.on_face]], lv.holes_hit[inner]])
    area = np.concatenate([lv.area[lv.on_face], lv.holes_area[inner]])
    u, v = kernel.local(hit, centers[members], yaws[members])
    gu, gv = np.abs(u) - half[None, :, 0], np.abs(v) - half[None, :, 1]
    # Euclidean distance outside a face, depth inside: beyond a face's edge a pixel is
    # nearer to it than to the neighbour beside it, which the max-norm would tie.
    d_out = np.where(
        (gu > 0) | (gv > 0),
        np.hypot(np.maximum(gu, 0.0), np.maximum(gv, 0.0)),
        np.maximum(gu, gv),
    )
    owner = np.argmin(d_out, axis=1)
    owned = d_out[np.arange(len(owner)), owner] <= reach
    return hit, area, owner, owned


def _face_moments(
    p: FloatArray,
    area: FloatArray,
    half: FloatArray,
    center: FloatArray,
    yaw: float,
    pitch: float,
    max_turn: float,
    seen_at: FloatArray,
    seen_area: float,
) -> tuple[FloatArray, float]:
    """A face moved by its pixels ``p``' centroid against that of its visible part, turned by
    their main axis; unchanged when they cover less than :data:`MIN_OWNED_SHARE` of that part.
    """
    mass = area.sum()
    hu, hv = half
    if seen_area <= 0 or mass < MIN_OWNED_SHARE * seen_area:
        return center, yaw
    wgt = area / mass
    mean = wgt @ p
    d = p - mean
    cxx, cyy, cxy = wgt @ (d[:, 0] ** 2), wgt @ (d[:, 1] ** 2), wgt @ (d[:, 0] * d[:, 1])
    # Corrections within the edge fit's reach are the edge fit's: moments are coarser.
    if np.hypot(*(mean - seen_at)) > max(pitch, MOMENT_SHIFT_MM):
        center = center + (mean - seen_at)
    if max(hu, hv) < SQUARE_RATIO * min(hu, hv):
        return center, yaw  # nearly square: the axes say nothing
    # The eigenvalues of [[cxx, cxy], [cxy, cyy]] (closed form: eigvalsh costs 70 us here).
    mid, spread = (cxx + cyy) / 2, np.hypot((cxx - cyy) / 2, cxy)
    if mid + spread < ROUND_RATIO * (mid - spread):
        return center, yaw
    axis = 0.5 * np.arctan2(2 * cxy, cxx - cyy)  # the long axis
    axis += 0.0 if hu >= hv else np.pi / 2  # the face's own x axis
    turn = (axis - yaw + np.pi / 2) % np.pi - np.pi / 2
    # A face partly out of sight has skewed axes: then only a large turn is believed.
    least = MIN_MOMENT_TURN if seen_area >= SEEN_WHOLE * 4 * hu * hv else MIN_PARTIAL_TURN
    if least <= abs(turn) <= max_turn and _holds_more(p, area, half, center, yaw, yaw + turn):
        yaw = yaw + turn
    return center, float(yaw)


def _holds_more(
    p: FloatArray, area: FloatArray, half: FloatArray, center: FloatArray, yaw: float, turned: float
) -> bool:
    """Whether the face turned holds clearly more of its pixels than it does as it is.

    Axes of a face that is nearly square, or whose pixels mix with a
    neighbour's, can point anywhere: a turn is kept only when it explains
    the pixels better (by :data:`TURN_GAIN` of the face's area).
    """
    held = []
    for y in (yaw, turned):
        u, v = kernel.local(p, center[None], np.array([y]))
        held.append(float(area[(np.abs(u[:, 0]) <= half[0]) & (np.abs(v[:, 0]) <= half[1])].sum()))
    return held[1] > held[0] + TURN_GAIN * 4 * half[0] * half[1]
