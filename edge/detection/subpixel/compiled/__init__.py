"""The sub-pixel pipeline's inner loops compiled (numba), by stage.

- :mod:`.fit`: :func:`gn_steps`, the face fit's Gauss-Newton loop with the same
  arithmetic as :mod:`edge.detection.subpixel.gauss_newton` (linearise, Cauchy
  weights, normal equations, prior, damped and clipped step, the move), entry
  by entry instead of array by array; :func:`face_fraction` and
  :func:`edge_candidates`, the numpy bodies of
  :func:`edge.detection.subpixel.coverage.face_fraction` and
  ``faces._level_rows`` pixel by pixel;
- :mod:`.rays`: the scan's ray methods (:func:`plane_hits`, :func:`slopes`,
  :func:`footprints`), face coordinates (:func:`local`), occlusion
  (:func:`rays_over_boxes`) and which pixels see each face (:func:`sight_pairs`);
- :mod:`.grid`: the scan's passes over the pixel grid (:func:`neighbour_extremes`,
  :func:`neighbourhood`, :func:`neighbour_flags`, :func:`ground_rays`) and the
  floor plane (:func:`plane_hypotheses`, :func:`plane_scores`, :func:`refine_plane`);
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

from edge.detection.subpixel.compiled.fit import (
    edge_candidates,
    face_fraction,
    gn_steps,
)
from edge.detection.subpixel.compiled.grid import (
    ground_rays,
    neighbour_extremes,
    neighbour_flags,
    neighbourhood,
    plane_hypotheses,
    plane_scores,
    refine_plane,
)
from edge.detection.subpixel.compiled.measure import (
    face_moments,
    level_score,
    probe_heights,
    rim_heights,
    wall_points,
    wall_shadows,
)
from edge.detection.subpixel.compiled.rays import (
    footprints,
    local,
    plane_hits,
    rays_over_boxes,
    sight_pairs,
    slopes,
)
from edge.detection.subpixel.compiled.verify import presence_level, unexplained_points

__all__ = [
    "edge_candidates",
    "face_fraction",
    "face_moments",
    "footprints",
    "gn_steps",
    "ground_rays",
    "level_score",
    "local",
    "neighbour_extremes",
    "neighbour_flags",
    "neighbourhood",
    "plane_hits",
    "plane_hypotheses",
    "plane_scores",
    "presence_level",
    "probe_heights",
    "rays_over_boxes",
    "refine_plane",
    "rim_heights",
    "sight_pairs",
    "slopes",
    "unexplained_points",
    "wall_points",
    "wall_shadows",
]
