"""Pallet models: parsing, validation that names file, parcel and field, visibility."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from edge.errors import ModelError
from edge.model import load_model, model_to_dict, parse_model, save_model


def layer(base: float = 0.0, prefix: str = "A") -> list[dict[str, Any]]:
    return [
        {"id": f"{prefix}{i}", "size_mm": [400, 300, 260], "center_mm": [200 + 400 * i, 150],
         "yaw_deg": 0, "base_mm": base}
        for i in range(3)
    ]


def model_data(parcels: list[dict[str, Any]]) -> dict[str, Any]:
    return {"pallet_id": "EPAL-1", "parcels": parcels}


def test_parse_defaults_and_round_trip(tmp_path: Path) -> None:
    model = parse_model(model_data(layer()), "m.yaml")
    assert model.pallet.length_mm == 1200 and model.pallet.height_mm == 144
    assert model.ids == ("A0", "A1", "A2")
    for name in ("m.yaml", "m.json"):
        save_model(model, tmp_path / name)
        again = load_model(tmp_path / name)
        assert model_to_dict(again) == model_to_dict(model)


@pytest.mark.parametrize(
    ("mutate", "message"),
    [
        (lambda p: p[1].update(id="A0"), "parcel A0 (parcels[1]).id: duplicate of parcels[0]"),
        (lambda p: p[0].update(size_mm=[400, 0, 260]), "parcel A0 (parcels[0]).size_mm[1]: must be positive"),
        (lambda p: p[0].update(size_mm=[400, 300]), "parcel A0 (parcels[0]).size_mm: must be a list of 3"),
        (lambda p: p[2].update(center_mm=[float("nan"), 1]), "parcel A2 (parcels[2]).center_mm[0]: must be finite"),
        (lambda p: p[0].update(yaw_deg="ten"), "parcel A0 (parcels[0]).yaw_deg: must be a number"),
        (lambda p: p[1].pop("center_mm"), "parcel A1 (parcels[1]).center_mm: missing"),
        (lambda p: p[1].update(colour="red"), "parcel A1 (parcels[1]): unknown key(s) ['colour']"),
        (lambda p: p[1].update(center_mm=[350, 150]), "parcel A1 (parcels[1]): interpenetrates parcel A0"),
        (lambda p: p[2].update(center_mm=[1500, 150]), "parcel A2 (parcels[2]).center_mm: footprint reaches"),
        (lambda p: p[0].update(base_mm=-5), "parcel A0 (parcels[0]).base_mm: must not be negative"),
    ],
)
def test_validation_names_file_parcel_and_field(mutate, message: str) -> None:  # type: ignore[no-untyped-def]
    parcels = layer()
    mutate(parcels)
    with pytest.raises(ModelError) as err:
        parse_model(model_data(parcels), "pallets/EPAL-1.yaml")
    assert str(err.value).startswith("pallets/EPAL-1.yaml: ")
    assert message in str(err.value)


def test_touching_parcels_are_fine_and_stacking_is_not_interpenetration() -> None:
    parcels = layer() + layer(base=260, prefix="B")
    model = parse_model(model_data(parcels), "m")
    assert list(model.visible) == [False] * 3 + [True] * 3


@pytest.mark.parametrize(("top_x", "expected"), [
    (600.5, {"A0": True, "A1": False, "A2": True, "T": True}),  # 0.5 mm onto A2: touching
    (602.0, {"A0": True, "A1": False, "A2": False, "T": True}),  # 2 mm onto A2: covered
])
def test_visibility_follows_the_spec(top_x: float, expected: dict[str, bool]) -> None:
    """Covered means: a parcel at or above its top overlaps its footprint by more than 1 mm."""
    parcels = layer() + [
        {"id": "T", "size_mm": [400, 300, 260], "center_mm": [top_x, 150], "base_mm": 260},
    ]
    model = parse_model(model_data(parcels), "m")
    assert {k: bool(v) for k, v in zip(model.ids, model.visible, strict=True)} == expected


def test_either_orientation_is_the_same_footprint() -> None:
    a = parse_model(model_data([{"id": "P", "size_mm": [400, 300, 260], "center_mm": [600, 400],
                                 "yaw_deg": 90}]), "a")
    b = parse_model(model_data([{"id": "P", "size_mm": [300, 400, 260], "center_mm": [600, 400],
                                 "yaw_deg": 0}]), "b")
    from edge.geometry import rect_corners

    ca = rect_corners(a.centers[0], a.sizes[0, :2], a.yaws[0])
    cb = rect_corners(b.centers[0], b.sizes[0, :2], b.yaws[0])
    assert sorted(map(tuple, ca.round(6))) == sorted(map(tuple, cb.round(6)))


def test_unreadable_and_malformed_files(tmp_path: Path) -> None:
    with pytest.raises(ModelError, match="cannot read model file"):
        load_model(tmp_path / "missing.yaml")
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(ModelError, match=r"bad.json: not valid json"):
        load_model(bad)
    empty = tmp_path / "empty.yaml"
    empty.write_text("")
    with pytest.raises(ModelError, match="must be a mapping"):
        load_model(empty)
    nolist = tmp_path / "nolist.json"
    nolist.write_text(json.dumps({"pallet_id": "X", "parcels": {"id": 1}}))
    with pytest.raises(ModelError, match="parcels: must be a list"):
        load_model(nolist)


def test_without_removes_picked_parcels_and_rejects_unknown_ids() -> None:
    model = parse_model(model_data(layer()), "m")
    assert model.without(["A1"]).ids == ("A0", "A2")
    with pytest.raises(ModelError, match="no parcel with id"):
        model.without(["Z9"])
