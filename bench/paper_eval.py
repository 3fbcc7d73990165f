"""The paper's evaluation (section 4) repeated on simulated scenes.

Three parts, each printed as a table:

- accuracy (Fig. 14): one parcel of the top layer of a 1-, 2- or 3-layer
  load shifted by 5/10/15 cm in x or y or turned by 5/15/30°, with pallet
  placement offsets; errors of that parcel against the simulator's truth;
- verdicts: clean loads of several kinds and faulty ones (missing parcel,
  extra parcel on top, foreign object on the load or on an empty deck area,
  missing top layer) as a confusion table — a false OK is the worst outcome;
- runtime (Fig. 17): detection time by layers × parcels per layer and by
  resolution.

The paper's own figures are printed beside ours. Seeds start at
``BENCH_SEED_BASE`` (100000), which tests and tuning never use.

    python bench/paper_eval.py                 # everything, 30 runs per cell
    python bench/paper_eval.py --method edge   # the same for the sub-pixel pipeline
    python bench/paper_eval.py --runs 5 --part accuracy
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from edge.detection import DetectionParams, detect
from edge.result import Detection
from edge.sim.scenarios import BENCH_SEED_BASE, SceneSpec, SimulatedScene, build

PAPER = {
    "xy": "10-15 mm mean",
    "rotation": "mostly < 4°; 5° mostly missed; 15°, 30° always",
    "z": "< 10 mm",
    "runtime": "400 ms mean, < 1100 ms worst (Q6700 3 GHz)",
}


@dataclass
class Case:
    label: str
    spec: SceneSpec
    seeds: range


def yaw_error(a: float, b: float) -> float:
    """Smallest angle between two rectangle orientations (mod 180°)."""
    return abs((a - b + 90.0) % 180.0 - 90.0)


def parcel_errors(
    scene: SimulatedScene, result: Detection, ids: Iterable[str]
) -> list[tuple[float, float, float]]:
    """(xy, yaw, z) errors of the given parcels where both truth and detection have them."""
    out = []
    for pid in ids:
        truth = scene.truth.parcels[pid]
        found = result.parcel(pid)
        if truth.get("present") and found.present and found.visible:
            out.append(
                (
                    float(np.hypot(found.x_mm - truth["x_mm"], found.y_mm - truth["y_mm"])),
                    yaw_error(found.yaw_deg, truth["yaw_deg"]),
                    float(found.z_mm - truth["z_mm"]),
                )
            )
    return out


def p95(values: list[float]) -> float:
    return float(np.percentile(values, 95)) if values else float("nan")


def run_cases(cases: list[Case], detector: Callable[[SimulatedScene], Detection]):  # type: ignore[no-untyped-def]
    for case in cases:
        for seed in case.seeds:
            scene = build(case.spec, seed)
            yield case, scene, detector(scene)


def accuracy_perturbations() -> list[tuple[str, dict[str, Any]]]:
    """Fig. 14's displacements of one top-layer parcel: (label, SceneSpec fields)."""
    perturbations: list[tuple[str, dict[str, Any]]] = []
    for d in (50, 100, 150):
        perturbations.append(
            (f"shift x {d // 10} cm", {"scenario": "shift", "shift_axis": "x", "shift_mm": d})
        )
    for d in (50, 100, 150):
        perturbations.append(
            (f"shift y {d // 10} cm", {"scenario": "shift", "shift_axis": "y", "shift_mm": d})
        )
    for a in (5, 15, 30):
        perturbations.append((f"rotate {a}°", {"scenario": "rotate", "rotate_deg": a}))
    return perturbations


def accuracy_spec(layers: int, kw: dict[str, Any]) -> SceneSpec:
    """The scene of one accuracy cell: an interlocked load of rows, one parcel displaced."""
    return SceneSpec(layers=layers, pattern="rows", interlocked=True, **kw)


