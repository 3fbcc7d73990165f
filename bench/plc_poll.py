"""What one PLC poll costs the appliance: the Modbus server's CPU per answered request.

A PLC polls ``result_job_id`` every few milliseconds while it waits for a
result; each poll is served on the appliance's Modbus thread, which then holds
the GIL the detection needs. Here a pymodbus client in another process polls
one register over loopback every ``--poll-ms`` for ``--seconds``, against:

- **edge**: :class:`~edge.plc.modbus.ModbusServerLink` on ``plc_maps/modbus.yaml``,
  started and ready, as the appliance runs it;
- **pymodbus**: a bare ``ModbusTcpServer`` with one ``SimDevice`` block of the
  same size (the baseline: what pymodbus itself costs).

Printed per server: the serving thread's CPU time per answered poll
(``time.thread_time`` on that thread; depends on the machine's load, so the
servers alternate, ``--rounds`` times), and from one profiled round (cProfile
on that thread; counts do not depend on the load): Python calls, event-loop
turns and socket calls per poll, and the calls by package.

Then what publishing a result costs the cell's thread (``--jobs``, 0 skips it):
a robot in another process triggers jobs and polls ``result_job_id`` every
``--poll-ms`` over Modbus TCP (:class:`~edge.peers.robot.ModbusRobot`); the
cell's loop answers each with a 12-parcel detection. Printed: the wall and CPU
time of :meth:`~edge.plc.link.RegisterLink.publish` and of each
:meth:`~edge.plc.link.RegisterLink.poll` (the read of the request registers
and the handshake), median and p95, beside the baseline: the same registers
written (and the request registers read) in a bare pymodbus server from a
thread outside its loop the way pymodbus offers, ``server.async_setValues``
through ``run_coroutine_threadsafe``, encoding not included.

    python bench/plc_poll.py
    python bench/plc_poll.py --seconds 10 --rounds 5 --poll-ms 0
    python bench/plc_poll.py --rounds 0 --jobs 500
"""

from __future__ import annotations

import argparse
import asyncio
import cProfile
import os
import pstats
import statistics
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Coroutine
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pymodbus.client import ModbusTcpClient
from pymodbus.server import ModbusTcpServer
from pymodbus.simulator import DataType, SimData, SimDevice

from edge.plc.block import result_block
from edge.plc.codec import bytes_to_registers, encode_values, spans
from edge.plc.config import PlcConfig
from edge.plc.handshake import Handshake, Request, TriggerRequest
from edge.plc.modbus import ModbusServerLink
from edge.plc.regmap import RegisterMap, load_map
from edge.result import Detection, ParcelResult, Verdict

ROOT = Path(__file__).resolve().parents[1]
MODBUS_MAP = ROOT / "plc_maps" / "modbus.yaml"
POLLED = "result_job_id"


@dataclass
class Server:
    """A running server: its loop (in a thread), its port and how to stop it."""

    loop: asyncio.AbstractEventLoop
    port: int
    close: Callable[[], None]
    modbus: ModbusTcpServer | None = None  # the bare pymodbus server

    def run(self, coro: Coroutine[Any, Any, Any]) -> Any:
        return asyncio.run_coroutine_threadsafe(coro, self.loop).result(10)


def edge_server(regmap: RegisterMap) -> Server:
    link = ModbusServerLink(regmap, PlcConfig(bind_host="127.0.0.1", port=0, peer_timeout_s=60))
    link.start()
    link.ready()
    assert link._loop is not None
    return Server(link._loop, link.port, link.close)


