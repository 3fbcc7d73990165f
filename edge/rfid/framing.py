"""CRC-16/MCRF4XX and a resynchronising scanner for length-prefixed binary frames.

Both binary reader families (Chafon/UHFReader18 and FEIG ISC) protect their
frames with the same CRC: preset 0xFFFF, reflected polynomial 0x8408, no final
XOR, sent low byte first, so that the CRC over a whole valid frame is 0.

The scanner is sans-I/O: bytes go in, complete CRC-valid frames come out. It
survives garbage before a frame, frames split into pieces, and frames whose
CRC is wrong, and it never hands out a frame that failed the CRC.
"""

from __future__ import annotations

from collections.abc import Callable

CRC_PRESET = 0xFFFF
CRC_POLY_REFLECTED = 0x8408
# The longest frame either protocol is allowed to claim (the FEIG advanced form
# may claim more, but no inventory answer of this project comes near it).
MAX_FRAME = 1024

# frame_length(buf, i) -> total length of the frame starting at buf[i],
# NEED_MORE when the header is not complete yet, NOT_A_FRAME when no frame can start there.
NEED_MORE = 0
NOT_A_FRAME = -1
FrameLength = Callable[[bytes | bytearray, int], int]


def crc16_mcrf4xx(data: bytes | bytearray, crc: int = CRC_PRESET) -> int:
    """CRC-16/MCRF4XX of ``data`` (check value of ``b"123456789"`` is 0x6F91)."""
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = (crc >> 1) ^ CRC_POLY_REFLECTED if crc & 1 else crc >> 1
    return crc


def with_crc(body: bytes) -> bytes:
    """``body`` followed by its CRC, low byte first."""
    return body + crc16_mcrf4xx(body).to_bytes(2, "little")


def crc_ok(frame: bytes | bytearray) -> bool:
    """True when ``frame`` ends in the CRC of what precedes it."""
    return len(frame) >= 3 and crc16_mcrf4xx(frame) == 0


class FrameScanner:
    """Finds CRC-valid frames in a byte stream that may hold garbage.

    Parameters
    ----------
    frame_length
        Tells from the header at ``buf[i]`` how long the frame starting there
        is (``NEED_MORE``, ``NOT_A_FRAME`` or a length in bytes, CRC included).
    max_buffer
        Bytes kept while waiting for a frame to complete; older bytes are
        dropped as garbage.

    Notes
    -----
    A frame is the earliest position whose claimed length is complete and
    whose CRC is valid. Bytes before it are garbage (counted in
    :attr:`discarded`); a complete candidate with a wrong CRC is counted in
    :attr:`rejected` so that a caller can tell a garbled answer from a missing
    one.
    """

    def __init__(self, frame_length: FrameLength, max_buffer: int = 2 * MAX_FRAME) -> None:
        self._frame_length = frame_length
        self._max_buffer = max_buffer
        self._buf = bytearray()
        self._dead: list[bool] = []  # positions known never to start a valid frame
        self.discarded = 0
        self.rejected = 0

    def reset(self) -> None:
        """Forget buffered bytes and counters (before a new request)."""
        self._buf.clear()
        self._dead.clear()
        self.discarded = 0
        self.rejected = 0

    @property
    def pending(self) -> int:
        """Bytes held that do not (yet) form a frame."""
        return len(self._buf)

    def feed(self, data: bytes) -> list[bytes]:
        """Add received bytes; return the complete, CRC-valid frames among them, in order."""
        self._buf.extend(data)
        self._dead.extend([False] * len(data))
        frames: list[bytes] = []
        while (found := self._find()) is not None:
            start, length = found
            self.discarded += start
            frames.append(bytes(self._buf[start : start + length]))
            del self._buf[: start + length]
            del self._dead[: start + length]
        overflow = len(self._buf) - self._max_buffer
        if overflow > 0:
            self.discarded += overflow
            del self._buf[:overflow]
            del self._dead[:overflow]
        return frames

    def _find(self) -> tuple[int, int] | None:
        buf = self._buf
        for i in range(len(buf)):
            if self._dead[i]:
                continue
            length = self._frame_length(buf, i)
            if length == NOT_A_FRAME or length > MAX_FRAME:
                self._dead[i] = True
                continue
            if length == NEED_MORE or i + length > len(buf):
                continue
            if crc_ok(buf[i : i + length]):
                return i, length
            self._dead[i] = True
            self.rejected += 1
        return None

    def diagnose(self) -> str:
        """Why no frame came out of what was received, for an error message."""
        if not self._buf and not self.discarded:
            return "no bytes received"
        if self.rejected:
            return (
                f"{self.rejected} frame(s) failed the CRC check "
                f"({self.discarded + self.pending} bytes unusable)"
            )
        head = self._frame_length(self._buf, 0) if self._buf else NOT_A_FRAME
        if head > 0:
            return f"incomplete frame: {len(self._buf)} of {head} bytes"
        return f"{self.discarded + self.pending} bytes that form no frame"
