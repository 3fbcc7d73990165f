r"""Generic line mode (ASCII "wedge" readers in scan mode): a sans-I/O codec.

The reader pushes each tag ID as text followed by a terminator, e.g.
``E00401005475C74F\r\n``; some frame it with a prefix and suffix (STX…ETX,
``xT…``), some answer a trigger command, some send ``NAK #nn`` error lines.
There is no checksum, so the reader driver is strict about what a line must
look like (prefix, suffix, the ID pattern) and about partial lines.
"""

from __future__ import annotations

import codecs
from dataclasses import dataclass
from enum import Enum

MAX_LINE = 256


def unescape(text: str) -> bytes:
    r"""Bytes from a configured string with C-style escapes (``\r``, ``\n``, ``\x02``)."""
    try:
        decoded = codecs.decode(text, "unicode_escape")
    except UnicodeDecodeError as err:
        raise ValueError(f"bad escape in {text!r}: {err.reason}") from err
    try:
        return decoded.encode("latin-1")
    except UnicodeEncodeError as err:
        raise ValueError(f"{text!r}: only single-byte characters are allowed") from err


class LineDecoder:
    """Splits a byte stream into lines at a terminator.

    Parameters
    ----------
    terminator
        The bytes that end a line (``b"\r\n"``, ``b"\r"``, ``b"#\r"``, ``b"\x03"``).
    synced
        False when the stream may start in the middle of a line (a scan-mode
        reader that was already talking): everything up to the first
        terminator is then dropped, never taken for a (truncated) ID.
    max_line
        A line longer than this is garbage; the decoder drops it and resyncs.
    """

    def __init__(self, terminator: bytes, *, synced: bool = True, max_line: int = MAX_LINE) -> None:
        if not terminator:
            raise ValueError("the line terminator must not be empty")
        self.terminator = terminator
        self.max_line = max_line
        self._buf = bytearray()
        self._synced = synced
        self.discarded = 0

    def reset(self, *, synced: bool) -> None:
        """Forget buffered bytes (before a new read)."""
        self._buf.clear()
        self._synced = synced
        self.discarded = 0

    @property
    def pending(self) -> int:
        return len(self._buf)

    def feed(self, data: bytes) -> list[bytes]:
        """Add received bytes; return the complete lines, terminators removed."""
        self._buf.extend(data)
        lines: list[bytes] = []
        while (end := self._buf.find(self.terminator)) >= 0:
            line = bytes(self._buf[:end])
            del self._buf[: end + len(self.terminator)]
            if not self._synced:
                self._synced = True
                self.discarded += len(line) + len(self.terminator)
                continue
            if len(line) > self.max_line:
                self.discarded += len(line)
                continue
            lines.append(line)
        if len(self._buf) > self.max_line:
            self.discarded += len(self._buf)
            self._buf.clear()
            self._synced = False
        return lines


class LineKind(Enum):
    TAG = "tag"  # an ID candidate (still to be checked against the ID pattern)
    NO_TAG = "no tag"  # the reader's configured "nothing read" answer
    ERROR = "error"  # the reader reports an error (NAK …)
    NOISE = "noise"  # not a line of the configured form


@dataclass(frozen=True)
class LineFormat:
    """What a reader's lines look like (all fields as bytes, already unescaped)."""

    prefix: bytes = b""
    suffix: bytes = b""
    no_tag: bytes = b""
    error_prefix: bytes = b"NAK"

    def classify(self, line: bytes) -> tuple[LineKind, str]:
        """Kind of a line and its text (the ID for a TAG line, without prefix and suffix)."""
        stripped = line.strip()
        if self.error_prefix and stripped.startswith(self.error_prefix):
            return LineKind.ERROR, _text(stripped)
        if self.no_tag and stripped == self.no_tag.strip():
            return LineKind.NO_TAG, _text(stripped)
        body = stripped
        if self.prefix:
            if not body.startswith(self.prefix):
                return LineKind.NOISE, _text(stripped)
            body = body[len(self.prefix) :]
        if self.suffix:
            if not body.endswith(self.suffix):
                return LineKind.NOISE, _text(stripped)
            body = body[: -len(self.suffix)]
        body = body.strip()
        if not body or not all(0x21 <= b <= 0x7E for b in body):
            return LineKind.NOISE, _text(stripped)
        return LineKind.TAG, body.decode("ascii")

    def encode(self, tag_id: str, terminator: bytes) -> bytes:
        """A line as such a reader would send it (the emulator's side)."""
        return self.prefix + tag_id.encode("ascii") + self.suffix + terminator


def _text(raw: bytes) -> str:
    return raw.decode("ascii", errors="backslashreplace")
