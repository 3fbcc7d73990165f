"""The project's one error hierarchy.

Exceptions mean faults (a file that cannot be read, a device that does not
answer). A pallet that is not OK is *not* an exception: it is a normal
``Detection`` with verdict ``NOK`` and reason codes.

Adapters translate library exceptions into these with ``raise ... from err``
so that nothing from pyserial, pymodbus, snap7, sqlite3 or xmlrpc leaks into
the cell cycle.
"""

from __future__ import annotations

from enum import StrEnum
from typing import ClassVar


class FaultCode(StrEnum):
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
    JOURNAL_FAULT = "JOURNAL_FAULT"  # the cycle journal cannot be read or written


class EdgeError(Exception):
    """Base of every error the appliance raises on purpose."""

    fault: ClassVar[FaultCode] = FaultCode.INTERNAL


class ConfigError(EdgeError):
    """A configuration file or value is wrong (names file, key and allowed values)."""

    fault = FaultCode.CONFIG


class CalibrationError(ConfigError):
    """A range calibration file or the frames to learn one from are unusable (names which)."""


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


class CameraError(DeviceOperationError):
    """The camera stopped answering, dropped a connection or answered wrongly."""

    fault = FaultCode.CAMERA_LOST


class CameraTimeoutError(CameraError, DeviceTimeoutError):
    """The camera did not answer a call or did not deliver a frame within its timeout."""


class CameraReplyError(CameraError):
    """The camera answered an XML-RPC call with a fault or a non-zero return code.

    ``method`` is the XML-RPC method, ``code`` the return code (or fault code).
    """

    def __init__(self, message: str, *, method: str, code: int) -> None:
        super().__init__(message)
        self.method = method
        self.code = code


class CameraFrameError(CameraError, FrameError):
    """The camera sent an image block or frame that cannot be decoded or is marked invalid."""

    fault = FaultCode.CAMERA_BAD_FRAME


class CameraInitError(DeviceInitError):
    """The camera could not be connected or configured (refused session, rejected setting)."""

    fault = FaultCode.CAMERA_INIT


class StoreError(EdgeError):
    """The model store is unavailable or inconsistent."""

    fault = FaultCode.STORE_UNAVAILABLE


class ModelNotFoundError(StoreError):
    """No model is stored for a pallet id."""

    fault = FaultCode.MODEL_NOT_FOUND


class StoreConflictError(StoreError):
    """Another writer changed the pallet since it was read: re-read, then retry."""

    fault = FaultCode.STORE_CONFLICT


class StoredModelCorruptError(StoreError):
    """A model in the store no longer validates (names the store, pallet and field)."""

    fault = FaultCode.MODEL_CORRUPT


class StoreReadOnlyError(StoreError):
    """A write was asked of a read-only store (the folder-of-YAML store)."""


class BadPickError(EdgeError):
    """A pick names a parcel the pallet does not have, or one already picked."""

    fault = FaultCode.PLC_BAD_REQUEST


class RfidError(DeviceError):
    """The RFID reader failed: port lost, protocol error, an error status."""

    fault = FaultCode.RFID_FAULT


class RfidInitError(RfidError, DeviceInitError):
    """The RFID reader's port could not be opened, or the reader is not the expected one."""


class RfidTimeoutError(RfidError, DeviceTimeoutError):
    """The RFID reader did not answer (completely) within the timeout."""


class NoTagError(RfidError):
    """No tag was in the field where one was required."""

    fault = FaultCode.RFID_NO_TAG


class MultipleTagsError(RfidError):
    """Several tags were in the field at once: the reader never guesses which one is meant."""

    fault = FaultCode.RFID_MULTIPLE_TAGS


class BadTagIdError(RfidError):
    """A tag was read whose ID does not look like a pallet tag (the ID pattern)."""

    fault = FaultCode.RFID_BAD_ID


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


class JournalError(EdgeError):
    """The cycle journal cannot be opened, read or written (names the file or folder).

    A failed write leaves nothing behind: no row, no frame file. The cell goes
    on and reports the fault.
    """

    fault = FaultCode.JOURNAL_FAULT
