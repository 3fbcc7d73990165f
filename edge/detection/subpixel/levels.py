"""Levels: the visible faces grouped by the height of their own tops, not by layer.

Each face lies at its own height: the model's, measured where pixels see it
(or, where a parcel's top is clearly elsewhere, that height: a taller or
shorter article, a parcel on its side). Faces whose heights lie closer than
the sensor can tell apart (``above_tolerance_mm``) form one level — a mixed
layer's parcels of 260 and 280 mm side by side, say — and the pixels of a
level see "a face" wherever they see any of its heights. A level keeps the
pixels that can tell about its faces: those whose ray meets it near where the
load can be, less those that see (or mix with) something higher, where a face
may be hidden. Each pixel carries what the edge fit needs: where its ray meets
the level, how that point moves with the height of the face it is compared
with, the footprint it covers and the measured share of it on a face
(:mod:`.coverage`).

Lower faces a partly emptied layer exposes are levels of their own; parcels
the model has under others join the level their top lies in, so that the part
of them a moved parcel uncovers is explained.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from edge.detection.params import DetectionParams, RefineParams
from edge.detection.shared.geometry import LoadPose, ModelGeometry, place
from edge.detection.subpixel import kernel
from edge.detection.subpixel.coverage import face_fraction, fraction_constants, fraction_fields
from edge.detection.subpixel.scan import Scan
from edge.geometry import FloatArray, rect_corners

# A level is measured from at least this many pixels, else the model's heights are used.
MIN_LEVEL_PIXELS = 10
# The measured heights of a level's faces: the model's moved by the offset that puts the most
# pixels within this window of them (searched in steps of OFFSET_STEP_MM up to phi_c).
OFFSET_WINDOW_MM = 8.0
OFFSET_STEP_MM = 1.0


@dataclass(frozen=True)
class Level:
    """The pixels that can tell about faces at one height, and what they measure there.

    Pixels that see (or mix with) something higher are left out: there the
    face may be hidden.
    """

    height: float
    band: tuple[float, float]  # lowest and highest face height of the level
    pixels: NDArray[np.intp]
    hit: FloatArray  # (K, 2) where each pixel's ray meets the plane z = height
    slope: FloatArray  # (K, 2) how far that point moves per mm of plane height
    e_col: FloatArray  # (K, 2) footprint sides on that plane
    e_row: FloatArray
    fraction: FloatArray  # (K,) measured share of the footprint on a face at this height
    on_face: NDArray[np.bool_]  # the pixel sees only a surface at this height
    area: FloatArray  # (K,) footprint area, mm²
    pitch: float  # largest footprint side at this level, mm
    region: NDArray[np.intp]  # every usable pixel near the load, also those left out above
    region_hit: FloatArray
    region_slope: FloatArray
    region_fraction: FloatArray
    region_usable: NDArray[np.bool_]  # the region pixel tells about this level (see coverage)
    holes_hit: FloatArray  # (H, 2) where over-exposed pixels' rays meet the level
    holes_area: FloatArray


@dataclass(frozen=True)
class Faces:
    """The model's top faces (every parcel that may be there), ground frame."""

    half: FloatArray  # (n, 2)
    level: NDArray[np.intp]  # (n,) index into the list of levels, -1: none
    wall: FloatArray  # (n,) height of each parcel's side wall, mm
    height: FloatArray  # (n,) each face's own (measured) height, mm

    @property
    def base(self) -> FloatArray:
        """(n,) where each parcel stands, mm."""
        return self.height - self.wall

    def offset(self, faces: NDArray[np.intp], levels: list[Level]) -> FloatArray:
        """How far (mm) each of ``faces`` lies above the plane of its level."""
        plane = np.array([lv.height for lv in levels] + [0.0])[self.level[faces]]
        return np.where(self.level[faces] >= 0, self.height[faces] - plane, 0.0)


def make_level(
    scan: Scan,
    height: float,
    pixels: NDArray[np.intp],
    params: RefineParams,
    surfaces: FloatArray | None = None,
    band: tuple[float, float] | None = None,
    hits: FloatArray | None = None,
) -> Level:
    """The level at ``height`` as seen by ``pixels`` (the fit keeps those that tell about it).

    ``surfaces``: the sorted heights of the surfaces the model knows (see ``face_fraction``);
    ``band``: the lowest and highest face height of the level (default: just ``height``);
    ``hits``: where the pixels' rays meet the level, if known.
    """
    band = (height, height) if band is None else band
    h = np.full(pixels.size, height)
    region_hit = scan.plane_hits(pixels, h)[0] if hits is None else hits
    region_slope = scan.slopes(pixels)
    region_fraction, usable = face_fraction(scan, pixels, h, params, surfaces, band)
    sel = np.flatnonzero(usable)
    e_col, e_row = scan.footprints(pixels[sel], h[sel])
    z = scan.height[pixels[sel]]
    on_face = (z >= band[0] - params.face_tolerance_mm) & (z <= band[1] + params.face_tolerance_mm)
    area = np.abs(e_col[:, 0] * e_row[:, 1] - e_col[:, 1] * e_row[:, 0])
    pitch = float(max(np.hypot(*e_col.T).max(initial=1.0), np.hypot(*e_row.T).max(initial=1.0)))
    holes = _holes(scan, band, params)
    hh = np.full(holes.size, height)
    holes_hit, _ = scan.plane_hits(holes, hh)
    return Level(
        height,
        band,
        pixels[sel],
        region_hit[sel],
        region_slope[sel],
        e_col,
        e_row,
        region_fraction[sel],
        on_face,
        area,
        pitch,
        pixels,
        region_hit,
        region_slope,
        region_fraction,
        usable,
        holes_hit,
        scan.areas(holes, hh),
    )


