"""The face fit's compiled kernel against its numpy path: the same detections, to 0.01 mm."""

from __future__ import annotations

import subprocess
import sys
from dataclasses import replace
from functools import cache
from types import SimpleNamespace

import numpy as np
import pytest
from scipy.signal import fftconvolve

from edge.detection import DEFAULT_PARAMS, DetectionParams, detect
from edge.detection.shared.frame import (
    fit_floor_plane,
    plane_scores,
    planes_through,
    refine_plane,
)
from edge.detection.shared.geometry import ModelGeometry, nominal_pose, place
from edge.detection.shared.heights import probe_heights
from edge.detection.shared.visibility import discard_above_cloud, plane_hits
from edge.detection.subpixel import kernel
from edge.detection.subpixel.coverage import face_fraction
from edge.detection.subpixel.faces import edge_rows, fit_faces
from edge.detection.subpixel.levels import Faces, build_levels
from edge.detection.subpixel.load import CELL_MM, _correlate, _observed, _raster, best_shift
from edge.detection.subpixel.moments import _owned_pixels, _visible_parts, moment_poses
from edge.detection.subpixel.rim import rim_heights
from edge.detection.subpixel.scan import Scan, scan_frame
from edge.detection.subpixel.sight import sight_pairs
from edge.detection.subpixel.walls import wall_points, wall_shadows
from edge.geometry import rect_corners, segments_hit_rect
from edge.model import visible_among
from edge.result import Detection
from edge.sim.loads import FAULTS, draw
from edge.sim.scenarios import SceneSpec, build
from edge.sim.stage import SimulatedScene

TOLERANCE_MM = 0.01
TOLERANCE_DEG = 0.001


@pytest.fixture(scope="module", autouse=True)
def compiled() -> None:
    assert kernel.load(), kernel.unavailable()
    assert kernel.loaded() and kernel.steps() is not None


@cache
def scenes() -> list[tuple[SimulatedScene, DetectionParams]]:
    """Load-space loads (clean and each fault), and the paper's scenes (a shifted, a turned
    parcel), on tuning seeds."""
    out = []
    for k, fault in enumerate([None, None, None, *FAULTS]):
        scene = draw(500 + k, fault=fault)
        refine = replace(DEFAULT_PARAMS.refine, modulation_hz=scene.truth.spec.pmd.modulation_hz)
        out.append((scene, replace(DEFAULT_PARAMS, refine=refine)))
    for spec in (SceneSpec(), SceneSpec(scenario="shift"), SceneSpec(scenario="rotate")):
        out.append((build(spec, 700 + len(out)), DEFAULT_PARAMS))
    return out


def fit_inputs(scene: SimulatedScene):  # type: ignore[no-untyped-def]
    """What the pipeline hands the face fit, the faces at the nominal load pose."""
    p = DEFAULT_PARAMS
    geom = ModelGeometry.from_model(scene.model)
    nominal = nominal_pose(geom, p.placement.center_mm, p.placement.yaw_deg)
    scan, _ = scan_frame(scene.frame, p.preprocess, p.refine)
    assert isinstance(scan, Scan)
    kept, _ = discard_above_cloud(geom, scan.height[scan.usable & ~scan.flying], p.coarse.upsilon)
    seen = visible_among(geom.covered_by, kept)
    levels, faces = build_levels(scan, geom, kept, seen, nominal, p)
    centers, yaws = (a[0] for a in place(geom, nominal.as_array()[None]))
    return scan, levels, faces, centers, yaws, seen & (faces.level >= 0)


def differences(a: Detection, b: Detection) -> tuple[float, float]:
    assert [p.id for p in a.parcels] == [p.id for p in b.parcels]
    mm, deg = 0.0, 0.0
    for p, q in zip(a.parcels, b.parcels, strict=True):
        mm = max(mm, abs(p.x_mm - q.x_mm), abs(p.y_mm - q.y_mm), abs(p.z_mm - q.z_mm))
        deg = max(deg, abs(p.yaw_deg - q.yaw_deg))
    return mm, deg


@pytest.mark.parametrize("k", range(len(FAULTS) + 6))
def test_compiled_detection_equals_numpy(k: int) -> None:
    scene, params = scenes()[k]
    fast = detect(scene.frame, scene.model, params)
    with kernel.numpy_path():
        assert kernel.steps() is None
        slow = detect(scene.frame, scene.model, params)
    assert kernel.steps() is not None
    assert fast.verdict == slow.verdict
    assert [p.present for p in fast.parcels] == [p.present for p in slow.parcels]
    assert fast.reasons == slow.reasons
    mm, deg = differences(fast, slow)
    assert mm <= TOLERANCE_MM and deg <= TOLERANCE_DEG


@pytest.mark.parametrize("rigid", [True, False])
def test_compiled_steps_move_faces_as_numpy_does(rigid: bool) -> None:
    """One fit from poses well off the truth, so the steps (and their clipping) do work."""
    scan, levels, faces, centers, yaws, present = fit_inputs(build(SceneSpec(), 711))
    start_c, start_y = centers + np.array([12.0, -7.0]), yaws + np.radians(2.0)
    fast = fit_faces(scan, levels, faces, start_c, start_y, present, present, rigid, 12,
                     DEFAULT_PARAMS.refine)  # fmt: skip
    with kernel.numpy_path():
        slow = fit_faces(scan, levels, faces, start_c, start_y, present, present, rigid, 12,
                         DEFAULT_PARAMS.refine)  # fmt: skip
    assert fast[2] == slow[2] > 0
    assert np.abs(fast[0] - start_c).max() > 1.0  # the faces moved
    np.testing.assert_allclose(fast[0], slow[0], atol=1e-6)
    np.testing.assert_allclose(fast[1], slow[1], atol=1e-9)


