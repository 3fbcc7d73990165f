"""§3.6 for the sub-pixel pipeline: points too far above the fitted model's top surface.

The model's surface under a point is the highest top of the boxes (fitted
faces grown by the edge margin, parcels not fitted by the hidden margin, the
deck by the deck margin) whose footprint holds the point's ground position,
or the floor. A pixel integrates its footprint, and a flying one mixes what
lies around it, so what the model explains at a flying pixel is the highest
surface of its 5x5 neighbourhood. Points more than phi_f above that, near the pallet,
are grouped into blobs (:mod:`edge.detection.shared.blobs`); flying pixels
join them at half their footprint (they see the object only in part), and so
do over-exposed pixels over the bare deck (something bright lies there) and
over-exposed pixels that touch such points (a bright object close to the
camera dazzles it: only its rim gives points, the rest no distance at all).
Over-exposed pixels with nothing raised beside them are tape, labels or a
glossy top's highlight, and stay out.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from edge.detection.params import DetectionParams
from edge.detection.shared.blobs import UnexplainedBlob, group_blobs
from edge.detection.shared.geometry import ModelGeometry
from edge.detection.shared.visibility import plane_hits
from edge.detection.subpixel import kernel
from edge.detection.subpixel.scan import Scan
from edge.geometry import FloatArray, segments_hit_rect

# A flying pixel at an object's border counts with this share of its footprint; what it can
# mix is what the model has within its FLYING_REACH x FLYING_REACH neighbourhood of pixels.
FLYING_SHARE = 0.5
FLYING_REACH = 5
# Over-exposed pixels join an object when at least this many raised points touch them: the
# rim of an object close enough to dazzle the camera gives several, while a lone raised
# point beside tape or a label is noise (clean tuning loads showed up to 3).
MIN_RAISED_RIM = 4


def unexplained(
    scan: Scan,
    geom: ModelGeometry,
    centers: FloatArray,
    yaws: FloatArray,
    solid: NDArray[np.bool_],
    fitted: NDArray[np.bool_],
    pallet_center: FloatArray,
    pallet_yaw: float,
    params: DetectionParams,
    tops: FloatArray | None = None,
) -> list[UnexplainedBlob]:
    """Blobs of points more than phi_f above the surface of the ``solid`` boxes and the deck.

    ``tops`` (n,): the boxes' measured heights (default: the model's).
    """
    tops = geom.tops if tops is None else tops
    vp = params.verify
    fast = kernel.compiled()
    if fast is not None:
        return _fused(fast, scan, geom, centers, yaws, solid, fitted, pallet_center, pallet_yaw,
                      params, tops)  # fmt: skip
    idx = np.flatnonzero(solid)
    box_c = np.vstack([centers[idx], pallet_center[None]])
    # A pixel straddling a fitted face's edge reports its footprint's mean, up to half a
    # pixel beyond the edge: the face is grown by that too.
    half_pixel = 0.5 * (scan.camera[2] - tops[idx]) * float(np.abs(scan.pitch).max())
    margin = np.where(fitted[idx], vp.edge_margin_mm + half_pixel, vp.hidden_margin_mm)
    box_h = np.vstack(
        [geom.half[idx] + margin[:, None], geom.pallet_half[None] + vp.deck_margin_mm]
    )
    box_y = np.append(yaws[idx], pallet_yaw)
    box_top = np.append(tops[idx], geom.deck_height)
    with np.errstate(invalid="ignore"):  # nothing lower can be that far above the model
        pts = np.flatnonzero(scan.usable & (scan.height > vp.phi_f_mm))
    xy, z = scan.xy[pts], scan.height[pts]
    u, v = kernel.local(xy, box_c, box_y)
    inside = (np.abs(u) <= box_h[None, :, 0]) & (np.abs(v) <= box_h[None, :, 1])
    surface = np.zeros(scan.shape[0] * scan.shape[1])
    surface[pts] = np.where(inside, box_top[None, :], 0.0).max(axis=1)
    # A flying pixel mixes what lies around it (and its neighbours may be flying too, beside a
    # gap): the highest surface of its 5x5 neighbourhood is what the model can explain there.
    around = ndimage.maximum_filter(surface.reshape(scan.shape), size=FLYING_REACH).reshape(-1)
    explained = np.where(scan.flying[pts], around[pts], surface[pts])
    roi_h = np.vstack([geom.half[idx], geom.pallet_half[None]]) + vp.roi_margin_mm
    in_roi = ((np.abs(u) <= roi_h[None, :, 0]) & (np.abs(v) <= roi_h[None, :, 1])).any(axis=1)
    above = z - explained
    bad = in_roi & (above > vp.phi_f_mm)
    # A flying pixel sees an object only in part: it joins the object's blob at half its area.
    share = np.where(scan.flying[pts[bad]], FLYING_SHARE, 1.0)
    area = share * scan.range_mm[pts[bad]] ** 2 * abs(scan.pitch[0] * scan.pitch[1])
    box_base = np.append(geom.bases[idx], 0.0)
    glare, glare_xy, glare_area = _glare(
        scan, geom, box_c, box_h, box_y, box_top, box_base, roi_h, vp.phi_f_mm
    )
    dazzled, dazzled_xy, dazzled_area = _dazzled(scan, pts[bad], z[bad], glare)
    return group_blobs(
        np.concatenate([pts[bad], glare, dazzled]),
        scan.shape,
        np.concatenate([above[bad], np.full(glare.size + dazzled.size, vp.phi_f_mm)]),
        np.vstack([xy[bad], glare_xy, dazzled_xy]),
        np.concatenate([area, glare_area, dazzled_area]),
        vp.min_object_area_mm2,
    )


def _fused(
    fast: Any,
    scan: Scan,
    geom: ModelGeometry,
    centers: FloatArray,
    yaws: FloatArray,
    solid: NDArray[np.bool_],
    fitted: NDArray[np.bool_],
    pallet_center: FloatArray,
    pallet_yaw: float,
    params: DetectionParams,
    tops: FloatArray,
) -> list[UnexplainedBlob]:
    """:func:`unexplained` with its boxes, raised points and glare in one kernel
    (:func:`~.compiled.verify.unexplained_points`)."""
    vp = params.verify
    f = kernel.floats
    turns = np.append(yaws, pallet_yaw)
    margins = np.array(
        [vp.edge_margin_mm, vp.hidden_margin_mm, vp.deck_margin_mm, vp.roi_margin_mm]
    )
    raised, above, xy, z, area, glare, glare_xy, glare_area = fast.unexplained_points(
        kernel.bools(solid), kernel.bools(fitted), f(centers), f(np.cos(turns)), f(np.sin(turns)),
        f(geom.half), f(tops), f(geom.bases), f(pallet_center), f(geom.pallet_half),
        float(geom.deck_height), f(scan.camera), f(scan.pitch), f(scan.height),
        kernel.bools(scan.usable), kernel.bools(scan.flying), f(scan.xy), f(scan.range_mm),
        kernel.bools(scan.saturated), f(scan.low), f(scan.direction), f(scan.ray_length),
        scan.shape[0], scan.shape[1], margins, float(vp.phi_f_mm), FLYING_SHARE, FLYING_REACH,
    )  # fmt: skip
    dazzled, dazzled_xy, dazzled_area = _dazzled(scan, raised, z, glare)
    return group_blobs(
        np.concatenate([raised, glare, dazzled]),
        scan.shape,
        np.concatenate([above, np.full(glare.size + dazzled.size, vp.phi_f_mm)]),
        np.vstack([xy, glare_xy, dazzled_xy]),
        np.concatenate([area, glare_area, dazzled_area]),
        vp.min_object_area_mm2,
    )


def _dazzled(
    scan: Scan, raised: NDArray[np.intp], raised_z: FloatArray, glare: NDArray[np.intp]
) -> tuple[NDArray[np.intp], FloatArray, FloatArray]:
    """Over-exposed pixels connected (8-neighbourhood) to ``raised`` points: the same object.

    Only groups with :data:`MIN_RAISED_RIM` raised points or more count. Each
    pixel is taken at the median height of the raised points of its group, the
    only distance the object gave; pixels already in ``glare`` are left to it.
    """
    sat = scan.saturated.copy()
    sat[glare] = False
    if raised.size == 0 or not sat.any():
        return np.zeros(0, dtype=np.intp), np.zeros((0, 2)), np.zeros(0)
    grid = sat.copy()
    grid[raised] = True
    labels, count = ndimage.label(grid.reshape(scan.shape), structure=np.ones((3, 3)))
    labels = labels.reshape(-1)
    group_z = np.zeros(count + 1)
    for label in np.unique(labels[raised]):  # a few groups at most
        group_z[label] = np.median(raised_z[labels[raised] == label])
    touched = np.bincount(labels[raised], minlength=count + 1) >= MIN_RAISED_RIM
    touched[0] = False
    pixels = np.flatnonzero(sat & touched[labels])
    hit, dist = scan.plane_hits(pixels, group_z[labels[pixels]])
    return pixels, hit, dist**2 * abs(scan.pitch[0] * scan.pitch[1])


def _glare(
    scan: Scan,
    geom: ModelGeometry,
    box_c: FloatArray,
    box_h: FloatArray,
    box_y: FloatArray,
    box_top: FloatArray,
    box_base: FloatArray,
    roi_h: FloatArray,
    height: float,
) -> tuple[NDArray[np.intp], FloatArray, FloatArray]:
    """Over-exposed pixels whose ray meets nothing but the bare deck: something bright is there.

    Tape and labels over-expose on the faces (their rays pass through a box of
    the model); where a ray reaches the deck past every box, nothing the model
    knows could dazzle the camera. They have no height; they are taken
    ``height`` above the deck. The last box is the deck itself.
    """
    # Something on the deck has the deck around it; tape on a face has the face.
    with np.errstate(invalid="ignore"):
        sat = np.flatnonzero(scan.saturated & (scan.low <= geom.deck_height + height))
    if sat.size == 0:
        return sat, np.zeros((0, 2)), np.zeros(0)
    dirs = scan.direction[sat]
    meets = np.zeros(sat.size, dtype=bool)
    if box_c.shape[0] > 1:
        top = plane_hits(scan.camera, dirs[None], box_top[:-1, None])
        base = plane_hits(scan.camera, dirs[None], box_base[:-1, None])
        meets = np.asarray(
            segments_hit_rect(
                top, base, box_c[:-1, None], 2 * box_h[:-1, None], box_y[:-1, None]
            ).any(axis=0)
        )
    hit, dist = scan.plane_hits(sat, np.full(sat.size, geom.deck_height + height))
    u, v = kernel.local(hit, box_c[-1:], box_y[-1:])
    on_deck = (np.abs(u[:, 0]) <= geom.pallet_half[0]) & (np.abs(v[:, 0]) <= geom.pallet_half[1])
    u, v = kernel.local(hit, box_c, box_y)
    in_roi = ((np.abs(u) <= roi_h[None, :, 0]) & (np.abs(v) <= roi_h[None, :, 1])).any(axis=1)
    keep = on_deck & in_roi & ~meets
    area = dist[keep] ** 2 * abs(scan.pitch[0] * scan.pitch[1])
    return sat[keep], hit[keep], area
