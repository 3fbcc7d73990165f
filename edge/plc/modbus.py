"""The appliance as a Modbus TCP server (pymodbus 3.16 ``SimDevice`` + ``ModbusTcpServer``).

The server runs its own asyncio loop in one thread owned by the link. The map
becomes one block of holding registers (address 0 to the map's end; unmapped
registers read as 0). A ``SimDevice`` action sees every access first and:

- refuses client writes to anything but the PLC's fields (exception 2,
  ILLEGAL DATA ADDRESS), writes that cover part of a field (exception 2) and
  a ``bool`` register written with anything but 0 or 1 (exception 3);
- refuses coil, discrete-input and input-register function codes (exception 1):
  the map lives in holding registers only;
- notes when a client last asked anything (:class:`PlcLost` after
  ``peer_timeout_s`` of silence).

Requests for another unit id reach a catch-all device that answers exception
11 (gateway target failed to respond), logged once, instead of a traceback.
An optional allow-list closes connections from other addresses at once.

The appliance's own writes go through ``server.async_setValues`` on the loop:
each group of a step is applied before any client request is served, so a
published result is one atomic update.
"""

from __future__ import annotations

import asyncio
import ipaddress
import logging
import threading
import time
from concurrent.futures import TimeoutError as FutureTimeout
from typing import Any

from pymodbus.constants import ExcCodes
from pymodbus.server import ModbusTcpServer
from pymodbus.server.requesthandler import ServerRequestHandler
from pymodbus.simulator import DataType, SimData, SimDevice

from edge.errors import PlcError, PlcInitError
from edge.plc.codec import bytes_to_registers, registers_to_bytes
from edge.plc.config import PlcConfig
from edge.plc.handshake import PlcBack, PlcEvent, PlcLost
from edge.plc.link import Clock, RegisterLink, SpanGroup
from edge.plc.regmap import Field, RegisterMap

logger = logging.getLogger(__name__)

READ_HOLDING = 3
WRITE_SINGLE = 6
WRITE_MULTIPLE = 16
READ_WRITE_MULTIPLE = 23
HOLDING_CODES = (READ_HOLDING, WRITE_SINGLE, WRITE_MULTIPLE, READ_WRITE_MULTIPLE)


