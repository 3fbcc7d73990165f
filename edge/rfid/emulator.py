"""Reader emulators for tests and rigs: a sans-I/O device per protocol, served on a pty or socket.

A device answers what the host sends (``receive``) and, for scan-mode line
readers, talks on its own (``tick``). It takes its tags from whoever starts it
(any callable returning the IDs in the field, e.g. a :class:`TagField`), and
its faults from :class:`Faults`, which can be swapped at any time::

    field = TagField("E2801170000002000000C0DE")
    with EmulatorServer(ChafonDevice(field)) as emu:     # a pty by default
        reader = open_reader(RfidConfig(protocol="chafon", port=emu.url))
        ...
        field.set()                                      # the pallet leaves
        emu.faults = Faults(bad_crc=True)                # the cable goes bad

:class:`EmulatorServer` runs one thread, stops it in ``close()`` (idempotent)
and never blocks on a host that does not read.
"""

from __future__ import annotations

import logging
import os
import random
import select
import socket
import threading
import time
import tty
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Literal, Protocol

from edge.rfid import chafon, feig
from edge.rfid.line import LineFormat

logger = logging.getLogger(__name__)

TagSource = Callable[[], Sequence[str]]
# The tag a "two tags at once" fault adds to the field.
SECOND_TAG = "E2801170000002000000BEEF"
TICK_S = 0.01


@dataclass(frozen=True)
class Faults:
    """What is wrong with the emulated reader right now (all off by default).

    Attributes
    ----------
    garbage
        Random bytes before every answer (line mode: a line of them).
    bad_crc
        Every answer frame carries a wrong CRC (binary protocols).
    split_gap_s
        Answers go out in pieces of 1..4 bytes with this gap between pieces.
    silent
        The reader stops answering (requests are swallowed).
    two_tags
        A second tag (:data:`SECOND_TAG`) is in the field with the real one.
    repeat
        Every tag is reported twice in one answer (one tag, seen twice).
    error_status
        Answer every inventory with this error status instead (binary
        protocols; line mode sends ``NAK #nn``).
    """

    garbage: bool = False
    bad_crc: bool = False
    split_gap_s: float = 0.0
    silent: bool = False
    two_tags: bool = False
    repeat: bool = False
    error_status: int | None = None


FAULT_NAMES = ("garbage", "bad_crc", "split", "silent", "two_tags", "repeat")


class TagField:
    """The tags in front of the antenna; thread-safe, callable as a tag source."""

    def __init__(self, *tags: str) -> None:
        self._lock = threading.Lock()
        self._tags = tuple(tags)

    def set(self, *tags: str) -> None:
        with self._lock:
            self._tags = tuple(tags)

    def clear(self) -> None:
        self.set()

    def __call__(self) -> tuple[str, ...]:
        with self._lock:
            return self._tags


class TagFile:
    """Tags read from a text file (one per line) each time they are asked for.

    A test rig writes the file to move pallets in and out; a missing file
    means no tag.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)

    def __call__(self) -> tuple[str, ...]:
        try:
            text = self.path.read_text(encoding="utf-8", errors="replace")[:65536]
        except OSError:
            return ()
        return tuple(line.strip() for line in text.splitlines() if line.strip())


def tag_bytes(tag_id: str) -> bytes:
    """A tag's ID bytes: hex IDs as their bytes, anything else as ASCII."""
    try:
        return bytes.fromhex(tag_id)
    except ValueError:
        return tag_id.encode("ascii", errors="replace")


class EmulatedDevice(Protocol):
    """A reader's behaviour, without I/O."""

    faults: Faults

    def receive(self, data: bytes) -> list[bytes]:
        """Answers to what the host sent, one item per frame or line."""
        ...

    def tick(self, now: float) -> list[bytes]:
        """What the reader sends on its own (scan mode), given monotonic ``now``."""
        ...

    def garbage(self, rng: random.Random) -> bytes:
        """Noise as this reader's line would carry it."""
        ...


