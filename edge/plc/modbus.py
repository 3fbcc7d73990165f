"""The appliance as a Modbus TCP server (pymodbus 3.16 ``SimDevice`` + ``ModbusTcpServer``).

The server runs its own asyncio loop in one thread owned by the link. The map
becomes one block of holding registers (address 0 to the map's end; unmapped
registers read as 0). A ``SimDevice`` action sees every access first and:

- refuses client writes to anything but the PLC's fields (exception 2,
  ILLEGAL DATA ADDRESS), writes that cover part of a field (exception 2) and
  a ``bool`` register written with anything but 0 or 1 (exception 3);
Before that, :mod:`edge.plc.modbus_server` checks every request
(:mod:`edge.plc.modbus_pdu`): function codes other than 3, 6, 16 and 23 get
exception 1 (the map lives in holding registers only), bad quantities,
byte counts and lengths exception 3, registers past 65535 exception 2. It
answers the map's unit id and, unless ``plc.strict_unit_id``, 0 and 255 as
well (the Modbus Messaging on TCP/IP Implementation Guide: a server reached
by its IP address should accept 0xFF; PLC client blocks send 255 or 0);
other unit ids get exception 11 (gateway target failed to respond), logged
once. It notes when a client last asked anything (:class:`PlcLost` after
``peer_timeout_s`` of silence). An optional allow-list closes connections
from other addresses at once.

The appliance's side never waits for the loop. Its writes land in an outbox
(the bytes each register should hold next, under a lock) and the action
copies the whole outbox into the registers at the start of the next client
request, before that request is read or written (the action's documented
right: "update registers (affect the current and future responses)"). A step
is put in the outbox whole, so a client sees all of its groups or none of
them: a published result is one atomic update. The PLC's accepted writes are
copied the other way, into a mirror of its request registers that
:meth:`ModbusServerLink.poll` reads. Neither side wakes the other's thread,
so a publish or a poll costs no round trip through the loop's self-pipe.
"""

from __future__ import annotations

import asyncio
import logging
import struct
import threading
import time
from concurrent.futures import TimeoutError as FutureTimeout
from typing import Any

from pymodbus.constants import ExcCodes
from pymodbus.simulator import DataType, SimData, SimDevice

from edge.errors import PlcError, PlcInitError
from edge.plc.config import PlcConfig
from edge.plc.handshake import PlcBack, PlcEvent, PlcLost
from edge.plc.link import Clock, RegisterLink, SpanGroup
from edge.plc.modbus_server import TcpServer
from edge.plc.regmap import Field, RegisterMap

logger = logging.getLogger(__name__)

# Unit ids a server reached by its IP address answers besides its own (unless strict).
TCP_UNIT_IDS = (0, 255)


