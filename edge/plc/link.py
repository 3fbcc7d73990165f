"""The PLC link the cell cycle talks to, and what both transports share.

The cell sees only :class:`PlcLink`. :func:`open_link` picks the
implementation named by ``PlcConfig.protocol`` (:data:`BACKENDS`). Both
implementations are a :class:`RegisterLink`: the pure handshake and codec plus
a transport that moves bytes (a pymodbus server, a snap7 client).

Typical use by the cell (one thread)::

    link = open_link(config)          # or ModbusServerLink(regmap, config)
    link.start()                      # serving / connecting; state = starting
    link.ready()                      # camera, reader, store are up
    while running:                    # the cycle's tick
        for event in link.poll():
            if isinstance(event, TriggerRequest):
                link.publish(event.job_id, detect(...))   # or answer_fault(...)
            elif isinstance(event, PickedReport):
                state.remove(event.parcel_id)
            elif isinstance(event, FaultResetRequest):
                if recovered(): link.clear_fault()
        link.progress()               # only while the cycle makes progress
    link.close()
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from typing import Protocol, runtime_checkable

from edge.errors import ConfigError, EdgeError, FaultCode, PlcValueError
from edge.plc.block import result_block
from edge.plc.codec import Encoded, decode_fields, encode_into, spans
from edge.plc.codes import InterfaceCode, StateCode, fault_code
from edge.plc.config import PlcConfig
from edge.plc.handshake import (
    Handshake,
    PlcEvent,
    PlcLost,
    Request,
    RequestRefused,
    Step,
    Timeouts,
    request_from_values,
)
from edge.plc.regmap import HEADER_FIELDS, RegisterMap, load_map
from edge.result import Detection

logger = logging.getLogger(__name__)

# One group of writes, as byte spans of the image: [(byte offset, data), ...].
SpanGroup = list[tuple[int, bytes]]
Clock = Callable[[], float]


@runtime_checkable
class PlcLink(Protocol):
    """What the cell cycle needs from its PLC, whatever the protocol."""

    def start(self) -> None:
        """Start serving (Modbus) or connecting (S7); the PLC sees ``state`` = starting."""

    def close(self) -> None:
        """Stop and release everything; safe to call more than once."""

    def poll(self) -> list[PlcEvent]:
        """Read the PLC's request fields, advance the handshake, return what happened.

        Raises :class:`~edge.errors.PlcError` if the transport itself fails
        (a PLC that is away is an event, :class:`PlcLost`, not an error).
        """

    def ready(self) -> None:
        """The appliance finished starting: ``state`` = ready."""

    def progress(self) -> None:
        """The cycle made progress: the heartbeat may advance (never call from a timer)."""

    def publish(self, job_id: int, detection: Detection) -> None:
        """Answer request ``job_id`` with a detection (block first, then job id and seq)."""

    def answer_fault(self, job_id: int, fault: FaultCode | int) -> None:
        """Answer request ``job_id`` with verdict 3 and the fault's code; stay ready."""

    def fault(self, fault: FaultCode | int) -> None:
        """Latch ``state`` = fault with the fault's code until :meth:`clear_fault`."""

    def clear_fault(self) -> None:
        """The cause of the fault is gone: ``state`` = ready."""

    @property
    def state(self) -> StateCode:
        """The appliance state the PLC sees."""