def test_one_frame_detection_does_not_import_numba() -> None:
    """A one-off process (``edge detect``) starts without numba: it runs the numpy path."""
    code = (
        "import sys\n"
        "from edge.detection import detect\n"
        "from edge.sim.scenarios import SceneSpec, build\n"
        "s = build(SceneSpec(), 3)\n"
        "assert detect(s.frame, s.model).parcels\n"
        "assert 'numba' not in sys.modules, 'numba imported'\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)


def test_compiled_local_equals_numpy() -> None:
    rng = np.random.default_rng(5)
    points = rng.normal(0, 500, (40, 2))
    centers, yaws = rng.normal(0, 400, (6, 2)), rng.uniform(-3, 3, 6)
    fast = kernel.local(points, centers, yaws)
    with kernel.numpy_path():
        slow = kernel.local(points, centers, yaws)
    assert slow[0] is not fast[0]
    np.testing.assert_allclose(fast[0], slow[0], rtol=0, atol=1e-9)
    np.testing.assert_allclose(fast[1], slow[1], rtol=0, atol=1e-9)
    one = kernel.local(points, centers[None, 0], np.array([yaws[0]]))  # one face, as load.py asks
    np.testing.assert_allclose(one[0][:, 0], fast[0][:, 0], rtol=0, atol=1e-9)


def test_compiled_sight_pairs_equal_numpy() -> None:
    """Pixels under boxes of every turn, some rays straight down (parallel to no slab, and to
    both), faces low and high: the same (face, pixel) pairs, in the same order."""
    rng = np.random.default_rng(6)
    k_n, n = 600, 7
    dirs = np.column_stack([rng.normal(0, 0.25, (k_n, 2)), -np.ones(k_n)])
    dirs[:50, :2] = 0.0  # straight down: a segment of length 0
    dirs[50:100, 0] = 0.0  # along y only
    camera = np.array([30.0, -20.0, 3000.0])
    scan = SimpleNamespace(camera=camera, direction=dirs)
    plane = 400.0
    hit = camera[:2] + (plane - camera[2]) / dirs[:, 2:] * dirs[:, :2]
    slope = dirs[:, :2] / dirs[:, 2:]
    half = rng.uniform(50, 300, (n, 2))
    half[0] = 1.0  # shrunk to nothing: blocks no ray
    centers, yaws = rng.normal(0, 300, (n, 2)), rng.uniform(-3, 3, n)
    yaws[1] = 0.0
    tops, bases = rng.uniform(600, 1500, n), rng.uniform(0, 500, n)
    tops[2] = tops[3] + 0.5  # within HIGHER_MM: does not hide it
    solid = np.ones(n, dtype=bool)
    solid[4] = False  # not there: hides nothing
    which = np.array([5, 3, 0, 6, 2])
    pixels = np.arange(k_n)
    args = (hit, slope, pixels, which, tops[which] - plane, half, bases, tops, centers, yaws, solid)
    fast = sight_pairs(scan, *args)  # type: ignore[arg-type]
    with kernel.numpy_path():
        slow = sight_pairs(scan, *args)  # type: ignore[arg-type]
    assert 50 < slow.slot.size < which.size * k_n // 2  # some pairs, some rays blocked
    assert len(set(slow.slot)) >= 3  # (face 0 is too small for any pixel)
    np.testing.assert_array_equal(fast.slot, slow.slot)
    np.testing.assert_array_equal(fast.index, slow.index)
    np.testing.assert_allclose(fast.u, slow.u, rtol=0, atol=1e-9)
    np.testing.assert_allclose(fast.v, slow.v, rtol=0, atol=1e-9)
    hidden = sight_pairs(scan, *args[:-1], np.zeros(n, dtype=bool))  # type: ignore[arg-type]
    assert hidden.slot.size > fast.slot.size  # nothing solid: no ray blocked


def test_compiled_level_score_equals_the_fft_correlation() -> None:
    """Every level of the load-space scenes, the faces turned and shifted off their pixels:
    the compiled raster, binning and run sums, and the numpy path's FFT, against _raster,
    _observed and scipy's fftconvolve."""
    from edge.detection.subpixel import compiled as kernels  # noqa: PLC0415

    rng = np.random.default_rng(9)
    checked = 0
    for scene, _ in scenes():
        _, levels, faces, centers, yaws, seen = fit_inputs(scene)
        for li, lv in enumerate(levels):
            mine = np.flatnonzero(seen & (faces.level == li))
            if mine.size == 0 or not lv.on_face.any():
                continue
            c = centers[mine] + rng.normal(0, 60, 2)
            y = yaws[mine] + rng.normal(0, 0.2)
            corners = rect_corners(c, 2 * faces.half[mine], y).reshape(-1, 2)
            lo = corners.min(axis=0)
            shape = np.ceil((corners.max(axis=0) - lo) / CELL_MM).astype(int) + 1
            margin = 15
            template = _raster(c, faces.half[mine], y, lo, shape)
            observed = _observed(lv, lo - margin * CELL_MM, shape + 2 * margin)
            slow = fftconvolve(observed, template[::-1, ::-1], mode="valid")
            fast, covered, cells = kernels.level_score(
                c, faces.half[mine].copy(), y, lo, int(shape[0]), int(shape[1]),
                lv.hit[lv.on_face], lv.area[lv.on_face], margin, CELL_MM,
            )  # fmt: skip
            assert cells == template.sum() > 0
            assert covered == pytest.approx(observed.sum(), rel=1e-12)
            assert slow.max() > 0.5 * covered  # the faces lie over many of their pixels
            np.testing.assert_allclose(fast, slow, rtol=0, atol=1e-6 * slow.max())
            ours = _correlate(observed, template)  # the numpy path's, on numpy's FFT
            np.testing.assert_allclose(ours, slow, rtol=0, atol=1e-6 * slow.max())
            checked += 1
    assert checked >= 10


def test_compiled_scan_equals_numpy() -> None:
    """Every pixel's labels, ray, point, neighbourhood, extremes and step flags (nans where
    numpy has them; the ground frame's matrix products round in another order)."""
    p = DEFAULT_PARAMS
    for scene, _ in scenes():
        fast, _ = scan_frame(scene.frame, p.preprocess, p.refine)
        with kernel.numpy_path():
            slow, _ = scan_frame(scene.frame, p.preprocess, p.refine)
        assert isinstance(fast, Scan) and isinstance(slow, Scan)
        assert slow.flying_count > 0 and slow.nb_step.any() and np.isnan(slow.nb_height).any()
        for name in ("usable", "flying", "nb_step", "saturated"):
            np.testing.assert_array_equal(getattr(fast, name), getattr(slow, name), name)
        for name in ("range_mm", "height", "xy", "direction", "ray_length", "pitch", "nb_height",
                     "nb_amp", "low", "high", "amp_low", "amp_high", "sigma"):  # fmt: skip
            np.testing.assert_allclose(getattr(fast, name), getattr(slow, name), 1e-12, 1e-9,
                                       err_msg=name)  # fmt: skip


def test_compiled_rays_and_footprints_equal_numpy() -> None:
    """Scan's ray methods on every pixel (those without a point too), planes low and high."""
    scene, _ = scenes()[0]
    scan, *_ = fit_inputs(scene)
    pixels = np.arange(scan.usable.size)
    h = np.random.default_rng(4).uniform(-50, 1500, pixels.size)
    calls = (
        lambda: scan.plane_hits(pixels, h), lambda: scan.slopes(pixels),
        lambda: scan.footprints(pixels, h), lambda: scan.areas(pixels, h),
        lambda: scan.ranges_at(pixels, h),
    )  # fmt: skip
    for call in calls:
        fast = call()
        with kernel.numpy_path():
            slow = call()
        fast, slow = (r if isinstance(r, tuple) else (r,) for r in (fast, slow))
        for a, b in zip(fast, slow, strict=True):
            assert np.all(np.isfinite(b)) and np.ptp(b) > 0.1  # (slopes: tangents)
            np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-9)