class ModbusServerLink(RegisterLink):
    """:class:`~edge.plc.link.PlcLink` as a Modbus TCP server.

    Parameters
    ----------
    regmap
        A ``modbus`` register map.
    config
        ``bind_host``, ``port`` (0: a free port, see :attr:`port`), ``unit_id``
        (0: the map's), ``strict_unit_id``, ``allow``, ``timeout_s``,
        ``peer_timeout_s`` and the handshake's timeouts are used.
    """

    def __init__(
        self, regmap: RegisterMap, config: PlcConfig, clock: Clock = time.monotonic
    ) -> None:
        if regmap.protocol != "modbus":
            raise PlcInitError(f"{regmap.source}: not a modbus map")
        super().__init__(regmap, config, clock)
        self.unit_id = config.unit_id or regmap.unit_id
        self.unit_ids = (self.unit_id,) if config.strict_unit_id else (self.unit_id, *TCP_UNIT_IDS)
        self._allowed = config.allowed_networks
        self._registers = regmap.size // 2
        self._plc_field_at: dict[int, Field] = {
            f.address + i: f for f in regmap.owned_by_plc() for i in range(f.registers)
        }
        self._loop: asyncio.AbstractEventLoop | None = None
        self._thread: threading.Thread | None = None
        self._server: TcpServer | None = None
        # Shared with the loop's thread, under _shared: the appliance's bytes the clients
        # see from the next request on (dirty byte spans: start -> end), and the PLC's.
        self._shared = threading.Lock()
        self._outbox = bytearray(regmap.size)
        self._dirty: dict[int, int] = {}
        self._requested = bytearray(regmap.size)
        self._last_client = 0.0
        self._peer_lost = False
        self._unknown_unit_logged = False
        self._written = threading.Event()  # a client wrote a request field since the last wait
        self.port = config.port

    @property
    def address(self) -> tuple[str, int]:
        """(host, port) the server listens on (the real port when configured as 0)."""
        return self.config.bind_host, self.port

    def describe(self) -> str:
        also = "" if self.config.strict_unit_id else " (also 0 and 255)"
        return (
            f"Modbus TCP server on {self.config.bind_host}:{self.port}, "
            f"unit id {self.unit_id}{also}"
        )

    # ------------------------------------------------------------------ transport

    def _open(self) -> None:
        loop = asyncio.new_event_loop()
        self._loop = loop
        self._thread = threading.Thread(
            target=self._run_loop, args=(loop,), name="plc-modbus", daemon=True
        )
        self._thread.start()
        where = f"{self.config.bind_host}:{self.config.port}"
        try:
            self.port = self._call(self._serve(), f"listen on {where}")
        except PlcError as err:
            self._shutdown()
            raise PlcInitError(f"Modbus server: cannot listen on {where}: {err}") from err
        self._last_client = self._clock()
        logger.info(
            "Modbus server on %s:%d, unit ids %s, map %s",
            self.config.bind_host,
            self.port,
            "/".join(map(str, self.unit_ids)),
            self.regmap.source,
        )

    def _shutdown(self) -> None:
        loop, thread, server = self._loop, self._thread, self._server
        if loop is None or thread is None:
            return
        if server is not None:
            try:
                self._call(server.shutdown(), "shut down")
            except PlcError as err:
                logger.warning("Modbus server: %s", err)
        loop.call_soon_threadsafe(loop.stop)
        thread.join(self.config.timeout_s)
        if thread.is_alive():
            logger.error("Modbus server thread did not stop within %.1f s", self.config.timeout_s)
        self._loop = self._thread = self._server = None

    def _read_request(self) -> bytes | None:
        with self._shared:
            return bytes(self._requested)

    def _write(self, groups: list[SpanGroup]) -> None:
        """Put a step's groups in the outbox, all at once: the next client request sees
        every one of them (their order no longer matters, nothing is seen in between)."""
        with self._shared:
            for group in groups:
                for start, data in group:
                    end = start + len(data)
                    self._outbox[start:end] = data
                    if self._dirty.get(start, 0) < end:
                        self._dirty[start] = end

    def wait(self, timeout: float) -> None:
        """Up to ``timeout`` s, ended by a client's accepted write: a trigger is served at once,
        not after the rest of the pause (a write before the next poll is never missed, since
        the flag is cleared before that poll reads the registers)."""
        if self._written.wait(timeout):
            self._written.clear()

    def _peer_events(self) -> list[PlcEvent]:
        silent = self._clock() - self._last_client
        if silent > self.config.peer_timeout_s and not self._peer_lost:
            self._peer_lost = True
            return [PlcLost(f"no Modbus request for {silent:.1f} s")]
        if silent <= self.config.peer_timeout_s and self._peer_lost:
            self._peer_lost = False
            return [PlcBack("a Modbus client is polling again")]
        return []

    # ------------------------------------------------------------------ on the loop

    def _run_loop(self, loop: asyncio.AbstractEventLoop) -> None:
        asyncio.set_event_loop(loop)
        try:
            loop.run_forever()
        finally:
            pending = asyncio.all_tasks(loop)
            for task in pending:
                task.cancel()
            loop.run_until_complete(asyncio.gather(*pending, return_exceptions=True))
            loop.run_until_complete(loop.shutdown_asyncgens())
            loop.close()

    def _call(self, coro: Any, what: str) -> Any:
        assert self._loop is not None
        future = asyncio.run_coroutine_threadsafe(coro, self._loop)
        try:
            return future.result(self.config.timeout_s)
        except FutureTimeout as err:
            future.cancel()
            raise PlcError(
                f"Modbus server: could not {what} within {self.config.timeout_s:g} s"
            ) from err
        except (OSError, RuntimeError, TypeError) as err:
            raise PlcError(f"Modbus server: could not {what}: {err}") from err

    async def _serve(self) -> int:
        block = [SimData(0, count=self._registers, values=0, datatype=DataType.REGISTERS)]
        devices = [SimDevice(id=self.unit_id, simdata=block, action=self._action)]
        server = TcpServer(
            devices,
            address=(self.config.bind_host, self.config.port),
            allowed=self._allowed,
            route=self._route,
            seen=self._seen,
        )
        await server.serve_forever(background=True)
        self._server = server
        sockets = getattr(server.transport, "sockets", None)
        return int(sockets[0].getsockname()[1]) if sockets else self.config.port

    async def _action(
        self,
        function_code: int,
        start_address: int,
        address: int,
        count: int,
        registers: list[int],
        values: list[int] | list[bool] | None,
    ) -> ExcCodes | None:
        # pymodbus reads or writes ``registers`` right after this returns, with no await
        # in between: what the outbox holds is what this request sees.
        with self._shared:
            if self._dirty:
                self._deliver(start_address, registers)
        if values is None:
            return None
        written = [int(v) for v in values]
        refused = self._check_client_write(address, count, written)
        if refused is None:
            data = struct.pack(f">{count}H", *written)
            with self._shared:
                self._requested[2 * address : 2 * (address + count)] = data
            self._written.set()  # after the mirror has the values: the poll it wakes sees them
        return refused

    def _deliver(self, start_address: int, registers: list[int]) -> None:
        """Copy the outbox's dirty spans into the datastore's registers (under ``_shared``)."""
        for start, end in self._dirty.items():
            first = start // 2 - start_address
            registers[first : first + (end - start) // 2] = struct.unpack(
                f">{(end - start) // 2}H", self._outbox[start:end]
            )
        self._dirty.clear()

    def _check_client_write(self, address: int, count: int, values: list[int]) -> ExcCodes | None:
        for i in range(count):
            f = self._plc_field_at.get(address + i)
            if f is None:
                name = self._name_at(address + i)
                logger.warning(
                    "Modbus: client write to register %d (%s) refused: the appliance writes it",
                    address + i,
                    name,
                )
                return ExcCodes.ILLEGAL_ADDRESS
            if f.address < address or f.address + f.registers > address + count:
                logger.warning(
                    "Modbus: client write to part of %s (%d registers at %d) refused",
                    f.name,
                    f.registers,
                    f.address,
                )
                return ExcCodes.ILLEGAL_ADDRESS
            if f.type == "bool" and values[i] not in (0, 1):
                logger.warning(
                    "Modbus: client wrote %d to %s (register %d): only 0 or 1",
                    values[i],
                    f.name,
                    address + i,
                )
                return ExcCodes.ILLEGAL_VALUE
        return None

    def _name_at(self, address: int) -> str:
        for f in self.regmap.fields:
            if f.address <= address < f.address + f.registers:
                return f.name
        return "unused"

    def _route(self, asked: int) -> int | None:
        """The unit a request for ``asked`` is served as, or ``None`` (exception 11)."""
        if asked in self.unit_ids:
            return self.unit_id
        if not self._unknown_unit_logged:
            self._unknown_unit_logged = True
            logger.warning(
                "Modbus: request for unit id %d refused (exception 11): this server answers "
                "%s; further ones are not logged",
                asked,
                "/".join(map(str, self.unit_ids)),
            )
        return None

    def _seen(self) -> None:
        self._last_client = self._clock()