class RegisterLink:
    """The handshake and codec over a byte image; subclasses supply the transport.

    Thread-safe: every public method holds one lock. A subclass implements
    ``_open``, ``_shutdown``, ``_read_request`` (the PLC-owned bytes, or None
    while the PLC is away), ``_write`` (ordered span groups) and may add
    ``_peer_events``.
    """

    def __init__(
        self, regmap: RegisterMap, config: PlcConfig, clock: Clock = time.monotonic
    ) -> None:
        self.regmap = regmap
        self.config = config
        self._clock = clock
        self._hs = Handshake(
            regmap,
            Timeouts(config.result_timeout_s, config.trigger_hold_s, config.heartbeat_period_s),
        )
        self._image = bytearray(regmap.size)  # the appliance's view of every field
        self._request_spans = spans(regmap.owned_by_plc())
        self._request_names = [f.name for f in regmap.owned_by_plc()]
        self._lock = threading.RLock()
        self._started = False
        self._closed = False

    # ------------------------------------------------------------------ PlcLink

    @property
    def state(self) -> StateCode:
        return self._hs.state

    @property
    def heartbeat(self) -> int:
        return self._hs.heartbeat

    @property
    def last_request(self) -> Request:
        """The PLC's request fields as the handshake last saw them (for health pages)."""
        return self._hs.last_request

    def start(self) -> None:
        with self._lock:
            if self._closed:
                raise EdgeError("PLC link: closed, cannot start again")
            if self._started:
                return
            self._apply(self._hs.initial(), write=False)
            self._open()
            self._started = True
            self._write(self._full_image())

    def close(self) -> None:
        with self._lock:
            if self._closed:
                return
            self._closed = True
            started = self._started
        if started:  # outside the lock: a transport thread may be waiting for it
            self._shutdown()

    def __enter__(self) -> RegisterLink:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def poll(self) -> list[PlcEvent]:
        with self._lock:
            self._check_running()
            events: list[PlcEvent] = list(self._peer_events())
            raw = self._read_request()
            if raw is not None:
                try:
                    values = decode_fields(self.regmap, raw, self._request_names)
                except PlcValueError as err:  # an S7 PLC cannot write a bad bool; Modbus refuses
                    logger.warning("PLC request fields unreadable: %s", err)
                else:
                    step = self._hs.update(request_from_values(values), self._clock())
                    self._apply(step)
                    events += step.events
            for e in events:
                level = logging.WARNING if isinstance(e, RequestRefused | PlcLost) else logging.INFO
                logger.log(level, "PLC: %s", e)
            return events

    def ready(self) -> None:
        with self._lock:
            self._apply(self._hs.ready())

    def progress(self) -> None:
        with self._lock:
            self._check_running()
            self._apply(self._hs.beat(self._clock()))

    def publish(self, job_id: int, detection: Detection) -> None:
        """Answer ``job_id`` with ``detection``.

        Raises
        ------
        PlcStateError
            ``job_id`` is not waiting for an answer (never asked, or timed out).
        PlcValueError
            The detection cannot be encoded (a value beyond its field, an
            inconsistent verdict): the PLC got fault 272 instead, nothing wrong.
        """
        with self._lock:
            self._check_running()
            try:
                block = result_block(detection, self.config.calibration, self.regmap.slot_count)
                step = self._hs.publish(job_id, block, self._clock())
            except PlcValueError as err:
                logger.error("PLC: result for job %d not sent: %s", job_id, err)
                self._apply(
                    self._hs.answer_fault(
                        job_id, int(InterfaceCode.RESULT_UNENCODABLE), self._clock()
                    )
                )
                raise
            if block.left_out:
                logger.warning(
                    "PLC: job %d: %d visible parcels beyond the map's %d slots are "
                    "left for the next request",
                    job_id,
                    block.left_out,
                    self.regmap.slot_count,
                )
            self._apply(step)

    def answer_fault(self, job_id: int, fault: FaultCode | int) -> None:
        with self._lock:
            self._check_running()
            self._apply(self._hs.answer_fault(job_id, _code(fault), self._clock()))

    def fault(self, fault: FaultCode | int) -> None:
        with self._lock:
            self._check_running()
            self._apply(self._hs.fault(_code(fault), self._clock()))

    def clear_fault(self) -> None:
        with self._lock:
            self._apply(self._hs.clear_fault())

    def wait(self, timeout: float) -> None:
        """The pause between two turns of the cell: ``timeout`` s, or less when the transport
        knows that the PLC wrote a request field meanwhile (then the next poll sees it)."""
        time.sleep(timeout)

    # ------------------------------------------------------------------ internals

    def _check_running(self) -> None:
        if not self._started or self._closed:
            raise EdgeError("PLC link: not running (call start() first, not after close())")

    def _apply(self, step: Step, write: bool = True) -> None:
        groups: list[SpanGroup] = []
        image = self._image
        for values in step.writes:
            encoded = values if isinstance(values, Encoded) else self._hs.encoder.check(values)
            encoded.put(image)
            groups.append([(a, bytes(image[a:b])) for a, b in encoded.spans])
        if write and groups and self._started:
            self._write(groups)

    def _full_image(self) -> list[SpanGroup]:
        """Every appliance-owned byte for a (re)connect, in the order of an answer:
        ``result_job_id`` = 0 first (whatever the PLC's DB held is then not a
        result), everything else, the result header last."""
        owned = self.regmap.owned_by_appliance()
        header = [f for f in owned if f.name in HEADER_FIELDS]
        body = [f for f in owned if f not in header]
        invalid = bytearray(self._image)
        job = self.regmap["result_job_id"]
        encode_into(invalid, job, 0)
        return [
            [(job.byte_offset, bytes(invalid[job.byte_offset : job.end]))],
            *([(a, bytes(self._image[a:b])) for a, b in spans(part)] for part in (body, header)),
        ]

    def describe(self) -> str:
        """Where the link talks, for people (log lines, ``edge plc-serve``)."""
        return type(self).__name__

    def _peer_events(self) -> list[PlcEvent]:
        return []

    def _open(self) -> None:
        raise NotImplementedError

    def _shutdown(self) -> None:
        raise NotImplementedError

    def _read_request(self) -> bytes | None:
        raise NotImplementedError

    def _write(self, groups: list[SpanGroup]) -> None:
        raise NotImplementedError


def _code(fault: FaultCode | int) -> int:
    return fault_code(fault) if isinstance(fault, FaultCode) else int(fault)


def open_link(config: PlcConfig, regmap: RegisterMap | None = None) -> RegisterLink:
    """The link ``config.protocol`` names, with its map (loaded from ``config`` if not given)."""
    regmap = regmap or load_map(config.map_path)
    if regmap.protocol != config.protocol:
        raise ConfigError(
            f"{regmap.source}: a {regmap.protocol} map, but plc.protocol is {config.protocol}"
        )
    return BACKENDS[config.protocol](regmap, config)


def _modbus(regmap: RegisterMap, config: PlcConfig) -> RegisterLink:
    from edge.plc.modbus import ModbusServerLink

    return ModbusServerLink(regmap, config)


def _s7(regmap: RegisterMap, config: PlcConfig) -> RegisterLink:
    from edge.plc.s7 import S7ClientLink

    return S7ClientLink(regmap, config)


BACKENDS: dict[str, Callable[[RegisterMap, PlcConfig], RegisterLink]] = {
    "modbus": _modbus,
    "s7": _s7,
}