def test_compiled_floor_plane_scores_and_refit_equal_numpy() -> None:
    """Hypotheses through a load's points, scored and refined as the numpy path does."""
    from edge.detection.subpixel import compiled as kernels  # noqa: PLC0415

    scene, _ = scenes()[0]
    f = scene.frame
    cloud = 1000.0 * np.column_stack([f.x.reshape(-1), f.y.reshape(-1), f.z.reshape(-1)]).astype(
        float
    )
    cloud = cloud[np.isfinite(cloud).all(axis=1) & (cloud[:, 2] > 0)]
    rng = np.random.default_rng(3)
    normals = rng.normal(0, 0.05, (40, 3)) + [0.0, 0.0, -1.0]
    normals /= np.linalg.norm(normals, axis=1)[:, None]
    offsets = np.median(cloud[:, 2]) + rng.normal(0, 200, 40)
    idx = rng.integers(0, len(cloud), (48, 3))
    drawn = kernels.plane_hypotheses(cloud, idx, 0.95), planes_through(cloud, idx, 0.95)
    assert 5 < drawn[1][0].shape[0] < 48  # some hypotheses tilted too far, some not
    for a, b in zip(*drawn, strict=True):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-9)
    fast = kernels.plane_scores(cloud, normals, offsets, 10.0, 30.0)
    slow = plane_scores(cloud, normals, offsets, 10.0, 30.0)
    assert slow[0].max() > 100 and 0 < slow[1].mean() < 1  # some planes hold many points
    np.testing.assert_array_equal(fast[0], slow[0])
    np.testing.assert_allclose(fast[1], slow[1], rtol=0, atol=1e-12)
    floor = fit_floor_plane(cloud, DEFAULT_PARAMS.preprocess, np.random.default_rng(0))
    assert floor is not None
    start = floor[0] + [0.002, -0.001, 0.0]  # a hypothesis near the floor, refined onto it
    refined = refine_plane(cloud, start, floor[1] + 3.0, 10.0)
    assert refined is not None and refined[2] > 300
    normal, offset, count = kernels.refine_plane(cloud, start, floor[1] + 3.0, 10.0)
    assert count == refined[2]
    np.testing.assert_allclose(normal, refined[0], rtol=0, atol=1e-12)
    assert offset == pytest.approx(refined[1], abs=1e-9)
    assert kernels.refine_plane(cloud, start, 1e6, 10.0)[2] < 3  # no point near it


def test_a_wall_abutted_edge_to_edge_is_hidden_whatever_the_rounding() -> None:
    """Parcels packed edge to edge: one of a wall's three probes lies exactly on the
    neighbour's edge. Moved by 1e-12 mm either way, the neighbour still hides the wall, in
    both paths (without the touch margin rounding decided, and the two paths disagreed on
    two loads in a thousand of the load space)."""
    scene = draw(520)
    scan, _ = scan_frame(scene.frame, DEFAULT_PARAMS.preprocess, DEFAULT_PARAMS.refine)
    assert isinstance(scan, Scan)
    # A's +u wall probes at x = 230 (30 mm out), y = -75, 0, 75; B spans y = -75 .. 275.
    faces = Faces(
        np.array([[200.0, 150.0], [200.0, 175.0]]), np.array([0, 0]),
        np.array([300.0, 300.0]), np.array([500.0, 500.0]),
    )  # fmt: skip
    yaws, present = np.zeros(2), np.ones(2, dtype=bool)
    for nudge in (-1e-12, 0.0, 1e-12):
        centers = np.array([[0.0, 0.0], [400.0, 100.0 + nudge]])
        fast = wall_shadows(scan, faces, [], centers, yaws, present)
        with kernel.numpy_path():
            slow = wall_shadows(scan, faces, [], centers, yaws, present)
        assert fast[1][0, 0] == slow[1][0, 0] == 0.0, nudge  # A's +u wall: hidden by B
        assert fast[1][0, 1] == slow[1][0, 1] == 300.0  # A's -u wall: nothing beyond it
    centers = np.array([[0.0, 0.0], [400.0, 101.0]])  # B 1 mm short of the probe: seen
    assert wall_shadows(scan, faces, [], centers, yaws, present)[1][0, 0] == 300.0


def test_compiled_walls_equal_numpy() -> None:
    """Seen walls (their shadows and heights) and the points on them, faces moved about."""
    rng = np.random.default_rng(8)
    shadows_seen = points_seen = 0
    for scene, _ in scenes():
        scan, levels, faces, centers, yaws, present = fit_inputs(scene)
        centers = centers + rng.normal(0, 5, centers.shape)
        surfaces = np.unique(np.concatenate([[0.0], faces.height[present], faces.base[present]]))
        args = (scan, faces, levels, centers, yaws, present)
        fast = wall_shadows(*args)
        with kernel.numpy_path():
            slow = wall_shadows(*args)
        for a, b in zip(fast, slow, strict=True):
            np.testing.assert_allclose(a, b, rtol=0, atol=1e-9)
        rest = (*fast, present, DEFAULT_PARAMS.refine, surfaces)
        got = wall_points(*args[:-1], *rest)
        with kernel.numpy_path():
            want = wall_points(*args[:-1], *rest)
        for a, b in zip(got, want, strict=True):
            np.testing.assert_allclose(a, b, rtol=0, atol=1e-9)
        shadows_seen += int((slow[0] > 0).sum())
        points_seen += want[0].size
    assert shadows_seen > 20 and points_seen > 20


