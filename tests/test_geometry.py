"""Rectangle geometry: the intersection test of the fine fit (Fig. 11) and friends."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from edge.geometry import (
    points_in_rects,
    ray_boxes,
    rect_corners,
    rect_penetration,
    segments_hit_rect,
    wrap_half_turn_deg,
)

coord = st.floats(-500, 500, allow_nan=False)
side = st.floats(5, 400, allow_nan=False)
angle = st.floats(-np.pi, np.pi, allow_nan=False)


def brute_overlap(a, b, n=60):  # type: ignore[no-untyped-def]
    """Whether a dense grid of points inside rectangle a has one inside b."""
    (ca, sa, ya), (cb, sb, yb) = a, b
    u = (np.arange(n) + 0.5) / n - 0.5
    g = np.stack(np.meshgrid(u * sa[0], u * sa[1]), -1).reshape(-1, 2)
    c, s = np.cos(ya), np.sin(ya)
    pts = g @ np.array([[c, s], [-s, c]]) + ca
    return bool(points_in_rects(pts, np.array([cb]), np.array([sb]), np.array([yb]))[0].any())


@settings(max_examples=300, deadline=None)
@given(coord, coord, side, side, angle, coord, coord, side, side, angle)
def test_penetration_agrees_with_brute_force(ax, ay, aw, ah, ayaw, bx, by, bw, bh, byaw):  # type: ignore[no-untyped-def]
    a = (np.array([ax, ay]), np.array([aw, ah]), ayaw)
    b = (np.array([bx, by]), np.array([bw, bh]), byaw)
    depth = float(rect_penetration(*a, *b))
    # Grid spacing bounds what the brute force can miss.
    slack = max(aw, ah, bw, bh) / 60 * 1.5
    if depth > slack:
        assert brute_overlap(a, b) or brute_overlap(b, a)
    if depth < -1e-9:
        assert not brute_overlap(a, b) and not brute_overlap(b, a)
    assert depth == pytest.approx(float(rect_penetration(*b, *a)), abs=1e-6)  # symmetric


def test_figure_11_cases() -> None:
    """a, b: contact allowed; c, d: overlaps; e: containment; f: a cross with no corner inside."""
    unit = np.array([100.0, 100.0])
    cases = {
        "a edge contact": ((0, 0), unit, 0, (100, 0), unit, 0, False),
        "b corner contact": ((0, 0), unit, 0, (100, 100), unit, 0, False),
        "c corner inside": ((0, 0), unit, 0, (80, 80), unit, 0, True),
        "d turned overlap": ((0, 0), unit, 0, (110, 0), unit, np.pi / 4, True),
        "e containment": ((0, 0), unit, 0, (5, 5), np.array([20.0, 20.0]), 0.3, True),
        "f cross": ((0, 0), np.array([300.0, 40.0]), 0, (0, 0), np.array([40.0, 300.0]), 0, True),
    }
    for name, (ca, sa, ya, cb, sb, yb, expected) in cases.items():
        # The fine fit's rule: overlapping by more than the contact tolerance intersects.
        got = bool(rect_penetration(np.array(ca, float), sa, ya, np.array(cb, float), sb, yb) > 1.0)
        assert got is expected, name


def test_cross_has_no_corner_inside() -> None:
    """Fig. 11 f is the case a corner-in-rectangle test gets wrong."""
    a = rect_corners(np.array([0.0, 0.0]), np.array([300.0, 40.0]), 0.0)
    inside = points_in_rects(a, np.array([[0.0, 0.0]]), np.array([[40.0, 300.0]]), np.array([0.0]))
    assert not inside.any()
    assert rect_penetration([0, 0], [300, 40], 0, [0, 0], [40, 300], 0) > 1


@settings(max_examples=200, deadline=None)
@given(coord, coord, coord, coord, coord, coord, side, side, angle)
def test_segment_hits_rect_agrees_with_sampling(x0, y0, x1, y1, cx, cy, w, h, yaw):  # type: ignore[no-untyped-def]
    center, size = np.array([cx, cy]), np.array([w, h])
    hit = bool(segments_hit_rect(np.array([x0, y0]), np.array([x1, y1]), center, size, yaw))
    t = np.linspace(0, 1, 4001)[:, None]
    pts = np.array([x0, y0]) + t * (np.array([x1, y1]) - np.array([x0, y0]))
    sampled_in = points_in_rects(pts, center[None], size[None], np.array([yaw]), margin=-0.5)[0]
    sampled_near = points_in_rects(pts, center[None], size[None], np.array([yaw]), margin=1.0)[0]
    if sampled_in.any():
        assert hit
    if not sampled_near.any() and np.hypot(x1 - x0, y1 - y0) / 4000 < 0.5:
        assert not hit


def test_ray_boxes_top_and_side() -> None:
    origin = np.array([0.0, 0.0, 1000.0])
    dirs = np.array([[0.0, 0.0, -1.0], [1.0, 0.0, 0.0], [0.6, 0.0, -0.8]])
    t, axis = ray_boxes(
        origin,
        dirs,
        np.array([[0.0, 0.0]]),
        np.array([[100.0, 100.0]]),
        np.array([0.0]),
        np.array([0.0]),
        np.array([500.0]),
    )
    assert t[0, 0] == pytest.approx(500.0) and axis[0, 0] == 2  # straight down onto the top
    assert np.isinf(t[0, 1])  # horizontal ray above the box
    # The slanted ray meets the top plane at x = 375: beyond the box, so it misses.
    assert np.isinf(t[0, 2])
    t2, axis2 = ray_boxes(
        np.array([-300.0, 0.0, 200.0]),
        np.array([[1.0, 0.0, 0.0]]),
        np.array([[0.0, 0.0]]),
        np.array([[100.0, 100.0]]),
        np.array([0.3]),
        np.array([0.0]),
        np.array([500.0]),
    )
    assert axis2[0, 0] in (0, 1) and 180 < t2[0, 0] < 230  # through a side face


@pytest.mark.parametrize(
    ("angle", "expected"), [(0, 0), (90, 90), (-90, 90), (91, -89), (180, 0), (-135, 45), (270, 90)]
)
def test_wrap_half_turn(angle: float, expected: float) -> None:
    assert float(wrap_half_turn_deg(angle)) == pytest.approx(expected)
