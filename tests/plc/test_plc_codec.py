"""The codec: round trips (hypothesis), explicit rounding and word order, refusals."""

from __future__ import annotations

import dataclasses
import math
import struct
from decimal import Decimal

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from pymodbus.client.mixin import ModbusClientMixin

from edge.errors import PlcValueError
from edge.plc.codec import (
    Encoder,
    bytes_to_registers,
    decode,
    encode_into,
    encode_values,
    from_raw,
    registers_to_bytes,
    round_half_away,
    spans,
    to_raw,
)
from edge.plc.regmap import INTEGER_TYPES, Field, RegisterMap

DT = ModbusClientMixin.DATATYPE


def field(
    ftype: str,
    scale: float = 1.0,
    word_order: str = "big",
    offset: int = 4,
    bit: int | None = None,
    length: int = 0,
) -> Field:
    size = (
        1 if bit is not None else length if ftype == "string" else 4 if ftype.endswith("32") else 2
    )
    return Field("f", ftype, "read", offset, size, bit, scale, "mm", "", length, word_order)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("value", "expected"),
    [(2.5, 3), (-2.5, -3), (0.5, 1), (-0.5, -1), (1.4999999, 1), (3.5, 4), (4.5, 5)],
)
def test_round_half_away_from_zero(value: float, expected: int) -> None:
    assert round_half_away(value) == expected
    assert round(4.5) == 4  # what the codec must not do


@pytest.mark.parametrize(
    ("value", "raw"),
    [(12.35, 124), (-12.35, -124), (0.05, 1), (-0.05, -1), (12.34, 123), (1e-9, 0)],
)
def test_scaling_rounds_the_printed_value_half_away(value: float, raw: int) -> None:
    assert to_raw(field("int32", 0.1), value) == raw


@pytest.mark.parametrize("ftype", sorted(INTEGER_TYPES))
@pytest.mark.parametrize("word_order", ["big", "little"])
@given(data=st.data())
def test_integer_round_trip_is_exact(ftype: str, word_order: str, data: st.DataObject) -> None:
    lo, hi, _ = INTEGER_TYPES[ftype]
    scale = data.draw(st.sampled_from([1.0, 0.1, 0.01, 0.5, 10.0]))
    raw = data.draw(st.integers(lo, hi))
    f = field(ftype, scale, word_order)
    image = bytearray(b"\xa5" * 12)
    value = raw * scale if scale != 1 else raw
    encode_into(image, f, value)
    assert image[:4] == b"\xa5" * 4 and image[8:] == b"\xa5" * 4  # nothing else touched
    assert to_raw(f, decode(image, f)) == raw
    assert abs(float(decode(image, f)) - raw * scale) <= 1e-9 * max(1.0, abs(raw * scale))


@given(value=st.floats(-2e5, 2e5, allow_nan=False), word_order=st.sampled_from(["big", "little"]))
def test_scaled_value_decodes_within_half_a_step(value: float, word_order: str) -> None:
    f = field("int32", 0.1, word_order)
    image = bytearray(8)
    encode_into(image, f, value)
    assert abs(float(decode(image, f)) - value) <= 0.05 + 1e-9


@given(
    value=st.floats(width=32, allow_nan=False, allow_infinity=False),
    word_order=st.sampled_from(["big", "little"]),
)
def test_float32_round_trip(value: float, word_order: str) -> None:
    f = field("float32", 1.0, word_order)
    image = bytearray(8)
    encode_into(image, f, value)
    assert decode(image, f) == value


@given(text=st.text(alphabet=st.characters(min_codepoint=1, max_codepoint=127), max_size=32))
def test_string_round_trip(text: str) -> None:
    f = field("string", length=32, offset=0)
    image = bytearray(32)
    encode_into(image, f, text)
    assert decode(image, f) == text


@given(bits=st.lists(st.booleans(), min_size=8, max_size=8))
def test_s7_bits_leave_their_neighbours_alone(bits: list[bool]) -> None:
    image = bytearray(1)
    for b, v in enumerate(bits):
        encode_into(image, field("bool", offset=0, bit=b), v)
    assert [decode(image, field("bool", offset=0, bit=b)) for b in range(8)] == bits