def accuracy(runs: int, detector: Callable[[SimulatedScene], Detection], seed0: int) -> None:
    print("\n## Accuracy (Fig. 14): the displaced parcel of the top layer")
    print(f"paper: xy {PAPER['xy']}, rotations {PAPER['rotation']}, z {PAPER['z']}\n")
    perturbations = accuracy_perturbations()
    print(
        "| layers | displacement | runs | found | OK | xy mean | xy p95 | yaw mean | yaw p95 | "
        "yaw ≤ 2° | yaw ≤ 5° | z mean | z max |"
    )
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    totals: dict[str, list[float]] = {"xy": [], "yaw5": [], "big": []}
    k = 0
    for layers in (1, 2, 3):
        for label, kw in perturbations:
            spec = accuracy_spec(layers, kw)
            seeds = range(seed0 + k * runs, seed0 + (k + 1) * runs)
            k += 1
            errs, ok, found = [], 0, 0
            for _, scene, result in run_cases([Case(label, spec, seeds)], detector):
                e = parcel_errors(scene, result, [scene.truth.target])
                ok += result.ok
                if e:
                    found += 1
                    errs.extend(e)
            xy = [e[0] for e in errs]
            yaw = [e[1] for e in errs]
            z = [abs(e[2]) for e in errs]
            within = sum(1 for v in yaw if v <= 2.0) / runs
            within5 = sum(1 for v in yaw if v <= 5.0) / runs
            totals["xy"].extend(xy)
            if kw.get("rotate_deg") == 5:
                totals["yaw5"].append(within)
            elif "rotate_deg" in kw:
                totals["big"].append(within5)
            print(
                f"| {layers} | {label} | {runs} | {found}/{runs} | {ok}/{runs} | "
                f"{np.mean(xy):.1f} | {p95(xy):.1f} | {np.mean(yaw):.2f} | {p95(yaw):.2f} | "
                f"{within:.0%} | {within5:.0%} | {np.mean(z):.1f} | "
                f"{max(z, default=float('nan')):.1f} |"
            )
            sys.stdout.flush()
    print(
        f"\nall displaced parcels: xy mean {np.mean(totals['xy']):.1f} mm, "
        f"p95 {p95(totals['xy']):.1f} mm; 5° rotations found within 2°: "
        f"{np.mean(totals['yaw5']):.0%}; 15° and 30° rotations found within 5°: "
        f"{np.mean(totals['big']):.0%}"
    )


def verdict_cases() -> list[tuple[str, str, SceneSpec]]:
    clean = SceneSpec(scenario="clean")
    return [
        ("OK", "clean, 3 layers of 8", clean),
        ("OK", "clean, interlocked", replace(clean, pattern="rows", interlocked=True)),
        ("OK", "clean, 4 brown layers", replace(clean, layers=4, pattern="brown")),
        ("OK", "clean, mixed sizes", replace(clean, pattern="mixed", layers=2)),
        ("OK", "clean, camera tilted 3°", replace(clean, tilt_deg=3.0)),
        ("OK", "clean, heavy tape", replace(clean, tape="heavy")),
        ("OK", "clean, 1 layer", replace(clean, layers=1)),
        ("OK", "partly emptied top layer", replace(clean, scenario="partial", picked=3)),
        ("NOK", "missing parcel", replace(clean, scenario="missing")),
        ("NOK", "extra parcel on top", replace(clean, scenario="extra")),
        ("NOK", "foreign object on the load", replace(clean, scenario="foreign_load")),
        ("NOK", "foreign object on empty deck", replace(clean, scenario="foreign_deck", layers=1)),
        ("NOK", "missing top layer", replace(clean, scenario="missing_layer")),
    ]