class _Device:
    faults: Faults

    def __init__(self, tags: TagSource, faults: Faults | None) -> None:
        self._tags = tags
        self.faults = faults or Faults()

    def field(self) -> list[str]:
        tags = list(self._tags())
        faults = self.faults
        if faults.two_tags and tags:
            tags.append(SECOND_TAG)
        if faults.repeat:
            tags = [t for t in tags for _ in range(2)]
        return tags

    def tick(self, now: float) -> list[bytes]:
        return []

    def garbage(self, rng: random.Random) -> bytes:
        return bytes(rng.randrange(256) for _ in range(rng.randint(3, 12)))

    def _seal(self, frame: bytes) -> bytes:
        if self.faults.bad_crc:
            return frame[:-1] + bytes([frame[-1] ^ 0x5A])
        return frame


class ChafonDevice(_Device):
    """A UHFReader18: inventory (multi-frame beyond ``tags_per_frame``) and reader info."""

    def __init__(
        self,
        tags: TagSource,
        *,
        address: int = 0,
        reader_type: int = chafon.TYPE_UHFREADER18,
        tags_per_frame: int = 2,
        faults: Faults | None = None,
    ) -> None:
        super().__init__(tags, faults)
        self.address = address
        self.reader_type = reader_type
        self.tags_per_frame = max(1, tags_per_frame)
        self._scanner = chafon.command_scanner()

    def receive(self, data: bytes) -> list[bytes]:
        out: list[bytes] = []
        for frame in self._scanner.feed(data):
            cmd = chafon.decode_command(frame)
            if cmd.address not in (self.address, chafon.BROADCAST):
                continue
            out.extend(self._seal(f) for f in self._answer(cmd))
        return out

    def _response(self, command: int, status: int, data: bytes = b"") -> bytes:
        return chafon.encode_response(chafon.Response(self.address, command, status, data))

    def _answer(self, cmd: chafon.Command) -> list[bytes]:
        if cmd.command == chafon.CMD_READER_INFO:
            info = chafon.ReaderInfo((3, 1), self.reader_type, 0x02, 0x3E, 0x00, 0x1E, 0x0A)
            return [self._response(cmd.command, chafon.STATUS_OK, chafon.encode_reader_info(info))]
        if cmd.command != chafon.CMD_INVENTORY:
            return [self._response(0, 0xFE)]
        if self.faults.error_status is not None:
            return [self._response(cmd.command, self.faults.error_status)]
        epcs = [tag_bytes(t) for t in self.field()]
        if not epcs:
            return [self._response(cmd.command, chafon.STATUS_NO_TAG)]
        n = self.tags_per_frame
        chunks = [epcs[i : i + n] for i in range(0, len(epcs), n)]
        statuses = [chafon.STATUS_MORE_FRAMES] * (len(chunks) - 1) + [chafon.STATUS_DONE]
        return [
            self._response(cmd.command, status, chafon.encode_inventory(chunk))
            for status, chunk in zip(statuses, chunks, strict=True)
        ]


class FeigDevice(_Device):
    """An OBID ISC reader: inventory with "more data" beyond ``tags_per_frame``.

    ``hf=True`` reports ISO 15693 records (8-byte UIDs), otherwise EPC Class 1
    Gen 2 records.
    """

    def __init__(
        self,
        tags: TagSource,
        *,
        address: int = 0,
        hf: bool = False,
        tags_per_frame: int = 2,
        faults: Faults | None = None,
    ) -> None:
        super().__init__(tags, faults)
        self.address = address
        self.hf = hf
        self.tags_per_frame = max(1, tags_per_frame)
        self._scanner = feig.request_scanner()
        self._waiting: list[feig.Transponder] = []

    def receive(self, data: bytes) -> list[bytes]:
        out: list[bytes] = []
        for frame in self._scanner.feed(data):
            request = feig.decode_request(frame)
            if request.address not in (self.address, feig.BROADCAST):
                continue
            out.append(self._seal(self._answer(request)))
        return out

    def _response(self, command: int, status: int, data: bytes = b"") -> bytes:
        return feig.encode_response(feig.Response(self.address, command, status, data))

    def _record(self, tag_id: str) -> feig.Transponder:
        uid = tag_bytes(tag_id)
        if self.hf:
            return feig.Transponder(feig.TR_TYPE_ISO15693, uid[:8].rjust(8, b"\x00"), 0)
        return feig.Transponder(feig.TR_TYPE_EPC_C1G2, uid, 0)

    def _answer(self, request: feig.Request) -> bytes:
        if request.command != feig.CMD_ISO_HOST or request.data[:1] != bytes([feig.SUB_INVENTORY]):
            return self._response(request.command, 0x80)
        if self.faults.error_status is not None:
            return self._response(request.command, self.faults.error_status)
        mode = request.data[1] if len(request.data) > 1 else 0
        if not mode & feig.MODE_MORE:
            self._waiting = [self._record(t) for t in self.field()]
        if not self._waiting:
            return self._response(request.command, feig.STATUS_NO_TRANSPONDER)
        batch, self._waiting = (
            self._waiting[: self.tags_per_frame],
            self._waiting[self.tags_per_frame :],
        )
        status = feig.STATUS_MORE_DATA if self._waiting else feig.STATUS_OK
        return self._response(request.command, status, feig.encode_inventory(batch))


