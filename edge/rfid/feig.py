"""FEIG OBID ISC standard protocol (i-scan HF/UHF, Siemens SIMATIC RF290R): a sans-I/O codec.

Standard frame::

    LENGTH COM-ADR CMD [STATUS] DATA… CRC_lo CRC_hi

``LENGTH`` counts the whole frame, itself and the CRC included; STATUS is in
answers only. Frames longer than 255 bytes use the advanced form
``0x02 LEN_hi LEN_lo COM-ADR CMD [STATUS] DATA… CRC_lo CRC_hi``. The CRC is
CRC-16/MCRF4XX over everything before it, low byte first; data fields are
big-endian.

Inventory is ISO-host command 0xB0, sub-command 0x01 with a MODE byte. Each
transponder record is, for HF types (TR-TYPE bit 7 clear), ``TR-TYPE DSFID
UID[8]``, and for UHF types (bit 7 set, e.g. 0x84 EPC Class 1 Gen 2)
``TR-TYPE IDDT IDD-LEN IDD…``. Status 0x01 means no transponder; 0x94 means
more records wait: ask again with MODE bit 7 set.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from edge.errors import RfidError
from edge.rfid.framing import NEED_MORE, NOT_A_FRAME, FrameLength, FrameScanner, with_crc

BROADCAST = 0xFF
STX = 0x02
CMD_ISO_HOST = 0xB0
SUB_INVENTORY = 0x01
MODE_MORE = 0x80

STATUS_OK = 0x00
STATUS_NO_TRANSPONDER = 0x01
STATUS_MORE_DATA = 0x94

ERROR_STATUSES = {
    0x0F: "reader busy",
    0x80: "unknown command",
    0x81: "length error",
    0x83: "RF communication error",
}

TR_TYPE_ISO15693 = 0x03
TR_TYPE_EPC_C1G2 = 0x84
HF_UID_LEN = 8

MIN_REQUEST_LEN = 5  # LENGTH ADR CMD CRC CRC
MIN_RESPONSE_LEN = 6  # LENGTH ADR CMD STATUS CRC CRC
ADVANCED_EXTRA = 2  # STX and a second length byte


@dataclass(frozen=True)
class Request:
    address: int
    command: int
    data: bytes = b""


@dataclass(frozen=True)
class Response:
    address: int
    command: int
    status: int
    data: bytes = b""


@dataclass(frozen=True)
class Transponder:
    """One inventory record: its type, its ID (UID or EPC) and DSFID (HF) or IDDT (UHF)."""

    tr_type: int
    uid: bytes
    info: int = 0

    @property
    def is_uhf(self) -> bool:
        return bool(self.tr_type & 0x80)


def _frame(address: int, command: int, rest: bytes) -> bytes:
    for value, what in ((address, "address"), (command, "command")):
        if not 0 <= value <= 0xFF:
            raise ValueError(f"{what} must be a byte (0..255), got {value}")
    body = bytes([address, command]) + rest
    if len(body) + 3 <= 0xFF:
        return with_crc(bytes([len(body) + 3]) + body)
    total = len(body) + 3 + ADVANCED_EXTRA
    if total > 0xFFFF:
        raise ValueError(f"frame too long: {total} bytes")
    return with_crc(bytes([STX]) + total.to_bytes(2, "big") + body)


def encode_request(command: int, data: bytes = b"", address: int = BROADCAST) -> bytes:
    """A complete request frame (standard form, advanced beyond 255 bytes).

    >>> encode_request(CMD_ISO_HOST, bytes([SUB_INVENTORY, 0])).hex(" ")
    '07 ff b0 01 00 1c 56'
    """
    return _frame(address, command, data)


def encode_response(response: Response) -> bytes:
    """A complete response frame (the emulator's side)."""
    if not 0 <= response.status <= 0xFF:
        raise ValueError(f"status must be a byte, got {response.status}")
    return _frame(response.address, response.command, bytes([response.status]) + response.data)


def _split(frame: bytes, minimum: int) -> tuple[int, int, bytes]:
    """(address, command, rest) of a CRC-valid frame in either form."""
    if frame and frame[0] == STX:
        header = 3
        claimed = int.from_bytes(frame[1:3], "big") if len(frame) >= 3 else -1
        minimum += ADVANCED_EXTRA
    else:
        header = 1
        claimed = frame[0] if frame else -1
    if len(frame) < minimum or claimed != len(frame):
        raise RfidError(f"feig: malformed frame {frame.hex(' ')}")
    return frame[header], frame[header + 1], bytes(frame[header + 2 : -2])


def decode_request(frame: bytes) -> Request:
    """Split a CRC-valid request frame (from :func:`request_scanner`)."""
    address, command, data = _split(frame, MIN_REQUEST_LEN)
    return Request(address, command, data)


def decode_response(frame: bytes) -> Response:
    """Split a CRC-valid response frame (from :func:`response_scanner`)."""
    address, command, rest = _split(frame, MIN_RESPONSE_LEN)
    return Response(address, command, rest[0], rest[1:])


def _length(minimum: int) -> FrameLength:
    def frame_length(buf: bytes | bytearray, i: int) -> int:
        if i >= len(buf):
            return NEED_MORE
        if buf[i] == STX:
            if i + 3 > len(buf):
                return NEED_MORE
            total = int.from_bytes(buf[i + 1 : i + 3], "big")
            return total if total >= minimum + ADVANCED_EXTRA else NOT_A_FRAME
        return buf[i] if buf[i] >= minimum else NOT_A_FRAME

    return frame_length


def response_scanner() -> FrameScanner:
    """A scanner that finds response frames in what the reader sends."""
    return FrameScanner(_length(MIN_RESPONSE_LEN))


def request_scanner() -> FrameScanner:
    """A scanner that finds request frames in what the host sends (the emulator's side)."""
    return FrameScanner(_length(MIN_REQUEST_LEN))


def inventory_request(address: int = BROADCAST, more: bool = False) -> bytes:
    """Inventory (0xB0 0x01, MODE 0x00; MODE bit 7 set to fetch the records that wait)."""
    return encode_request(CMD_ISO_HOST, bytes([SUB_INVENTORY, MODE_MORE if more else 0]), address)


def encode_inventory(transponders: Sequence[Transponder]) -> bytes:
    """Inventory response data: record count, then the records (the emulator's side)."""
    if len(transponders) > 0xFF:
        raise ValueError("at most 255 records per answer")
    out = bytearray([len(transponders)])
    for t in transponders:
        if t.is_uhf:
            if not 1 <= len(t.uid) <= 0xFF:
                raise ValueError(f"EPC length must be 1..255 bytes, got {len(t.uid)}")
            out.extend([t.tr_type, t.info, len(t.uid)])
        else:
            if len(t.uid) != HF_UID_LEN:
                raise ValueError(f"an HF UID has {HF_UID_LEN} bytes, got {len(t.uid)}")
            out.extend([t.tr_type, t.info])
        out.extend(t.uid)
    return bytes(out)


def parse_inventory(data: bytes) -> tuple[Transponder, ...]:
    """The records of an inventory answer.

    Raises
    ------
    RfidError
        When the count and the record lengths do not add up to the data exactly.
    """
    if not data:
        raise RfidError("feig: inventory answer without a record count")
    count, pos, records = data[0], 1, []
    for k in range(count):
        if pos + 2 > len(data):
            raise RfidError(f"feig: inventory answer ends before record {k + 1} of {count}")
        tr_type, info = data[pos], data[pos + 1]
        if tr_type & 0x80:
            if pos + 3 > len(data):
                raise RfidError(f"feig: record {k + 1}: IDD length missing")
            n, start = data[pos + 2], pos + 3
            if n == 0:
                raise RfidError(f"feig: record {k + 1}: empty IDD")
        else:
            n, start = HF_UID_LEN, pos + 2
        if start + n > len(data):
            raise RfidError(f"feig: record {k + 1} claims {n} ID bytes, {len(data) - start} left")
        records.append(Transponder(tr_type, bytes(data[start : start + n]), info))
        pos = start + n
    if pos != len(data):
        raise RfidError(
            f"feig: inventory answer has {len(data) - pos} bytes after its {count} record(s)"
        )
    return tuple(records)


def status_text(status: int) -> str:
    """A person's words for a response status."""
    known = {
        STATUS_OK: "ok",
        STATUS_NO_TRANSPONDER: "no transponder",
        STATUS_MORE_DATA: "more data",
    }
    text = known.get(status) or ERROR_STATUSES.get(status) or "unknown status"
    return f"0x{status:02X} ({text})"