def test_compiled_rays_over_boxes_equal_segments_hit_rect() -> None:
    """Rays over boxes of every turn, some straight down (parallel to no slab, and to both)."""
    from edge.detection.subpixel import compiled as kernels  # noqa: PLC0415

    rng = np.random.default_rng(6)
    camera = np.array([30.0, -20.0, 3000.0])
    dirs = np.column_stack([rng.normal(0, 0.25, (500, 2)), -np.ones(500)])
    dirs[:50, :2] = 0.0  # straight down: a segment of length 0
    dirs[50:100, 0] = 0.0  # along y only
    n = 7
    half = rng.uniform(50, 300, (n, 2))
    half[0] = 0.0  # no footprint: blocks no ray
    centers, yaws = rng.normal(0, 400, (n, 2)), rng.uniform(-3, 3, n)
    yaws[1] = 0.0
    tops, bases = rng.uniform(600, 1500, n), rng.uniform(0, 500, n)
    fast = kernels.rays_over_boxes(camera, dirs, bases, tops, centers, half, np.cos(yaws),
                                   np.sin(yaws))  # fmt: skip
    top = plane_hits(camera, dirs[None], tops[:, None])
    base = plane_hits(camera, dirs[None], bases[:, None])
    slow = segments_hit_rect(top, base, centers[:, None], 2 * half[:, None], yaws[:, None])
    assert 50 < slow.any(axis=0).sum() < 450  # some rays blocked, some not
    np.testing.assert_array_equal(fast, slow.any(axis=0))


def test_compiled_moments_equal_numpy() -> None:
    """Faces started off their pixels (moved 40-80 mm, turned 10-30 degrees): the moments
    move and turn them alike on both paths, and do move some."""
    rng = np.random.default_rng(12)
    moved = turned = 0
    for scene, _ in scenes():
        scan, levels, faces, centers, yaws, present = fit_inputs(scene)
        off = centers + rng.uniform(40, 80, centers.shape) * rng.choice([-1, 1], centers.shape)
        twist = yaws + np.radians(rng.uniform(10, 30, yaws.shape))
        which = np.flatnonzero(present)
        args = (scan, levels, faces, off, twist, present, which, 60.0, np.radians(45.0))
        fast = moment_poses(*args)
        with kernel.numpy_path():
            slow = moment_poses(*args)
        np.testing.assert_allclose(fast[0], slow[0], rtol=0, atol=1e-6)
        np.testing.assert_allclose(fast[1], slow[1], rtol=0, atol=1e-9)
        moved += int((np.hypot(*(slow[0] - off).T) > 1.0).sum())
        turned += int((np.abs(slow[1] - twist) > 0.01).sum())
    assert moved > 10 and turned > 3


def test_compiled_rim_heights_equal_numpy() -> None:
    """Bulging tops with stray points, a face whose points all lie beyond the trim after the
    first fit, and one without points."""
    rng = np.random.default_rng(3)
    half = np.array([[200.0, 150.0], [100.0, 100.0], [150.0, 150.0], [80.0, 60.0]])
    group = np.repeat([0, 1, 2], 300)
    u = rng.uniform(-1, 1, group.size) * half[group, 0]
    v = rng.uniform(-1, 1, group.size) * half[group, 1]
    dome = (1 - (u / half[group, 0]) ** 2) * (1 - (v / half[group, 1]) ** 2)
    z = np.array([500.0, 740.0, 300.0])[group] + 6.0 * dome + rng.normal(0.0, 1.0, u.size)
    z[:10] += 25.0
    z[group == 2] = np.where(rng.random(300) < 0.5, 250.0, 350.0)  # two surfaces, no rim
    sigma = rng.uniform(0.3, 2.0, u.size)
    fast = rim_heights(group, 4, u, v, z, sigma, half)
    with kernel.numpy_path():
        slow = rim_heights(group, 4, u, v, z, sigma, half)
    assert np.isfinite(slow[:3]).all() and np.isnan(slow[3])
    np.testing.assert_allclose(fast, slow, rtol=0, atol=1e-9)


def test_compiled_probe_heights_equal_numpy() -> None:
    """Faces at the heights their points show, and some thought 60 mm off (remeasured, moved
    to the surface there, or kept): the compiled probe gives numpy's heights."""
    from edge.detection.subpixel import _PROBE_CONSTANTS  # noqa: PLC0415
    from edge.detection.subpixel import compiled as kernels  # noqa: PLC0415

    changed = 0
    for scene, _ in scenes():
        scan, _, faces, centers, yaws, present = fit_inputs(scene)
        solid = np.flatnonzero(scan.usable & ~scan.flying)
        which = np.flatnonzero(present)
        guess = faces.height.copy()
        guess[which[::2]] += 60.0
        args = (scan.xy[solid], scan.height[solid], scan.slopes(solid), centers, yaws,
                faces.half, guess, faces.base, which, 8.0, scan.sigma[solid])  # fmt: skip
        slow = probe_heights(*args)
        fast = kernels.probe_heights(*args, _PROBE_CONSTANTS)
        np.testing.assert_allclose(fast, slow, rtol=0, atol=1e-9)
        changed += int((np.abs(slow - guess) > 1.0).sum())
    assert changed > 10


def test_no_detection_compiles_anything() -> None:
    """Every kernel keeps the one compiled type that load() made: a cycle that met another
    (a read-only or strided array) would pay for compiling it."""
    from edge.detection.subpixel import compiled as kernels  # noqa: PLC0415

    for scene, params in scenes():
        detect(scene.frame, scene.model, params)
    names = [n for n, obj in vars(kernels).items() if hasattr(obj, "signatures") and n[0] != "_"]
    assert len(names) >= 15 and "gn_steps" in names and "wall_points" in names
    for name in names:
        assert len(getattr(kernels, name).signatures) == 1, name


@pytest.mark.parametrize("modulation_hz", [0.0, 20e6])
def test_compiled_face_fraction_equals_numpy(modulation_hz: float) -> None:
    """Every usable pixel of a load, at a level and in a band, with and without surfaces."""
    scene = draw(520)
    params = replace(DEFAULT_PARAMS.refine, modulation_hz=modulation_hz)
    scan, _ = scan_frame(scene.frame, DEFAULT_PARAMS.preprocess, params)
    assert isinstance(scan, Scan)
    pixels = np.flatnonzero(scan.usable)
    level = float(ModelGeometry.from_model(scene.model).tops.max())
    surfaces = np.array([0.0, 144.0, level - 200.0])
    for band, surf in [(None, None), ((level - 15.0, level + 10.0), surfaces), (None, surfaces)]:
        h = np.full(pixels.size, level)
        fast = face_fraction(scan, pixels, h, params, surf, band)
        with kernel.numpy_path():
            slow = face_fraction(scan, pixels, h, params, surf, band)
        np.testing.assert_array_equal(fast[1], slow[1])
        assert 0.05 < slow[0][slow[1]].mean() < 0.95  # faces and background both seen
        np.testing.assert_allclose(fast[0], slow[0], rtol=0, atol=1e-12)