def _holes(scan: Scan, band: tuple[float, float], params: RefineParams) -> NDArray[np.intp]:
    """Over-exposed pixels amid pixels that all see this level: tape or labels on its faces."""
    lo, hi = band[0] - params.face_tolerance_mm, band[1] + params.face_tolerance_mm
    with np.errstate(invalid="ignore"):
        amid = (scan.high >= lo) & (scan.high <= hi) & (scan.low >= lo) & (scan.low <= hi)
    return np.flatnonzero(scan.saturated & amid)


def build_levels(
    scan: Scan,
    geom: ModelGeometry,
    kept: NDArray[np.bool_],
    seen: NDArray[np.bool_],
    nominal: LoadPose,
    params: DetectionParams,
    heights: FloatArray | None = None,
    previous: list[Level] | None = None,
) -> tuple[list[Level], Faces]:
    """Group the seen faces by their own heights into levels, measure them, gather their pixels.

    ``heights`` (n,): the faces' own heights where known (default: the model's
    tops, measured here). A level keeps the usable pixels whose rays meet it
    near where the load can be (the nominal placement grown by the search
    range and the fit's reach). Levels of ``previous`` at the same heights are
    taken over as they are.
    """
    fast = kernel.compiled()
    if fast is not None:
        return _compiled_levels(fast, scan, geom, kept, seen, nominal, params, heights, previous)
    gap = params.refine.above_tolerance_mm
    tops = geom.tops if heights is None else heights
    if heights is None:
        solid = scan.height[scan.usable & ~scan.flying]
        groups = group_heights(tops[seen], gap)
        tops = measured_tops(solid, tops, seen, groups, params.coarse.phi_c_mm)
    groups = group_heights(tops[seen], gap)
    usable = np.flatnonzero(scan.usable)
    lo, hi = _load_region(geom, nominal, params)
    surfaces = np.unique(np.concatenate([[0.0, geom.deck_height], geom.tops[kept]]))
    level = np.full(len(tops), -1)
    levels: list[Level] = []
    tol = params.refine.face_tolerance_mm
    for band in groups:
        # Hidden parcels whose top lies in a level's band render into it.
        level[kept & (tops >= band[0] - tol) & (tops <= band[1] + tol)] = len(levels)
        plane = float(np.median(tops[seen & (tops >= band[0]) & (tops <= band[1])]))
        same = [lv for lv in previous or [] if lv.band == band and lv.height == plane]
        if same:
            levels.append(same[0])
            continue
        hit, _ = scan.plane_hits(usable, np.full(usable.size, plane))
        x, y = hit[:, 0], hit[:, 1]  # (column by column: np.all(axis=1) is slow on pairs)
        inside = (x >= lo[0]) & (x <= hi[0]) & (y >= lo[1]) & (y <= hi[1])
        levels.append(
            make_level(scan, plane, usable[inside], params.refine, surfaces, band, hit[inside])
        )
    faces = Faces(geom.half, level, geom.tops - geom.bases, np.asarray(tops, dtype=float))
    return levels, faces


