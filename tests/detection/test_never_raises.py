"""Any valid frame with any valid model gives a result: random loads and degenerate cases.

Both pipelines see 1000 loads from the generator (a third of them faulty,
every fault kind in turn) from the tests' own seed range, and a set of
degenerate cases. Each must give a well-formed result: one entry per parcel,
a verdict with reasons exactly when NOK, and JSON without NaN or infinity
(the result goes to the PLC and the journal as it is).
"""

from __future__ import annotations

import json
import multiprocessing
import os
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace

import numpy as np
import pytest

from edge.detection import DEFAULT_PARAMS, detect
from edge.detection.subpixel import kernel
from edge.frame import Frame, make_frame
from edge.model import PalletModel, Parcel
from edge.result import Detection, ReasonCode, Verdict
from edge.sim.loads import FAULTS, draw

PROPERTY_SEEDS = range(20_000, 21_000)  # not tuning (< 1000), not bench (>= 100000)
# Two footprint samples per pixel side: pixels still mix at edges, and rendering is cheap.
PROPERTY_SUB = 2
METHODS = ("edge", "paper")


def check(result: Detection, model: PalletModel) -> None:
    """A result an integrator can rely on, whatever the verdict."""
    assert [p.id for p in result.parcels] == list(model.ids)
    assert result.verdict in (Verdict.OK, Verdict.NOK)
    assert (result.verdict is Verdict.NOK) == bool(result.reasons)
    json.dumps(result.to_dict(), allow_nan=False)


def run_all(frame: Frame, model: PalletModel) -> dict[str, Detection]:
    return {m: detect(frame, model, replace(DEFAULT_PARAMS, method=m)) for m in METHODS}


def failures_among(seeds: range) -> list[str]:
    """Every seed's load through both pipelines; what went wrong, one line each."""
    failures = []
    for seed in seeds:
        fault = FAULTS[(seed // 3) % len(FAULTS)] if seed % 3 == 0 else None
        scene = draw(seed, fault, sub=PROPERTY_SUB)
        for method in METHODS:
            try:
                result = detect(scene.frame, scene.model, replace(DEFAULT_PARAMS, method=method))
                check(result, scene.model)
            except Exception as err:  # noqa: BLE001 - every failure is collected and shown
                failures.append(f"seed {seed} ({fault or 'clean'}), {method}: {err!r}")
    return failures


def test_a_thousand_random_loads_give_a_result_in_both_pipelines() -> None:
    # The edge pipeline as the appliance runs it: compiled (loaded before the workers fork;
    # test_kernel.py holds the numpy path to it).
    assert kernel.load(), kernel.unavailable()
    # The suite runs one test at a time: this one, the longest, uses every core.
    workers = max(1, min(4, os.cpu_count() or 1))
    step = len(PROPERTY_SEEDS) // workers + 1
    chunks = [PROPERTY_SEEDS[i : i + step] for i in range(0, len(PROPERTY_SEEDS), step)]
    with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("fork")) as pool:
        failures = [line for part in pool.map(failures_among, chunks) for line in part]
    assert sum(len(c) for c in chunks) == 1000
    assert not failures, "\n".join(failures[:20])


@pytest.fixture(scope="module")
def base() -> tuple[Frame, PalletModel]:
    scene = draw(20_000 + 1)
    return scene.frame, scene.model


def test_an_empty_model(base) -> None:  # type: ignore[no-untyped-def]
    frame, model = base
    empty = PalletModel(model.pallet_id, ())
    for result in run_all(frame, empty).values():
        check(result, empty)
        assert result.verdict is Verdict.NOK  # a loaded pallet, a model without parcels
        assert ReasonCode.UNEXPECTED_OBJECT in {r.code for r in result.reasons}


def test_a_one_parcel_model(base) -> None:  # type: ignore[no-untyped-def]
    frame, model = base
    one = PalletModel(model.pallet_id, model.parcels[:1])
    for result in run_all(frame, one).values():
        check(result, one)


def test_a_model_much_larger_than_the_scene(base) -> None:  # type: ignore[no-untyped-def]
    frame, model = base
    big = PalletModel(
        model.pallet_id,
        tuple(
            Parcel(
                f"B{k}",
                (500.0, 400.0, 400.0),
                (250.0 + 500 * (k % 3), 200.0),
                0.0,
                400.0 * (k // 3),
            )
            for k in range(12)
        ),
    )
    for result in run_all(frame, big).values():
        check(result, big)
        assert result.verdict is Verdict.NOK


@pytest.mark.parametrize("fill", [-1.0, -2.0])
def test_an_all_invalid_frame(base, fill: float) -> None:  # type: ignore[no-untyped-def]
    frame, model = base
    z = np.full(frame.shape, fill, dtype=np.float32)
    bad = make_frame(np.zeros_like(z), np.zeros_like(z), z)
    for result in run_all(bad, model).values():
        check(result, model)
        assert [r.code for r in result.reasons] == [ReasonCode.BAD_FRAME]


def test_a_frame_of_one_flat_plane_and_a_tiny_frame(base) -> None:  # type: ignore[no-untyped-def]
    frame, model = base
    flat = make_frame(frame.x, frame.y, np.where(frame.z > 0, 3.0, frame.z).astype(np.float32))
    rows = np.linspace(-0.5, 0.5, 4, dtype=np.float32)
    x, y = np.meshgrid(rows, rows)
    tiny = make_frame(x, y, np.full((4, 4), 3.0, dtype=np.float32))
    for f in (flat, tiny):
        for result in run_all(f, model).values():
            check(result, model)
            assert result.verdict is Verdict.NOK


def test_a_model_beside_the_view(base) -> None:  # type: ignore[no-untyped-def]
    frame, model = base
    away = PalletModel(
        model.pallet_id,
        tuple(
            replace(p, center_mm=(p.center_mm[0] + 150.0, p.center_mm[1] - 180.0))
            for p in model.parcels
        ),
    )
    far = replace(DEFAULT_PARAMS.placement, center_mm=(3000.0, -2500.0))
    for method in METHODS:
        params = replace(DEFAULT_PARAMS, method=method, placement=far)
        check(detect(frame, away, params), away)
