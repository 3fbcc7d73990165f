"""The ``store:`` section of the configuration."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from edge.config import setting

StoreKind = Literal["sqlite", "yaml"]
DEFAULT_SQLITE_PATH = "/var/lib/edge/models.sqlite3"


@dataclass(frozen=True)
class StoreConfig:
    """Where the pallet models live."""

    kind: StoreKind = setting(
        "sqlite", doc="sqlite: one file, read-write; yaml: a folder of model files, read-only"
    )
    path: str = setting(DEFAULT_SQLITE_PATH, doc="the SQLite file, or the folder of model files")
    busy_timeout_s: float = setting(
        5.0, lo=0.1, hi=600.0, doc="sqlite: how long a write waits for another writer"
    )