class LineDevice(_Device):
    """An ASCII reader: scan mode (pushes every ``period_s``) or answers a trigger."""

    def __init__(
        self,
        tags: TagSource,
        *,
        terminator: bytes = b"\r\n",
        line_format: LineFormat | None = None,
        trigger: bytes = b"",
        period_s: float = 0.05,
        faults: Faults | None = None,
    ) -> None:
        super().__init__(tags, faults)
        self.terminator = terminator
        self.line_format = line_format or LineFormat()
        self.trigger = trigger
        self.period_s = period_s
        self._next = 0.0
        self._turn = 0
        self._received = bytearray()

    def _lines(self, tags: Sequence[str]) -> list[bytes]:
        return [self.line_format.encode(t, self.terminator) for t in tags]

    def _error_line(self) -> list[bytes]:
        return [f"NAK #{self.faults.error_status:02d}".encode() + self.terminator]

    def receive(self, data: bytes) -> list[bytes]:
        if not self.trigger:
            return []
        self._received.extend(data)
        out: list[bytes] = []
        while (at := self._received.find(self.trigger)) >= 0:
            del self._received[: at + len(self.trigger)]
            if self.faults.error_status is not None:
                out.extend(self._error_line())
                continue
            tags = list(dict.fromkeys(self.field())) if not self.faults.repeat else self.field()
            if tags:
                out.extend(self._lines(tags))
            elif self.line_format.no_tag:
                out.append(self.line_format.no_tag + self.terminator)
        del self._received[: -len(self.trigger) or None]
        return out

    def tick(self, now: float) -> list[bytes]:
        if self.trigger or now < self._next:
            return []
        self._next = now + self.period_s
        if self.faults.error_status is not None:
            return self._error_line()
        tags = self.field()
        if not tags:
            return []
        if self.faults.repeat:
            return self._lines(tags)
        self._turn = (self._turn + 1) % len(tags)
        return self._lines([tags[self._turn]])

    def garbage(self, rng: random.Random) -> bytes:
        noise = bytes(rng.randrange(0x80, 0x100) for _ in range(rng.randint(3, 12)))
        return noise + self.terminator