@pytest.mark.parametrize(
    ("word_order", "dtype", "value"),
    [
        ("big", DT.INT32, -123456),
        ("little", DT.INT32, -123456),
        ("big", DT.UINT32, 4000000000),
        ("little", DT.FLOAT32, 1.5),
    ],
)
def test_word_order_matches_pymodbus(word_order: str, dtype: DT, value: float) -> None:
    ftype = {DT.INT32: "int32", DT.UINT32: "uint32", DT.FLOAT32: "float32"}[dtype]
    f = field(ftype, word_order=word_order, offset=0)
    image = bytearray(4)
    encode_into(image, f, value)
    assert bytes_to_registers(image) == ModbusClientMixin.convert_to_registers(
        value, dtype, word_order=word_order
    )  # type: ignore[arg-type]


def test_big_word_order_is_high_word_first() -> None:
    image = bytearray(4)
    encode_into(image, field("uint32", offset=0), 0x12345678)
    assert bytes_to_registers(image) == [0x1234, 0x5678]
    encode_into(image, field("uint32", word_order="little", offset=0), 0x12345678)
    assert bytes_to_registers(image) == [0x5678, 0x1234]


@pytest.mark.parametrize(
    ("f", "value", "message"),
    [
        (field("int16", 0.1), 3276.8, r"f: 3276.8 mm is raw 32768, outside the int16 range"),
        (field("uint16"), -1, r"outside the uint16 range"),
        (field("int32", 0.1), math.nan, r"cannot be sent"),
        (field("int32", 0.1), math.inf, r"cannot be sent"),
        (field("float32"), 1e39, r"beyond the float32 range"),
        (field("uint16"), "7", r"needs a number"),
        (field("uint16"), True, r"needs a number"),
        (field("bool", bit=0), 1, r"needs True or False"),
        (field("string", length=4), "ABCDE", r"longer than 4"),
        (field("string", length=8), "Grüße", r"not plain ASCII"),
    ],
)
def test_values_that_do_not_fit_are_refused_never_clipped(
    f: Field, value: object, message: str
) -> None:
    image = bytearray(16)
    with pytest.raises(PlcValueError, match=message):
        encode_into(image, f, value)  # type: ignore[arg-type]
    assert image == bytearray(16)


def test_modbus_bool_register_must_hold_0_or_1() -> None:
    f = field("bool", offset=0)
    assert decode(registers_to_bytes([1]), f) is True
    with pytest.raises(PlcValueError, match="must hold 0 or 1, got 2"):
        decode(registers_to_bytes([2]), f)


def test_encode_values_checks_all_before_writing(modbus_map: RegisterMap) -> None:
    image = bytearray(modbus_map.size)
    with pytest.raises(PlcValueError, match=r"parcels\[0\].x"):
        encode_values(modbus_map, {"verdict": 1, "parcels[0].x": 1e12}, image)
    assert image == bytearray(modbus_map.size)
    written = encode_values(modbus_map, {"result_seq": 7, "result_job_id": 3}, image)
    assert [f.name for f in written] == ["result_job_id", "result_seq"]
    assert spans(written) == [(40, 44)]
    assert struct.unpack(">HH", image[40:44]) == (3, 7)


# ----------------------------------------------------------------- the encoder's fast paths

