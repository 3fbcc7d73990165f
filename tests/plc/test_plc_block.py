"""A detection becomes slots: robot frame, pick order, status; inconsistent input is refused."""

from __future__ import annotations

import struct
from decimal import ROUND_CEILING, ROUND_HALF_UP, Decimal

import pytest
from hypothesis import given
from hypothesis import strategies as st
from plc_helpers import detection

from edge.errors import PlcValueError
from edge.plc.block import (
    decode_block,
    fault_block,
    register_yaw,
    result_block,
    to_robot,
    wrap_half_turn,
)
from edge.plc.codec import encode_values
from edge.plc.codes import SlotStatus, VerdictCode
from edge.plc.config import CellCalibration
from edge.plc.regmap import RegisterMap
from edge.result import Detection, ParcelResult, Verdict

IDENTITY = CellCalibration()


def parcel(
    pid: str,
    x: float,
    y: float,
    z: float,
    yaw: float = 0.0,
    visible: bool = True,
    present: bool = True,
) -> ParcelResult:
    return ParcelResult(pid, visible, present, x, y, z, yaw)


def test_calibration_turns_then_moves() -> None:
    cal = CellCalibration(x_mm=1000.0, y_mm=-200.0, z_mm=50.0, yaw_deg=90.0)
    x, y, z, yaw = to_robot(parcel("A", 100.0, 0.0, 900.0, 30.0), cal)
    assert (x, y, z, yaw) == pytest.approx(
        (1000.0, -100.0, 950.0, 120.0)
    )  # wrapped in the register
    assert to_robot(parcel("A", 1.0, 2.0, 3.0, 4.0), IDENTITY) == (1.0, 2.0, 3.0, 4.0)


@pytest.mark.parametrize(
    ("deg", "wrapped"),
    [(90, 90), (-90, 90), (91, -89), (180, 0), (-180, 0), (270, 90), (-91, 89), (0, 0)],
)
def test_yaw_stays_in_the_half_open_half_turn(deg: float, wrapped: float) -> None:
    assert wrap_half_turn(deg) == pytest.approx(wrapped)


@pytest.mark.parametrize(
    ("yaw", "cal_yaw", "raw"),
    [
        (0.005, 0.0, 1),  # half away from zero: a float wrap first made it 0.004999... -> 0
        (1.005, 0.0, 101),
        (12.345, 0.0, 1235),
        (-89.995, 0.0, 9000),  # -90.00 after rounding, so 90.00 after wrapping
        (89.995, 0.0, 9000),
        (-89.994, 0.0, -8999),
        (90.004, 0.0, 9000),
        (0.005, 10.0, 1001),
        (85.0, 10.0, -8500),
        (-5.005, -85.0, 8999),
    ],
)
def test_yaw_registers_are_rounded_to_their_resolution_then_wrapped(
    modbus_map: RegisterMap, yaw: float, cal_yaw: float, raw: int
) -> None:
    det = Detection("YAW", Verdict.OK, (), (parcel("A", 0, 0, 900, yaw),))
    block = result_block(det, CellCalibration(yaw_deg=cal_yaw), modbus_map.slot_count)
    image = bytearray(modbus_map.size)
    encode_values(modbus_map, block.values(modbus_map), image)
    f = modbus_map["parcels[0].yaw"]
    assert struct.unpack(">i", image[f.byte_offset : f.end])[0] == raw
    assert block.slots[0].yaw == pytest.approx(yaw + cal_yaw)  # as computed: the register wraps


@given(st.floats(-1000.0, 1000.0) | st.integers(-99999, 99999).map(lambda k: k / 1000 + 0.005))
def test_yaw_registers_hold_the_decimal_answer(modbus_map: RegisterMap, deg: float) -> None:
    """The register's yaw, also where no wrap is needed, is the one decimal arithmetic gives:
    rounded half away at 0.01 deg, then wrapped into (-90, 90]."""
    f = modbus_map["parcels[0].yaw"]
    steps = (Decimal(repr(deg)) / Decimal("0.01")).to_integral_value(rounding=ROUND_HALF_UP)
    held = steps * Decimal("0.01")
    turns = ((held - 90) / 180).to_integral_value(rounding=ROUND_CEILING)
    assert register_yaw(f, deg) == float(held - 180 * turns)


def test_a_float32_yaw_is_wrapped_after_float32_rounding(s7_map: RegisterMap) -> None:
    f = s7_map["parcels[0].yaw"]
    assert f.type == "float32"
    assert register_yaw(f, -89.99999999) == 90.0  # float32(-89.99999999) is -90.0
    assert register_yaw(f, 45.5) == 45.5


def test_slots_hold_visible_parcels_top_layer_first_then_x_then_y() -> None:
    parcels = (
        parcel("low", 0.0, 0.0, 600.0),
        parcel("b", 200.0, 0.0, 905.0),
        parcel("a", 100.0, 50.0, 890.0),
        parcel("c", 100.0, -50.0, 900.0),
        parcel("under", 0.0, 0.0, 300.0, visible=False),
    )
    block = result_block(Detection("P", Verdict.OK, (), parcels), IDENTITY, 20)
    assert [s.parcel_id for s in block.slots] == ["c", "a", "b", "low"]
    assert [s.index for s in block.slots] == [4, 3, 2, 1]  # 1-based model order
    assert all(s.status is SlotStatus.PICK for s in block.slots)
    assert block.pickable == {4: "c", 3: "a", 2: "b", 1: "low"}


def test_nok_releases_nothing_and_names_the_reason() -> None:
    parcels = (parcel("A", 0, 0, 900), parcel("B", 100, 0, 900, present=False))
    det = Detection("P", Verdict.NOK, (detection(verdict=Verdict.NOK, parcel="B").reasons), parcels)
    block = result_block(det, IDENTITY, 20)
    assert block.verdict is VerdictCode.NOK
    assert (block.reason_code, block.reason_parcel) == (101, 2)
    assert [s.status for s in block.slots] == [SlotStatus.FOUND, SlotStatus.MISSING]
    assert block.pickable == {}


def test_empty_slots_are_marked_by_status(modbus_map: RegisterMap) -> None:
    values = result_block(detection(2), IDENTITY, modbus_map.slot_count).values(modbus_map)
    assert values["parcel_count"] == 2
    assert values["parcels[1].status"] == SlotStatus.PICK
    assert values["parcels[0].x"] == 0.0  # a real pose at the origin is still PICK
    for i in range(2, modbus_map.slot_count):
        assert values[f"parcels[{i}].status"] == SlotStatus.EMPTY
    back = decode_block(values, modbus_map.slot_count)
    assert len(back.slots) == 2 and back.verdict is VerdictCode.OK


def test_more_visible_parcels_than_slots_are_left_for_later() -> None:
    block = result_block(detection(25), IDENTITY, 20)
    assert len(block.slots) == 20 and block.left_out == 5


def test_an_ok_with_a_missing_visible_parcel_is_never_sent() -> None:
    det = Detection("P", Verdict.OK, (), (parcel("A", 0, 0, 900, present=False),))
    with pytest.raises(PlcValueError, match="verdict OK but visible parcel A was not found"):
        result_block(det, IDENTITY, 20)
    with pytest.raises(PlcValueError, match="NOK without a reason"):
        result_block(Detection("P", Verdict.NOK, (), ()), IDENTITY, 20)


def test_fault_block_has_no_slots(modbus_map: RegisterMap) -> None:
    values = fault_block(211).values(modbus_map)
    assert (values["verdict"], values["reason_code"], values["parcel_count"]) == (3, 211, 0)
    assert values["parcels[0].status"] == SlotStatus.EMPTY
