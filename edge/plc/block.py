"""What a detection becomes in the PLC's result block: pure, no I/O.

- Poses go from the ground frame (where a :class:`~edge.result.Detection`
  reports them) to the robot frame by the cell calibration: a rotation about
  ``z`` by ``yaw_deg`` and an offset, ``p_robot = R(yaw) p_ground + (x, y, z)``.
  In the registers yaw is in (-90, 90] (a parcel's top face looks the same
  turned by 180°): the robot-frame angle is rounded to the register's
  resolution first and wrapped after (:func:`register_yaw`), so -89.995° at
  0.01° is 90.00, never -90.00, and 0.005° is 0.01 by the half-away rule,
  never 0.00 through a wrap's binary rounding.
- Slots hold the *visible* parcels (the ones the robot can reach now) in pick
  order: top layer first (parcels whose tops are within
  :data:`LAYER_TOLERANCE_MM` of the highest one form a layer), and within a
  layer by robot ``x``, then robot ``y``, ascending.
- A slot's ``status`` alone says whether its pose may be used; an unused slot
  is EMPTY (its pose fields are written as 0 and mean nothing).
- ``index`` is the parcel's 1-based position in the detection (the model's
  order); the PLC reports it in ``picked``.
"""

from __future__ import annotations

import functools
import math
import struct
from collections.abc import Mapping
from dataclasses import dataclass
from decimal import ROUND_CEILING, Decimal

from edge.errors import PlcValueError
from edge.plc.codec import from_raw, to_raw
from edge.plc.codes import NORMAL_CODES, SlotStatus, VerdictCode, reason_code
from edge.plc.config import CellCalibration
from edge.plc.regmap import Field, RegisterMap
from edge.result import Detection, ParcelResult, Verdict

Value = bool | int | float | str

# Parcel tops closer than this to the highest remaining top belong to its layer.
LAYER_TOLERANCE_MM = 30.0
HALF_TURN = Decimal(180)


@dataclass(frozen=True)
class Slot:
    """One filled slot: a parcel in the robot frame (mm, deg).

    ``yaw`` is the angle as computed (parcel yaw plus the calibration's, any
    turn); the register holds it rounded, then wrapped into (-90, 90].
    """

    index: int
    parcel_id: str
    status: SlotStatus
    x: float
    y: float
    z: float
    yaw: float


@dataclass(frozen=True)
class ResultBlock:
    """The result as the PLC sees it, before encoding."""

    verdict: VerdictCode
    reason_code: int
    reason_parcel: int = 0
    pallet_id: str = ""
    slots: tuple[Slot, ...] = ()
    left_out: int = 0  # visible parcels beyond the map's slot count (picked next time)

    @property
    def pickable(self) -> dict[int, str]:
        """index -> parcel id of the slots released for picking."""
        return {s.index: s.parcel_id for s in self.slots if s.status is SlotStatus.PICK}

    def values(self, regmap: RegisterMap) -> dict[str, Value]:
        """Every result-block field of ``regmap`` (all slots: filled or EMPTY)."""
        out: dict[str, Value] = {
            "verdict": int(self.verdict),
            "reason_code": self.reason_code,
            "reason_parcel": self.reason_parcel,
            "parcel_count": len(self.slots),
            "pallet_id": self.pallet_id,
        }
        names = regmap.names
        for i, (index, status, x, y, z, yaw) in enumerate(_slot_names(regmap.slot_count)):
            if i < len(self.slots):
                s = self.slots[i]
                out[index], out[status] = s.index, int(s.status)
                out[x], out[y], out[z] = s.x, s.y, s.z
                out[yaw] = register_yaw(regmap[yaw], s.yaw) if yaw in names else 0
            else:
                out[index], out[status] = 0, int(SlotStatus.EMPTY)
                out[x] = out[y] = out[z] = out[yaw] = 0
        return {k: v for k, v in out.items() if k in names}


@functools.lru_cache(maxsize=8)
def _slot_names(count: int) -> tuple[tuple[str, str, str, str, str, str], ...]:
    """Each slot's field names (index, status, x, y, z, yaw): built once, not per result."""
    return tuple(
        tuple(f"parcels[{i}].{n}" for n in ("index", "status", "x", "y", "z", "yaw"))  # type: ignore[misc]
        for i in range(count)
    )


def fault_block(code: int) -> ResultBlock:
    """The answer to a request the appliance could not serve: verdict 3, no slots."""
    return ResultBlock(VerdictCode.FAULT, code)


