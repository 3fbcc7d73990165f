"""The thin I/O layer under every reader: a pyserial port opened by URL.

``serial_for_url`` accepts device paths (``/dev/ttyUSB0``, a pty's slave
path), ``socket://host:port`` (serial-to-Ethernet converters, the emulator)
and ``loop://``. pyserial's exceptions stop here: they become
:class:`~edge.errors.RfidError` subclasses with ``raise ... from err``.
"""

from __future__ import annotations

import logging
import os
import time
from types import TracebackType
from typing import Literal

import serial

try:
    from termios import error as TermiosError
except ImportError:  # not a POSIX system

    class TermiosError(Exception):  # type: ignore[no-redef]
        pass


from edge.errors import RfidError, RfidInitError, RfidTimeoutError

logger = logging.getLogger(__name__)

Parity = Literal["N", "E", "O"]
PARITIES = {"N": serial.PARITY_NONE, "E": serial.PARITY_EVEN, "O": serial.PARITY_ODD}
# What a port operation may raise: pyserial's own, the OS's, and termios's (a pty whose
# other side went away fails tcflush with termios.error, which is no OSError).
PORT_ERRORS = (serial.SerialException, OSError, TermiosError)
# Each blocking read waits at most this long, so that a deadline is kept to within it.
POLL_S = 0.02
WRITE_TIMEOUT_S = 1.0


def is_pty(url: str) -> bool:
    """True when ``url`` names a pseudo-terminal's slave device (``/dev/pts/N``)."""
    if "://" in url:
        return False
    return os.path.realpath(url).startswith("/dev/pts/")


class SerialLink:
    """A serial port with deadline-bounded reads; ``close()`` is idempotent.

    Build it with :meth:`open`.
    """

    def __init__(self, port: serial.SerialBase, url: str) -> None:
        self._port: serial.SerialBase | None = port
        self.url = url

    @classmethod
    def open(
        cls,
        url: str,
        *,
        baudrate: int,
        parity: Parity = "N",
        bytesize: int = 8,
        stopbits: int = 1,
    ) -> SerialLink:
        """Open ``url``; :class:`~edge.errors.RfidInitError` names it when that fails.

        A pseudo-terminal (an emulator's pty) carries no parity: Linux refuses
        to set it on a pty that was already configured, so parity is dropped
        there. Real serial ports get exactly what is asked.
        """
        if parity != "N" and is_pty(url):
            logger.debug("%s is a pty: parity %s not applied", url, parity)
            parity = "N"
        try:
            port = serial.serial_for_url(
                url,
                baudrate=baudrate,
                parity=PARITIES[parity],
                bytesize=bytesize,
                stopbits=stopbits,
                timeout=POLL_S,
                write_timeout=WRITE_TIMEOUT_S,
            )
        except (*PORT_ERRORS, ValueError) as err:
            raise RfidInitError(f"{url}: cannot open the reader's port: {err}") from err
        logger.info("opened %s at %d %d%s%d", url, baudrate, bytesize, parity, stopbits)
        return cls(port, url)

    @property
    def closed(self) -> bool:
        return self._port is None

    def _require(self) -> serial.SerialBase:
        if self._port is None:
            raise RfidError(f"{self.url}: port is closed")
        return self._port

    def write(self, data: bytes) -> None:
        port = self._require()
        try:
            port.write(data)
            port.flush()
        except serial.SerialTimeoutException as err:
            raise RfidTimeoutError(f"{self.url}: write timed out (no flow?)") from err
        except PORT_ERRORS as err:
            raise RfidError(f"{self.url}: write failed, port lost? {err}") from err

    def read_some(self, deadline: float) -> bytes:
        """The bytes that arrive before ``deadline`` (monotonic seconds), ``b""`` if none.

        Returns as soon as something arrived, or after at most :data:`POLL_S`.
        """
        port = self._require()
        if time.monotonic() >= deadline:
            return b""
        try:
            waiting = port.in_waiting
            return bytes(port.read(max(1, waiting)))
        except PORT_ERRORS as err:
            raise RfidError(f"{self.url}: read failed, port lost? {err}") from err

    def discard_input(self) -> None:
        """Drop whatever the reader sent before (stale answers, scan-mode lines)."""
        port = self._require()
        try:
            port.reset_input_buffer()
        except PORT_ERRORS as err:
            raise RfidError(f"{self.url}: cannot flush input, port lost? {err}") from err

    def close(self) -> None:
        port, self._port = self._port, None
        if port is None:
            return
        try:
            port.close()
        except PORT_ERRORS as err:
            logger.warning("%s: error while closing: %s", self.url, err)

    def __enter__(self) -> SerialLink:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
