"""Commissioning: serve fixed detection results through the real link and handshake.

``edge plc-serve`` wires this to the command line: every trigger the PLC
raises is answered, after ``busy_s``, with the next of the given detections
(in turn), exactly as the cell would answer it, so a PLC program can be tested
before any pallet or camera is there.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable, Sequence

from edge.errors import PlcStateError, PlcValueError
from edge.plc.handshake import FaultResetRequest, PickedReport, TriggerRequest
from edge.plc.link import RegisterLink
from edge.result import Detection

logger = logging.getLogger(__name__)

TICK_S = 0.02


def serve_fixed(
    link: RegisterLink,
    detections: Sequence[Detection],
    *,
    busy_s: float = 0.2,
    duration_s: float | None = None,
    stop: threading.Event | None = None,
    report: Callable[[str], None] = logger.info,
) -> int:
    """Answer triggers with ``detections`` in turn until ``stop`` is set or ``duration_s`` ends.

    The link must be started; this marks it ready, and it calls
    ``link.progress()`` on every tick (the loop is the cycle here). Returns the
    number of requests answered.
    """
    if not detections:
        raise ValueError("serve_fixed needs at least one detection")
    stop = stop or threading.Event()
    link.ready()
    end = None if duration_s is None else time.monotonic() + duration_s
    due: dict[int, float] = {}
    answered = 0
    while not stop.is_set() and (end is None or time.monotonic() < end):
        for event in link.poll():
            if isinstance(event, TriggerRequest):
                due[event.job_id] = time.monotonic() + busy_s
                report(f"trigger: job {event.job_id}")
            elif isinstance(event, PickedReport):
                report(
                    f"picked: index {event.index} (parcel {event.parcel_id}) of job {event.job_id}"
                )
            elif isinstance(event, FaultResetRequest):
                link.clear_fault()
                report("fault reset")
            else:
                report(f"{type(event).__name__}: {getattr(event, 'detail', event)}")
        for job in [j for j, t in due.items() if time.monotonic() >= t]:
            del due[job]
            detection = detections[answered % len(detections)]
            answered += 1
            try:
                link.publish(job, detection)
            except PlcValueError as err:
                report(f"job {job}: answered with fault 272, the result does not fit: {err}")
                continue
            except PlcStateError as err:
                report(f"job {job}: not answered: {err}")
                continue
            report(f"answered job {job}: pallet {detection.pallet_id} {detection.verdict.value}")
        link.progress()
        stop.wait(TICK_S)
    return answered
