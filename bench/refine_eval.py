"""Accuracy, verdicts and speed of the sub-pixel pipeline (``detection.method: edge``).

The development bench of issue 3 (the side-by-side comparison with the
paper's pipeline is ``bench/compare.py``). Errors are defined as in
``bench/paper_eval.py`` (imported from there), so figures compare:

- displaced parcels: one top-layer parcel of a 1-, 2- or 3-layer interlocked
  load shifted by 5/10/15 cm or turned by 5/15/30° (the paper's Fig. 14);
- all visible parcels of clean loads (3° tilt, heavy tape, interlocked, four
  brown layers, ...), also at 352×264;
- verdicts: the paper_eval scenes, false OK and false NOK;
- time per frame (frame in memory → Detection): wall clock and process CPU,
  at 64×50, 200×200 and 352×264.

Seeds start at ``BENCH_SEED_BASE`` (100000), which tests and tuning never use.

    python bench/refine_eval.py                  # 20 runs per cell
    python bench/refine_eval.py --runs 5 --part accuracy
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from dataclasses import replace
from typing import Any

import numpy as np
from paper_eval import p95, parcel_errors, verdict_cases  # the same error definitions

from edge.detection import DetectionParams, detect
from edge.sim.scenarios import BENCH_SEED_BASE, SceneSpec, build

TARGETS = {
    "xy_mean": 4.0,
    "xy_p95": 10.0,
    "yaw_mean": 0.8,
    "turn5_within2": 0.95,
    "z_max": 10.0,
    "false_nok": 0.01,
    "median_ms": 5.0,
    "worst_ms": 20.0,
    "hires_ratio": 25.0,
    "hires_xy_mean": 3.0,
}


def _verdict(ok: bool) -> str:
    return "met" if ok else "NOT met"


def accuracy(runs: int, seed0: int, params: DetectionParams) -> dict[str, Any]:
    print("\n## Displaced parcels (paper Fig. 14): the perturbed top-layer parcel")
    print("| layers | displacement | runs | found | OK | xy mean | xy p95 | yaw mean | yaw ≤ 2° |")
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|")
    cases: list[tuple[str, dict[str, Any]]] = []
    for d in (50, 100, 150):
        for axis in ("x", "y"):
            cases.append(
                (f"shift {axis} {d // 10} cm", dict(scenario="shift", shift_axis=axis, shift_mm=d))
            )
    for a in (5, 15, 30):
        cases.append((f"rotate {a}°", dict(scenario="rotate", rotate_deg=a)))
    xy_all: list[float] = []
    yaw_all: list[float] = []
    z_all: list[float] = []
    turn5: list[bool] = []
    k = 0
    for layers in (1, 2, 3):
        for label, kw in cases:
            spec = SceneSpec(layers=layers, pattern="rows", interlocked=True, **kw)
            errs, ok, found = [], 0, 0
            for seed in range(seed0 + k * runs, seed0 + (k + 1) * runs):
                scene = build(spec, seed)
                result = detect(scene.frame, scene.model, params)
                ok += result.ok
                e = parcel_errors(scene, result, [scene.truth.target])
                found += bool(e)
                errs.extend(e)
                if kw.get("rotate_deg") == 5:
                    turn5.append(bool(e) and e[0][1] <= 2.0)
            k += 1
            xy = [e[0] for e in errs]
            yaw = [e[1] for e in errs]
            xy_all += xy
            yaw_all += yaw
            z_all += [abs(e[2]) for e in errs]
            within = sum(v <= 2.0 for v in yaw) / runs
            print(
                f"| {layers} | {label} | {runs} | {found}/{runs} | {ok}/{runs} | "
                f"{np.mean(xy):.1f} | {p95(xy):.1f} | {np.mean(yaw):.2f} | {within:.0%} |"
            )
            sys.stdout.flush()
    out = {
        "xy_mean": float(np.mean(xy_all)),
        "xy_p95": p95(xy_all),
        "yaw_mean": float(np.mean(yaw_all)),
        "turn5_within2": float(np.mean(turn5)),
        "z_max": float(max(z_all)),
    }
    print(
        f"\ndisplaced parcels: xy mean {out['xy_mean']:.1f} mm, p95 {out['xy_p95']:.1f} mm; "
        f"yaw mean {out['yaw_mean']:.2f}°; 5° turns within 2°: {out['turn5_within2']:.0%}; "
        f"|z| max {out['z_max']:.1f} mm"
    )
    return out


CLEAN = {
    "3 layers of 8": SceneSpec(),
    "interlocked": SceneSpec(pattern="rows", interlocked=True),
    "4 brown layers": SceneSpec(layers=4, pattern="brown"),
    "camera tilted 3°": SceneSpec(tilt_deg=3.0),
    "heavy tape": SceneSpec(tape="heavy"),
    "mixed sizes": SceneSpec(pattern="mixed", layers=2),
    "partly emptied": SceneSpec(scenario="partial", picked=3),
}


def visible_parcels(
    runs: int, seed0: int, params: DetectionParams, resolution: str
) -> dict[str, Any]:
    print(f"\n## Every visible parcel of clean loads, {resolution}")
    print("| load | runs | parcels | xy mean | xy p95 | yaw mean | z mean | z max |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|")
    xy_all: list[float] = []
    yaw_all: list[float] = []
    z_all: list[float] = []
    for k, (label, spec) in enumerate(CLEAN.items()):
        errs = []
        for seed in range(seed0 + k * runs, seed0 + (k + 1) * runs):
            scene = build(replace(spec, resolution=resolution), seed)
            result = detect(scene.frame, scene.model, params)
            errs += parcel_errors(scene, result, [p.id for p in result.parcels if p.visible])
        xy, yaw, z = ([e[i] for e in errs] for i in range(3))
        xy_all += xy
        yaw_all += yaw
        z_all += [abs(v) for v in z]
        print(
            f"| {label} | {runs} | {len(errs)} | {np.mean(xy):.1f} | {p95(xy):.1f} | "
            f"{np.mean(yaw):.2f} | {np.mean(np.abs(z)):.1f} | {np.max(np.abs(z)):.1f} |"
        )
        sys.stdout.flush()
    out = {
        "xy_mean": float(np.mean(xy_all)),
        "xy_p95": p95(xy_all),
        "yaw_mean": float(np.mean(yaw_all)),
        "z_max": float(max(z_all)),
    }
    print(
        f"\nall visible parcels ({resolution}): xy mean {out['xy_mean']:.1f} mm, "
        f"p95 {out['xy_p95']:.1f} mm; yaw mean {out['yaw_mean']:.2f}°; "
        f"|z| max {out['z_max']:.1f} mm"
    )
    return out


def verdicts(runs: int, seed0: int, params: DetectionParams) -> dict[str, Any]:
    print("\n## Verdicts (the scenes of paper_eval)")
    print("| scene | expected | runs | OK | NOK | wrong | reasons seen |")
    print("|---|---|---:|---:|---:|---:|---|")
    false_ok = false_nok = n_ok = n_nok = 0
    for k, (expected, label, spec) in enumerate(verdict_cases()):
        counts = {"OK": 0, "NOK": 0}
        reasons: dict[str, int] = {}
        for seed in range(seed0 + k * runs, seed0 + (k + 1) * runs):
            scene = build(spec, seed)
            result = detect(scene.frame, scene.model, params)
            counts[result.verdict.value] += 1
            for code in {r.code.value for r in result.reasons}:
                reasons[code] = reasons.get(code, 0) + 1
        wrong = counts["NOK"] if expected == "OK" else counts["OK"]
        if expected == "OK":
            false_nok += wrong
            n_ok += runs
        else:
            false_ok += wrong
            n_nok += runs
        seen = ", ".join(f"{c} {n}" for c, n in sorted(reasons.items(), key=lambda x: -x[1]))
        ok, nok = counts["OK"], counts["NOK"]
        print(f"| {label} | {expected} | {runs} | {ok} | {nok} | {wrong} | {seen} |")
        sys.stdout.flush()
    print(f"\nfalse OK: {false_ok} of {n_nok}; false NOK: {false_nok} of {n_ok}")
    return {"false_ok": false_ok, "false_nok": false_nok / max(n_ok, 1)}


def timing(runs: int, seed0: int, params: DetectionParams) -> dict[str, Any]:
    print("\n## Time per frame (frame in memory → Detection)")
    print("wall: perf_counter (as timing_ms.total); cpu: process_time of this process\n")
    print("| resolution | scenes | median wall ms | max wall ms | median cpu ms | max cpu ms |")
    print("|---|---:|---:|---:|---:|---:|")
    out: dict[str, Any] = {}
    for res, n in (("64x50", runs), ("200x200", max(3, runs // 4)), ("352x264", max(3, runs // 4))):
        wall, cpu = [], []
        kinds = list(CLEAN.values())
        for i, seed in enumerate(range(seed0, seed0 + n)):
            scene = build(replace(kinds[i % len(kinds)], resolution=res), seed)
            detect(scene.frame, scene.model, params)  # warm caches for these shapes
            for _ in range(3):
                c0, w0 = time.process_time(), time.perf_counter()
                detect(scene.frame, scene.model, params)
                cpu.append((time.process_time() - c0) * 1000)
                wall.append((time.perf_counter() - w0) * 1000)
        out[res] = (statistics.median(wall), max(wall), statistics.median(cpu), max(cpu))
        print(
            f"| {res} | {n} | {out[res][0]:.1f} | {out[res][1]:.1f} | {out[res][2]:.1f} | "
            f"{out[res][3]:.1f} |"
        )
        sys.stdout.flush()
    ratio = out["352x264"][0] / out["64x50"][0]
    cpu_ratio = out["352x264"][2] / out["64x50"][2]
    # At high resolution numpy's BLAS runs on both cores: CPU time exceeds the wall clock.
    print(f"\n352x264 / 64x50: {ratio:.1f}x (median wall), {cpu_ratio:.1f}x (median cpu)")
    return {
        "median_ms": out["64x50"][0],
        "worst_ms": out["64x50"][1],
        "hires_ratio": ratio,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--runs", type=int, default=20, help="runs per table cell")
    ap.add_argument(
        "--part", choices=["accuracy", "visible", "verdicts", "timing", "all"], default="all"
    )
    ap.add_argument("--seed-base", type=int, default=BENCH_SEED_BASE)
    args = ap.parse_args(argv)
    params = DetectionParams()  # method: edge
    started = time.perf_counter()
    print(f"# sub-pixel pipeline: {args.runs} runs per cell, seeds from {args.seed_base}")
    got: dict[str, Any] = {}
    if args.part in ("accuracy", "all"):
        acc = accuracy(args.runs, args.seed_base, params)
        got.update(acc)
    if args.part in ("visible", "all"):
        low = visible_parcels(args.runs, args.seed_base + 30_000, params, "64x50")
        high = visible_parcels(max(2, args.runs // 5), args.seed_base + 40_000, params, "352x264")
        got["visible_xy_mean"] = low["xy_mean"]
        got["z_max"] = max(got.get("z_max", 0.0), low["z_max"])
        got["hires_xy_mean"] = high["xy_mean"]
    if args.part in ("verdicts", "all"):
        got.update(verdicts(args.runs, args.seed_base + 10_000, params))
    if args.part in ("timing", "all"):
        got.update(timing(args.runs, args.seed_base + 20_000, params))
    print("\n## Targets of issue 3")
    print("| target | bar | measured | |\n|---|---:|---:|---|")
    for key, bar in TARGETS.items():
        if key not in got:
            continue
        value = got[key]
        higher_is_better = key == "turn5_within2"
        met = value >= bar if higher_is_better else value <= bar
        print(f"| {key} | {bar:g} | {value:.3g} | {_verdict(met)} |")
    if "false_ok" in got:
        print(f"| false OK | 0 | {got['false_ok']} | {_verdict(got['false_ok'] == 0)} |")
    print(f"\n(benchmark took {time.perf_counter() - started:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