class EmulatorServer:
    """Serves a device on a pty (``transport="pty"``) or a TCP socket on the loopback.

    Parameters
    ----------
    device
        What to emulate.
    transport
        ``pty``: :attr:`url` is the slave's device path. ``socket``:
        :attr:`url` is ``socket://127.0.0.1:PORT`` (one client at a time).
    port
        TCP port for ``socket`` (0 picks a free one).
    seed
        Seed of the garbage and split-size generator.
    """

    def __init__(
        self,
        device: EmulatedDevice,
        *,
        transport: Literal["pty", "socket"] = "pty",
        host: str = "127.0.0.1",
        port: int = 0,
        seed: int = 0,
    ) -> None:
        self.device = device
        self._rng = random.Random(seed)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._master: int | None = None
        self._slave: int | None = None
        self._listener: socket.socket | None = None
        self._client: socket.socket | None = None
        if transport == "pty":
            self._master, self._slave = os.openpty()
            tty.setraw(self._slave)  # no echo, no line editing before a client configures it
            os.set_blocking(self._master, False)
            self.url = os.ttyname(self._slave)
        elif transport == "socket":
            self._listener = socket.create_server((host, port))
            self._listener.setblocking(False)
            self.url = f"socket://{host}:{self._listener.getsockname()[1]}"
        else:
            raise ValueError(f"transport must be pty or socket, got {transport!r}")
        self.transport = transport

    @property
    def faults(self) -> Faults:
        return self.device.faults

    @faults.setter
    def faults(self, faults: Faults) -> None:
        self.device.faults = faults

    def start(self) -> EmulatorServer:
        if self._thread is None:
            self._thread = threading.Thread(
                target=self._run, name=f"rfid-emulator {self.url}", daemon=True
            )
            self._thread.start()
        return self

    def close(self) -> None:
        """Stop the thread and release the pty or socket (idempotent)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            if self._thread.is_alive():
                logger.error("emulator thread for %s did not stop", self.url)
            self._thread = None
        for fd_name in ("_master", "_slave"):
            fd = getattr(self, fd_name)
            if fd is not None:
                os.close(fd)
                setattr(self, fd_name, None)
        for sock_name in ("_client", "_listener"):
            sock = getattr(self, sock_name)
            if sock is not None:
                sock.close()
                setattr(self, sock_name, None)

    def __enter__(self) -> EmulatorServer:
        return self.start()

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    # ---------------------------------------------------------------- the thread

    def _run(self) -> None:
        try:
            while not self._stop.is_set():
                data = self._poll()
                out = self.device.receive(data) if data else []
                out += self.device.tick(time.monotonic())
                for chunk in out:
                    self._send(chunk)
        except Exception:  # the thread must not die silently in a test rig
            logger.exception("emulator %s failed", self.url)

    def _poll(self) -> bytes:
        """Wait up to TICK_S for bytes from the host."""
        if self._master is not None:
            readable, _, _ = select.select([self._master], [], [], TICK_S)
            if not readable:
                return b""
            try:
                return os.read(self._master, 4096)
            except (BlockingIOError, OSError):
                return b""
        assert self._listener is not None
        watched = (self._client or self._listener).fileno()
        readable, _, _ = select.select([watched], [], [], TICK_S)
        if not readable:
            return b""
        if self._client is None:
            try:
                self._client, _ = self._listener.accept()
            except BlockingIOError:
                return b""
            self._client.settimeout(0.5)
            return b""
        try:
            data = self._client.recv(4096)
        except OSError:
            data = b""
        if not data:  # the host went away: wait for the next one
            self._client.close()
            self._client = None
        return data

    def _send(self, chunk: bytes) -> None:
        faults = self.device.faults
        if faults.silent:
            return
        if faults.garbage:
            self._write(self.device.garbage(self._rng))
        if faults.split_gap_s <= 0:
            self._write(chunk)
            return
        pos = 0
        while pos < len(chunk) and not self._stop.is_set():
            n = self._rng.randint(1, 4)
            self._write(chunk[pos : pos + n])
            pos += n
            self._stop.wait(faults.split_gap_s)

    def _write(self, data: bytes) -> None:
        try:
            if self._master is not None:
                os.write(self._master, data)
            elif self._client is not None:
                self._client.sendall(data)
        except (BlockingIOError, TimeoutError, OSError) as err:
            logger.debug("emulator %s: dropped %d bytes: %s", self.url, len(data), err)


def make_device(protocol: str, tags: TagSource, **options: object) -> EmulatedDevice:
    """The device for a protocol name (``chafon``, ``feig``, ``line``)."""
    kinds: dict[str, Callable[..., EmulatedDevice]] = {
        "chafon": ChafonDevice,
        "feig": FeigDevice,
        "line": LineDevice,
    }
    if protocol not in kinds:
        raise ValueError(f"unknown protocol {protocol!r}; known: {sorted(kinds)}")
    return kinds[protocol](tags, **options)
