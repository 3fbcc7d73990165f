"""Cycles of simulated scenes for the health tests (seeds below 1000)."""

from __future__ import annotations

import functools
from datetime import UTC, datetime

from edge.detection import DetectionParams, detect
from edge.health.picture import LastCycle, reason_lines
from edge.result import Detection
from edge.sim.scenarios import SceneSpec, SimulatedScene, build

STARTED = datetime(2026, 12, 12, 16, 0, 0, tzinfo=UTC)


@functools.lru_cache(maxsize=16)
def detected(
    spec: SceneSpec, seed: int, params: DetectionParams | None = None
) -> tuple[SimulatedScene, Detection]:
    scene = build(spec, seed)
    return scene, detect(scene.frame, scene.model, params or DetectionParams())


def cycle_of(scene: SimulatedScene, detection: Detection, number: int = 1) -> LastCycle:
    verdict = detection.verdict.value
    return LastCycle(
        number=number,
        started_utc=STARTED,
        pallet_id=detection.pallet_id,
        verdict=verdict,
        code=1 if verdict == "OK" else 101,
        reasons=reason_lines(detection),
        frame=scene.frame,
        model=scene.model,
        detection=detection,
        cycle_s=0.5,
    )


def missing_cycle(number: int = 1) -> tuple[SimulatedScene, Detection, LastCycle]:
    """The NOK cycle of the README's demo: seed 7's top layer lacks a parcel."""
    scene, det = detected(SceneSpec(scenario="missing"), 7)
    return scene, det, cycle_of(scene, det, number)
