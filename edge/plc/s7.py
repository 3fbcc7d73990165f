"""The appliance as an S7 client writing a PLC data block (python-snap7 3.3).

The PLC owns the DB; the appliance reads the PLC's request bytes and writes
its own bytes, never a byte the PLC writes (the map guarantees they are
separate: the emulated server, and a PLC program doing ``MOVE`` on a byte,
overwrite whole bytes).

One worker thread owned by the link does all network I/O, so a PLC that is
away never blocks the cell's loop: every ``poll_interval_s`` it reads the
request bytes (the snapshot :meth:`poll` works on) and writes the queued
span groups in order. When a read or write fails the link reports
:class:`PlcLost`, reconnects with backoff (``reconnect_min_s`` doubling to
``reconnect_max_s``) and, once back, rewrites every appliance-owned byte
(result header last) before anything else: a PLC that restarted with a
zeroed DB sees the current state again.

The DB must be non-optimised and the CPU must permit PUT/GET access.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque

from snap7 import Client
from snap7.error import S7Error

from edge.errors import PlcInitError
from edge.plc.config import PlcConfig
from edge.plc.handshake import PlcBack, PlcEvent, PlcLost
from edge.plc.link import Clock, RegisterLink, SpanGroup
from edge.plc.regmap import RegisterMap

logger = logging.getLogger(__name__)


class S7ClientLink(RegisterLink):
    """:class:`~edge.plc.link.PlcLink` as an S7 client of the PLC at ``config.s7_host``.

    Parameters
    ----------
    regmap
        An ``s7`` register map.
    config
        ``s7_host``, ``s7_port``, ``rack``, ``slot``, ``db`` (0: the map's),
        ``timeout_s``, ``poll_interval_s``, ``reconnect_min_s``/``_max_s`` and
        the handshake's timeouts are used.
    """

    def __init__(
        self, regmap: RegisterMap, config: PlcConfig, clock: Clock = time.monotonic
    ) -> None:
        if regmap.protocol != "s7":
            raise PlcInitError(f"{regmap.source}: not an s7 map")
        if not config.s7_host:
            raise PlcInitError("S7 link: plc.s7_host is not set")
        super().__init__(regmap, config, clock)
        self.db = config.db or regmap.db
        self.peer = f"{config.s7_host}:{config.s7_port} rack {config.rack} slot {config.slot}"
        self._snapshot: bytes | None = None
        self._queue: deque[list[SpanGroup]] = deque()
        self._events: list[PlcEvent] = []
        self._connected = False
        self._lost_reported = False
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    @property
    def connected(self) -> bool:
        return self._connected

    def describe(self) -> str:
        return f"S7 client of {self.peer}, DB{self.db}"

    # ------------------------------------------------------------------ transport

    def _open(self) -> None:
        self._thread = threading.Thread(target=self._worker, name="plc-s7", daemon=True)
        self._thread.start()
        logger.info("S7 link to %s, DB%d, map %s", self.peer, self.db, self.regmap.source)

    def _shutdown(self) -> None:
        self._stop.set()
        if self._thread is not None:
            # A connect attempt may take snap7's own 5 s connect timeout.
            self._thread.join(self.config.timeout_s + 6.0)
            if self._thread.is_alive():
                logger.error("S7 worker thread did not stop")
            self._thread = None

    def _read_request(self) -> bytes | None:
        return self._snapshot

    def _write(self, groups: list[SpanGroup]) -> None:
        if self._connected:  # while away, the image is rewritten whole on reconnect
            self._queue.append(groups)

    def _peer_events(self) -> list[PlcEvent]:
        events, self._events = self._events, []
        return events

    # ------------------------------------------------------------------ worker thread

    def _worker(self) -> None:
        client: Client | None = None
        delay = self.config.reconnect_min_s
        next_try = 0.0
        while not self._stop.is_set():
            if client is None and self._clock() >= next_try:
                client = self._connect()
                if client is None:
                    next_try = self._clock() + delay
                    delay = min(2.0 * delay, self.config.reconnect_max_s)
                else:
                    delay = self.config.reconnect_min_s
            if client is not None and not self._exchange(client):
                self._disconnect(client)
                client = None
                next_try = self._clock() + delay
            self._stop.wait(self.config.poll_interval_s)
        if client is not None:
            self._disconnect(client)

    def _connect(self) -> Client | None:
        client = Client()
        try:
            client.connect(
                self.config.s7_host,
                self.config.rack,
                self.config.slot,
                tcp_port=self.config.s7_port,
            )
            sock = getattr(getattr(client, "connection", None), "socket", None)
            if sock is not None:
                sock.settimeout(self.config.timeout_s)
            with self._lock:  # writes from now on are queued behind this full image
                groups = self._full_image()
                self._queue.clear()
                self._connected = True
            self._send(client, groups)
        except (S7Error, OSError) as err:
            self._disconnect(client)
            self._lost(f"cannot connect to S7 PLC {self.peer}: {err}")
            return None
        with self._lock:
            self._events.append(PlcBack(f"connected to S7 PLC {self.peer}, DB{self.db}"))
            self._lost_reported = False
        return client

    def _exchange(self, client: Client) -> bool:
        image = bytearray(self.regmap.size)
        try:
            for start, end in self._request_spans:
                image[start:end] = client.db_read(self.db, start, end - start)
            while True:
                with self._lock:
                    groups = self._queue.popleft() if self._queue else None
                if groups is None:
                    break
                self._send(client, groups)
        except (S7Error, OSError) as err:
            self._lost(f"S7 PLC {self.peer}, DB{self.db}: {err}")
            return False
        self._snapshot = bytes(image)
        return True

    def _send(self, client: Client, groups: list[SpanGroup]) -> None:
        for group in groups:
            for start, data in group:
                client.db_write(self.db, start, bytearray(data))

    def _lost(self, detail: str) -> None:
        with self._lock:
            self._connected = False
            self._snapshot = None
            if not self._lost_reported:
                self._lost_reported = True
                self._events.append(PlcLost(detail))

    @staticmethod
    def _disconnect(client: Client) -> None:
        try:
            client.disconnect()
        except (S7Error, OSError) as err:
            logger.debug("S7 disconnect: %s", err)
