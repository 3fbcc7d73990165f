"""The vocabulary of a register map: field names, types, and the validated map itself.

A :class:`RegisterMap` holds :class:`Field` records located in the protocol's
byte image; :mod:`edge.plc.regmap` builds one from a ``plc_maps/*.yaml`` file.
Code refers to fields by name only.
"""

from __future__ import annotations

from collections.abc import Iterator, KeysView
from dataclasses import dataclass
from typing import Any, Literal

Protocol = Literal["modbus", "s7"]

# Modbus: at most this many registers in one read request (function code 3).
MODBUS_MAX_READ = 125
MODBUS_ADDRESS_SPACE = 65536

INTEGER_TYPES = {
    "uint16": (0, 2**16 - 1, 2),
    "int16": (-(2**15), 2**15 - 1, 2),
    "uint32": (0, 2**32 - 1, 4),
    "int32": (-(2**31), 2**31 - 1, 4),
}
TYPES = ("bool", *INTEGER_TYPES, "float32", "string")

# Who writes each known field, and the types that make sense for it.
_COUNTER = ("uint16", "uint32")
_CODE = ("uint16",)
_POSE = ("int16", "int32", "float32")
PLC_FIELDS: dict[str, tuple[str, ...]] = {
    "trigger": ("bool", "uint16"),
    "job_id": _COUNTER,
    "picked": _COUNTER,
    "fault_reset": ("bool", "uint16"),
}
APPLIANCE_FIELDS: dict[str, tuple[str, ...]] = {
    "heartbeat": _COUNTER,
    "state": _CODE,
    "fault_code": _CODE,
    "request_error": _CODE,
    "picked_ack": _COUNTER,
    "result_job_id": _COUNTER,
    "result_seq": _COUNTER,
    "verdict": _CODE,
    "reason_code": _CODE,
    "reason_parcel": _COUNTER,
    "parcel_count": _CODE,
    "cycle_time_ms": ("uint16", "uint32", "float32"),
    "pallet_id": ("string",),
}
SLOT_FIELDS: dict[str, tuple[str, ...]] = {
    "index": _COUNTER,
    "status": _CODE,
    "x": _POSE,
    "y": _POSE,
    "z": _POSE,
    "yaw": _POSE,
}
# The interface spec's fields every map must have; the others above are optional.
REQUIRED_FIELDS = (
    "trigger",
    "job_id",
    "picked",
    "heartbeat",
    "state",
    "result_job_id",
    "result_seq",
    "verdict",
    "reason_code",
    "parcel_count",
)
REQUIRED_SLOT_FIELDS = tuple(SLOT_FIELDS)
# The result header: written last when a result is published.
HEADER_FIELDS = ("result_job_id", "result_seq")


@dataclass(frozen=True)
class Field:
    """One field of a map, located in the protocol's byte image.

    ``byte_offset`` is where the field starts in the image the codec works on:
    for Modbus twice the register address (registers are big-endian words), for
    S7 the byte offset in the data block. ``bit`` is set for S7 ``bool`` only.
    """

    name: str
    type: str
    access: Literal["read", "write"]
    byte_offset: int
    size: int  # bytes the field occupies (an S7 bool: the 1 byte it shares)
    bit: int | None = None
    scale: float = 1.0
    unit: str = ""
    description: str = ""
    length: int = 0  # strings: characters
    word_order: Literal["big", "little"] = "big"

    @property
    def address(self) -> int:
        """Modbus register address (0-based protocol address)."""
        return self.byte_offset // 2

    @property
    def registers(self) -> int:
        """Modbus registers the field occupies."""
        return self.size // 2

    @property
    def end(self) -> int:
        """Byte offset just after the field."""
        return self.byte_offset + self.size

    @property
    def plc_writes(self) -> bool:
        return self.access == "write"


