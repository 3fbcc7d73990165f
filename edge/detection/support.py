"""Supporting points of top faces (eqs. 11–14) and the model's placement.

Both fitting stages score a placement by the points that lie inside a top
face's rectangle (``inrect``, eq. 12) within ``phi_c`` of its height (eq. 13):
their number (``point``, eq. 11) is maximised, their summed height error
(``euclid``, eq. 14) breaks ties (eq. 15).

A point's height error does not depend on where the model is in x and y, so
the points near each distinct top height are found once ("bands") and every
candidate placement only repeats the point-in-rectangle test.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from edge.geometry import FloatArray, rotation_2d
from edge.model import PalletModel


@dataclass(frozen=True)
class ModelGeometry:
    """The model's parcels as the fit needs them.

    Attributes
    ----------
    centers : (n, 2) footprint centres in the pallet frame, mm
    half : (n, 2) half footprint along each parcel's own axes, mm
    yaws : (n,) parcel yaw in the pallet frame, rad
    tops, bases : (n,) heights above the floor (ground z), mm
    visible : (n,) no other parcel lies on it (model definition)
    covered_by : (n, n) parcel j lies on parcel i
    pivot : (2,) rotation centre of the whole model (pallet frame): the
        area-weighted centroid of the visible top faces
    pallet_center : (2,) centre of the pallet deck (pallet frame)
    deck_height : height of the deck above the floor, mm
    """

    centers: FloatArray
    half: FloatArray
    yaws: FloatArray
    tops: FloatArray
    bases: FloatArray
    visible: NDArray[np.bool_]
    covered_by: NDArray[np.bool_]
    pivot: FloatArray
    pallet_center: FloatArray
    pallet_half: FloatArray
    deck_height: float

    @classmethod
    def from_model(cls, model: PalletModel) -> ModelGeometry:
        deck = model.pallet.height_mm
        half = model.sizes[:, :2] / 2
        visible = model.visible
        pallet_center = np.array([model.pallet.length_mm, model.pallet.width_mm]) / 2
        area = 4 * half[:, 0] * half[:, 1] * visible
        pivot = (
            (model.centers * area[:, None]).sum(0) / area.sum() if area.sum() > 0 else pallet_center
        )
        return cls(
            centers=model.centers,
            half=half,
            yaws=model.yaws,
            tops=model.tops + deck,
            bases=model.bases + deck,
            visible=visible,
            covered_by=model.covered_by,
            pivot=pivot,
            pallet_center=pallet_center,
            pallet_half=pallet_center.copy(),
            deck_height=deck,
        )


@dataclass(frozen=True)
class LoadPose:
    """Placement of the whole model: the pivot lands at ``(x, y)`` turned by ``yaw`` (rad)."""

    x: float
    y: float
    yaw: float

    def as_array(self) -> FloatArray:
        return np.array([self.x, self.y, self.yaw])


def place(
    geom: ModelGeometry, poses: FloatArray, centers: FloatArray | None = None
) -> tuple[FloatArray, FloatArray]:
    """Ground-frame footprint centres and yaws of the parcels for candidate poses.

    Parameters
    ----------
    poses : (C, 3) rows of (x, y, yaw) as in :class:`LoadPose`
    centers : (n, 2) pallet-frame points to place, default the parcel centres

    Returns
    -------
    centers : (C, n, 2) mm; yaws : (C, n) rad
    """
    pts = geom.centers if centers is None else centers
    rot = rotation_2d(poses[:, 2])  # (C, 2, 2)
    placed = np.einsum("cij,nj->cni", rot, pts - geom.pivot) + poses[:, None, :2]
    yaws = geom.yaws[None, :] + poses[:, 2:3] if centers is None else poses[:, 2:3]
    return placed, yaws


def nominal_pose(geom: ModelGeometry, center_mm: tuple[float, float], yaw_deg: float) -> LoadPose:
    """The pose that puts the pallet centre at ``center_mm`` turned by ``yaw_deg``."""
    yaw = np.radians(yaw_deg)
    pivot_ground = rotation_2d(yaw) @ (geom.pivot - geom.pallet_center) + np.asarray(center_mm)
    return LoadPose(float(pivot_ground[0]), float(pivot_ground[1]), float(yaw))


@dataclass(frozen=True)
class Band:
    """Points within phi_c of one distinct top height, and the parcels at that height."""

    parcels: NDArray[np.intp]
    points: NDArray[np.intp]
    error: FloatArray  # |t_z - z| of those points (eq. 13)


def height_bands(
    z: FloatArray, tops: FloatArray, parcels: NDArray[np.intp], phi_c: float
) -> list[Band]:
    """Group ``parcels`` by top height and find the points supporting each height."""
    levels = np.round(tops[parcels] * 2) / 2
    bands = []
    for level in np.unique(levels):
        members = parcels[levels == level]
        err = np.abs(z - tops[members[0]])
        idx = np.flatnonzero(err <= phi_c)
        bands.append(Band(members, idx, err[idx]))
    return bands


def support_scores(
    xy: FloatArray,
    bands: list[Band],
    centers: FloatArray,
    yaws: FloatArray,
    half: FloatArray,
    n_points: int,
) -> tuple[NDArray[np.int_], FloatArray]:
    """``point`` (eq. 11) and ``euclid`` (eq. 14) for candidate placements.

    Parameters
    ----------
    xy : (N, 2) point coordinates, ground frame
    bands : from :func:`height_bands`
    centers : (C, n, 2), yaws : (C, n) placed parcels per candidate
    half : (n, 2) half footprints

    Returns
    -------
    count : (C,) points covered by at least one top face within phi_c
    cost : (C,) sum over those points of the smallest height error
    """
    n_cand = centers.shape[0]
    best = np.full((n_cand, n_points), np.inf)
    for band in bands:
        if band.points.size == 0:
            continue
        pts = xy[band.points]  # (M, 2)
        c = centers[:, band.parcels]  # (C, P, 2)
        cos = np.cos(yaws[:, band.parcels])[..., None]
        sin = np.sin(yaws[:, band.parcels])[..., None]
        dx = pts[None, None, :, 0] - c[..., 0:1]
        dy = pts[None, None, :, 1] - c[..., 1:2]
        h = half[band.parcels]
        inside = (np.abs(cos * dx + sin * dy) <= h[None, :, 0:1]) & (
            np.abs(-sin * dx + cos * dy) <= h[None, :, 1:2]
        )
        covered = inside.any(axis=1)  # (C, M)
        cand = np.where(covered, band.error[None, :], np.inf)
        best[:, band.points] = np.minimum(best[:, band.points], cand)
    hit = np.isfinite(best)
    return hit.sum(axis=1), np.where(hit, best, 0.0).sum(axis=1)


def moves(tau: float, rho: float) -> FloatArray:
    """The paper's candidate moves (eqs. 10, 19), rows of (dx, dy, dyaw).

    Stay, x ± tau, y ± tau (ground axes), yaw ± rho; the first row is the
    current placement, so a tie keeps it.
    """
    return np.array(
        [
            [0, 0, 0],
            [tau, 0, 0],
            [-tau, 0, 0],
            [0, tau, 0],
            [0, -tau, 0],
            [0, 0, rho],
            [0, 0, -rho],
        ],
        dtype=float,
    )


def select_best(
    count: NDArray[np.int_], cost: FloatArray, allowed: NDArray[np.bool_]
) -> NDArray[np.intp]:
    """Eq. 15 row by row: most supporting points, then least cost, ties to the first.

    Each row holds one set of candidates, candidate 0 the current placement:
    a tie keeps it (deterministic where the paper picks at random). The
    caller allows candidate 0, so every row has a choice.
    """
    c = np.where(allowed, count, -1)
    top = c == c.max(axis=-1, keepdims=True)
    return np.argmin(np.where(top, cost, np.inf), axis=-1)
