"""The cycle picture: image, overlay and page, for OK, NOK, BAD_FRAME and FAULT cycles."""

from __future__ import annotations

import base64
import io
import re
from dataclasses import replace
from html.parser import HTMLParser

import numpy as np
import pytest
from health_helpers import STARTED, cycle_of, detected, missing_cycle
from PIL import Image

from edge.detection import DetectionParams, detect
from edge.frame import make_frame
from edge.health.picture import (
    OVEREXPOSED_RGB,
    UNDEREXPOSED_RGB,
    LastCycle,
    cycle_page,
    cycle_png,
    depth_rgb,
    picture_scale,
    reason_lines,
)
from edge.health.view import camera_view
from edge.result import ReasonCode
from edge.sim.scenarios import SceneSpec


class Elements(HTMLParser):
    """Every start tag with its attributes and the text inside svg ``text`` elements."""

    def __init__(self) -> None:
        super().__init__()
        self.tags: list[tuple[str, dict[str, str]]] = []
        self.texts: list[tuple[dict[str, str], str]] = []
        self._text: dict[str, str] | None = None

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        a = {k: v or "" for k, v in attrs}
        self.tags.append((tag, a))
        if tag == "text":
            self._text = a

    def handle_data(self, data: str) -> None:
        if self._text is not None:
            self.texts.append((self._text, data))
            self._text = None

    def with_class(self, tag: str, cls: str) -> list[dict[str, str]]:
        return [a for t, a in self.tags if t == tag and cls in a.get("class", "").split()]


def parse(page: str) -> Elements:
    e = Elements()
    e.feed(page)
    return e


def test_missing_parcel_is_crossed_out_labelled_and_flagged_in_the_table() -> None:
    scene, det, cycle = missing_cycle()
    target = scene.truth.target
    page = parse(cycle_page(cycle))
    wrong = [a["data-parcel"] for a in page.with_class("polygon", "wrong")]
    assert wrong == [target]  # its nominal face, drawn in the NOK style, and no other
    assert [a["data-parcel"] for a in page.with_class("path", "cross")] == [target]
    assert page.with_class("polygon", "detected")  # the found parcels are drawn too
    assert target not in [a["data-parcel"] for a in page.with_class("polygon", "detected")]
    labels = {a.get("data-parcel"): (a["class"], text) for a, text in page.texts}
    assert labels[target] == ("label wrong", f"{target} missing")
    assert all(cls == "label" for pid, (cls, _) in labels.items() if pid != target)
    rows = {a["data-parcel"]: a["class"] for a in page.with_class("tr", "wrong")}
    assert rows == {target: "wrong"}
    # The table lists what the camera sees first, then the covered parcels.
    order = [a["data-parcel"] for t, a in page.tags if t == "tr" and "data-parcel" in a]
    visible = {p.id for p in det.parcels if p.visible}
    assert set(order[: len(visible)]) == visible and len(order) == len(det.parcels)
    # Every label is anchored far enough inside the picture to be read whole.
    svg = page.with_class("svg", "overlay")[0]
    w = float(svg["width"])
    for a, text in page.texts:
        half = len(text) * 9.0 / 2
        assert half <= float(a["x"]) <= w - half, text
    html = cycle_page(cycle)
    assert '<span class="verdict NOK">NOK</span>' in html
    assert f"PARCEL_MISSING {target}: " in html
    assert "Legend" in html


def test_page_image_is_the_depth_image_at_the_overlay_size() -> None:
    scene, _, cycle = missing_cycle()
    page = cycle_page(cycle)
    src = re.search(r'<img src="data:image/png;base64,([^"]+)" width="(\d+)" height="(\d+)"', page)
    assert src is not None
    img = np.asarray(Image.open(io.BytesIO(base64.b64decode(src.group(1)))).convert("RGB"))
    assert np.array_equal(img, depth_rgb(scene.frame))
    svg = parse(page).with_class("svg", "overlay")[0]
    assert svg["viewbox"] == f"0 0 {img.shape[1]} {img.shape[0]}"
    assert (int(src.group(2)), int(src.group(3))) == (img.shape[1], img.shape[0])
    png = cycle_png(cycle)
    assert png is not None
    assert np.array_equal(np.asarray(Image.open(io.BytesIO(png)).convert("RGB")), img)


def test_ok_cycle_marks_nothing_wrong() -> None:
    scene, det = detected(SceneSpec(), 13)
    assert det.verdict.value == "OK"
    page = parse(cycle_page(cycle_of(scene, det)))
    assert not [a for t, a in page.tags if "wrong" in a.get("class", "").split()]
    visible = sum(p.visible for p in det.parcels)
    assert len(page.with_class("polygon", "detected")) == visible
    assert len(page.with_class("polygon", "nominal")) == visible


