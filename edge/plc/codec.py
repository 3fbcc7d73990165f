"""Pure codec: engineering values <-> the bytes of a register map's image.

Both protocols are handled as one byte image:

- **Modbus**: register ``a`` is bytes ``2a, 2a+1`` of the image, high byte
  first (bytes inside a register are always big-endian). A 32-bit value takes
  two registers; the map's ``word_order`` says which comes first: ``big`` =
  high word at the lower address (``ABCD``), ``little`` = low word first
  (``CDAB``, what ``mbpoll`` reads without ``-B``). A ``bool`` is a whole
  register holding 0 or 1.
- **S7**: the image is the data block, big-endian throughout; a ``bool`` is
  one bit of a byte.

Scaling: engineering value = raw × scale. Integers are rounded half away from
zero from the value's shortest decimal form (``12.35`` mm at scale 0.1 is
124, never banker's 123 or 123.4999… = 123); a value outside the type's range,
NaN or infinity raises :class:`PlcValueError` naming the field: nothing is
clipped. Strings are ASCII, padded with NUL bytes.
"""

from __future__ import annotations

import functools
import math
import struct
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from decimal import ROUND_HALF_UP, Decimal

from edge.errors import PlcValueError
from edge.plc.regmap import INTEGER_TYPES, Field, RegisterMap

Value = bool | int | float | str

_FLOAT32_MAX = 3.4028234663852886e38
_STRUCT = {"uint16": ">H", "int16": ">h", "uint32": ">I", "int32": ">i", "float32": ">f"}
_EXACT_INT = 2**53  # integers a float holds exactly
_TIE_MARGIN = 1e-9  # relative: far wider than the float quotient's error (~5e-16)


def round_half_away(x: float | Decimal) -> int:
    """Round to the nearest integer, halves away from zero (2.5 -> 3, -2.5 -> -3)."""
    return int(Decimal(x).to_integral_value(rounding=ROUND_HALF_UP))


def scaled_integer(value: int | float, scale: float) -> int:
    """``value / scale`` rounded half away from zero, both taken in their shortest decimal form.

    A quotient whose fraction is clearly away from one half is rounded in float
    arithmetic: its error (a few parts in 1e16) cannot move it across an integer
    or a half, so the integer is the one exact decimal arithmetic gives, at a
    fraction of the cost (a result block has hundreds of fields). Near a half,
    and for integers beyond a float's 53 bits, the decimal quotient decides.
    """
    if not (isinstance(value, int) and abs(value) > _EXACT_INT):
        n = _round_clear(value / scale)
        if n is not None:
            return n
    exact = Decimal(value) if isinstance(value, int) else Decimal(repr(float(value)))
    return round_half_away(exact / Decimal(repr(scale)))


def _round_clear(q: float) -> int | None:
    """``q`` rounded to the nearest integer if its fraction is clearly away from one half
    (then float arithmetic gives the exact answer); ``None`` when the decimal form must decide."""
    if not math.isfinite(q):
        return None
    a = abs(q)
    whole = math.floor(a)
    fraction = a - whole  # exact in binary floating point
    if abs(fraction - 0.5) <= _TIE_MARGIN * (1.0 + a):
        return None
    n = whole + (1 if fraction > 0.5 else 0)
    return n if q >= 0 else -n


def to_raw(f: Field, value: Value) -> Value:
    """The raw register value for an engineering value (scaled, rounded, range-checked)."""
    if f.type == "bool":
        if not isinstance(value, bool):
            raise PlcValueError(f"{f.name}: a bool field needs True or False, got {value!r}")
        return value
    if f.type == "string":
        if not isinstance(value, str):
            raise PlcValueError(f"{f.name}: a string field needs a str, got {value!r}")
        if not value.isascii() or "\x00" in value:
            raise PlcValueError(f"{f.name}: {value!r} is not plain ASCII")
        if len(value) > f.length:
            raise PlcValueError(f"{f.name}: {value!r} is longer than {f.length} characters")
        return value
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise PlcValueError(f"{f.name}: needs a number, got {value!r}")
    if not math.isfinite(value):
        raise PlcValueError(f"{f.name}: {value!r} cannot be sent to the PLC")
    if f.type == "float32":
        raw = value / f.scale
        if abs(raw) > _FLOAT32_MAX:
            raise PlcValueError(f"{f.name}: {value!r} is beyond the float32 range")
        return float(raw)
    n = scaled_integer(value, f.scale)
    lo, hi, _ = INTEGER_TYPES[f.type]
    if not lo <= n <= hi:
        raise PlcValueError(
            f"{f.name}: {value!r} {f.unit} is raw {n}, outside the {f.type} "
            f"range [{lo}, {hi}] at scale {f.scale}"
        )
    return n