def test_compiled_levels_equal_numpy() -> None:
    """Every level's fields, the load's scenes (holes where tape is, several levels mixed)."""
    p = DEFAULT_PARAMS
    holes = bands = mixed = 0
    for scene, _ in scenes():
        scan, _ = scan_frame(scene.frame, p.preprocess, p.refine)
        assert isinstance(scan, Scan)
        geom = ModelGeometry.from_model(scene.model)
        nominal = nominal_pose(geom, p.placement.center_mm, p.placement.yaw_deg)
        kept, _ = discard_above_cloud(
            geom, scan.height[scan.usable & ~scan.flying], p.coarse.upsilon
        )
        seen = visible_among(geom.covered_by, kept)
        fast, fast_faces = build_levels(scan, geom, kept, seen, nominal, p)
        with kernel.numpy_path():
            slow, slow_faces = build_levels(scan, geom, kept, seen, nominal, p)
        np.testing.assert_array_equal(fast_faces.level, slow_faces.level)
        assert len(fast) == len(slow)
        for a, b in zip(fast, slow, strict=True):
            assert (a.height, a.band, a.pitch) == (b.height, b.band, b.pitch)
            for name in ("pixels", "on_face", "region", "region_usable"):
                np.testing.assert_array_equal(getattr(a, name), getattr(b, name), name)
            for name in ("hit", "slope", "e_col", "e_row", "fraction", "area", "region_hit",
                         "region_slope", "region_fraction", "holes_hit", "holes_area"):  # fmt: skip
                np.testing.assert_allclose(getattr(a, name), getattr(b, name), 1e-12, 1e-9,
                                           err_msg=name)  # fmt: skip
            holes += b.holes_hit.shape[0]
            bands += b.band[0] < b.band[1]
            mixed += int(((b.fraction > 0) & (b.fraction < 1)).sum())
    assert holes > 0 and bands > 0 and mixed > 0  # tape, mixed heights, edge pixels


def test_compiled_edge_rows_equal_numpy() -> None:
    """The face fit's rows and pairs, field by field: faces moved about, some standing still,
    every level (several levels in the mixed loads)."""
    rng = np.random.default_rng(9)
    levels_seen = pairs = 0
    for scene, _ in scenes():
        scan, levels, faces, centers, yaws, present = fit_inputs(scene)
        centers = centers + rng.normal(0, 5, centers.shape)
        moving = present & (rng.random(present.size) < 0.8)
        shadows, _ = wall_shadows(scan, faces, levels, centers, yaws, present)
        args = (levels, faces, centers, yaws, present, moving, shadows, 15.0, DEFAULT_PARAMS.refine)
        fast = edge_rows(*args)
        with kernel.numpy_path():
            slow = edge_rows(*args)
        assert fast.n_rows == slow.n_rows
        for name in ("pair_row", "face"):
            np.testing.assert_array_equal(getattr(fast, name), getattr(slow, name), name)
        for name in ("hx", "hy", "ecx", "ecy", "erx", "ery", "half", "fraction"):
            np.testing.assert_allclose(getattr(fast, name), getattr(slow, name), 0, 1e-9, name)
        levels_seen += len(set(faces.level[slow.face]))
        pairs += slow.face.size
    assert levels_seen > len(scenes()) and pairs > 1000


def test_compiled_moment_inputs_equal_numpy() -> None:
    """Each level's face pixels and inner holes, which face owns each, and each face's visible
    part: faces moved about (pixels change hands, some lie beyond every face's reach)."""
    rng = np.random.default_rng(10)
    holes = unowned = seen = 0
    for scene, _ in scenes():
        scan, levels, faces, centers, yaws, present = fit_inputs(scene)
        centers = centers + rng.normal(0, 30, centers.shape)
        for li, lv in enumerate(levels):
            members = np.flatnonzero(present & (faces.level == li))
            if members.size == 0:
                continue
            args = (scan, lv, faces, members, centers, yaws, 100.0)
            fast = _owned_pixels(*args)
            with kernel.numpy_path():
                slow = _owned_pixels(*args)
            np.testing.assert_allclose(fast[0], slow[0], 0, 1e-9)
            np.testing.assert_allclose(fast[1], slow[1], 0, 1e-9)
            np.testing.assert_array_equal(fast[2], slow[2])
            np.testing.assert_array_equal(fast[3], slow[3])
            holes += slow[0].shape[0] - int(lv.on_face.sum())
            unowned += int((~slow[3]).sum())
            parts = (scan, lv, faces, members, centers, yaws, present)
            got = _visible_parts(*parts)
            with kernel.numpy_path():
                want = _visible_parts(*parts)
            for (at, area), (want_at, want_area) in zip(got, want, strict=True):
                np.testing.assert_allclose(at, want_at, 0, 1e-9)
                assert area == pytest.approx(want_area, rel=1e-12, abs=1e-9)
                seen += want_area > 0
    assert holes > 0 and unowned > 0 and seen > 20


def test_compiled_scan_labels_equal_numpy() -> None:
    """The fused labels (compiled.scan_labels): camera points, spikes, flying pixels, ranges
    and the solid points, against label_pixels (spikes added to each frame)."""
    from edge.detection.shared.frame import frame_counts  # noqa: PLC0415
    from edge.detection.subpixel import compiled as kernels  # noqa: PLC0415
    from edge.detection.subpixel.scan import label_pixels  # noqa: PLC0415
    from edge.frame import OVEREXPOSED, UNDEREXPOSED  # noqa: PLC0415

    p = DEFAULT_PARAMS.refine
    rng = np.random.default_rng(11)
    for scene, _ in scenes():
        f = scene.frame
        x, y = f.x.reshape(-1).astype(float), f.y.reshape(-1).astype(float)
        z = f.z.reshape(-1).astype(float)
        spiked = rng.choice(np.flatnonzero(frame_counts(f)[0]), 50, replace=False)
        z[spiked[:30]] = np.abs(z[spiked[:30]] + rng.choice([-0.4, 0.4], 30))
        z[spiked[30:40]], z[spiked[40:]] = OVEREXPOSED, UNDEREXPOSED
        valid = np.isfinite(z) & (z > 0)
        cam = 1000.0 * np.stack([x, y, z], axis=1)
        with kernel.numpy_path():
            usable, flying, rng_mm = label_pixels(cam, valid, f.shape, p)
        out = kernels.scan_labels(
            x, y, z, *f.shape, p.spike_mm, p.flying_step_mm, float(OVEREXPOSED),
            float(UNDEREXPOSED),
        )  # fmt: skip
        assert flying.any() and (valid & ~usable).sum() >= 10  # flying pixels and spikes met
        np.testing.assert_array_equal(out[0], cam)
        for got, want in zip(out[1:4], (valid, usable, flying), strict=True):
            np.testing.assert_array_equal(got, want)
        np.testing.assert_allclose(out[4], rng_mm, rtol=1e-15, atol=0)
        np.testing.assert_array_equal(out[5], cam[usable & ~flying])
        np.testing.assert_array_equal(out[6], z == OVEREXPOSED)
        counts = [valid.sum(), (z == OVEREXPOSED).sum(), (z == UNDEREXPOSED).sum()]
        assert list(out[7]) == [*counts, (valid & ~usable).sum()]


