"""Whether the sub-pixel pipeline's inner loops run compiled (numba) or as numpy calls.

Compiled (:mod:`.compiled`), each else its numpy original: the face fit's
Gauss-Newton steps (:mod:`.gauss_newton`); a level's pixels
(:func:`~.levels.make_level`), face fractions (:func:`~.coverage.face_fraction`)
and edge rows (:func:`~.faces.edge_rows`); the whole scan
(:func:`~.scan.scan_frame`: labels, floor, ground frame, neighbourhoods) and its
ray methods (plane hits, slopes, footprints); which pixels see each face
(:func:`~.sight.sight_pairs`) and presence (:func:`~.presence.presence`); the
load's turn, translation search and pose (:func:`~.load.edge_yaw`,
:func:`~.load.load_translation`, :func:`~.load.pose_from`); the moments' inputs
(:func:`~.moments.moment_poses`); the verification's unexplained points
(:func:`~.unexplained.unexplained`, up to its blobs); and face
coordinates (:func:`local`; the shared stages and the paper pipeline keep
calling :mod:`edge.detection.shared`'s). Both paths compute the same; the compiled one is used once
:func:`load` has run in the process: a long-running appliance calls it
before it reports ready, so no cycle pays for importing numba (about half a
second to a second here) or for compiling (once per installation: the machine
code is cached on disk). A one-off process such as a one-frame ``edge
detect`` does not call it and starts as fast as without numba; its results
agree with the compiled path's to rounding.

Where numba is missing or cannot cache (no writable cache directory: set
``NUMBA_CACHE_DIR``), :func:`load` says why and the numpy path stays.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from edge.detection.shared import geometry
from edge.geometry import FloatArray

logger = logging.getLogger(__name__)

_compiled: Any = None  # the compiled module (.compiled), once loaded
_why_not: str | None = None  # why they could not be loaded
_forced_numpy = False


def load(cache_dir: Path | None = None) -> bool:
    """Import and compile (or load from the disk cache) the kernels; whether they are in use.

    numba caches beside the package when it may write there, else in
    ``NUMBA_CACHE_DIR``; without either (a read-only install whose user has no
    cache of its own), in ``cache_dir`` (the appliance's state folder).
    """
    global _compiled, _why_not
    if _compiled is not None:
        return True
    if _why_not is not None:
        return False
    try:
        import numba

        here = Path(__file__).parent / "compiled"  # where numba keeps its cache, if it may
        own = here / "__pycache__"
        writable = os.access(own if own.exists() else here, os.W_OK)
        if cache_dir is not None and not writable and not numba.config.CACHE_DIR:  # type: ignore[attr-defined]
            numba.config.CACHE_DIR = str(cache_dir)  # type: ignore[attr-defined]
        from edge.detection.subpixel import compiled

        _warm(compiled)
    except Exception as exc:  # numba missing, no cache directory, a compiler fault
        _why_not = f"{type(exc).__name__}: {exc}"
        logger.warning("detection on numpy: its compiled kernels are unavailable (%s)", _why_not)
        return False
    _compiled = compiled
    return True


def steps() -> Callable[..., int] | None:
    """The compiled steps if loaded (and not switched off by :func:`numpy_path`), else None."""
    return None if _forced_numpy or _compiled is None else _compiled.gn_steps  # type: ignore[no-any-return]


def compiled() -> Any:
    """The compiled module (:mod:`.compiled`) if loaded and not switched off, else None."""
    return None if _forced_numpy else _compiled


def loaded() -> bool:
    """Whether :func:`load` has loaded the compiled kernels (whatever :func:`numpy_path` says)."""
    return _compiled is not None


def unavailable() -> str | None:
    """Why :func:`load` failed, or None."""
    return _why_not


@contextmanager
def numpy_path() -> Iterator[None]:
    """Run the numpy path inside the block, loaded kernel or not (benchmarks, tests)."""
    global _forced_numpy
    before = _forced_numpy
    _forced_numpy = True
    try:
        yield
    finally:
        _forced_numpy = before


def local(points: FloatArray, center: FloatArray, yaw: FloatArray) -> tuple[FloatArray, FloatArray]:
    """:func:`edge.detection.shared.geometry.local`, compiled once loaded."""
    if _compiled is None or _forced_numpy:
        return geometry.local(points, center, yaw)
    yaw = np.asarray(yaw, dtype=float)
    u, v = _compiled.local(
        floats(points).reshape(-1, 2), floats(center).reshape(-1, 2),
        floats(np.cos(yaw)).reshape(-1), floats(np.sin(yaw)).reshape(-1),
    )  # fmt: skip
    return u, v


def floats(a: Any) -> FloatArray:
    """``a`` as the kernels take it: contiguous, writable float64 (one compiled type each)."""
    out = np.ascontiguousarray(a, dtype=float)
    return out if out.flags.writeable else out.copy()


def ints(a: Any) -> NDArray[np.intp]:
    out = np.ascontiguousarray(a, dtype=np.intp)
    return out if out.flags.writeable else out.copy()


def bools(a: Any) -> NDArray[np.bool_]:
    out = np.ascontiguousarray(a, dtype=np.bool_)
    return out if out.flags.writeable else out.copy()


def _warm(compiled: Any) -> None:
    """One call of each kernel with arguments of the types they are given: compiles (or
    loads) them."""
    f, i = np.zeros(1), np.zeros(1, dtype=np.intp)
    two = np.zeros((1, 2))
    centers, yaws, start = np.zeros((1, 2)), np.zeros(1), np.zeros((1, 3))
    half = np.full((1, 2), 100.0)
    for rigid in (True, False):
        compiled.gn_steps(
            1, i, i, f, f, f + 1.0, f, f, f + 1.0, half, f + 0.5,
            i, i, two, f + 1.0, f + 100.0,
            i, i, rigid, centers, yaws, start, 1, 1.0, 2,
            0.2, 50.0, 60.0, 30.0, 4.0,
        )  # fmt: skip
    compiled.local(two, two, f + 1.0, f)
    nine, eight = np.full((9, 1), 100.0), np.zeros((8, 1), dtype=np.bool_)
    yes = np.ones(1, dtype=np.bool_)
    compiled.face_fraction(
        i, f + 100.0, 100.0, 100.0, True, f + 90.0, f + 100.0, f, f + 1.0, yes, f + 2900.0,
        f + 1.0, f + 1.0, nine, nine, eight, f - 1.0, f + 1.0, 3000.0, f, 2.5, 8.0, 10.0, 0.0,
        5.0,
    )  # fmt: skip
    compiled.level_pixels(
        i, 100.0, 100.0, 100.0, f, f + 1.0, np.array([0.0, 0.0, 3000.0]), np.eye(3), np.ones(2),
        np.array([[0.0, 0.0, -1.0]]), np.zeros(1, dtype=np.bool_), f + 90.0, f + 100.0, f,
        f + 1.0, yes, f + 2900.0, f + 1.0, f + 1.0, nine, nine, eight, f - 1.0, f + 1.0, f, 2.5,
        8.0, 10.0, 0.0, 5.0,
    )  # fmt: skip
    compiled.level_bands(
        f + 100.0, True, f + 100.0, yes, yes, f + 100.0, yes, ~yes, 50.0, 10.0, 2.5, 144.0,
        np.zeros((0, 3)), two, half, f, np.zeros(2), np.ones(2), np.zeros(2), np.zeros(3), 10.0,
    )  # fmt: skip
    down = np.array([[0.0, 0.0, -1.0]])
    compiled.plane_hits(np.array([0.0, 0.0, 3000.0]), down, f + 1.0, i, f)
    compiled.slopes(down, i)
    compiled.footprints(3000.0, np.eye(3), np.ones(2), down, i, f)
    cloud = np.array([[0.0, 0.0, 3000.0], [1.0, 0.0, 3000.0], [0.0, 1.0, 3000.0]])
    compiled.plane_hypotheses(cloud, np.array([[0, 1, 2]]), 0.9)
    compiled.plane_scores(cloud, down, f, 10.0, 30.0)
    compiled.refine_plane(cloud, down[0].copy(), -3000.0, 10.0)
    compiled.wall_points(
        two, f, yes, i, f + 1.0, f, f + 1.0, f + 1.0, f, two, half, np.zeros((1, 4)), f, 2.5,
        10.0, 2.0,
    )  # fmt: skip
    compiled.wall_shadows(
        np.array([0.0, 0.0, 3000.0]), two, f + 1.0, f, half, f, f, i, 30.0, 1.0, 0.5
    )  # fmt: skip
    compiled.rays_over_boxes(np.array([0.0, 0.0, 3000.0]), down, f, f + 1.0, two, half, f + 1.0, f)
    compiled.owned_pixels(
        two, i, yes, f + 1.0, two, f + 1.0, two, f + 1.0, f, half, 10.0, 200.0
    )  # fmt: skip
    compiled.visible_parts(i, i, two, two, i, f, f, 1, 3000.0, np.eye(3), np.ones(2), down)
    compiled.face_moments(
        two, f + 1.0, i, yes, i, i, two, f + 1.0, half, two.copy(), f.copy(), 10.0, 0.3,
        np.zeros(8),
    )  # fmt: skip
    compiled.rim_heights(i, 1, f, f, f, f + 1.0, half, 3.0, 20.0, 3.0, 0.5)
    compiled.probe_heights(two, f, two, two, f, half, f, f, i, 2.5, f + 1.0, np.zeros(10))
    compiled.level_score(centers, half, yaws, np.zeros(2), 3, 3, two, f + 1.0, 1, 20.0)
    compiled.sight_pairs(
        two, two, np.array([[0.0, 0.0, -1.0]]), i, i, f, yes, half, f, f + 1.0, two, f + 1.0, f,
        np.array([0.0, 0.0, 3000.0]), 2.0, 1.0,
    )  # fmt: skip
    cam = np.array([0.0, 0.0, 3000.0])
    compiled.unexplained_points(
        yes, yes, two, np.ones(2), np.zeros(2), half, f + 1.0, f, np.zeros(2), np.ones(2), 0.0,
        cam, np.ones(2), f + 1.0, yes, yes, two, f + 1.0, yes, f, down, f + 1.0, 1, 1,
        np.zeros(4), 10.0, 0.5, 5,
    )  # fmt: skip
    compiled.presence_level(
        two, two, i, yes, f, 0.0, 0, i, i, yes, half, f, f + 1.0, two, f + 1.0, f, cam, down,
        2.0, 1.0, f, yes, f + 1.0, 10.0, half, np.ones(4), np.zeros(1),
        np.zeros(1, dtype=np.intp), np.zeros(1, dtype=np.intp), np.zeros(1),
    )  # fmt: skip
    _warm_scan(compiled)
    _warm_load(compiled)
    _warm_fit(compiled)


def _warm_scan(compiled: Any) -> None:
    """:func:`_warm` of :mod:`.compiled.scan`'s kernels."""
    f, yes = np.ones(4), np.ones(4, dtype=np.bool_)
    compiled.scan_labels(f, f, f, 2, 2, 60.0, 40.0, -1.0, -2.0)
    cloud = np.array([[0.0, 0.0, 3000.0], [1.0, 0.0, 3000.0], [0.0, 1.0, 3000.0]])
    compiled.floor_far(cloud)
    idx = np.array([[0, 1, 2]])
    compiled.floor_fit(cloud, cloud, cloud, cloud, idx, 0.9, 10.0, 30.0, 0.1)
    cam = np.tile(cloud[:1], (4, 1))
    normal = np.array([0.0, 0.0, -1.0])
    compiled.ground_scan(cam, yes, yes, ~yes, f, normal, 3000.0, 2, 20.0, np.ones(6))


def _warm_load(compiled: Any) -> None:
    """:func:`_warm` of :mod:`.compiled.load`'s kernels."""
    f, two, i = np.zeros(9), np.zeros((1, 2)), np.zeros(1, dtype=np.intp)
    yes = np.ones(9, dtype=np.bool_)
    down = np.tile([0.0, 0.0, -1.0], (9, 1))
    compiled.edge_turn(f, yes, 3, 3000.0, np.eye(3), np.ones(2), down, 0.0, np.ones(5))
    half, one = np.full((1, 2), 100.0), np.zeros(1)
    compiled.pose_move(two, np.zeros(2), one, two, one, yes[:1], 0.0, 0.0, 0.0)
    compiled.load_shift(
        two, np.zeros(2), one, half, i, i, 0.0, 0.0, 0.0, two, one + 1.0, yes[:1],
        np.array([0, 1]), 3, 20.0, 60.0, 0.25,
    )  # fmt: skip


def _warm_fit(compiled: Any) -> None:
    """:func:`_warm` of :mod:`.compiled.facefit`'s kernels."""
    f, two, i = np.zeros(1), np.zeros((1, 2)), np.zeros(1, dtype=np.intp)
    yes = np.ones(1, dtype=np.bool_)
    compiled.edge_rows(
        two, two, f, two, two, np.array([0, 1]), f + 10.0, f + 100.0, np.full((1, 2), 100.0),
        i, f + 100.0, two, f + 1.0, f, yes, yes, np.zeros((1, 4)), 1.0, np.ones(12),
    )  # fmt: skip
    compiled.face_fit(
        np.array([0.0, 0.0, 3000.0]), two, f, yes, np.full((1, 2), 100.0), i, f + 100.0,
        f + 100.0, two, two, f, two, two, np.array([0, 1]), f + 10.0, f + 100.0, two.copy(),
        f.copy(), yes, yes, True, 1, 1.0, 2, np.ones(12),
    )  # fmt: skip