def from_raw(f: Field, raw: Value) -> Value:
    """The engineering value of a raw register value (raw × scale)."""
    if f.type in ("bool", "string") or f.scale == 1:
        return raw
    if f.type == "float32":
        return float(raw) * f.scale
    divisor = _divisor(f.scale)
    if divisor is not None and abs(int(raw)) <= _EXACT_INT:
        # raw × scale is exactly raw / divisor, and a float division is correctly
        # rounded: the same float as the decimal product gives.
        return int(raw) / divisor
    return float(Decimal(int(raw)) * Decimal(repr(f.scale)))


@functools.lru_cache(maxsize=64)
def _divisor(scale: float) -> int | None:
    """The integer ``1 / scale`` when that is exact in decimal (0.1, 0.01, 0.5 ...), else None."""
    exact = Decimal(repr(scale))
    inverse = 1 / exact
    if inverse != inverse.to_integral_value() or exact * int(inverse) != 1:
        return None
    return int(inverse)


def encode_into(image: bytearray, f: Field, value: Value) -> None:
    """Write one field's engineering value into ``image`` (nothing else changes)."""
    _put_raw(image, f, to_raw(f, value))


def _put_raw(image: bytearray, f: Field, raw: Value) -> None:
    """Write a raw value that :func:`to_raw` made into the field's bytes."""
    if f.type == "bool":
        if f.bit is None:  # Modbus: a register holding 0 or 1
            image[f.byte_offset : f.end] = (1 if raw else 0).to_bytes(2, "big")
        elif raw:
            image[f.byte_offset] |= 1 << f.bit
        else:
            image[f.byte_offset] &= ~(1 << f.bit) & 0xFF
        return
    if f.type == "string":
        data = str(raw).encode("ascii").ljust(f.size, b"\x00")
    else:
        data = _swap_words(f, struct.pack(_STRUCT[f.type], raw))
    image[f.byte_offset : f.end] = data


def decode(image: bytes | bytearray, f: Field) -> Value:
    """One field's engineering value from ``image``.

    A Modbus ``bool`` register holding anything but 0 or 1 raises
    :class:`PlcValueError`: the PLC must write 0 or 1.
    """
    data = bytes(image[f.byte_offset : f.end])
    if len(data) != f.size:
        raise PlcValueError(f"{f.name}: the image ends before the field")
    if f.type == "bool":
        if f.bit is not None:
            return bool(data[0] >> f.bit & 1)
        word = int.from_bytes(data, "big")
        if word not in (0, 1):
            raise PlcValueError(f"{f.name}: a bool register must hold 0 or 1, got {word}")
        return word == 1
    if f.type == "string":
        return data.rstrip(b"\x00").decode("ascii", errors="replace")
    (raw,) = struct.unpack(_STRUCT[f.type], _swap_words(f, data))
    return from_raw(f, raw)


def encode_values(
    regmap: RegisterMap, values: Mapping[str, Value], image: bytearray
) -> list[Field]:
    """Encode several fields into ``image``; all are checked before any byte changes.

    Returns the fields written, in map order. Unknown names are an error (a bug).
    """
    fields = sorted((regmap[name] for name in values), key=_position)
    raws = [to_raw(f, values[f.name]) for f in fields]
    for f, raw in zip(fields, raws, strict=True):
        _put_raw(image, f, raw)
    return fields


class Encoded(Mapping[str, Value]):
    """Field values checked and turned into raw values once (:meth:`Encoder.check`).

    A mapping of the engineering values, like any group of a step's writes, that
    also carries the raws and the byte spans they cover: writing it into an image
    (:meth:`put`) checks and rounds nothing again.
    """

    def __init__(self, values: Mapping[str, Value], layout: _Layout, raws: list[Value]) -> None:
        self._values = values
        self._layout = layout
        self._raws = raws
        self.spans = layout.spans  # (start, end) of the bytes the fields cover, map order

    def __getitem__(self, name: str) -> Value:
        return self._values[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self._values)

    def __len__(self) -> int:
        return len(self._values)

    def __repr__(self) -> str:
        return f"Encoded({dict(self._values)!r})"

    def put(self, image: bytearray) -> None:
        """Write the raws into ``image`` (nothing else changes)."""
        raws = self._raws
        for write, first, end in self._layout.runs:
            write(image, raws[first:end])


