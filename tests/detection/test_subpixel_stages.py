"""The sub-pixel pipeline's stages, each on its own, on loads built by hand."""

from __future__ import annotations

import contextlib
from dataclasses import replace

import numpy as np
import pytest
from hand import BROWN, Change, grid, hand_load

from edge.detection import DEFAULT_PARAMS, detect
from edge.detection.shared.geometry import LoadPose, ModelGeometry, nominal_pose, place
from edge.detection.shared.visibility import discard_above_cloud
from edge.detection.subpixel import kernel
from edge.detection.subpixel.coverage import face_fraction
from edge.detection.subpixel.gauss_newton import (
    Unknowns,
    apply_step,
    damped_step,
    normal_equations,
    pair_products,
)
from edge.detection.subpixel.levels import build_levels, group_heights, measured_tops
from edge.detection.subpixel.load import deck_pose, edge_yaw, load_translation
from edge.detection.subpixel.moments import _holds_more
from edge.detection.subpixel.rim import rim_heights
from edge.detection.subpixel.scan import Scan, scan_frame
from edge.detection.subpixel.unexplained import unexplained
from edge.detection.subpixel.walls import wall_shadows
from edge.model import PalletModel, visible_among
from edge.result import Verdict
from edge.sim.loads import draw
from edge.sim.render import Box, Surface

P = DEFAULT_PARAMS
WHITE = (400.0, 300.0, 260.0)


def scan_of(scene) -> Scan:  # type: ignore[no-untyped-def]
    sc, _ = scan_frame(scene.frame, P.preprocess, P.refine)
    assert isinstance(sc, Scan)
    return sc


def levels_of(scene, sc: Scan):  # type: ignore[no-untyped-def]
    geom = ModelGeometry.from_model(scene.model)
    kept = np.ones(len(geom.tops), dtype=bool)
    seen = visible_among(geom.covered_by, kept)
    nominal = nominal_pose(geom, P.placement.center_mm, P.placement.yaw_deg)
    return geom, kept, seen, nominal, build_levels(sc, geom, kept, seen, nominal, P)


def test_heights_closer_than_the_sensor_tells_apart_are_one_level() -> None:
    assert group_heights(np.array([404.0, 424.0, 684.0, 700.0, 404.0]), 40.0) == [
        (404.0, 424.0),
        (684.0, 700.0),
    ]
    assert group_heights(np.array([]), 40.0) == []


def test_a_levels_heights_move_by_one_offset_the_pixels_show() -> None:
    rng = np.random.default_rng(1)
    tops = np.array([404.0, 424.0, 684.0])
    z = np.r_[rng.normal(411, 2, 300), rng.normal(431, 2, 100), rng.normal(680, 2, 200)]
    out = measured_tops(z, tops, np.ones(3, bool), group_heights(tops, 40.0), 50.0)
    assert out == pytest.approx([411.0, 431.0, 680.0], abs=0.6)


def test_brown_and_white_parcels_20_mm_apart_share_a_level_with_their_own_heights() -> None:
    parcels = grid(WHITE, 3, 2, 0.0, "U", {1: (380.0, 280.0, 280.0)})
    scene = hand_load(parcels, 3, surfaces={"U2": BROWN})
    sc = scan_of(scene)
    geom, *_, (levels, faces) = levels_of(scene, sc)
    assert len(levels) == 1 and levels[0].band[1] - levels[0].band[0] == pytest.approx(20.0)
    assert faces.height[1] - faces.height[0] == pytest.approx(20.0)
    picked = grid(WHITE, 3, 2, 0.0, "L") + grid(WHITE, 3, 2, 260.0, "U")[1:]  # U1 taken
    two = hand_load(picked, 4)
    _, _, _, _, (levels2, faces2) = levels_of(two, scan_of(two))
    assert len(levels2) == 2  # the exposed lower face is a level of its own
    assert faces2.level[two.model.ids.index("L1")] == 0


def test_the_loads_turn_comes_from_its_edges() -> None:
    parcels = grid(WHITE, 3, 2, 0.0, "L") + grid(WHITE, 3, 2, 260.0, "U")
    scene = hand_load(parcels, 5, placement=(40.0, -60.0, 8.0))
    yaw = edge_yaw(scan_of(scene), LoadPose(0.0, 0.0, 0.0), P)
    assert yaw is not None and np.degrees(yaw) == pytest.approx(8.0, abs=1.5)


def test_a_missing_parcel_does_not_pull_the_loads_shift() -> None:
    parcels = grid(WHITE, 3, 2, 0.0, "U")
    scene = hand_load(parcels, 6, {"U1": Change(missing=True)}, placement=(120.0, 90.0, 0.0))
    sc = scan_of(scene)
    geom, kept, seen, nominal, (levels, faces) = levels_of(scene, sc)
    pose = load_translation(levels, faces, geom, seen, nominal, P)
    pallet, _ = place(geom, pose.as_array()[None], geom.pallet_center[None])
    assert np.hypot(*(pallet[0, 0] - [120.0, 90.0])) < 30.0  # a 20 mm grid, then the edges