def verdicts(runs: int, detector: Callable[[SimulatedScene], Detection], seed0: int) -> None:
    print("\n## Verdicts: what the robot is told")
    print("a false OK (a NOK load reported OK) is the worst outcome there is\n")
    print("| scene | expected | runs | OK | NOK | wrong | reasons seen |")
    print("|---|---|---:|---:|---:|---:|---|")
    confusion = {("OK", "OK"): 0, ("OK", "NOK"): 0, ("NOK", "OK"): 0, ("NOK", "NOK"): 0}
    for k, (expected, label, spec) in enumerate(verdict_cases()):
        seeds = range(seed0 + k * runs, seed0 + (k + 1) * runs)
        counts = {"OK": 0, "NOK": 0}
        reasons: dict[str, int] = {}
        for _, _, result in run_cases([Case(label, spec, seeds)], detector):
            counts[result.verdict.value] += 1
            confusion[(expected, result.verdict.value)] += 1
            for code in {r.code.value for r in result.reasons}:
                reasons[code] = reasons.get(code, 0) + 1
        wrong = counts["NOK"] if expected == "OK" else counts["OK"]
        seen = ", ".join(f"{c} {n}" for c, n in sorted(reasons.items(), key=lambda x: -x[1]))
        ok, nok = counts["OK"], counts["NOK"]
        print(f"| {label} | {expected} | {runs} | {ok} | {nok} | {wrong} | {seen} |")
        sys.stdout.flush()
    ok_total = confusion[("OK", "OK")] + confusion[("OK", "NOK")]
    nok_total = confusion[("NOK", "OK")] + confusion[("NOK", "NOK")]
    print("\n| truth \\ verdict | OK | NOK |\n|---|---:|---:|")
    print(
        f"| OK load | {confusion[('OK', 'OK')]} | {confusion[('OK', 'NOK')]} (false NOK "
        f"{confusion[('OK', 'NOK')] / ok_total:.1%}) |"
    )
    print(f"| NOK load | {confusion[('NOK', 'OK')]} (false OK) | {confusion[('NOK', 'NOK')]} |")
    print(
        f"\nfalse OK: {confusion[('NOK', 'OK')]} of {nok_total}; "
        f"false NOK: {confusion[('OK', 'NOK')]} of {ok_total}"
    )


def runtime(runs: int, detector: Callable[[SimulatedScene], Detection], seed0: int) -> None:
    print("\n## Runtime (Fig. 17): detection only, frame in memory to result")
    print(f"paper: {PAPER['runtime']}; here: one core of this machine\n")
    print("| resolution | layers | parcels in top layer | runs | median ms | max ms |")
    print("|---|---:|---:|---:|---:|---:|")
    k = 0
    for layers in (1, 2, 3, 4):
        for top in (2, 4, 6, 8):
            spec = SceneSpec(scenario="partial", layers=layers, picked=8 - top)
            times = _times(spec, range(seed0 + k * runs, seed0 + (k + 1) * runs), detector)
            k += 1
            print(
                f"| 64x50 | {layers} | {top} | {runs} | {statistics.median(times):.1f} | "
                f"{max(times):.1f} |"
            )
            sys.stdout.flush()
    for res in ("64x50", "200x200", "352x264"):
        spec = SceneSpec(scenario="clean", resolution=res)
        n = max(3, runs // 3) if res != "64x50" else runs
        times = _times(spec, range(seed0 + k * runs, seed0 + k * runs + n), detector)
        k += 1
        print(f"| {res} | 3 | 8 | {n} | {statistics.median(times):.1f} | {max(times):.1f} |")
        sys.stdout.flush()


def _times(
    spec: SceneSpec, seeds: range, detector: Callable[[SimulatedScene], Detection]
) -> list[float]:
    times = []
    for seed in seeds:
        scene = build(spec, seed)
        detector(scene)  # warm caches for this scene's shapes
        result = detector(scene)
        times.append(result.timing_ms["total"])
    return times


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--runs", type=int, default=30, help="runs per table cell (paper: 30)")
    ap.add_argument("--part", choices=["accuracy", "verdicts", "runtime", "all"], default="all")
    ap.add_argument("--seed-base", type=int, default=BENCH_SEED_BASE)
    ap.add_argument(
        "--method",
        choices=["edge", "paper"],
        default="paper",
        help="paper: the literal paper pipeline (default); edge: the sub-pixel one",
    )
    args = ap.parse_args(argv)
    params = replace(DetectionParams(), method=args.method)

    def detector(scene: SimulatedScene) -> Detection:
        return detect(scene.frame, scene.model, params)

    started = time.perf_counter()
    print(
        f"# edge paper evaluation: method {args.method}, {args.runs} runs per cell, "
        f"seeds from {args.seed_base}"
    )
    if args.part in ("accuracy", "all"):
        accuracy(args.runs, detector, args.seed_base)
    if args.part in ("verdicts", "all"):
        verdicts(args.runs, detector, args.seed_base + 10_000)
    if args.part in ("runtime", "all"):
        runtime(args.runs, detector, args.seed_base + 20_000)
    print(f"\n(benchmark took {time.perf_counter() - started:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