class ModbusServerLink(RegisterLink):
    """:class:`~edge.plc.link.PlcLink` as a Modbus TCP server.

    Parameters
    ----------
    regmap
        A ``modbus`` register map.
    config
        ``bind_host``, ``port`` (0: a free port, see :attr:`port`), ``unit_id``
        (0: the map's), ``allow``, ``timeout_s``, ``peer_timeout_s`` and the
        handshake's timeouts are used.
    """

    def __init__(
        self, regmap: RegisterMap, config: PlcConfig, clock: Clock = time.monotonic
    ) -> None:
        if regmap.protocol != "modbus":
            raise PlcInitError(f"{regmap.source}: not a modbus map")
        super().__init__(regmap, config, clock)
        self.unit_id = config.unit_id or regmap.unit_id
        self._allowed = config.allowed_networks
        self._registers = regmap.size // 2
        self._plc_field_at: dict[int, Field] = {
            f.address + i: f for f in regmap.owned_by_plc() for i in range(f.registers)
        }
        self._loop: asyncio.AbstractEventLoop | None = None
        self._thread: threading.Thread | None = None
        self._server: ModbusTcpServer | None = None
        self._app_access = False
        self._last_client = 0.0
        self._peer_lost = False
        self._unknown_unit_logged = False
        self.port = config.port

    @property
    def address(self) -> tuple[str, int]:
        """(host, port) the server listens on (the real port when configured as 0)."""
        return self.config.bind_host, self.port

    def describe(self) -> str:
        return f"Modbus TCP server on {self.config.bind_host}:{self.port}, unit id {self.unit_id}"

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
            "Modbus server on %s:%d, unit id %d, map %s",
            self.config.bind_host,
            self.port,
            self.unit_id,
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
        return self._call(self._read_async(), "read the request registers")

    def _write(self, groups: list[SpanGroup]) -> None:
        self._call(self._write_async(groups), "write registers")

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
        devices.append(
            SimDevice(
                id=0,
                simdata=[SimData(0, count=self._registers, values=0, datatype=DataType.REGISTERS)],
                action=self._unknown_unit,
            )
        )
        server = _TcpServer(
            devices, address=(self.config.bind_host, self.config.port), allowed=self._allowed
        )
        await server.serve_forever(background=True)
        self._server = server
        sockets = getattr(server.transport, "sockets", None)
        return int(sockets[0].getsockname()[1]) if sockets else self.config.port

    async def _read_async(self) -> bytes:
        assert self._server is not None
        image = bytearray(self.regmap.size)
        self._app_access = True
        try:
            for start, end in self._request_spans:
                regs = await self._server.async_getValues(
                    self.unit_id, READ_HOLDING, start // 2, (end - start) // 2
                )
                image[start:end] = registers_to_bytes(regs)  # type: ignore[arg-type]
        finally:
            self._app_access = False
        return bytes(image)

    async def _write_async(self, groups: list[SpanGroup]) -> None:
        assert self._server is not None
        # No await below suspends (the action never waits), so no client request is
        # served between these calls: the groups land as one update, in order.
        self._app_access = True
        try:
            for group in groups:
                for start, data in group:
                    await self._server.async_setValues(
                        self.unit_id, WRITE_MULTIPLE, start // 2, bytes_to_registers(data)
                    )
        finally:
            self._app_access = False

    async def _action(
        self,
        function_code: int,
        _start: int,
        address: int,
        count: int,
        _registers: list[int],
        values: list[int] | list[bool] | None,
    ) -> ExcCodes | None:
        if self._app_access:
            return None
        self._last_client = self._clock()
        if function_code not in HOLDING_CODES:
            logger.warning(
                "Modbus: function code %d refused: the map is in holding registers", function_code
            )
            return ExcCodes.ILLEGAL_FUNCTION
        if values is None:
            return None
        return self._check_client_write(address, count, [int(v) for v in values])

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

    async def _unknown_unit(self, *_args: object) -> ExcCodes:
        if not self._unknown_unit_logged:
            self._unknown_unit_logged = True
            logger.warning(
                "Modbus: request for a unit id other than %d refused (exception 11); "
                "further ones are not logged",
                self.unit_id,
            )
        return ExcCodes.GATEWAY_NO_RESPONSE


class _TcpServer(ModbusTcpServer):
    """A ModbusTcpServer whose connections check the allow-list and log their peer."""

    def __init__(
        self,
        devices: list[SimDevice],
        *,
        address: tuple[str, int],
        allowed: tuple[ipaddress.IPv4Network | ipaddress.IPv6Network, ...],
    ) -> None:
        super().__init__(devices, address=address)
        self.allowed = allowed

    def callback_new_connection(self) -> ServerRequestHandler:
        return _ClientHandler(self, self.trace_packet, self.trace_pdu, self.trace_connect)


class _ClientHandler(ServerRequestHandler):
    peer = "?"

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        super().connection_made(transport)
        peer = transport.get_extra_info("peername") or ("?", 0)
        self.peer = f"{peer[0]}:{peer[1]}"
        allowed = self.server.allowed
        if allowed and not _in(peer[0], allowed):
            logger.warning("Modbus: connection from %s refused: not in plc.allow", self.peer)
            self.close()
            return
        logger.info("Modbus: client %s connected", self.peer)

    def callback_disconnected(self, exc: Exception | None) -> None:
        logger.info("Modbus: client %s disconnected%s", self.peer, f" ({exc})" if exc else "")
        super().callback_disconnected(exc)


def _in(host: str, networks: tuple[ipaddress.IPv4Network | ipaddress.IPv6Network, ...]) -> bool:
    try:
        ip = ipaddress.ip_address(host)
    except ValueError:
        return False
    if isinstance(ip, ipaddress.IPv6Address) and ip.ipv4_mapped:
        ip = ip.ipv4_mapped
    return any(ip in net for net in networks)