@pytest.mark.parametrize("points", [800, 100000])
def test_compiled_floor_plane_equals_numpy(points: int) -> None:
    """floor_plane on a load's solid points (a sample of them, or all of them scored on a
    draw of MAX_SCORE_POINTS): the same draws, the same plane and inlier count."""
    from edge.detection.subpixel.scan import floor_plane  # noqa: PLC0415

    pre, refine = DEFAULT_PARAMS.preprocess, replace(DEFAULT_PARAMS.refine, ransac_points=points)
    for scene, _ in scenes()[:4]:
        f = scene.frame
        cloud = 1000.0 * np.column_stack([f.x.reshape(-1), f.y.reshape(-1), f.z.reshape(-1)])
        cloud = cloud[np.isfinite(cloud).all(axis=1) & (cloud[:, 2] > 0)].astype(float)
        cloud = np.concatenate([cloud, cloud + [0.5, -0.5, 1.0]])  # more than 4000 points
        fast = floor_plane(cloud, pre, refine)
        with kernel.numpy_path():
            slow = floor_plane(cloud, pre, refine)
        assert fast is not None and slow is not None and slow[2] > 1000
        assert fast[2] == slow[2]
        np.testing.assert_allclose(fast[0], slow[0], rtol=0, atol=1e-12)
        assert fast[1] == pytest.approx(slow[1], abs=1e-9)
    tilted = replace(pre, max_tilt_deg=0.0)  # no hypothesis upright enough: no floor
    assert floor_plane(cloud, tilted, refine) is None


def test_compiled_edge_turn_equals_numpy() -> None:
    """edge_yaw (compiled.edge_turn) on every scene from nominal turns near and far, and on
    the scenes roughened (edges every way: votes that often disagree)."""
    from edge.detection.subpixel.load import edge_yaw  # noqa: PLC0415

    found = beyond = disagree = 0
    rng = np.random.default_rng(13)
    for scene, params in scenes():
        scan, *_ = fit_inputs(scene)
        rough = replace(scan, height=scan.height + rng.normal(0, 200, scan.height.shape))
        nominal = nominal_pose(ModelGeometry.from_model(scene.model), (0.0, 0.0), 0.0)
        for yaw in (-0.5, -0.1, 0.0, 0.05, 0.3, 0.7):
            for seen in (scan, rough):
                start = replace(nominal, yaw=yaw)
                fast = edge_yaw(seen, start, params)
                with kernel.numpy_path():
                    slow = edge_yaw(seen, start, params)
                assert (fast is None) == (slow is None)
                if slow is not None:
                    found += 1
                    assert fast == pytest.approx(slow, abs=1e-9)
                elif seen is scan:
                    beyond += 1
                elif yaw == 0.0:
                    disagree += 1
    assert found >= 10 and beyond >= 5 and disagree >= 3


def test_compiled_load_shift_and_pose_equal_numpy() -> None:
    """load_translation (compiled.load_shift) and pose_from (compiled.pose_move) from starts
    shifted and turned off the nominal pose, with faces moved about."""
    from edge.detection.subpixel.load import load_translation, pose_from  # noqa: PLC0415

    rng = np.random.default_rng(12)
    p = DEFAULT_PARAMS
    shifted = 0
    for scene, _ in scenes():
        _, levels, faces, centers, yaws, seen = fit_inputs(scene)
        geom = ModelGeometry.from_model(scene.model)
        nominal = nominal_pose(geom, p.placement.center_mm, p.placement.yaw_deg)
        for _ in range(4):
            dx, dy = rng.normal(0, 80, 2)
            start = replace(nominal, x=nominal.x + dx, y=nominal.y + dy,
                            yaw=nominal.yaw + rng.normal(0, 0.05))  # fmt: skip
            fast = load_translation(levels, faces, geom, seen, start, p)
            with kernel.numpy_path():
                slow = load_translation(levels, faces, geom, seen, start, p)
            assert fast == slow
            shifted += slow != start
            moved_c = centers + rng.normal(0, 10, centers.shape)
            moved_y = yaws + rng.normal(0, 0.02, yaws.shape)
            for kept in (seen, np.zeros_like(seen)):
                fast_pose = pose_from(geom, start, moved_c, moved_y, kept)
                with kernel.numpy_path():
                    slow_pose = pose_from(geom, start, moved_c, moved_y, kept)
                np.testing.assert_allclose(fast_pose.as_array(), slow_pose.as_array(),
                                           rtol=0, atol=1e-9)  # fmt: skip
                assert kept.any() or fast_pose == start
    assert shifted >= 20


