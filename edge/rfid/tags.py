"""What every reader shares: the read result, the reader interface, ID checks, de-duplication.

A read ends in exactly one of: one tag ID (:class:`TagRead` with ``tag_id``),
"no tag" (:class:`TagRead` with ``tag_id is None``, a normal answer), or an
exception: :class:`~edge.errors.MultipleTagsError` when several distinct tags
were in the field, :class:`~edge.errors.BadTagIdError` when what was read does
not look like a pallet tag, :class:`~edge.errors.RfidError` and its
subclasses for reader faults. Nothing in between is ever guessed.
"""

from __future__ import annotations

import logging
import re
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Literal, Protocol

from edge.errors import BadTagIdError, MultipleTagsError, NoTagError, RfidError

logger = logging.getLogger(__name__)

DEFAULT_ID_PATTERN = "[0-9A-F]{8,64}"
IdEncoding = Literal["hex", "ascii"]


@dataclass(frozen=True)
class TagRead:
    """The outcome of one read: a tag ID, or ``None`` when no tag was in the field."""

    tag_id: str | None
    protocol: str = ""

    @property
    def found(self) -> bool:
        return self.tag_id is not None

    def require(self) -> str:
        """The tag ID; :class:`~edge.errors.NoTagError` (fault RFID_NO_TAG) when there is none."""
        if self.tag_id is None:
            raise NoTagError(f"{self.protocol or 'rfid'}: no tag in the field")
        return self.tag_id


class TagReader(Protocol):
    """A reader the cell can ask for the tag in front of it.

    ``read`` returns within ``timeout`` seconds (the reader's configured
    timeout when ``None``) plus a bounded margin; faults are exceptions from
    :mod:`edge.errors` (``RfidError`` and subclasses). ``close`` is idempotent.
    """

    protocol: str

    def read(self, timeout: float | None = None) -> TagRead: ...

    def close(self) -> None: ...


class IdPolicy:
    """Turns raw reads into tag IDs and decides what a read means.

    Parameters
    ----------
    pattern
        Regular expression an ID must match as a whole (after normalisation).
    encoding
        How a binary protocol's ID bytes become text: ``hex`` (upper-case hex,
        most significant byte first) or ``ascii`` (the bytes are the text,
        padding of NULs and spaces stripped).
    """

    def __init__(self, pattern: str = DEFAULT_ID_PATTERN, encoding: IdEncoding = "hex") -> None:
        try:
            self.pattern = re.compile(pattern)
        except re.error as err:
            raise ValueError(f"ID pattern {pattern!r} is not a regular expression: {err}") from err
        if encoding not in ("hex", "ascii"):
            raise ValueError(f"ID encoding must be hex or ascii, got {encoding!r}")
        self.encoding: IdEncoding = encoding

    def from_bytes(self, raw: bytes) -> str:
        """The ID text of a binary protocol's ID bytes."""
        if self.encoding == "hex":
            return raw.hex().upper()
        text = raw.strip(b"\x00 ")
        if not text or not all(0x21 <= b <= 0x7E for b in text):
            raise BadTagIdError(
                f"tag ID {raw.hex().upper()} is not printable ASCII "
                f"(the reader is set to id_encoding: ascii)"
            )
        return text.decode("ascii")

    @staticmethod
    def from_text(text: str) -> str:
        """The ID of a text line: whitespace stripped, hex upper-cased."""
        text = text.strip()
        if re.fullmatch(r"[0-9A-Fa-f]+", text):
            return text.upper()
        return text

    def accepts(self, tag_id: str) -> bool:
        return self.pattern.fullmatch(tag_id) is not None

    def resolve(self, ids: Sequence[str], protocol: str) -> TagRead:
        """One read's IDs (repeats allowed) → one tag, no tag, or a fault.

        Repeats of the same ID count once. Two or more distinct IDs are a
        :class:`MultipleTagsError` even when some fail the pattern (a second tag
        is a second tag); a single ID that fails the pattern is a
        :class:`BadTagIdError`.
        """
        distinct = list(dict.fromkeys(ids))
        if not distinct:
            return TagRead(None, protocol)
        if len(distinct) > 1:
            raise MultipleTagsError(
                f"{protocol}: {len(distinct)} tags in the field at once: {', '.join(distinct)}"
            )
        tag_id = distinct[0]
        if not self.accepts(tag_id):
            raise BadTagIdError(
                f"{protocol}: read {tag_id!r}, which does not match the ID pattern "
                f"{self.pattern.pattern!r}"
            )
        return TagRead(tag_id, protocol)


class Deduplicator:
    """Suppresses repeats of the same ID within a time window (scan-mode readers repeat).

    Parameters
    ----------
    window_s
        An ID seen again less than this long after it was last seen is a repeat.
    clock
        Monotonic seconds (injectable for tests).
    """

    def __init__(self, window_s: float, clock: Callable[[], float] = time.monotonic) -> None:
        if window_s < 0:
            raise ValueError("the de-duplication window must not be negative")
        self.window_s = window_s
        self._clock = clock
        self._last: dict[str, float] = {}

    def is_new(self, tag_id: str) -> bool:
        """True for the first sighting of ``tag_id`` in the window; every sighting restarts it."""
        now = self._clock()
        last = self._last.get(tag_id)
        self._last[tag_id] = now
        for old in [k for k, t in self._last.items() if now - t > self.window_s]:
            del self._last[old]
        return last is None or now - last > self.window_s


def watch(
    reader: TagReader,
    stop: threading.Event,
    *,
    dedup_window_s: float = 2.0,
    period_s: float = 0.2,
    on_fault: Callable[[RfidError], None] | None = None,
) -> Iterator[str]:
    """Yield each tag as it arrives, repeats within ``dedup_window_s`` suppressed.

    Runs until ``stop`` is set (checked between reads; each read is bounded
    by the reader's timeout). Faults go to ``on_fault`` and the watch goes on;
    without ``on_fault`` they are raised.
    """
    seen = Deduplicator(dedup_window_s)
    while not stop.is_set():
        try:
            result = reader.read()
        except RfidError as err:
            if on_fault is None:
                raise
            on_fault(err)
            stop.wait(period_s)
            continue
        if result.tag_id is not None and seen.is_new(result.tag_id):
            yield result.tag_id
        stop.wait(period_s)
