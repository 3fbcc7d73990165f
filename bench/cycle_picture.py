"""What the cycle picture costs, beside the detection it shows (same scenes, same run).

For each resolution: the detection's time (the baseline), then the page
(``/cycles/last``, image inline) and the PNG (``/cycles/last.png``) of the
same cycle, min of ``--runs`` each, and their sizes. The health server renders
on request, in its own thread, and keeps the last two renderings, so this is
the cost of the first look at a cycle, not a cost of the cycle.

    python bench/cycle_picture.py [--runs 5]
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from datetime import UTC, datetime
from typing import Any

from edge.detection import detect
from edge.health.picture import LastCycle, cycle_page, cycle_png, reason_lines
from edge.sim.scenarios import BENCH_SEED_BASE, SceneSpec, build

RESOLUTIONS = ("64x50", "200x200", "352x264")


def best_ms(fn: Callable[[], Any], runs: int) -> tuple[float, Any]:
    best, out = float("inf"), None
    for _ in range(runs):
        t = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t)
    return best * 1000.0, out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=5, help="timings per figure (min is shown)")
    args = parser.parse_args()
    print("| resolution | scene | detection ms | page ms | page KiB | png ms | png KiB |")
    print("|---|---|---:|---:|---:|---:|---:|")
    for k, res in enumerate(RESOLUTIONS):
        seed = BENCH_SEED_BASE + k
        scene = build(SceneSpec(scenario="missing", resolution=res), seed)
        det_ms, det = best_ms(lambda s=scene: detect(s.frame, s.model), args.runs)
        cycle = LastCycle(
            1,
            datetime.now(UTC),
            det.pallet_id,
            det.verdict.value,
            101,
            reason_lines(det),
            scene.frame,
            scene.model,
            det,
        )
        page_ms, page = best_ms(lambda c=cycle: cycle_page(c), args.runs)
        png_ms, png = best_ms(lambda c=cycle: cycle_png(c), args.runs)
        print(
            f"| {res} | missing, seed {seed}, {det.verdict.value} | {det_ms:.1f} | {page_ms:.1f} "
            f"| {len(page.encode()) / 1024:.0f} | {png_ms:.1f} | {len(png) / 1024:.0f} |"
        )


if __name__ == "__main__":
    main()
