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

    python bench/plc_poll.py
    python bench/plc_poll.py --seconds 10 --rounds 5 --poll-ms 0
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

from edge.plc.config import PlcConfig
from edge.plc.modbus import ModbusServerLink
from edge.plc.regmap import RegisterMap, load_map

ROOT = Path(__file__).resolve().parents[1]
MODBUS_MAP = ROOT / "plc_maps" / "modbus.yaml"
POLLED = "result_job_id"


@dataclass
class Server:
    """A running server: its loop (in a thread), its port and how to stop it."""

    loop: asyncio.AbstractEventLoop
    port: int
    close: Callable[[], None]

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

    return Server(loop, port, close)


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


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--seconds", type=float, default=5.0, help="polling time per round")
    ap.add_argument("--poll-ms", type=float, default=1.0, help="the client's pause between polls")
    ap.add_argument("--rounds", type=int, default=3, help="timed rounds per server")
    ap.add_argument("--client", nargs=5, metavar="ARG", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.client:
        port, address, unit, seconds, poll_s = args.client
        print(poll(int(port), int(address), int(unit), float(seconds), float(poll_s)))
        return 0
    regmap = load_map(MODBUS_MAP)
    poll_s = args.poll_ms / 1000
    one, five, _ = os.getloadavg()
    print("# CPU per answered Modbus poll")
    given = argv if argv is not None else sys.argv[1:]
    print(f"command: python bench/plc_poll.py {' '.join(given)}")
    print(f"load average {one:.2f} (1 min), {five:.2f} (5 min) on {os.cpu_count()} cores\n")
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
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