@pytest.mark.parametrize("compiled", [True, False])
def test_of_equally_good_shifts_the_load_takes_the_least(compiled: bool) -> None:
    """A face seen smaller than the model's lies wholly inside it for a plateau of shifts:
    the search keeps the load where it starts, not wherever rounding puts the peak."""
    parcels = grid((600.0, 500.0, 260.0), 1, 1)
    scene = hand_load(parcels, 8, {"A1": Change(size=(400.0, 300.0, 260.0))}, placement=(0, 0, 0))
    sc = scan_of(scene)
    geom, kept, seen, nominal, (levels, faces) = levels_of(scene, sc)
    assert kernel.load()
    with contextlib.nullcontext() if compiled else kernel.numpy_path():
        pose = load_translation(levels, faces, geom, seen, nominal, P)
    assert (pose.x, pose.y) == (nominal.x, nominal.y)
    shifted = LoadPose(nominal.x + 60.0, nominal.y - 40.0, nominal.yaw)  # on the plateau too
    with contextlib.nullcontext() if compiled else kernel.numpy_path():
        pose = load_translation(levels, faces, geom, seen, shifted, P)
    assert (pose.x, pose.y) == (shifted.x, shifted.y)


def test_a_bare_pallet_is_placed_by_its_deck() -> None:
    scene = hand_load(grid(WHITE, 1, 1), 7, {"A1": Change(missing=True)}, placement=(90, 60, 0))
    sc = scan_of(scene)
    geom = ModelGeometry.from_model(PalletModel("E", ()))
    pose = deck_pose(sc, geom, nominal_pose(geom, (0.0, 0.0), 0.0), P)
    pallet, _ = place(geom, pose.as_array()[None], geom.pallet_center[None])
    assert np.hypot(*(pallet[0, 0] - [90.0, 60.0])) < 25.0


def test_the_sparse_normal_equations_are_the_dense_ones() -> None:
    rng = np.random.default_rng(2)
    row = np.sort(rng.integers(0, 40, 120))
    slot = rng.integers(0, 5, 120)
    d, w, res = rng.normal(size=(120, 3)), rng.uniform(0.1, 1, 40), rng.normal(size=40)
    hess, grad = normal_equations(row, slot, d, w, res, 5, pair_products(row, slot, 5))
    jac = np.zeros((40, 15))
    np.add.at(jac, (row[:, None], 3 * slot[:, None] + np.arange(3)), d)
    assert np.allclose(hess, jac.T @ (jac * w[:, None])) and np.allclose(grad, jac.T @ (w * res))


def test_a_step_is_clipped_and_a_rigid_one_turns_the_body() -> None:
    step = damped_step(np.eye(3), np.array([-100.0, 0.0, -1.0]), P.refine)
    assert np.hypot(*step[0, :2]) == pytest.approx(P.refine.max_step_mm)
    assert step[0, 2] == pytest.approx(np.radians(P.refine.max_step_deg))
    centers, yaws = np.array([[100.0, 0.0], [0.0, 50.0]]), np.zeros(2)
    apply_step(
        np.array([[0.0, 0.0, np.pi / 2]]), centers, yaws, Unknowns(np.arange(2), np.arange(2), True)
    )
    assert centers == pytest.approx(np.array([[0.0, 100.0], [-50.0, 0.0]]))
    assert yaws == pytest.approx([np.pi / 2] * 2)


def test_a_pixel_on_a_lower_face_beside_a_gap_is_not_half_covered() -> None:
    """A 130 mm lower neighbour with a gap: its pixels say nothing about the taller face."""
    parcels = grid((300.0, 300.0, 380.0), 1, 1, 0.0, "H") + [
        replace(grid((300.0, 300.0, 250.0), 1, 1, 0.0, "L")[0], center_mm=(930.0, 400.0))
    ]
    scene = hand_load(parcels, 8, tilt_deg=0.0, placement=(0.0, 0.0, 0.0))
    sc = scan_of(scene)
    low = scene.truth.parcels["L1"]
    pix = np.flatnonzero(sc.usable & (np.abs(sc.height - low["z_mm"]) < 15))
    top = scene.truth.parcels["H1"]["z_mm"]
    fraction, usable = face_fraction(sc, pix, np.full(pix.size, top), P.refine)
    assert np.median(fraction[usable]) < 0.05


def test_a_turn_is_kept_only_if_the_face_holds_more_of_its_pixels() -> None:
    rng = np.random.default_rng(3)
    u, v = rng.uniform(-200, 200, 2000), rng.uniform(-100, 100, 2000)
    c, s = np.cos(0.5), np.sin(0.5)
    p = np.column_stack([c * u - s * v, s * u + c * v])  # a 400x200 face turned by 0.5 rad
    half, area = np.array([200.0, 100.0]), np.full(2000, 20.0)
    assert _holds_more(p, area, half, np.zeros(2), 0.0, 0.5)
    assert not _holds_more(p, area, half, np.zeros(2), 0.5, 0.0)