def to_robot(p: ParcelResult, cal: CellCalibration) -> tuple[float, float, float, float]:
    """(x, y, z, yaw) of a parcel's top-face centre in the robot frame.

    ``yaw`` is the exact decimal sum of the two angles, not yet wrapped: the
    register wraps it after rounding (:func:`register_yaw`).
    """
    a = math.radians(cal.yaw_deg)
    c, s = math.cos(a), math.sin(a)
    x = c * p.x_mm - s * p.y_mm + cal.x_mm
    y = s * p.x_mm + c * p.y_mm + cal.y_mm
    return x, y, p.z_mm + cal.z_mm, float(_exact(p.yaw_deg) + _exact(cal.yaw_deg))


def wrap_half_turn(deg: float) -> float:
    """An angle in degrees mapped into (-90, 90], in decimal: no binary rounding on the way."""
    return float(_wrap(_exact(deg)))


def register_yaw(f: Field, deg: float) -> float:
    """The yaw field ``f`` holds for ``deg``: rounded to its resolution first, then wrapped.

    Wrapping first and rounding after breaks both rules at the edges: a
    float wrap turns 0.005° into 0.004999…° (sent as 0.00 at 0.01°), and
    -89.995° rounds to -90.00, outside (-90, 90].
    """
    raw = to_raw(f, deg)
    if f.type == "float32":  # the register's resolution is float32's
        raw = struct.unpack(">f", struct.pack(">f", raw))[0]
    held = from_raw(f, raw)
    assert isinstance(held, int | float)
    if -90.0 < held <= 90.0:  # the wrap would give it back as it is
        return float(held)
    return float(_wrap(_exact(float(held))))


def _exact(deg: float) -> Decimal:
    """A float by its shortest decimal form (12.345 is 12.345, not 12.3449999…)."""
    return Decimal(repr(float(deg)))


def _wrap(deg: Decimal) -> Decimal:
    """``deg`` minus the whole half turns that bring it into (-90, 90]."""
    turns = ((deg - 90) / HALF_TURN).to_integral_value(rounding=ROUND_CEILING)
    return deg - HALF_TURN * turns


def result_block(detection: Detection, cal: CellCalibration, slot_count: int) -> ResultBlock:
    """The result block for a detection; raises :class:`PlcValueError` if it is inconsistent.

    An inconsistent detection (OK with a missing visible parcel, NOK without a
    reason) is never sent as it is: the caller answers with a fault instead.
    """
    ok = detection.verdict is Verdict.OK
    index = {p.id: i + 1 for i, p in enumerate(detection.parcels)}
    candidates: list[Slot] = []
    for p in detection.parcels:
        if not p.visible:
            continue
        if ok and not p.present:
            raise PlcValueError(
                f"pallet {detection.pallet_id}: verdict OK but visible parcel {p.id} was not found"
            )
        status = (SlotStatus.PICK if ok else SlotStatus.FOUND) if p.present else SlotStatus.MISSING
        x, y, z, yaw = to_robot(p, cal)
        candidates.append(Slot(index[p.id], p.id, status, x, y, z, yaw))
    ordered = pick_order(candidates)
    if ok:
        code, parcel = NORMAL_CODES["OK"], 0
    else:
        if not detection.reasons:
            raise PlcValueError(f"pallet {detection.pallet_id}: verdict NOK without a reason")
        first = detection.reasons[0]
        code = reason_code(first.code)
        parcel = index.get(first.parcel, 0) if first.parcel is not None else 0
    verdict = VerdictCode.OK if ok else VerdictCode.NOK
    return ResultBlock(
        verdict,
        code,
        parcel,
        detection.pallet_id,
        tuple(ordered[:slot_count]),
        max(0, len(ordered) - slot_count),
    )


def pick_order(slots: list[Slot]) -> list[Slot]:
    """Top layer first; within a layer by x, then y (robot frame)."""
    rest = sorted(slots, key=lambda s: -s.z)
    ordered: list[Slot] = []
    while rest:
        top = rest[0].z
        layer = [s for s in rest if s.z >= top - LAYER_TOLERANCE_MM]
        rest = [s for s in rest if s.z < top - LAYER_TOLERANCE_MM]
        ordered.extend(sorted(layer, key=lambda s: (s.x, s.y, s.index)))
    return ordered


def decode_block(values: Mapping[str, Value], slot_count: int) -> ResultBlock:
    """The inverse of :meth:`ResultBlock.values` (what a PLC reads back), for tests and tools."""
    slots = []
    for i in range(min(int(values["parcel_count"]), slot_count)):
        status = SlotStatus(int(values[f"parcels[{i}].status"]))
        slots.append(
            Slot(
                int(values[f"parcels[{i}].index"]),
                "",
                status,
                *(float(values[f"parcels[{i}].{a}"]) for a in ("x", "y", "z", "yaw")),
            )
        )
    return ResultBlock(
        VerdictCode(int(values["verdict"])),
        int(values["reason_code"]),
        int(values.get("reason_parcel", 0)),
        str(values.get("pallet_id", "")),
        tuple(slots),
    )
