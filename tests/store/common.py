"""Models and detections the store tests share."""

from __future__ import annotations

from edge.model import PalletModel, parse_model
from edge.result import Detection, ParcelResult, Verdict


def make_model(
    pallet_id: str = "EPAL-000123", layers: int = 1, height: float = 250.0, shift_mm: float = 0.0
) -> PalletModel:
    """A 3 x 2 grid of 400 x 400 mm parcels per layer on a euro pallet."""
    parcels = [
        {
            "id": f"L{k + 1}-{chr(65 + j)}{i + 1}",
            "size_mm": [400, 400, height],
            "center_mm": [200 + 400 * i + shift_mm, 200 + 400 * j],
            "base_mm": k * height,
        }
        for k in range(layers)
        for j in range(2)
        for i in range(3)
    ]
    return parse_model({"pallet_id": pallet_id, "parcels": parcels}, source="<test>")


def make_detection(model: PalletModel, dx_mm: float = 3.0) -> Detection:
    """An OK detection of every parcel of ``model``, shifted by ``dx_mm``."""
    return Detection(
        model.pallet_id,
        Verdict.OK,
        (),
        tuple(
            ParcelResult(
                p.id,
                True,
                True,
                p.center_mm[0] - 600 + dx_mm,
                p.center_mm[1] - 400,
                144 + p.top_mm,
                0.5,
                dx_mm,
                0.0,
                0.5,
            )
            for p in model.parcels
        ),
        {"total": 3.0},
    )
