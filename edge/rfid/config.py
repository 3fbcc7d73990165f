r"""The ``rfid:`` section of the configuration.

Serial settings left empty take the protocol's default (see
:data:`SERIAL_DEFAULTS`). Line-mode strings accept C-style escapes
(``"\r\n"``, ``"\x02"``) even in single-quoted YAML.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Literal

from edge.config import setting
from edge.rfid.line import unescape
from edge.rfid.tags import DEFAULT_ID_PATTERN

Protocol = Literal["chafon", "feig", "line"]
PROTOCOLS: tuple[Protocol, ...] = ("chafon", "feig", "line")
# protocol → (baud rate, parity, default address)
SERIAL_DEFAULTS: dict[str, tuple[int, Literal["N", "E", "O"], int]] = {
    "chafon": (57600, "N", 0),
    "feig": (38400, "E", 255),
    "line": (9600, "N", 0),
}


@dataclass(frozen=True)
class LineModeConfig:
    """How a line-mode reader frames its IDs."""

    terminator: str = setting("\\r\\n", doc="bytes that end a line (escapes allowed)")
    prefix: str = setting("", doc="text before the ID on each line, e.g. '\\x02' or 'xT'")
    suffix: str = setting("", doc="text after the ID, before the terminator")
    trigger: str = setting("", doc="command that makes the reader read once; empty: scan mode")
    no_tag: str = setting("", doc="the reader's answer when nothing was read (triggered mode)")
    error_prefix: str = setting("NAK", doc="lines starting with this are reader errors")
    collect_s: float = setting(
        0.2, lo=0.0, hi=10.0, doc="after the first ID, listen this long for a second tag"
    )
    confirmations: int = setting(
        1, lo=1, hi=10, doc="times the same ID must arrive in one read (no checksum in line mode)"
    )

    def __post_init__(self) -> None:
        for name in ("terminator", "prefix", "suffix", "trigger", "no_tag", "error_prefix"):
            unescape(getattr(self, name))  # raises ValueError on a bad escape
        if not unescape(self.terminator):
            raise ValueError("line.terminator must not be empty")


@dataclass(frozen=True)
class RfidConfig:
    """Which reader, on which port, and what a pallet tag looks like."""

    protocol: Protocol = setting("chafon", doc="chafon | feig | line")
    port: str = setting(
        "/dev/ttyUSB0", doc="pyserial URL: device path, socket://host:port, loop://"
    )
    baudrate: int | None = setting(
        None, lo=300, hi=921600, doc="empty: 57600 chafon, 38400 feig, 9600 line"
    )
    parity: Literal["N", "E", "O"] | None = setting(
        None, doc="N | E | O; empty: N chafon, E feig, N line"
    )
    bytesize: Literal[7, 8] = setting(8, doc="data bits")
    stopbits: Literal[1, 2] = setting(1, doc="stop bits")
    address: int | None = setting(
        None, lo=0, hi=255, doc="bus address; empty: 0 chafon, 255 (broadcast) feig"
    )
    timeout_s: float = setting(2.0, lo=0.05, hi=60.0, doc="longest wait for one read")
    connect_timeout_s: float = setting(
        2.0, lo=0.05, hi=60.0, doc="longest wait for the reader-info answer on connect"
    )
    id_pattern: str = setting(
        DEFAULT_ID_PATTERN, doc="regular expression a pallet tag ID must match as a whole"
    )
    id_encoding: Literal["hex", "ascii"] = setting(
        "hex", doc="binary protocols: tag bytes as upper-case hex, or as ASCII text"
    )
    dedup_window_s: float = setting(
        2.0, lo=0.0, hi=3600.0, doc="watching: a repeat of the same ID within this is suppressed"
    )
    line: LineModeConfig = setting(LineModeConfig(), doc="line mode only")

    def __post_init__(self) -> None:
        try:
            re.compile(self.id_pattern)
        except re.error as err:
            raise ValueError(
                f"id_pattern {self.id_pattern!r} is not a regular expression: {err}"
            ) from err

    @property
    def serial_settings(self) -> tuple[int, Literal["N", "E", "O"], int]:
        """(baud rate, parity, address) with the protocol's defaults filled in."""
        baud, parity, address = SERIAL_DEFAULTS[self.protocol]
        return (
            self.baudrate if self.baudrate is not None else baud,
            self.parity if self.parity is not None else parity,
            self.address if self.address is not None else address,
        )
