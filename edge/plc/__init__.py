"""The PLC interface: register maps as data, a pure codec and handshake, two transports.

What the cell cycle uses (see :mod:`edge.plc.link` for a sketch of the loop):

- :class:`PlcLink` (the protocol), built by :func:`open_link` from a
  :class:`PlcConfig`: :class:`~edge.plc.modbus.ModbusServerLink` (the
  appliance is a Modbus TCP server) or :class:`~edge.plc.s7.S7ClientLink`
  (it writes a PLC's data block).
- The events :meth:`PlcLink.poll` returns: :class:`TriggerRequest`,
  :class:`TriggerDropped`, :class:`PickedReport`, :class:`FaultResetRequest`,
  :class:`RequestRefused`, :class:`JobTimedOut`, :class:`PlcLost`,
  :class:`PlcBack`.

Only this package imports pymodbus and snap7 (the transports import them
lazily through :data:`~edge.plc.link.BACKENDS`).
"""

from edge.plc.config import CellCalibration, PlcConfig
from edge.plc.handshake import (
    FaultResetRequest,
    JobTimedOut,
    PickedReport,
    PlcBack,
    PlcEvent,
    PlcLost,
    RequestRefused,
    TriggerDropped,
    TriggerRequest,
)
from edge.plc.link import PlcLink, RegisterLink, open_link
from edge.plc.regmap import RegisterMap, load_map

__all__ = [
    "CellCalibration",
    "FaultResetRequest",
    "JobTimedOut",
    "PickedReport",
    "PlcBack",
    "PlcConfig",
    "PlcEvent",
    "PlcLink",
    "PlcLost",
    "RegisterLink",
    "RegisterMap",
    "RequestRefused",
    "TriggerDropped",
    "TriggerRequest",
    "load_map",
    "open_link",
]