# One field of each kind the codec knows, back to back in one map (adjacent numbers are
# packed together), a string and both bools among them.
NUMBERS = tuple(
    field(t, s, w, 0)
    for t in sorted(INTEGER_TYPES)
    for s in (1.0, 0.1, 0.01, 0.5, 0.3, 10.0)
    for w in ("big", "little")
)
ENCODER_FIELDS = (
    *NUMBERS[:20],
    field("string", length=6, offset=0),
    *NUMBERS[20:30],
    field("bool", offset=0, bit=3),  # S7: one bit of a byte
    *NUMBERS[30:],
    field("float32", 0.1, "little", 0),
    field("float32", 1.0, "big", 0),
    field("bool", offset=0),  # Modbus: a whole register
    field("uint16", 0.1),
)
OFFSETS = [sum(f.size for f in ENCODER_FIELDS[:i]) for i in range(len(ENCODER_FIELDS))]
ENCODER_MAP = RegisterMap(
    "modbus",
    tuple(
        dataclasses.replace(f, name=f"f{i}", byte_offset=offset)
        for i, (f, offset) in enumerate(zip(ENCODER_FIELDS, OFFSETS, strict=True))
    ),
    slot_count=0,
)
ENCODER_NAMES = [f.name for f in ENCODER_MAP.fields]
VALUES = (
    st.floats()  # NaN and infinities too
    | st.floats(-1e6, 1e6).map(lambda v: float(repr(round(v, 2) + 0.005)))  # printed halves
    | st.integers(-(2**70), 2**70)
    | st.integers(-70000, 70000)
    | st.floats(-1e6, 1e6).map(np.float64)
    | st.just(0)
    | st.booleans()
    | st.text(st.characters(max_codepoint=300), max_size=8)
)


@st.composite
def field_values(draw: st.DrawFn) -> dict[str, object]:
    """Values for a run of neighbouring fields (often), plus a few anywhere in the map."""
    first = draw(st.integers(0, len(ENCODER_NAMES) - 1))
    names = ENCODER_NAMES[first : first + draw(st.integers(0, 12))]
    names += draw(st.lists(st.sampled_from(ENCODER_NAMES), max_size=4))
    return {
        n: draw(
            fitting(ENCODER_MAP[n]) | VALUES if draw(st.booleans()) else fitting(ENCODER_MAP[n])
        )
        for n in names
    }


def fitting(f: Field) -> st.SearchStrategy[object]:
    """Values ``f`` takes (so that runs of fields get written, not refused)."""
    if f.type == "bool":
        return st.booleans()
    if f.type == "string":
        return st.text("AZ09-", max_size=f.length)
    return st.integers(0, 200) | st.floats(0, 200)


@given(field_values())
def test_encoder_writes_what_encode_values_writes_or_refuses_alike(
    values: dict[str, object],
) -> None:
    slow, fast = bytearray(b"\xa5" * ENCODER_MAP.size), bytearray(b"\xa5" * ENCODER_MAP.size)
    slow_error = fast_error = None
    try:
        written = encode_values(ENCODER_MAP, values, slow)  # type: ignore[arg-type]
    except PlcValueError as err:
        slow_error = str(err)
    try:
        encoded = Encoder(ENCODER_MAP).check(values)  # type: ignore[arg-type]
        encoded.put(fast)
    except PlcValueError as err:
        fast_error = str(err)
    assert fast_error == slow_error
    assert fast == slow  # also every byte no field of values covers: untouched
    if slow_error is None:
        assert encoded == values and encoded.spans == tuple(spans(written))


@given(
    st.integers(-(2**32), 2**32),
    st.sampled_from((0.1, 0.01, 0.001, 0.5, 0.25, 0.125, 0.2, 0.05, 0.3, 1e-6, 2.0, 10.0)),
)
def test_decoded_scaled_integers_are_the_decimal_product(raw: int, scale: float) -> None:
    assert from_raw(field("int32", scale), raw) == float(Decimal(raw) * Decimal(repr(scale)))


@pytest.mark.parametrize(
    ("f", "value", "message"),
    [
        (field("int16", 0.1), 3276.8, r"f: 3276.8 mm is raw 32768, outside the int16 range"),
        (field("int32", 0.1), math.nan, r"cannot be sent"),
        (field("uint16"), True, r"needs a number"),
        (field("uint16", 0.1), -0.06, r"f: -0.06 mm is raw -1, outside the uint16 range"),
    ],
)
def test_the_encoder_refuses_naming_the_field(f: Field, value: object, message: str) -> None:
    regmap = RegisterMap("modbus", (f,), slot_count=0)
    with pytest.raises(PlcValueError, match=message):
        Encoder(regmap).check({"f": value})  # type: ignore[dict-item]