def test_a_wall_is_seen_above_a_lower_neighbour_and_not_beside_a_taller_one() -> None:
    parcels = [
        *grid((300.0, 400.0, 380.0), 1, 1, 0.0, "H"),
        replace(grid((300.0, 400.0, 250.0), 1, 1, 0.0, "L")[0], center_mm=(900.0, 400.0)),
        replace(grid((300.0, 400.0, 500.0), 1, 1, 0.0, "T")[0], center_mm=(300.0, 400.0)),
    ]
    scene = hand_load(parcels, 9, tilt_deg=0.0, placement=(-700.0, 0.0, 0.0))
    sc = scan_of(scene)
    geom, kept, seen, nominal, (levels, faces) = levels_of(scene, sc)
    centers, yaws = (a[0] for a in place(geom, nominal.as_array()[None]))
    centers = np.array(
        [[scene.truth.parcels[i]["x_mm"], scene.truth.parcels[i]["y_mm"]] for i in scene.model.ids]
    )
    shadow, visible = wall_shadows(sc, faces, levels, centers, geom.yaws, kept)
    h = scene.model.ids.index("H1")
    # +u faces the camera (at x = 0, beyond L1): seen, down to L1's top; -u abuts the taller T1.
    assert shadow[h, 0] > 2.0 and visible[h, 0] == pytest.approx(130.0, abs=8.0)
    assert shadow[h, 1] == 0.0


def test_something_bright_on_the_bare_deck_is_an_object_tape_on_a_face_is_not() -> None:
    parcels = grid(WHITE, 1, 2, 0.0, "A")
    bright = Box((250.0, 0.0), (150.0, 150.0, 150.0), 0.0, 144.0, Surface(40.0))
    scene = hand_load(parcels, 10, extra=[bright], placement=(-250.0, 0.0, 0.0))
    sc = scan_of(scene)
    assert sc.saturated.sum() >= 4
    geom, kept, seen, nominal, _ = levels_of(scene, sc)
    centers = np.array(
        [[scene.truth.parcels[i]["x_mm"], scene.truth.parcels[i]["y_mm"]] for i in scene.model.ids]
    )
    yaws = np.zeros(len(centers))
    pallet = np.array([-250.0, 0.0])
    found = unexplained(sc, geom, centers, yaws, kept, kept, pallet, 0.0, P)
    assert found and found[0].area_mm2 >= P.verify.min_object_area_mm2
    assert np.hypot(found[0].x_mm - 250.0, found[0].y_mm) < 80.0
    assert discard_above_cloud(geom, sc.height[sc.usable], 0.08)[0].all()


@pytest.mark.parametrize("bulge", [0.0, 4.0, 8.0, -3.0])
def test_a_bulging_top_is_measured_at_its_rim(bulge: float) -> None:
    rng = np.random.default_rng(3)
    half = np.array([[200.0, 150.0], [100.0, 100.0]])
    group = np.repeat([0, 1], 300)
    u = rng.uniform(-1, 1, group.size) * half[group, 0]
    v = rng.uniform(-1, 1, group.size) * half[group, 1]
    dome = (1 - (u / half[group, 0]) ** 2) * (1 - (v / half[group, 1]) ** 2)
    rims = np.array([500.0, 740.0])
    z = rims[group] + bulge * dome + rng.normal(0.0, 1.0, u.size)
    z[:10] += 25.0  # a few stray points (an edge's mixed pixels) do not pull it
    h = rim_heights(group, 3, u, v, z, np.ones(u.size), np.vstack([half, half[1:]]))
    assert np.all(np.abs(h[:2] - rims) < 0.15 * abs(bulge) + 0.3)
    assert np.isnan(h[2])  # a face no point sees
    if bulge:
        assert abs(float(np.median(z[group == 0])) - 500.0) > 0.3 * abs(bulge)  # the median


@pytest.mark.parametrize("seed", [783, 863])
def test_a_bright_object_on_a_parcel_that_dazzles_the_camera_is_an_object(seed: int) -> None:
    # A foreign object close to the camera over-exposes: its top gives no distance, only its
    # rim gives raised points. Those and the over-exposed pixels they touch are one object.
    scene = draw(seed, "foreign_parcel")
    result = detect(scene.frame, scene.model, DEFAULT_PARAMS)
    assert scene.frame.z[scene.frame.z == -1].size >= 20  # the object is over-exposed
    codes = {(r.code.name, r.parcel) for r in result.reasons}
    assert ("PARCEL_UNSEEN", scene.truth.target) in codes
    assert ("UNEXPECTED_OBJECT", None) in codes


@pytest.mark.parametrize("seed", [27, 536])
def test_tape_beside_a_lone_raised_point_is_no_object(seed: int) -> None:
    # Clean loads whose over-exposed tape touches one to three raised (noisy) points.
    scene = draw(seed)
    result = detect(scene.frame, scene.model, DEFAULT_PARAMS)
    assert result.verdict is Verdict.OK, result.reasons
