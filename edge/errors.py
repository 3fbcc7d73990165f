"""The project's one error hierarchy.

Exceptions mean faults (a file that cannot be read, a device that does not
answer). A pallet that is not OK is *not* an exception: it is a normal
``Detection`` with verdict ``NOK`` and reason codes.

Adapters translate library exceptions into these with ``raise ... from err``
so that nothing from pyserial, pymodbus, snap7, sqlite3 or xmlrpc leaks into
the cell cycle.
"""

from __future__ import annotations


class EdgeError(Exception):
    """Base of every error the appliance raises on purpose."""


class ConfigError(EdgeError):
    """A configuration file or value is wrong (names file, key and allowed values)."""


class ModelError(EdgeError):
    """A pallet model is malformed (names file, parcel and field)."""


class FrameError(EdgeError):
    """A depth frame is malformed (names file, key, shape or dtype)."""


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


class ModelNotFoundError(StoreError):
    """No model is stored for a pallet id."""
