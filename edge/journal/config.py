"""The ``journal:`` section of the configuration."""

from __future__ import annotations

from dataclasses import dataclass

from edge.config import setting


@dataclass(frozen=True)
class JournalConfig:
    """Where the cycle journal lives and how much of it is kept.

    Measured (``bench/journal_bench.py``, 24-parcel loads): a row of an OK or
    NOK cycle takes about 6.5 KB (the detection at full precision with its
    poses and diagnostics; each distinct model is stored once), a fault row
    without a detection about 0.5 KB, a kept frame about 43 KB (frame file
    and model YAML of a 64x50 image). At one cycle every 20 s that is about
    28 MB of rows a day: set ``max_cycles`` or ``max_age_days`` on a small disk.
    """

    path: str = setting(
        "journal.sqlite", doc="the SQLite file; a relative path is inside the state directory"
    )
    frames_dir: str = setting(
        "frames", doc="folder of kept frames; a relative path is inside the state directory"
    )
    keep_ok_frames_every: int = setting(
        0,
        lo=0,
        hi=1_000_000,
        doc="keep the frame of every Nth OK cycle (0: none); NOK and FAULT frames are always kept",
    )
    max_frames_mb: float = setting(
        500.0, lo=1.0, hi=1_000_000.0, doc="disk budget of kept frames; the oldest are pruned"
    )
    max_cycles: int = setting(
        0, lo=0, hi=1_000_000_000, doc="rows kept; older ones are deleted (0: keep all)"
    )
    max_age_days: float = setting(
        0.0, lo=0.0, hi=36_500.0, doc="rows older than this are deleted (0: keep all)"
    )
    busy_timeout_s: float = setting(
        5.0, lo=0.1, hi=600.0, doc="how long a write waits for a reader's lock before it fails"
    )