def pymodbus_server(regmap: RegisterMap) -> Server:
    loop = asyncio.new_event_loop()
    thread = threading.Thread(target=loop.run_forever, name="bare-pymodbus", daemon=True)
    thread.start()

    async def serve() -> tuple[ModbusTcpServer, int]:
        block = [SimData(0, count=regmap.size // 2, values=0, datatype=DataType.REGISTERS)]
        device = SimDevice(id=regmap.unit_id, simdata=block)
        server = ModbusTcpServer([device], address=("127.0.0.1", 0))
        await server.serve_forever(background=True)
        return server, int(server.transport.sockets[0].getsockname()[1])  # type: ignore[union-attr]

    server, port = asyncio.run_coroutine_threadsafe(serve(), loop).result(10)

    def close() -> None:
        asyncio.run_coroutine_threadsafe(server.shutdown(), loop).result(10)
        loop.call_soon_threadsafe(loop.stop)
        thread.join(10)

    return Server(loop, port, close, server)


SERVERS = {"edge": edge_server, "pymodbus": pymodbus_server}


def poll(port: int, address: int, unit: int, seconds: float, poll_s: float) -> int:
    """The client (run in its own process): read one register until ``seconds`` pass."""
    client = ModbusTcpClient("127.0.0.1", port=port)
    if not client.connect():
        raise SystemExit(f"cannot connect to 127.0.0.1:{port}")
    count, end = 0, time.monotonic() + seconds
    while time.monotonic() < end:
        answer = client.read_holding_registers(address, count=1, device_id=unit)
        if answer.isError():
            raise SystemExit(f"poll {count + 1}: {answer}")
        count += 1
        if poll_s:
            time.sleep(poll_s)
    client.close()
    return count


def polled_by_client(server: Server, regmap: RegisterMap, seconds: float, poll_s: float) -> int:
    field = regmap[POLLED]
    command = [
        sys.executable, __file__, "--client", str(server.port), str(field.address),
        str(regmap.unit_id), str(seconds), str(poll_s),
    ]  # fmt: skip
    out = subprocess.run(command, check=True, capture_output=True, text=True, timeout=seconds + 60)
    return int(out.stdout)


async def thread_cpu() -> float:
    return time.thread_time()


def cpu_per_poll_us(server: Server, regmap: RegisterMap, seconds: float, poll_s: float) -> float:
    before = server.run(thread_cpu())
    polls = polled_by_client(server, regmap, seconds, poll_s)
    return 1e6 * (server.run(thread_cpu()) - before) / polls


@dataclass
class Counts:
    """Per answered poll, from a profiled round."""

    calls: float
    loop_turns: float
    socket_calls: dict[str, float]
    by_package: dict[str, float]


def package(path: str, name: str) -> str:
    if "site-packages/pymodbus" in path:
        return "pymodbus"
    if f"{os.sep}edge{os.sep}" in path:
        return "edge"
    if "asyncio" in path or "selectors" in path or "select.epoll" in name:
        return "asyncio"
    return "other (builtins, stdlib)"


def counts(server: Server, regmap: RegisterMap, seconds: float, poll_s: float) -> Counts:
    profiler = cProfile.Profile()

    async def enable() -> None:
        profiler.enable()

    async def disable() -> None:
        profiler.disable()

    server.run(enable())
    polls = polled_by_client(server, regmap, seconds, poll_s)
    server.run(disable())
    stats = pstats.Stats(profiler).stats  # type: ignore[attr-defined]
    calls, turns, sockets, packages = 0, 0, {}, {}
    for (path, _, name), (_, ncalls, *_) in stats.items():
        calls += ncalls
        if name == "_run_once":
            turns += ncalls
        if name in ("<method 'send' of '_socket.socket' objects>",
                    "<method 'recv' of '_socket.socket' objects>"):  # fmt: skip
            method = name.split("'")[1]
            sockets[method] = sockets.get(method, 0) + ncalls / polls
        where = package(path, name)
        packages[where] = packages.get(where, 0) + ncalls / polls
    return Counts(calls / polls, turns / polls, sockets, packages)


# ----------------------------------------------------------------- publishing a result

PARCELS = 12


def detection(job: int) -> Detection:
    """A 12-parcel OK result in two layers, poses not on any round number."""
    parcels = tuple(
        ParcelResult(
            f"P{i}", True, True, 137.3 * (i % 4) + 0.01 * job, 211.7 * (i // 4) - 3.3,
            900.0 - 180.4 * (i // 8), 7.31 * i - 40.0 + 0.003 * job,
        )
        for i in range(PARCELS)
    )  # fmt: skip
    return Detection(f"EPAL-{job:06d}", Verdict.OK, (), parcels)


def robot(port: int, jobs: int, poll_s: float) -> None:
    """The robot (run in its own process): trigger ``jobs`` jobs, polling for each result."""
    from edge.peers.robot import ModbusRobot

    plc = ModbusRobot(load_map(MODBUS_MAP), "127.0.0.1", port, poll_s=poll_s).connect()
    plc.wait_for(["state"], lambda v: int(v["state"]) == 1, 30.0, "ready")
    for job in range(1, jobs + 1):
        plc.request(job, timeout=10.0)
        time.sleep(0.02)  # the robot picks; the next trigger comes later
    plc.close()


@dataclass
class Timed:
    """Wall and CPU times of one operation, ms."""

    wall: list[float]
    cpu: list[float]

    def add(self, wall_s: float, cpu_s: float) -> None:
        self.wall.append(1e3 * wall_s)
        self.cpu.append(1e3 * cpu_s)


def timed() -> Timed:
    return Timed([], [])


def edge_publish(regmap: RegisterMap, jobs: int, poll_s: float) -> dict[str, Timed]:
    link = ModbusServerLink(regmap, PlcConfig(bind_host="127.0.0.1", port=0, peer_timeout_s=60))
    link.start()
    link.ready()
    out = {"publish": timed(), "poll": timed()}
    command = [sys.executable, __file__, "--robot", str(link.port), str(jobs), str(poll_s)]
    plc = subprocess.Popen(command)
    try:
        while plc.poll() is None:
            w, c = time.perf_counter(), time.thread_time()
            events = link.poll()
            out["poll"].add(time.perf_counter() - w, time.thread_time() - c)
            for event in events:
                if isinstance(event, TriggerRequest):
                    answer = detection(event.job_id)
                    w, c = time.perf_counter(), time.thread_time()
                    link.publish(event.job_id, answer)
                    out["publish"].add(time.perf_counter() - w, time.thread_time() - c)
            link.progress()
            link.wait(0.002)
    finally:
        plc.wait(60)
        link.close()
    if plc.returncode:
        raise SystemExit(f"the robot failed (exit {plc.returncode})")
    return out


def answer_registers(regmap: RegisterMap) -> list[list[tuple[int, list[int]]]]:
    """The groups of one answer as (register address, registers): what a publish writes."""
    hs = Handshake(regmap)
    hs.ready()
    hs.update(Request(trigger=True, job_id=1), 0.0)
    block = result_block(detection(1), PlcConfig().calibration, regmap.slot_count)
    image = bytearray(regmap.size)
    groups = []
    for values in hs.publish(1, block, 0.01).writes:
        written = encode_values(regmap, values, image)
        groups.append([(a // 2, bytes_to_registers(image[a:b])) for a, b in spans(written)])
    return groups


def pymodbus_publish(regmap: RegisterMap, jobs: int, poll_s: float) -> dict[str, Timed]:
    server = pymodbus_server(regmap)
    modbus = server.modbus
    assert modbus is not None
    unit = regmap.unit_id
    groups = answer_registers(regmap)
    request = [(f.address, f.registers) for f in regmap.owned_by_plc()]

    async def write() -> None:
        for group in groups:
            for address, registers in group:
                await modbus.async_setValues(unit, 16, address, registers)

    async def read() -> None:
        for address, count in request:
            await modbus.async_getValues(unit, 3, address, count)

    out = {"publish": timed(), "poll": timed()}
    seconds = jobs * 0.03  # about as long as the robot's jobs take
    client = subprocess.Popen(
        [sys.executable, __file__, "--client", str(server.port),
         str(regmap[POLLED].address), str(unit), str(seconds), str(poll_s)],
        stdout=subprocess.DEVNULL,
    )  # fmt: skip
    try:
        time.sleep(0.5)  # the client is polling
        for _ in range(jobs):
            for name, op in (("poll", read), ("publish", write)):
                w, c = time.perf_counter(), time.thread_time()
                server.run(op())
                out[name].add(time.perf_counter() - w, time.thread_time() - c)
            time.sleep(0.02)
    finally:
        client.wait(seconds + 60)
        server.close()
    return out


def report_publish(args: argparse.Namespace, regmap: RegisterMap) -> None:
    poll_s = args.poll_ms / 1000
    runs = {"edge": edge_publish(regmap, args.jobs, poll_s),
            "pymodbus": pymodbus_publish(regmap, args.jobs, poll_s)}  # fmt: skip
    names = list(runs)
    print(f"\n# Publishing a {PARCELS}-parcel result while a robot polls every {args.poll_ms:g} ms")
    print(
        "edge: ModbusServerLink.publish and .poll on the cell's thread; pymodbus: the same "
        "registers written, and the request registers read, through run_coroutine_threadsafe "
        "on a bare server (no encoding, no handshake)\n"
    )
    print("| ms (load-dependent) | " + " | ".join(names) + " |")
    print("|---|" + "---:|" * len(names))
    for op, label in (
        ("publish", "publish / the answer's writes"),
        ("poll", "poll / the request read"),
    ):
        for kind in ("wall", "cpu"):
            cells = []
            for n in names:
                v = sorted(getattr(runs[n][op], kind))
                cells.append(f"{statistics.median(v):.3f} (p95 {v[int(0.95 * (len(v) - 1))]:.3f})")
            print(f"| {label}, {kind} median | " + " | ".join(cells) + " |")
    print(
        f"\n{len(runs['edge']['publish'].wall)} answers and {len(runs['edge']['poll'].wall)} polls "
        f"(edge); {args.jobs} of each (pymodbus)."
    )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--seconds", type=float, default=5.0, help="polling time per round")
    ap.add_argument("--poll-ms", type=float, default=1.0, help="the client's pause between polls")
    ap.add_argument("--rounds", type=int, default=3, help="timed rounds per server")
    ap.add_argument("--jobs", type=int, default=200, help="published results (0: none)")
    ap.add_argument("--client", nargs=5, metavar="ARG", help=argparse.SUPPRESS)
    ap.add_argument("--robot", nargs=3, metavar="ARG", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.client:
        port, address, unit, seconds, poll_s = args.client
        print(poll(int(port), int(address), int(unit), float(seconds), float(poll_s)))
        return 0
    if args.robot:
        robot(int(args.robot[0]), int(args.robot[1]), float(args.robot[2]))
        return 0
    regmap = load_map(MODBUS_MAP)
    one, five, _ = os.getloadavg()
    given = argv if argv is not None else sys.argv[1:]
    print(f"command: python bench/plc_poll.py {' '.join(given)}")
    print(f"load average {one:.2f} (1 min), {five:.2f} (5 min) on {os.cpu_count()} cores")
    if args.rounds > 0:
        report_polls(args, regmap)
    if args.jobs > 0:
        report_publish(args, regmap)
    return 0


def report_polls(args: argparse.Namespace, regmap: RegisterMap) -> None:
    poll_s = args.poll_ms / 1000
    print("\n# CPU per answered Modbus poll\n")
    cpu: dict[str, list[float]] = {name: [] for name in SERVERS}
    counted: dict[str, Counts] = {}
    for k in range(args.rounds + 1):
        for name, make in SERVERS.items():
            server = make(regmap)
            try:
                if k == args.rounds:
                    counted[name] = counts(server, regmap, args.seconds, poll_s)
                else:
                    cpu[name].append(cpu_per_poll_us(server, regmap, args.seconds, poll_s))
            finally:
                server.close()
    names = list(SERVERS)

    def row(label: str, values: Callable[[str], str]) -> None:
        print(f"| {label} | " + " | ".join(values(n) for n in names) + " |")

    print("| per answered poll | " + " | ".join(names) + " |")
    print("|---|" + "---:|" * len(names))
    row("serving thread CPU, µs (median of rounds; load-dependent)",
        lambda n: f"{statistics.median(cpu[n]):.0f}")  # fmt: skip
    row("… each round, µs", lambda n: ", ".join(f"{v:.0f}" for v in cpu[n]))
    row("Python calls (cProfile)", lambda n: f"{counted[n].calls:.0f}")
    for p in sorted({p for c in counted.values() for p in c.by_package}):
        row(f"… in {p}", lambda n, p=p: f"{counted[n].by_package.get(p, 0):.0f}")
    row("event-loop turns", lambda n: f"{counted[n].loop_turns:.1f}")
    for m in sorted({m for c in counted.values() for m in c.socket_calls}):
        row(f"socket {m} calls", lambda n, m=m: f"{counted[n].socket_calls.get(m, 0):.1f}")
    print(
        f"\nThe client polls {POLLED} (one register) every {args.poll_ms:g} ms from another "
        f"process, {args.seconds:g} s per round."
    )


if __name__ == "__main__":
    raise SystemExit(main())