def test_best_shift_takes_the_least_of_equal_scores_in_both_paths() -> None:
    """The translation's peak: the highest score to a thousandth within the search, of equal
    ones the least shift, of equally far ones the first in row order. Made cases with
    their answers, then grids full of ties: the compiled choice is the numpy one."""
    from edge.detection.subpixel.compiled.load import best_shift as compiled  # noqa: PLC0415

    margin, cell, search = 4, 5.0, 20.0
    centre = (margin, margin)

    def grid(cells: dict[tuple[int, int], float]) -> np.ndarray:
        score = np.zeros((2 * margin + 1, 2 * margin + 1))
        for (i, j), value in cells.items():
            score[centre[0] + i, centre[1] + j] = value
        return score

    cases = [
        ({(2, -1): 7.0}, (10.0, -5.0)),  # one peak
        ({(4, 4): 99.0, (1, 1): 3.0}, (5.0, 5.0)),  # the corner lies beyond the search
        ({(1, 0): 6.0, (0, 1): 6.0, (-1, 0): 6.0, (2, 2): 6.0}, (-5.0, 0.0)),  # first in row order
        ({(0, 0): 5.0, (3, 0): 5.0004}, (0.0, 0.0)),  # equal to a thousandth: the least
        ({(0, 0): 5.0, (3, 0): 5.002}, (15.0, 0.0)),  # higher by more: the far one
    ]
    for cells, expected in cases:
        score = grid(cells)
        assert best_shift(score, margin, cell, search) == expected
        assert compiled(score, margin, cell, search) == expected
    rng = np.random.default_rng(13)
    for _ in range(300):
        score = rng.integers(0, 3, (2 * margin + 1, 2 * margin + 1)) + rng.choice(
            [0.0, 1e-4, 4e-3], (2 * margin + 1, 2 * margin + 1)
        )
        assert compiled(score, margin, cell, search) == best_shift(score, margin, cell, search)


def _verify_inputs(scene: SimulatedScene, rng: np.random.Generator):  # type: ignore[no-untyped-def]
    """fit_inputs, the faces moved 25 mm and turned some 3 degrees off their parcels."""
    scan, levels, faces, centers, yaws, seen = fit_inputs(scene)
    centers = centers + rng.normal(0, 25, centers.shape)
    yaws = yaws + rng.normal(0, 0.05, yaws.shape)
    return scan, levels, faces, centers, yaws, seen


def test_compiled_unexplained_equals_numpy() -> None:
    """Load-space scenes, the faces off their parcels (raised points beside them, flying ones
    among them), some parcels solid or fitted at random and over-exposed pixels strewn over
    the scene (glare over the deck, dazzled rims): the same blobs. With no area too small,
    every unexplained pixel is in one, so a wrong point changes a blob."""
    from edge.detection.subpixel.unexplained import unexplained  # noqa: PLC0415

    rng = np.random.default_rng(11)
    verify = replace(DEFAULT_PARAMS.verify, min_object_area_mm2=0.0)
    params = replace(DEFAULT_PARAMS, verify=verify)
    pixels = flying = saturated = 0
    for scene, _ in scenes():
        scan, _, faces, centers, yaws, seen = _verify_inputs(scene, rng)
        scan = replace(scan, saturated=scan.saturated | (rng.random(scan.saturated.size) < 0.05))
        geom = ModelGeometry.from_model(scene.model)
        p = DEFAULT_PARAMS.placement
        nominal = nominal_pose(geom, p.center_mm, p.yaw_deg)
        pallet, _ = place(geom, nominal.as_array()[None], geom.pallet_center[None])
        solid = seen | (rng.random(seen.size) < 0.3)
        fitted = seen & (rng.random(seen.size) < 0.8)
        args = (scan, geom, centers, yaws, solid, fitted, pallet[0, 0], nominal.yaw, params,
                faces.height)  # fmt: skip
        fast = unexplained(*args)
        with kernel.numpy_path():
            slow = unexplained(*args)
        assert len(fast) == len(slow)
        for a, b in zip(fast, slow, strict=True):
            assert a.members is not None and b.members is not None
            np.testing.assert_array_equal(a.members, b.members)
            np.testing.assert_allclose(a.points, b.points, rtol=0, atol=1e-9)  # type: ignore[arg-type]
            assert a.area_mm2 == pytest.approx(b.area_mm2, rel=1e-12)
            assert a.height_above_mm == pytest.approx(b.height_above_mm, abs=1e-9)
            pixels += b.members.size
            flying += int(scan.flying[b.members].sum())
            saturated += int(scan.saturated[b.members].sum())
    assert pixels > 500 and flying > 20 and saturated > 20


def test_compiled_presence_equals_numpy() -> None:
    """Load-space scenes, the faces off their parcels and some of the others solid at random
    (hiding parts of lower faces), the lenient and the strict test: the same counts, support,
    verdicts and rim heights."""
    from edge.detection.subpixel.presence import presence  # noqa: PLC0415

    rng = np.random.default_rng(12)
    present = absent = covered = 0
    for scene, params in scenes():
        scan, levels, faces, centers, yaws, seen = _verify_inputs(scene, rng)
        geom = ModelGeometry.from_model(scene.model)
        which = np.flatnonzero(geom.visible)
        occluders = seen | (rng.random(seen.size) < 0.3)
        for initial in (True, False):
            args = (scan, levels, faces, geom, centers, yaws, which, occluders, params, initial)
            fast = presence(*args)
            with kernel.numpy_path():
                slow = presence(*args)
            for name in ("support", "expected", "covered", "present", "seen"):
                np.testing.assert_array_equal(getattr(fast, name), getattr(slow, name), name)
            np.testing.assert_allclose(fast.height, slow.height, rtol=0, atol=1e-9)
            present += int(slow.present.sum())
            absent += int((slow.seen & ~slow.present).sum())
            covered += int((slow.covered > 0).sum())
    assert present > 20 and absent > 5 and covered > 5