class Encoder:
    """One map's fields ready to encode: a raw function per field, built once.

    :meth:`check` gives what :func:`encode_values` would write, with the same
    rounding and the same errors, at a fraction of the cost (a result block
    has over a hundred fields): an integer field's raw is computed in float
    arithmetic when that is exact (:func:`_round_clear`) and by :func:`to_raw`
    otherwise, which also says what is wrong with a value. Adjacent numeric
    fields are written by one ``struct`` pack.
    """

    _LAYOUTS = 64  # distinct field sets remembered (a handshake writes a handful)

    def __init__(self, regmap: RegisterMap) -> None:
        self.regmap = regmap
        self._raw = {f.name: _raw_function(f) for f in regmap.fields}
        self._layouts: dict[tuple[str, ...], _Layout] = {}

    def check(self, values: Mapping[str, Value]) -> Encoded:
        """``values`` checked and encoded; :class:`PlcValueError` names the first bad field.

        Unknown names are an error (a bug), as in :func:`encode_values`.
        """
        layout = self._layout(tuple(values))
        raws = [raw(values[name]) for name, raw in zip(layout.names, layout.raw, strict=True)]
        return Encoded(values, layout, raws)

    def _layout(self, names: tuple[str, ...]) -> _Layout:
        layout = self._layouts.get(names)
        if layout is None:
            fields = sorted((self.regmap[n] for n in names), key=_position)
            layout = _Layout(
                tuple(f.name for f in fields),
                tuple(self._raw[f.name] for f in fields),
                _runs(fields),
                tuple(spans(fields)),
            )
            if len(self._layouts) < self._LAYOUTS:
                self._layouts[names] = layout
        return layout


_Writer = Callable[[bytearray, Sequence[Value]], None]


@dataclass(frozen=True)
class _Layout:
    names: tuple[str, ...]  # map order
    raw: tuple[Callable[[Value], Value], ...]
    runs: tuple[tuple[_Writer, int, int], ...]  # (writer, first raw, end raw)
    spans: tuple[tuple[int, int], ...]


def _raw_function(f: Field) -> Callable[[Value], Value]:
    """:func:`to_raw` for ``f``, with a float fast path for integer fields."""
    if f.type not in INTEGER_TYPES:
        return lambda value: to_raw(f, value)
    lo, hi, _ = INTEGER_TYPES[f.type]
    scale = f.scale

    def raw(value: Value) -> Value:
        kind = type(value)
        if kind is int and scale == 1.0:
            if lo <= value <= hi:  # type: ignore[operator]
                return value
        elif isinstance(value, float) or (kind is int and abs(value) <= _EXACT_INT):  # type: ignore[arg-type]
            if not value:  # 0 at any scale (an empty slot's pose)
                return 0
            n = _round_clear(value / scale)  # type: ignore[operator]
            if n is not None and lo <= n <= hi:
                return n
        return to_raw(f, value)  # the exact decision, or the error that names the field

    return raw


def _runs(fields: Sequence[Field]) -> tuple[tuple[_Writer, int, int], ...]:
    """Writers for ``fields`` (sorted): one ``struct`` pack for each run of adjacent numbers
    in big word order, :func:`_put_raw` for each other field."""
    runs: list[tuple[_Writer, int, int]] = []
    i = 0
    while i < len(fields):
        end = i + 1
        if _packs(fields[i]):
            while (
                end < len(fields)
                and _packs(fields[end])
                and fields[end].byte_offset == fields[end - 1].end
            ):
                end += 1
            packer = struct.Struct(">" + "".join(_STRUCT[f.type][1] for f in fields[i:end]))
            runs.append((_packing(packer, fields[i].byte_offset), i, end))
        else:
            runs.append((_putting(fields[i]), i, end))
        i = end
    return tuple(runs)


def _packs(f: Field) -> bool:
    return f.type in _STRUCT and not (f.word_order == "little" and f.size == 4)


def _packing(packer: struct.Struct, offset: int) -> _Writer:
    return lambda image, raws: packer.pack_into(image, offset, *raws)


def _putting(f: Field) -> _Writer:
    return lambda image, raws: _put_raw(image, f, raws[0])


def _position(f: Field) -> tuple[int, int]:
    return f.byte_offset, f.bit or 0


def decode_fields(
    regmap: RegisterMap, image: bytes | bytearray, names: Iterable[str]
) -> dict[str, Value]:
    """Decode several fields by name."""
    return {name: decode(image, regmap[name]) for name in names}


def spans(fields: Sequence[Field]) -> list[tuple[int, int]]:
    """Byte ranges (start, end) covering ``fields``, adjacent ones merged, gaps kept out."""
    out: list[tuple[int, int]] = []
    for f in sorted(fields, key=lambda f: f.byte_offset):
        if out and f.byte_offset <= out[-1][1]:
            out[-1] = (out[-1][0], max(out[-1][1], f.end))
        else:
            out.append((f.byte_offset, f.end))
    return out


def bytes_to_registers(data: bytes | bytearray) -> list[int]:
    """Big-endian 16-bit registers from an even number of bytes."""
    if len(data) % 2:
        raise ValueError("Modbus data must be a whole number of registers")
    return [int.from_bytes(data[i : i + 2], "big") for i in range(0, len(data), 2)]


def registers_to_bytes(registers: Iterable[int]) -> bytes:
    """Bytes of 16-bit registers, each high byte first."""
    return b"".join(int(r).to_bytes(2, "big") for r in registers)


def _swap_words(f: Field, data: bytes) -> bytes:
    if f.word_order == "little" and len(data) == 4:
        return data[2:] + data[:2]
    return data
