"""pymodbus's TCP server, wrapped so that every request gets a well-formed answer.

pymodbus 3.16 answers a request whose PDU it cannot decode (function 3 with a
quantity of 0 or 126, a truncated PDU, an unknown function code) with
function code 0 and exception 1 (``80 01``) instead of the request's function
code with the exception due (``83 03``); a frame with a protocol identifier
other than 0 stays in its buffer and blocks the connection; and of several
requests that arrive in one TCP segment it serves the first only. Here:

- :class:`_Decoder` checks each request first (:func:`~edge.plc.modbus_pdu.check_request`)
  and turns a refused one into a PDU that answers with the right exception;
- :class:`_ClientHandler` serves every request in a segment, in order (and
  keeps the start of a request that the segment cuts, which pymodbus drops
  when it sends an answer); drops
  frames that are not Modbus; closes a connection whose stream cannot be
  followed; answers the unit ids the link accepts (and echoes the one asked),
  refuses others with exception 11; and keeps the allow-list.
"""

from __future__ import annotations

import asyncio
import ipaddress
import logging
from collections.abc import Callable
from typing import Any

from pymodbus.constants import ExcCodes
from pymodbus.pdu import DecodePDU, ExceptionResponse, ModbusPDU
from pymodbus.server import ModbusTcpServer
from pymodbus.server.requesthandler import ServerRequestHandler
from pymodbus.simulator import SimDevice

from edge.plc.modbus_pdu import FrameAction, Refusal, check_frame, check_request

logger = logging.getLogger(__name__)

Networks = tuple[ipaddress.IPv4Network | ipaddress.IPv6Network, ...]


class _Refused(ModbusPDU):
    """A request that gets an exception without touching the datastore."""

    def __init__(self, function_code: int, refusal: Refusal) -> None:
        super().__init__()
        self.function_code = function_code
        self.refusal = refusal

    async def datastore_update(self, context: Any, device_id: int) -> ModbusPDU:
        return ExceptionResponse(self.function_code, ExcCodes(self.refusal.code))


class _Decoder(DecodePDU):
    """pymodbus's request decoder, after our own checks; it never returns ``None``."""

    def decode(self, frame: bytes) -> ModbusPDU | None:
        refusal = check_request(frame)
        if refusal is None:
            pdu = super().decode(frame)
            if pdu is not None:
                return pdu
            refusal = Refusal(ExcCodes.ILLEGAL_VALUE.value, "pymodbus could not decode it")
        function = frame[0] if frame else 0
        logger.warning("Modbus: function %d refused with exception %d: %s", function,
                       refusal.code, refusal.why)  # fmt: skip
        return _Refused(function, refusal)


class TcpServer(ModbusTcpServer):
    """A ModbusTcpServer with our decoder, unit routing, allow-list and a request hook.

    Parameters
    ----------
    route
        ``route(unit_id)``: the device to serve the request with, or ``None``
        to refuse it with exception 11.
    seen
        Called for every request (the link's "the PLC is polling" clock).
    """

    def __init__(
        self,
        devices: list[SimDevice],
        *,
        address: tuple[str, int],
        allowed: Networks,
        route: Callable[[int], int | None],
        seen: Callable[[], None],
    ) -> None:
        super().__init__(devices, address=address)
        self.decoder = _Decoder(True)
        self.allowed = allowed
        self.route = route
        self.seen = seen

    def callback_new_connection(self) -> ServerRequestHandler:
        return _ClientHandler(self, self.trace_packet, self.trace_pdu, self.trace_connect)


class _ClientHandler(ServerRequestHandler):
    peer = "?"
    server: TcpServer

    def __init__(self, *args: Any) -> None:
        super().__init__(*args)
        self._serving: set[asyncio.Task[None]] = set()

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

    def callback_data(self, data: bytes, addr: tuple[Any, ...] | None = None) -> int:
        """Take every whole frame in ``data``; the bytes used (the rest waits for more)."""
        used = 0
        while used < len(data):
            check = check_frame(data[used:])
            if check.action is FrameAction.DROP:
                logger.warning("Modbus: frame from %s dropped: %s", self.peer, check.why)
                used += check.length
                continue
            if check.action is FrameAction.CLOSE:
                logger.warning("Modbus: connection from %s closed: %s", self.peer, check.why)
                self.close()
                return len(data)
            taken = int(super().callback_data(data[used:], addr))
            pdu, self.last_pdu = self.last_pdu, None  # served below, not by handle_later
            if pdu is not None:
                # The loop holds tasks weakly; _serve drops its own at its end (a done
                # callback would cost the loop one more turn per request).
                self._serving.add(self.loop.create_task(self._serve(pdu, self.last_addr)))
            if taken == 0:
                break  # the start of a frame: wait for the rest
            used += taken
        return used

    def send(self, data: bytes, addr: tuple[Any, ...] | None = None) -> None:
        """pymodbus's send, which empties the receive buffer (a client's habit: one request,
        then its answer); kept here, since the start of the next request may wait there."""
        waiting = self.recv_buffer
        super().send(data, addr)
        self.recv_buffer = waiting

    def handle_later(self) -> None:
        """Not used: :meth:`callback_data` starts one :meth:`_serve` per request, in order.

        pymodbus calls this once per request to start :meth:`handle_request` through
        ``run_coroutine_threadsafe``: a wake-up of the loop through its self-pipe and two
        more futures per poll, which cost as much CPU as serving the request itself.
        """

    async def handle_request(self) -> None:
        """Not used (see :meth:`handle_later`)."""

    async def _serve(self, pdu: ModbusPDU, addr: Any) -> None:
        """Serve the request as the unit the link routes it to; answer as the unit asked."""
        try:
            self.server.seen()
            asked = pdu.dev_id
            unit = self.server.route(asked)
            response: ModbusPDU
            if unit is None:
                response = ExceptionResponse(pdu.function_code, ExcCodes.GATEWAY_NO_RESPONSE)
            else:
                try:
                    response = await pdu.datastore_update(self.server.context, unit)  # type: ignore[arg-type]
                except Exception:  # a bug: answer like a device failure, keep serving
                    logger.exception("Modbus: request from %s failed", self.peer)
                    response = ExceptionResponse(pdu.function_code, ExcCodes.DEVICE_FAILURE)
            response.transaction_id = pdu.transaction_id
            response.dev_id = asked
            self.server_send(response, addr)
        finally:
            self._serving.discard(asyncio.current_task())  # type: ignore[arg-type]


def _in(host: str, networks: Networks) -> bool:
    try:
        ip = ipaddress.ip_address(host)
    except ValueError:
        return False
    if isinstance(ip, ipaddress.IPv6Address) and ip.ipv4_mapped:
        ip = ip.ipv4_mapped
    return any(ip in net for net in networks)