def _compiled_levels(
    fast: Any,
    scan: Scan,
    geom: ModelGeometry,
    kept: NDArray[np.bool_],
    seen: NDArray[np.bool_],
    nominal: LoadPose,
    params: DetectionParams,
    heights: FloatArray | None,
    previous: list[Level] | None,
) -> tuple[list[Level], Faces]:
    """:func:`build_levels` compiled: one call up to the levels' pixels
    (:func:`.compiled.levels.level_bands`), one per level measured (``level_pixels``)."""
    f, b = kernel.floats, kernel.bools
    previous = previous or []
    known = np.array([(*lv.band, lv.height) for lv in previous]).reshape(-1, 3)
    refine = params.refine
    tops, level, bands, planes, reused, lo, hi, surfaces, usable = fast.level_bands(
        f(geom.tops if heights is None else heights), heights is None, f(geom.tops), b(seen),
        b(kept), f(scan.height), b(scan.usable), b(scan.flying), float(params.coarse.phi_c_mm),
        float(refine.above_tolerance_mm), float(refine.face_tolerance_mm),
        float(geom.deck_height), f(known), f(geom.centers), f(geom.half), f(geom.yaws),
        f(geom.pallet_center), f(geom.pallet_half), f(geom.pivot), f(nominal.as_array()),
        float(params.placement.search_mm + refine.reach_mm),
    )  # fmt: skip
    levels: list[Level] = []
    args: tuple[Any, ...] = ()
    for height, band, taken in zip(planes.tolist(), bands.tolist(), reused.tolist(), strict=True):
        if taken >= 0:
            levels.append(previous[taken])
            continue
        args = args or (
            f(scan.camera), f(scan.rotation), f(scan.pitch), f(scan.direction),
            b(scan.saturated), *fraction_fields(scan), surfaces, *fraction_constants(refine),
        )  # fmt: skip
        (
            region, region_hit, region_slope, region_fraction, region_usable, pixels, hit,
            slope, fraction, e_col, e_row, on_face, area, pitch, holes_hit, holes_area,
        ) = fast.level_pixels(usable, height, band[0], band[1], lo, hi, *args)  # fmt: skip
        levels.append(Level(
            height, tuple(band), pixels, hit, slope, e_col, e_row, fraction, on_face, area,
            pitch, region, region_hit, region_slope, region_fraction, region_usable, holes_hit,
            holes_area,
        ))  # fmt: skip
    return levels, Faces(geom.half, level, geom.tops - geom.bases, tops)


def group_heights(tops: FloatArray, gap: float) -> list[tuple[float, float]]:
    """Bands (lowest, highest) of heights that lie within ``gap`` of the next, bottom up."""
    heights = np.unique(tops)
    if heights.size == 0:
        return []
    breaks = np.flatnonzero(np.diff(heights) > gap)
    starts = np.concatenate([[0], breaks + 1])
    ends = np.concatenate([breaks, [heights.size - 1]])
    return [(float(heights[a]), float(heights[b])) for a, b in zip(starts, ends, strict=True)]


def measured_tops(
    solid: FloatArray,
    tops: FloatArray,
    seen: NDArray[np.bool_],
    groups: list[tuple[float, float]],
    reach: float,
) -> FloatArray:
    """The model's tops moved, level by level, by how far the pixels there see them off.

    The camera's range errors and the parcels' real sizes put a level's faces
    a few mm off the model's heights, together. The offset is the one (up to
    ``reach``, and less than halfway to the next level) that puts the most
    pixels within :data:`OFFSET_WINDOW_MM` of the level's heights, refined to
    the median offset of those pixels.
    """
    out = np.asarray(tops, dtype=float).copy()
    for k, (lo, hi) in enumerate(groups):
        below = groups[k - 1][1] if k > 0 else -np.inf
        above = groups[k + 1][0] if k + 1 < len(groups) else np.inf
        room = min(reach, (lo - below) / 2, (above - hi) / 2) - OFFSET_WINDOW_MM
        offset = _level_offset(solid, np.unique(tops[seen & (tops >= lo) & (tops <= hi)]), room)
        band = (tops >= lo) & (tops <= hi)
        out[band] = tops[band] + offset
    return out


def _level_offset(solid: FloatArray, heights: FloatArray, reach: float) -> float:
    """The offset (within ``reach``) that puts the most of the pixels on the given heights."""
    if reach <= 0:
        return 0.0
    lo, hi = heights.min() - reach - OFFSET_WINDOW_MM, heights.max() + reach + OFFSET_WINDOW_MM
    near = solid[(solid >= lo) & (solid <= hi)]
    if near.size < MIN_LEVEL_PIXELS:
        return 0.0
    # Every (pixel, height) pair votes for the offset that would put the pixel on it.
    votes = np.sort((near[:, None] - heights[None, :]).reshape(-1))
    grid = np.arange(-reach, reach + OFFSET_STEP_MM / 2, OFFSET_STEP_MM)
    counts = np.searchsorted(votes, grid + OFFSET_WINDOW_MM, "right") - np.searchsorted(
        votes, grid - OFFSET_WINDOW_MM, "left"
    )
    best = float(grid[int(np.argmax(counts))])
    shifted = near - best
    rest = shifted - heights[np.argmin(np.abs(shifted[:, None] - heights[None, :]), axis=1)]
    close = np.abs(rest) <= OFFSET_WINDOW_MM
    return best + (float(np.median(rest[close])) if close.any() else 0.0)


def _load_region(
    geom: ModelGeometry, nominal: LoadPose, params: DetectionParams
) -> tuple[FloatArray, FloatArray]:
    """Bounding box (lo, hi) of where the load's faces can be: nominal, grown by the search."""
    corners = rect_corners(geom.centers, 2 * geom.half, geom.yaws).reshape(-1, 2)
    if corners.size == 0:  # no parcels: the deck
        corners = rect_corners(geom.pallet_center, 2 * geom.pallet_half, 0.0)
    placed, _ = place(geom, nominal.as_array()[None], corners)
    grow = params.placement.search_mm + params.refine.reach_mm
    return placed[0].min(axis=0) - grow, placed[0].max(axis=0) + grow