def test_compiled_tops_equal_numpy() -> None:
    """The heights' bands, the offset vote and the medians of :mod:`.compiled.tops` against
    levels.py's numpy: load-space scenes, and votes made to tie, to find too few pixels, to
    have no room, and several levels at fractional distances."""
    from edge.detection.subpixel import levels as lv  # noqa: PLC0415
    from edge.detection.subpixel.compiled import tops as ct  # noqa: PLC0415

    assert (ct.MIN_PIXELS, ct.WINDOW_MM, ct.STEP_MM) == (
        lv.MIN_LEVEL_PIXELS, lv.OFFSET_WINDOW_MM, lv.OFFSET_STEP_MM,
    )  # fmt: skip
    rng = np.random.default_rng(14)
    for n in (1, 2, 3, 4, 7, 10, 501, 1000):  # odd and even, duplicates
        for values in (rng.normal(0, 3, n), rng.integers(-3, 4, n).astype(float)):
            assert ct.median(values) == np.median(values)
    p = DEFAULT_PARAMS
    cases = []
    for scene, _ in scenes():
        scan, _ = scan_frame(scene.frame, p.preprocess, p.refine)
        assert isinstance(scan, Scan)
        geom = ModelGeometry.from_model(scene.model)
        seen = visible_among(geom.covered_by, np.ones(geom.tops.size, dtype=bool))
        cases.append((scan.height[scan.usable & ~scan.flying], geom.tops, seen, 40.0, 50.0))
    for _ in range(60):  # levels 0.5 mm apart up to far apart, few or many pixels
        tops = np.round(rng.uniform(100, 900, rng.integers(1, 12)) * 2) / 2
        tops = np.r_[tops, tops[: rng.integers(0, 3)]]  # equal heights
        z = np.concatenate(
            [rng.normal(h + rng.uniform(-20, 20), 2, rng.integers(0, 60)) for h in tops]
        )
        cases.append((z, tops, rng.random(tops.size) < 0.8, rng.uniform(5, 60), rng.uniform(0, 60)))
    grid_z = np.r_[np.full(20, 400.0), np.full(20, 420.0)]  # offsets -8..8 and 12..22 tie
    cases += [(grid_z, np.array([400.0]), np.ones(1, bool), 40.0, 30.0)]
    cases += [(grid_z[:9], np.array([400.0]), np.ones(1, bool), 40.0, 30.0)]  # too few pixels
    fractional = 0
    for solid, tops, seen, gap, reach in cases:
        groups = lv.group_heights(tops[seen], gap)
        assert ct.bands(tops, seen, gap).tolist() == [list(g) for g in groups]
        fast = ct.measured(solid, tops, seen, ct.bands(tops, seen, gap), reach)
        np.testing.assert_array_equal(fast, lv.measured_tops(solid, tops, seen, groups, reach))
        for lo, hi in groups:
            heights = np.unique(tops[seen & (tops >= lo) & (tops <= hi)])
            for room in (reach - 8.0, reach - 7.5, reach - 7.7, -1.0):
                assert ct.level_offset(solid, heights, room) == lv._level_offset(
                    solid, heights, room
                )
                fractional += room % 1 != 0
    # The first of the tie, -8, refined by the median (+8): the last would give 20.
    assert ct.level_offset(grid_z, np.array([400.0]), 22.0) == 0.0
    assert lv._level_offset(grid_z, np.array([400.0]), 22.0) == 0.0
    assert fractional > 50


def test_compiled_levels_take_over_previous_levels_as_numpy_does() -> None:
    """The second build_levels of a frame (the faces' own heights, some moved): the same
    levels taken over from the first, the others measured again as numpy measures them, the
    nominal pose turned (the load's box)."""
    rng = np.random.default_rng(15)
    # Turned, and searched so little that the load's box cuts into the view.
    place_p = replace(DEFAULT_PARAMS.placement, yaw_deg=4.0, search_mm=0.0)
    refine = replace(DEFAULT_PARAMS.refine, reach_mm=20.0)
    taken = measured = cut = 0
    for scene, _ in scenes():
        p = replace(DEFAULT_PARAMS, placement=place_p, refine=refine)
        scan, _ = scan_frame(scene.frame, p.preprocess, p.refine)
        assert isinstance(scan, Scan)
        geom = ModelGeometry.from_model(scene.model)
        nominal = nominal_pose(geom, p.placement.center_mm, p.placement.yaw_deg)
        kept = rng.random(geom.tops.size) < 0.9
        seen = visible_among(geom.covered_by, kept)
        args = (scan, geom, kept, seen, nominal, p)
        fast, fast_faces = build_levels(*args)
        with kernel.numpy_path():
            slow, slow_faces = build_levels(*args)
        np.testing.assert_array_equal(fast_faces.height, slow_faces.height)
        heights = slow_faces.height + np.where(rng.random(geom.tops.size) < 0.2, 30.0, 0.0)
        fast2, fast_faces2 = build_levels(*args, heights, fast)
        with kernel.numpy_path():
            slow2, slow_faces2 = build_levels(*args, heights, slow)
        np.testing.assert_array_equal(fast_faces2.level, slow_faces2.level)
        np.testing.assert_array_equal(fast_faces2.height, slow_faces2.height)
        assert [(a.band, a.height) for a in fast2] == [(b.band, b.height) for b in slow2]
        for a, b in zip(fast2, slow2, strict=True):
            assert (a in fast) == (b in slow)  # the same levels taken over
            if a in fast:
                assert fast[fast.index(a)] is a and slow[slow.index(b)] is b
                taken += 1
                continue
            measured += 1
            cut += a.region.size < scan.usable.sum()
            np.testing.assert_array_equal(a.region, b.region)
            np.testing.assert_array_equal(a.pixels, b.pixels)
            np.testing.assert_allclose(a.fraction, b.fraction, rtol=0, atol=1e-12)
            np.testing.assert_allclose(a.holes_area, b.holes_area, rtol=1e-12)
    assert taken > 3 and measured > 3 and cut == measured


@pytest.mark.parametrize("rigid", [True, False])
def test_compiled_face_fit_equals_numpy(rigid: bool) -> None:
    """The whole face fit in one kernel (walls, edge rows of every level, wall points, steps)
    against the numpy path: load-space scenes, faces moved about, some standing still, some
    not there, with and without the blur; and the fits that make no step."""
    rng = np.random.default_rng(12 + rigid)
    rp = DEFAULT_PARAMS.refine
    walls = multi = 0
    for scene, _ in scenes():
        scan, levels, faces, centers, yaws, present = fit_inputs(scene)
        centers = centers + rng.normal(0, 6, centers.shape)
        yaws = yaws + np.radians(rng.normal(0, 1.5, yaws.shape))
        there = present & (rng.random(present.size) < 0.9)
        moving = there & (rng.random(present.size) < 0.8)
        for blur in (None, 0.0):
            args = (scan, levels, faces, centers, yaws, there, moving, rigid, 6, rp, blur)
            fast = fit_faces(*args)
            with kernel.numpy_path():
                slow = fit_faces(*args)
            assert fast[2] == slow[2]
            np.testing.assert_allclose(fast[0], slow[0], rtol=0, atol=1e-6)
            np.testing.assert_allclose(fast[1], slow[1], rtol=0, atol=1e-9)
        with kernel.numpy_path():
            shadows, visible = wall_shadows(scan, faces, levels, centers, yaws, there)
            walls += wall_points(
                scan, faces, levels, centers, yaws, shadows, visible, moving, rp
            )[0].size  # fmt: skip
        multi += len(set(faces.level[moving])) > 1
        still = fit_faces(scan, levels, faces, centers, yaws, there, ~there, rigid, 6, rp)
        assert still[2] == 0 and np.array_equal(still[0], centers)
        none = fit_faces(scan, levels, faces, centers, yaws, there, moving, rigid, 0, rp)
        assert none[2] == 0 and np.array_equal(none[1], yaws)
    assert walls > 20 and multi > 0
