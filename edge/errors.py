"""The project's one error hierarchy.

Exceptions mean faults (a file that cannot be read, a device that does not
answer). A pallet that is not OK is *not* an exception: it is a normal
``Detection`` with verdict ``NOK`` and reason codes.

Adapters translate library exceptions into these with ``raise ... from err``
so that nothing from pyserial, pymodbus, snap7, sqlite3 or xmlrpc leaks into
the cell cycle.
"""

from __future__ import annotations

from enum import Enum
from typing import ClassVar


class FaultCode(str, Enum):
    """What kind of fault an error is, as the cell reports it (PLC code, log, health).

    The PLC register map gives each a number; every error class below names
    its fault, and subclasses in the adapters pick the most specific one.
    """

    INTERNAL = "INTERNAL"  # a bug: anything not foreseen
    CONFIG = "CONFIG"
    CAMERA_INIT = "CAMERA_INIT"  # camera could not be connected or configured
    CAMERA_LOST = "CAMERA_LOST"  # camera stopped answering (timeout, dropped connection)
    CAMERA_BAD_FRAME = "CAMERA_BAD_FRAME"  # the camera sent a frame that cannot be decoded
    RFID_FAULT = "RFID_FAULT"  # reader not answering, port gone, protocol error
    RFID_NO_TAG = "RFID_NO_TAG"
    RFID_MULTIPLE_TAGS = "RFID_MULTIPLE_TAGS"  # several tags in the field: never guess
    RFID_BAD_ID = "RFID_BAD_ID"  # a read that does not look like a pallet tag
    MODEL_NOT_FOUND = "MODEL_NOT_FOUND"
    MODEL_CORRUPT = "MODEL_CORRUPT"  # a stored or supplied model fails validation
    STORE_UNAVAILABLE = "STORE_UNAVAILABLE"
    STORE_CONFLICT = "STORE_CONFLICT"  # two writers: the later one must re-read
    PLC_LOST = "PLC_LOST"
    PLC_BAD_REQUEST = "PLC_BAD_REQUEST"  # the PLC wrote nonsense (job id, picked index)


class EdgeError(Exception):
    """Base of every error the appliance raises on purpose."""

    fault: ClassVar[FaultCode] = FaultCode.INTERNAL


class ConfigError(EdgeError):
    """A configuration file or value is wrong (names file, key and allowed values)."""

    fault = FaultCode.CONFIG


class ModelError(EdgeError):
    """A pallet model is malformed (names file, parcel and field)."""

    fault = FaultCode.MODEL_CORRUPT


class FrameError(EdgeError):
    """A depth frame is malformed (names file, key, shape or dtype)."""

    fault = FaultCode.CAMERA_BAD_FRAME


class DeviceError(EdgeError):
    """A peer device (camera, RFID reader, PLC) failed."""


class DeviceInitError(DeviceError):
    """A device could not be opened or configured."""


class DeviceOperationError(DeviceError):
    """A device was open but an operation on it failed."""


class DeviceTimeoutError(DeviceOperationError):
    """A device did not answer within its timeout."""


class StoreError(EdgeError):
    """The model store is unavailable or inconsistent."""

    fault = FaultCode.STORE_UNAVAILABLE


class ModelNotFoundError(StoreError):
    """No model is stored for a pallet id."""

    fault = FaultCode.MODEL_NOT_FOUND


class PlcError(DeviceError):
    """The PLC link failed: the peer went away, a request to it failed or timed out."""

    fault = FaultCode.PLC_LOST


class PlcInitError(PlcError, DeviceInitError):
    """The PLC link could not be started (port in use, PLC unreachable at start)."""


class PlcMapError(ConfigError):
    """A register map is malformed (names the file and the field)."""


class PlcValueError(EdgeError):
    """A value does not fit its register field (names the field, the value and the range).

    Raised by the codec before anything is written: the result is then answered
    as a fault instead of being sent with a wrong number.
    """


class PlcStateError(EdgeError):
    """The PLC link was asked for something its handshake state does not allow.

    For instance a result for a job that is not (or no longer) waiting for one:
    the PLC already got an answer for it (a timeout) or never asked for it.
    """