@dataclass(frozen=True)
class RegisterMap:
    """A validated register map. Build it with :func:`load_map` or :func:`parse_map`."""

    protocol: Protocol
    fields: tuple[Field, ...]  # sorted by position
    slot_count: int
    source: str = "<map>"
    unit_id: int = 1  # modbus
    word_order: Literal["big", "little"] = "big"  # modbus
    db: int = 0  # s7
    description: str = ""

    def __post_init__(self) -> None:
        object.__setattr__(self, "_by_name", {f.name: f for f in self.fields})

    def __getitem__(self, name: str) -> Field:
        try:
            return self._by_name[name]  # type: ignore[attr-defined,no-any-return]
        except KeyError:
            raise KeyError(f"{self.source}: no field {name!r}") from None

    def __contains__(self, name: object) -> bool:
        return name in self._by_name  # type: ignore[attr-defined]

    @property
    def names(self) -> KeysView[str]:
        """Every field's name, as a set-like view (``in`` on it costs no Python call)."""
        return self._by_name.keys()  # type: ignore[attr-defined,no-any-return]

    def __iter__(self) -> Iterator[Field]:
        return iter(self.fields)

    @property
    def size(self) -> int:
        """Bytes of the image: from byte 0 to the end of the last field."""
        return max(f.end for f in self.fields)

    def owned_by_plc(self) -> tuple[Field, ...]:
        return tuple(f for f in self.fields if f.plc_writes)

    def owned_by_appliance(self) -> tuple[Field, ...]:
        return tuple(f for f in self.fields if not f.plc_writes)

    def slot_field(self, slot: int, name: str) -> Field:
        return self[f"parcels[{slot}].{name}"]

    def location(self, f: Field) -> str:
        """Where a field is, as a PLC programmer writes it (``40011``-style is not used)."""
        if self.protocol == "modbus":
            if f.registers > 1:
                return f"{f.address}–{f.address + f.registers - 1}"
            return str(f.address)
        if f.bit is not None:
            return f"DBX{f.byte_offset}.{f.bit}"
        if f.type == "string":
            return f"DBB{f.byte_offset}–{f.end - 1}"
        return {2: "DBW", 4: "DBD"}[f.size] + str(f.byte_offset)

    def to_dict(self) -> dict[str, Any]:
        """The flattened form of ``edge plc-map MAP --json`` (interface spec)."""
        head: dict[str, Any] = {"protocol": self.protocol}
        if self.protocol == "modbus":
            head["unit_id"] = self.unit_id
        else:
            head["db"] = self.db
        head["slots"] = self.slot_count
        head["fields"] = [self._field_dict(f) for f in self.fields]
        return head

    def _field_dict(self, f: Field) -> dict[str, Any]:
        out: dict[str, Any] = {"name": f.name}
        if self.protocol == "modbus":
            out.update(table="holding", address=f.address)
        else:
            out.update(db=self.db, offset=f.byte_offset)
            if f.bit is not None:
                out["bit"] = f.bit
        out.update(type=f.type)
        if f.type == "string":
            out["length"] = f.length
        scale = int(f.scale) if f.scale.is_integer() else f.scale
        out.update(
            scale=scale,
            unit=f.unit,
            access=f.access,
            word_order=f.word_order,
            description=f.description,
        )
        return out


def read_windows(regmap: RegisterMap, limit: int = MODBUS_MAX_READ) -> list[tuple[int, int]]:
    """Modbus reads (start address, register count) that cover every field, none split.

    Greedy: each window starts at the first field not yet covered and takes
    every following field that still ends within ``limit`` registers.
    """
    windows: list[tuple[int, int]] = []
    start = end = -1
    for f in sorted(regmap.fields, key=lambda f: f.byte_offset):
        first, last = f.address, f.address + f.registers
        if start >= 0 and last - start <= limit:
            end = max(end, last)
            continue
        if start >= 0:
            windows.append((start, end - start))
        start, end = first, last
    if start >= 0:
        windows.append((start, end - start))
    return windows


def notes(regmap: RegisterMap) -> list[str]:
    """What a PLC programmer must know that the table does not show at a glance."""
    if regmap.protocol != "modbus":
        return []
    windows = read_windows(regmap)
    if len(windows) <= 1:
        return []
    start, count = windows[0]
    beyond = [f.name for f in regmap.fields if f.address + f.registers > start + MODBUS_MAX_READ]
    reads = ", ".join(f"{a}–{a + n - 1}" for a, n in windows)
    return [
        f"The map spans more than one Modbus read ({MODBUS_MAX_READ} registers): "
        f"{len(beyond)} fields from {beyond[0]} on lie outside the first read. "
        f"Read it as {reads} and accept the result only if result_job_id and result_seq "
        "are the same before and after (see the handshake)."
    ]
