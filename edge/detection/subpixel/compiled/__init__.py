"""The sub-pixel pipeline's inner loops compiled (numba), by stage.

- :mod:`.fit`: :func:`gn_steps`, the face fit's Gauss-Newton loop with the same
  arithmetic as :mod:`edge.detection.subpixel.gauss_newton` (linearise, Cauchy
  weights, normal equations, prior, damped and clipped step, the move), entry
  by entry instead of array by array; ``fit.edge_candidates``, the numpy body of
  ``faces._level_rows`` pixel by pixel (called by :mod:`.facefit`);
- :mod:`.facefit`: :func:`face_fit`, the whole face fit (``faces.fit_faces``: seen walls,
  :func:`edge_rows` of every level, wall points, then :func:`gn_steps`) in one call;
- :mod:`.coverage`: :func:`face_fraction`, the numpy body of
  :func:`edge.detection.subpixel.coverage.face_fraction` pixel by pixel;
- :mod:`.rays`: the scan's ray methods (:func:`plane_hits`, :func:`slopes`,
  :func:`footprints`), face coordinates (:func:`local`), occlusion
  (:func:`rays_over_boxes`) and which pixels see each face (:func:`sight_pairs`);
- :mod:`.grid`: the scan's passes over the pixel grid (``neighbour_extremes``,
  ``neighbourhood``, ``neighbour_flags``, ``ground_rays``: called by :mod:`.scan`) and the
  floor plane (:func:`plane_hypotheses`, :func:`plane_scores`, :func:`refine_plane`);
- :mod:`.levels`: :func:`level_pixels`, a level's region and what its pixels
  measure (``levels.make_level``) in one call; :func:`level_bands`, the rest of
  ``levels.build_levels`` in one call (the tops measured and grouped by
  :mod:`.tops` in plain loops, each face's level, the planes, the load's box);
- :mod:`.moments`: the moments' inputs: each face's visible part
  (:func:`visible_parts`) and which face owns each face pixel of a level
  (:func:`owned_pixels`);
- :mod:`.rows`: ``fill_pairs``, a level's edge rows with each pair's point, footprint
  and face (for :func:`edge_rows`);
- :mod:`.scan`: the preprocess stage fused (:func:`scan_labels`, :func:`floor_far`,
  :func:`floor_fit`, :func:`ground_scan`: the glue of :mod:`..scan` around the above);
- :mod:`.load`: the load fit's glue fused (:func:`edge_turn`, :func:`load_shift`,
  :func:`pose_move`: the turn from the depth edges, the shift search, the pose of moved
  faces);
- :mod:`.measure`: the load's translation search (:func:`level_score`), the
  moments (:func:`face_moments`), the walls (:func:`wall_shadows`,
  :func:`wall_points`), rim and face heights (:func:`rim_heights`,
  :func:`probe_heights`);
- :mod:`.verify`: the verification's points above the model (:func:`unexplained_points`)
  and one level's presence pass (:func:`presence_level`).

Each is its numpy original in one pass over pixels (× faces), without the
temporaries. Sums run in another order than numpy's, so results agree with
the numpy path to rounding, not bit for bit (``tests/detection/test_kernel.py``
checks each kernel, and 0.01 mm on whole detections). Every kernel releases
the interpreter lock while it runs (``nogil``): the appliance's PLC server
threads answer polls meanwhile instead of waiting for the detection.

Importing this package imports numba; :mod:`edge.detection.subpixel.kernel`
decides whether it is used. The functions are cached on disk (``cache=True``):
numba keeps them in ``__pycache__`` beside these files, or where
``NUMBA_CACHE_DIR`` points.
"""

from __future__ import annotations

from edge.detection.subpixel.compiled.coverage import face_fraction
from edge.detection.subpixel.compiled.facefit import edge_rows, face_fit
from edge.detection.subpixel.compiled.fit import gn_steps
from edge.detection.subpixel.compiled.grid import (
    plane_hypotheses,
    plane_scores,
    refine_plane,
)
from edge.detection.subpixel.compiled.levels import level_bands, level_pixels
from edge.detection.subpixel.compiled.load import (
    edge_turn,
    load_shift,
    pose_move,
)
from edge.detection.subpixel.compiled.measure import (
    face_moments,
    level_score,
    probe_heights,
    rim_heights,
    wall_points,
    wall_shadows,
)
from edge.detection.subpixel.compiled.moments import owned_pixels, visible_parts
from edge.detection.subpixel.compiled.rays import (
    footprints,
    local,
    plane_hits,
    rays_over_boxes,
    sight_pairs,
    slopes,
)
from edge.detection.subpixel.compiled.scan import (
    floor_far,
    floor_fit,
    ground_scan,
    scan_labels,
)
from edge.detection.subpixel.compiled.verify import presence_level, unexplained_points

__all__ = [
    "edge_rows",
    "edge_turn",
    "face_fit",
    "face_fraction",
    "face_moments",
    "floor_far",
    "floor_fit",
    "footprints",
    "gn_steps",
    "ground_scan",
    "level_bands",
    "level_pixels",
    "level_score",
    "load_shift",
    "local",
    "owned_pixels",
    "plane_hits",
    "plane_hypotheses",
    "plane_scores",
    "pose_move",
    "presence_level",
    "probe_heights",
    "rays_over_boxes",
    "refine_plane",
    "rim_heights",
    "scan_labels",
    "sight_pairs",
    "slopes",
    "unexplained_points",
    "visible_parts",
    "wall_points",
    "wall_shadows",
]
