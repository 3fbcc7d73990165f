"""Cycles the journal tests record: real simulated scenes and their real detections."""

from __future__ import annotations

import functools
from datetime import UTC, datetime, timedelta

from edge.detection import detect
from edge.errors import FaultCode
from edge.frame import Frame
from edge.journal import CycleRecord
from edge.model import PalletModel
from edge.plc.codes import fault_code, reason_code
from edge.result import Detection
from edge.sim.scenarios import SceneSpec, build

START = datetime(2026, 12, 12, 8, 0, 0, 123456, tzinfo=UTC)


@functools.lru_cache(maxsize=8)
def detected(scenario: str, seed: int) -> tuple[Frame, PalletModel, Detection]:
    """A simulated scene and what detection made of it (cached: ~0.3 s each)."""
    scene = build(SceneSpec(scenario=scenario), seed)
    return scene.frame, scene.model, detect(scene.frame, scene.model)


def cycle(kind: str = "NOK", k: int = 0, *, frame: bool = True) -> CycleRecord:
    """Cycle ``k`` of a kind: OK (clean load), NOK (missing parcel), FAULT (a lost PLC
    after the detection) or FAULT_EARLY (no tag read: no model, no frame)."""
    started = START + timedelta(seconds=20 * k)
    if kind == "FAULT_EARLY":
        return CycleRecord(
            started_utc=started,
            pallet_id=None,
            job_id=k % 65535 + 1,
            trigger="plc",
            verdict="FAULT",
            code=fault_code(FaultCode.RFID_NO_TAG),
            fault=FaultCode.RFID_NO_TAG.value,
            message="no RFID tag was read; check the reader's antenna and the pallet's tag",
            timings_ms={"rfid": 2000.0 + k, "total": 2001.5 + k},
            settings_version="cell.yaml@3f2a",
        )
    scenario = "clean" if kind == "OK" else "missing"
    the_frame, model, detection = detected(scenario, 11 if kind == "OK" else 12)
    fault = FaultCode.PLC_LOST if kind == "FAULT" else None
    if kind == "OK":
        code = 1
    elif fault is not None:
        code = fault_code(fault)
    else:
        code = reason_code(detection.reasons[0].code)
    return CycleRecord(
        started_utc=started,
        pallet_id=model.pallet_id,
        job_id=k % 65535 + 1,
        trigger="rfid" if k % 2 else "plc",
        verdict=kind,  # type: ignore[arg-type]
        code=code,
        reasons=detection.reasons,
        fault=fault.value if fault else None,
        message="the PLC link was lost; check the cable" if fault else "",
        detection=detection,
        timings_ms={"rfid": 12.5, "acquire": 110.25, "detect": 61.0 + k, "total": 190.0 + k},
        settings_version="cell.yaml@3f2a",
        frame=the_frame if frame else None,
        model=model,
        model_version=7 + k,
    )