def test_displaced_parcel_is_drawn_where_found_with_the_move() -> None:
    params = DetectionParams()
    tight = replace(params, limits=replace(params.limits, max_shift_mm=40.0))
    scene, det = detected(SceneSpec(scenario="shift"), 21, tight)
    target = scene.truth.target
    assert (ReasonCode.DISPLACEMENT_LIMIT, target) in {(r.code, r.parcel) for r in det.reasons}
    page = parse(cycle_page(cycle_of(scene, det)))
    assert target in [
        a["data-parcel"] for a in page.with_class("polygon", "detected") if "wrong" in a["class"]
    ]
    assert [a["data-parcel"] for a in page.with_class("line", "move")] == [target]
    labels = {a.get("data-parcel"): text for a, text in page.texts}
    assert labels[target] == f"{target} moved"


def test_unexplained_object_is_circled() -> None:
    scene, det = detected(SceneSpec(scenario="foreign_deck"), 5)
    assert ReasonCode.UNEXPECTED_OBJECT in {r.code for r in det.reasons}
    page = parse(cycle_page(cycle_of(scene, det)))
    circles = page.with_class("circle", "object")
    assert len(circles) == len(det.diagnostics["unexplained"]) >= 1
    # The mark sits on the object: the pixel under it sees something near the blob, above the deck.
    view = camera_view(scene.frame, det)
    assert view is not None
    ground, valid = view.ground_points(scene.frame)
    scale = picture_scale(scene.frame.shape)
    col, row = (int(float(circles[0][k]) / scale) for k in ("cx", "cy"))
    spot = det.diagnostics["unexplained"][0]
    assert valid[row, col]
    assert np.hypot(*(ground[row, col, :2] - (spot["x_mm"], spot["y_mm"]))) <= 100.0
    assert ground[row, col, 2] > scene.model.pallet.height_mm + 50.0


def test_bad_frame_shows_the_image_and_says_why_there_are_no_outlines() -> None:
    scene, _ = detected(SceneSpec(), 12)
    z = scene.frame.z.copy()
    z[:, :] = -2.0
    z[:5, :5] = 3.0
    frame = make_frame(scene.frame.x, scene.frame.y, z)
    det = detect(frame, scene.model)
    assert det.reasons[0].code is ReasonCode.BAD_FRAME
    cycle = LastCycle(
        4, STARTED, det.pallet_id, "NOK", 107, reason_lines(det), frame, scene.model, det
    )
    html = cycle_page(cycle)
    assert "no floor plane" in html
    assert "<polygon" not in html
    assert "<img" in html


def test_fault_cycle_without_frame() -> None:
    cycle = LastCycle(
        5,
        STARTED,
        None,
        "FAULT",
        201,
        ("CAMERA_LOST",),
        fault="camera 192.168.0.69 did not answer within 2.0 s",
    )
    html = cycle_page(cycle)
    assert "Fault: camera 192.168.0.69 did not answer within 2.0 s" in html
    assert "No depth image" in html and "<img" not in html
    assert cycle_png(cycle) is None
    assert cycle.summary()["verdict"] == "FAULT"


def test_text_from_outside_is_escaped() -> None:
    cycle = LastCycle(
        6, STARTED, "<script>alert(1)</script>", "FAULT", 230, ("a < b & c",), fault='"x"'
    )
    html = cycle_page(cycle)
    assert "<script>" not in html
    assert "&lt;script&gt;" in html and "a &lt; b &amp; c" in html


def test_verdict_must_be_known() -> None:
    with pytest.raises(ValueError, match="verdict"):
        LastCycle(1, STARTED, None, "MAYBE", 0)


def test_depth_image_grey_by_distance_and_invalid_hatched() -> None:
    z = np.full((8, 8), 2.0, np.float32)
    z[:, :4] = 3.0  # left half farther
    z[0, 0] = -1.0
    z[7, 7] = -2.0
    frame = make_frame(np.zeros_like(z), np.zeros_like(z), z)
    rgb = depth_rgb(frame, scale=8)
    assert rgb.shape == (64, 64, 3)
    near, far = rgb[36, 60], rgb[36, 4]
    assert near[0] == near[1] == near[2] and far[0] == far[1] == far[2]
    assert int(near[0]) > int(far[0]) + 100
    over = {tuple(int(c) for c in px) for px in rgb[:8, :8].reshape(-1, 3)}
    under = {tuple(int(c) for c in px) for px in rgb[56:, 56:].reshape(-1, 3)}
    assert over == set(OVEREXPOSED_RGB)
    assert under == set(UNDEREXPOSED_RGB)
    assert picture_scale((50, 64)) == 10 and picture_scale((264, 352)) == 2
