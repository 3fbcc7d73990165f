"""Soak: the demo cell for a bounded time; is memory, cycle time and resource use stable?

Runs ``edge run`` on ``configs/demo.yaml`` (emulated camera, reader and
robot in the service's process) in a fresh state folder, and samples the
process every 2 s: resident memory, threads, open file descriptors. Cycle
times come from the cycle lines the demo prints. The first third of the run
is the baseline the last third is compared with.

    python bench/soak.py                 # 120 s
    python bench/soak.py --seconds 600
"""

from __future__ import annotations

import argparse
import os
import re
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
CYCLE_LINE = re.compile(r"^#\S+ \S+ job (\d+) pallet (\S+) (OK|NOK|FAULT).* (\d+) ms$")


def proc_status(pid: int) -> dict[str, int]:
    fields = {}
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        key, _, value = line.partition(":")
        if key in ("VmRSS", "Threads"):
            fields[key] = int(value.split()[0])
    fields["fds"] = len(os.listdir(f"/proc/{pid}/fd"))
    return fields


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=120.0)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="edge-soak-") as tmp:
        config = yaml.safe_load((ROOT / "configs" / "demo.yaml").read_text())
        config["state_dir"] = tmp
        config["demo"]["pallets"] = ["clean", "clean", "missing", "partial"]
        path = Path(tmp) / "soak.yaml"
        path.write_text(yaml.safe_dump(config))
        print(f"command: python bench/soak.py --seconds {args.seconds:g}")
        print(f"config: configs/demo.yaml (state in a temporary folder), {os.cpu_count()} cores")
        proc = subprocess.Popen(
            [sys.executable, "-m", "edge", "run", "--config", str(path)],
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
            text=True,
        )
        cycles: list[tuple[float, str, int]] = []  # (time, verdict, ms)
        pallets: list[str] = []  # in order of arrival
        nok_pallets: set[str] = set()

        def read() -> None:
            assert proc.stdout is not None
            for line in proc.stdout:
                m = CYCLE_LINE.match(line.strip())
                if m:
                    cycles.append((time.monotonic(), m.group(3), int(m.group(4))))
                    if m.group(2) not in pallets:
                        pallets.append(m.group(2))
                    if m.group(3) == "NOK":
                        nok_pallets.add(m.group(2))

        reader = threading.Thread(target=read, daemon=True)
        reader.start()
        start = time.monotonic()
        samples: list[tuple[float, dict[str, int]]] = []
        while time.monotonic() - start < args.seconds and proc.poll() is None:
            time.sleep(2.0)
            samples.append((time.monotonic() - start, proc_status(proc.pid)))
        proc.send_signal(signal.SIGTERM)
        t0 = time.monotonic()
        code = proc.wait(30)
        stop_s = time.monotonic() - t0
        reader.join(5)

    if len(samples) < 6 or len(cycles) < 6:
        print(f"too short: {len(samples)} samples, {len(cycles)} cycles (exit {code})")
        return 1
    third = args.seconds / 3
    first = [s for t, s in samples if t <= third]
    last = [s for t, s in samples if t >= 2 * third]
    c_first = [ms for t, _, ms in cycles if t - start <= third]
    c_last = [ms for t, _, ms in cycles if t - start >= 2 * third]
    verdicts = {v: sum(1 for _, w, _ in cycles if w == v) for v in ("OK", "NOK", "FAULT")}

    def row(name: str, a: float, b: float, unit: str) -> str:
        change = f"{100 * (b - a) / a:+.1f} %" if a else "n/a"
        return f"| {name} | {a:.1f} {unit} | {b:.1f} {unit} | {change} |"

    plan = config["demo"]["pallets"]
    faulty = {p for i, p in enumerate(pallets) if plan[i % len(plan)] == "missing"}
    print(
        f"\n{len(pallets)} pallets; NOK on the {len(faulty)} with a missing parcel: "
        f"{len(nok_pallets & faulty)}; NOK on the others: {len(nok_pallets - faulty)}"
    )
    print(
        f"{len(cycles)} cycles in {args.seconds:g} s: {verdicts}; SIGTERM exit {code} "
        f"after {stop_s:.1f} s\n"
    )
    print("| measure | first third | last third | change |")
    print("|---|---|---|---|")
    print(
        row(
            "resident memory (median)",
            statistics.median(s["VmRSS"] for s in first) / 1024,
            statistics.median(s["VmRSS"] for s in last) / 1024,
            "MiB",
        )
    )
    print(
        row("threads (max)", max(s["Threads"] for s in first), max(s["Threads"] for s in last), "")
    )
    print(row("open fds (max)", max(s["fds"] for s in first), max(s["fds"] for s in last), ""))
    print(row("cycle time median", statistics.median(c_first), statistics.median(c_last), "ms"))
    print(
        row(
            "cycle time p95",
            sorted(c_first)[int(0.95 * (len(c_first) - 1))],
            sorted(c_last)[int(0.95 * (len(c_last) - 1))],
            "ms",
        )
    )
    return 0 if code == 0 else 1


if __name__ == "__main__":
    raise SystemExit(main())
