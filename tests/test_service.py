"""The service's lifecycle: start-up, the loop, signals, shutdown and the grace period.

As uvicorn's tests/supervisors/test_signal.py does, the tests call the exit
handler directly (``service.handle_exit(signal.SIGINT, None)``) while the
service serves in a thread; one test sends a real SIGTERM to a service run in
the main thread. The cell runs on the in-memory peers (tests/cellrig.py), and
what systemd would hear goes to a real notify socket.
"""

from __future__ import annotations

import os
import signal
import socket
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import ExitStack, contextmanager
from dataclasses import replace
from pathlib import Path

import pytest
from cellrig import OK, Rig, make_rig

from edge.errors import PlcInitError
from edge.frame import Frame
from edge.health import HealthServer
from edge.kernel_cache import kernel_build_key, kernel_cache_dir, load_kernels
from edge.notify import Notifier
from edge.plc.codes import StateCode
from edge.service import EXIT_FORCED, EXIT_OK, WARM_UP_BUDGET_S, Service, last_cycle

WAIT_S = 10.0


class NotifySocket:
    """systemd's side of the notify protocol: every field received, in order."""

    def __init__(self, path: Path) -> None:
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self.sock.bind(str(path))
        self.sock.settimeout(0.05)
        self.path = path
        self.fields: list[tuple[float, str]] = []

    def drain(self) -> list[str]:
        while True:
            try:
                data = self.sock.recv(4096)
            except TimeoutError:
                return [f for _, f in self.fields]
            self.fields += [(time.monotonic(), f) for f in data.decode().split("\n")]

    def times(self, field: str) -> list[float]:
        self.drain()
        return [t for t, f in self.fields if f == field]


@pytest.fixture
def notify(tmp_path: Path) -> Iterator[NotifySocket]:
    sink = NotifySocket(tmp_path / "notify")
    yield sink
    sink.sock.close()


def wait_until(condition: Callable[[], bool], what: str) -> None:
    deadline = time.monotonic() + WAIT_S
    while not condition():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.01)


class Serving:
    """A service serving in a thread; ``status`` is its exit status once it returned."""

    def __init__(self, service: Service) -> None:
        self.service = service
        self.status: int | None = None
        self.error: BaseException | None = None
        self.thread = threading.Thread(target=self._serve, daemon=True)
        self.thread.start()

    def _serve(self) -> None:
        try:
            self.status = self.service.serve()
        except BaseException as err:
            self.error = err

    def join(self) -> int:
        self.thread.join(WAIT_S)
        assert not self.thread.is_alive(), "the service did not stop"
        if self.error is not None:
            raise self.error
        assert self.status is not None
        return self.status


def make_service(rig: Rig, notify: NotifySocket | None = None, **kw: object) -> Service:
    """The rig's cell as ``edge run`` holds it: its parts closed by the service's stack."""
    stack = ExitStack()
    stack.callback(rig.journal.close)
    stack.callback(rig.cell.close)
    env = {"NOTIFY_SOCKET": str(notify.path), "WATCHDOG_USEC": "400000"} if notify else {}
    return Service(
        rig.config,
        rig.cell,
        rig.link,
        stack=stack,
        notifier=Notifier(env, use_library=False),
        **kw,  # type: ignore[arg-type]
    )


class Gate:
    """A frame source that holds the camera inside a grab until it is opened."""

    def __init__(self, frames: Callable[[int], Frame]) -> None:
        self.frames = frames
        self.entered = threading.Event()
        self.open = threading.Event()

    def __call__(self, n: int) -> Frame:
        self.entered.set()
        assert self.open.wait(WAIT_S), "the gate was never opened"
        return self.frames(n)


@pytest.fixture
def rig(tmp_path: Path) -> Rig:
    return make_rig(tmp_path, started=False, service={"grace_s": 5.0})


# --------------------------------------------------------------------------- signals


def test_a_signal_finishes_the_running_request_then_stops(rig: Rig, notify: NotifySocket) -> None:
    lines: list[str] = []
    health = HealthServer(
        "127.0.0.1", 0, snapshot=rig.cell.health, metrics=rig.metrics, last_cycle=lambda: None
    )
    service = make_service(rig, notify, health=health, printer=lines.append)
    service.stack.callback(health.close)
    gate = Gate(rig.camera.frames)  # type: ignore[arg-type]
    rig.camera.frames = gate
    serving = Serving(service)
    wait_until(lambda: rig.state() is StateCode.READY, "ready")
    wait_until(lambda: bool(notify.times("WATCHDOG=1")), "the watchdog fed")
    url = health.url  # the port it got (0 asked)
    rig.plc.trigger(1)
    assert gate.entered.wait(WAIT_S)
    service.handle_exit(signal.SIGINT, None)  # mid-request
    assert service.should_exit and not service.force_exit
    gate.open.set()
    assert serving.join() == EXIT_OK
    result = rig.plc.read_result()
    assert result is not None and result.job_id == 1 and result.block.verdict == OK
    assert rig.store.closed and not rig.camera.connected  # the cell closed its peers
    fields = notify.drain()
    assert fields.index("READY=1") < fields.index("WATCHDOG=1") < fields.index("STOPPING=1")
    banner = lines[0].splitlines()
    assert banner[1] == f"  health  {url}/health" and not url.endswith(":0")
    assert banner[2:] == [
        "  PLC     memory link",
        f"  state   {rig.config.state_path}",
        "Ctrl-C to stop.",
    ]


def test_a_second_signal_stops_without_waiting_for_the_plc_side_peer(rig: Rig) -> None:
    stopping, release = threading.Event(), threading.Event()

    @contextmanager
    def robot(link: object) -> Iterator[None]:
        yield
        stopping.set()
        release.wait(WAIT_S)  # a robot that waits for an acknowledgement that never comes

    service = make_service(rig, plc_peer=robot)
    serving = Serving(service)
    wait_until(lambda: service.started, "started")
    service.handle_exit(signal.SIGTERM, None)
    assert stopping.wait(WAIT_S)
    time.sleep(0.1)
    assert serving.thread.is_alive()  # waiting for the robot, the loop still turning
    service.handle_exit(signal.SIGINT, None)
    assert service.force_exit
    assert serving.join() == EXIT_FORCED
    release.set()


def test_the_grace_period_ends_a_shutdown_that_hangs(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    rig = make_rig(tmp_path, started=False, service={"grace_s": 0.5})
    exits: list[int] = []
    hang = threading.Event()

    def hard_exit(status: int) -> None:  # os._exit in the field: here, release the hang
        exits.append(status)
        hang.set()

    service = make_service(rig, hard_exit=hard_exit)
    service.stack.callback(hang.wait, WAIT_S)  # a peer whose close never returns
    serving = Serving(service)
    wait_until(lambda: service.started, "started")
    asked = time.monotonic()
    service.handle_exit(signal.SIGTERM, None)
    serving.join()
    assert exits == [EXIT_FORCED]
    assert time.monotonic() - asked >= 0.5
    assert "SIGTERM: stopping (grace period 0.5 s)" in caplog.text
    assert "shutdown took longer than 0.5 s: exiting" in caplog.text


def test_capture_signals_handles_both_and_restores_the_handlers_before(rig: Rig) -> None:
    service = make_service(rig)
    seen: list[int] = []

    def before(sig: int, frame: object) -> None:
        seen.append(sig)

    old = {s: signal.signal(s, before) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        with service.capture_signals():
            assert signal.getsignal(signal.SIGTERM) == service.handle_exit
            assert signal.getsignal(signal.SIGINT) == service.handle_exit
            os.kill(os.getpid(), signal.SIGTERM)  # the handler only sets a flag
            wait_until(lambda: service.should_exit, "the flag")
        assert signal.getsignal(signal.SIGTERM) is before
        assert signal.getsignal(signal.SIGINT) is before
        assert seen == []  # not re-raised: the service returns its own exit status
    finally:
        for s, handler in old.items():
            signal.signal(s, handler)


def test_a_real_sigterm_stops_a_service_run_in_the_main_thread(rig: Rig) -> None:
    service = make_service(rig)

    def terminate() -> None:
        wait_until(lambda: service.started, "started")
        os.kill(os.getpid(), signal.SIGTERM)

    threading.Thread(target=terminate, daemon=True).start()
    before = signal.getsignal(signal.SIGTERM)
    assert service.run() == EXIT_OK
    assert signal.getsignal(signal.SIGTERM) == before
    assert not service._supervisor.is_alive()  # type: ignore[union-attr]


# --------------------------------------------------------------------------- start-up and the supervisor


def test_a_start_up_that_fails_closes_what_was_opened(rig: Rig) -> None:
    rig.link.fail("open", PlcInitError("memory link: port 5020 in use"))
    service = make_service(rig)
    with pytest.raises(PlcInitError, match="port 5020 in use"):
        service.serve()
    assert rig.store.closed and rig.camera.calls["close"] == 1
    with pytest.raises(Exception, match="closed"):
        rig.journal.count()
    assert not service._supervisor.is_alive()  # type: ignore[union-attr]


def test_a_stalled_stage_holds_the_heartbeat_and_the_watchdog(
    rig: Rig, notify: NotifySocket, caplog: pytest.LogCaptureFixture
) -> None:
    service = make_service(rig, notify)
    gate = Gate(rig.camera.frames)  # type: ignore[arg-type]
    rig.camera.frames = gate
    serving = Serving(service)
    wait_until(lambda: rig.state() is StateCode.READY, "ready")
    wait_until(lambda: len(notify.times("WATCHDOG=1")) >= 2, "the watchdog fed")
    rig.plc.trigger(1)
    assert gate.entered.wait(WAIT_S)
    rig.clock.now += rig.config.cycle.acquire_budget_s + 1  # the acquire stage overruns
    wait_until(lambda: "cycle stalled: stage acquire" in caplog.text, "the stall seen")
    beat, stalled_at = int(rig.plc.read("heartbeat")), time.monotonic()
    time.sleep(0.6)  # three watchdog periods
    assert int(rig.plc.read("heartbeat")) == beat
    assert not [t for t in notify.times("WATCHDOG=1") if t > stalled_at + 0.05]
    gate.open.set()
    wait_until(lambda: "cycle makes progress again" in caplog.text, "progress again")
    wait_until(lambda: int(rig.plc.read("heartbeat")) != beat, "the heartbeat again")
    service.handle_exit(signal.SIGTERM, None)
    assert serving.join() == EXIT_OK


def test_the_health_page_gets_the_last_cycle_as_the_cell_journalled_it(rig: Rig) -> None:
    rig.cell.start()
    assert last_cycle(rig.cell) is None
    rig.request()
    page = last_cycle(rig.cell)
    assert page is not None and page.number == rig.cell.last_number and page.verdict == "OK"
    assert page.frame is not None and page.detection is not None


def test_a_signal_during_start_up_stops_without_announcing_ready(
    rig: Rig, notify: NotifySocket
) -> None:
    lines: list[str] = []
    service = make_service(rig, notify, printer=lines.append)
    start = rig.cell.start

    def slow_start() -> None:  # SIGTERM while the camera is still being connected
        service.handle_exit(signal.SIGTERM, None)
        start()

    rig.cell.start = slow_start  # type: ignore[method-assign]
    assert service.serve() == EXIT_OK
    assert lines == [] and "READY=1" not in notify.drain()
    assert rig.store.closed


# --------------------------------------------------------------------------- kernels


@pytest.mark.parametrize("method", ["edge", "paper"])
def test_the_compiled_kernels_are_loaded_before_ready_for_the_edge_pipeline(
    rig: Rig, notify: NotifySocket, monkeypatch: pytest.MonkeyPatch, method: str
) -> None:
    loads: list[tuple[Path | None, list[str]]] = []
    monkeypatch.setattr(
        "edge.kernel_cache.kernel.load",
        lambda cache_dir=None: loads.append((cache_dir, notify.drain())) or True,
    )
    config = replace(rig.config, detection=replace(rig.config.detection, method=method))
    service = make_service(replace(rig, config=config), notify)
    serving = Serving(service)
    wait_until(lambda: bool(notify.times("READY=1")), "READY=1")
    service.handle_exit(signal.SIGTERM, None)
    assert serving.join() == EXIT_OK
    if method == "paper":
        assert loads == []  # the paper pipeline has no kernel: nothing to wait for
        return
    assert len(loads) == 1
    cache_dir, sent_before = loads[0]
    assert cache_dir == kernel_cache_dir(rig.config)  # a read-only install's fallback
    assert cache_dir.parent == rig.config.state_path / "cache"
    assert "READY=1" not in sent_before  # loaded (or compiled) before READY=1


def test_the_watchdog_is_fed_only_after_ready_however_slow_the_start_up(
    rig: Rig, notify: NotifySocket, monkeypatch: pytest.MonkeyPatch
) -> None:
    # A cold cache: the kernels compile for many watchdog periods (0.2 s here); then the
    # last look at health before READY=1 takes a while too.
    sent_before_load: list[str] = []

    def compiling(cache_dir: Path | None = None) -> bool:
        sent_before_load.extend(notify.drain())
        time.sleep(0.6)
        return True

    monkeypatch.setattr("edge.kernel_cache.kernel.load", compiling)
    health = rig.cell.health

    def slow_health() -> dict[str, object]:
        if sent_before_load:  # after the warm-up: between start-up and READY=1
            time.sleep(0.3)
        return health()

    rig.cell.health = slow_health  # type: ignore[method-assign]
    service = make_service(rig, notify)
    serving = Serving(service)
    wait_until(lambda: len(notify.times("WATCHDOG=1")) >= 2, "the watchdog fed")
    service.handle_exit(signal.SIGTERM, None)
    assert serving.join() == EXIT_OK
    (ready,) = notify.times("READY=1")
    assert min(notify.times("WATCHDOG=1")) > ready
    # Before compiling: systemd is told why start-up takes long, and to wait that long.
    assert f"EXTEND_TIMEOUT_USEC={int(WARM_UP_BUDGET_S * 1e6)}" in sent_before_load
    assert any(f.startswith("STATUS=loading the detection's kernels") for f in sent_before_load)
    assert "READY=1" not in sent_before_load and "WATCHDOG=1" not in sent_before_load


def test_the_cell_and_its_plc_side_peer_start_once_the_kernels_are_loaded(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # Once the cell runs, the PLC reads READY and may trigger (the demo's robot at once, and
    # it gives up on a job after 30 s): a cold compile (about 40 s) must come before.
    rig = make_rig(tmp_path, started=False)
    events: list[str] = []

    def compiling(cache_dir: Path | None = None) -> bool:
        events.append("kernels")
        return True

    start = rig.cell.start

    def starting() -> None:
        events.append("cell")
        start()

    rig.cell.start = starting  # type: ignore[method-assign]

    @contextmanager
    def robot(link: object) -> Iterator[None]:
        events.append("robot")
        yield

    monkeypatch.setattr("edge.kernel_cache.kernel.load", compiling)
    service = make_service(rig, plc_peer=robot)
    serving = Serving(service)
    wait_until(lambda: service.started, "started")
    service.handle_exit(signal.SIGTERM, None)
    assert serving.join() == EXIT_OK
    assert events == ["kernels", "cell", "robot"]


def test_a_signal_while_the_kernels_compile_stops_without_announcing_ready(
    rig: Rig, notify: NotifySocket, monkeypatch: pytest.MonkeyPatch
) -> None:
    service = make_service(rig, notify)

    def interrupted(cache_dir: Path | None = None) -> bool:  # systemctl stop meanwhile
        service.handle_exit(signal.SIGTERM, None)
        return True

    monkeypatch.setattr("edge.kernel_cache.kernel.load", interrupted)
    assert service.serve() == EXIT_OK
    fields = notify.drain()
    assert "READY=1" not in fields and "WATCHDOG=1" not in fields and "STOPPING=1" in fields


def test_the_kernels_report_what_numba_loaded_and_compiled(rig: Rig) -> None:
    kernels = load_kernels(rig.config)  # the real ones (this checkout's cache, or compiled)
    assert kernels.needed and kernels.in_use, kernels
    assert kernels.from_cache + kernels.compiled >= 6 and Path(kernels.cache).is_dir()
    assert "loaded from the cache" in kernels.describe()
    paper = replace(rig.config, detection=replace(rig.config.detection, method="paper"))
    assert load_kernels(paper) == load_kernels(paper) and not load_kernels(paper).needed


def test_the_kernel_cache_is_named_by_the_sources_it_was_compiled_from(tmp_path: Path) -> None:
    # numba invalidates a kernel when its own file changes, not when a module whose constants
    # it compiled in does (gauss_newton's DAMPING): the folder follows every source.
    sources = tmp_path / "detection"
    (sources / "subpixel").mkdir(parents=True)
    (sources / "subpixel" / "compiled.py").write_text("from .gauss_newton import DAMPING\n")
    (sources / "subpixel" / "gauss_newton.py").write_text("DAMPING = 1e-3\n")
    first = kernel_build_key(sources)
    assert kernel_build_key(sources) == first and len(first) == 12
    (sources / "subpixel" / "gauss_newton.py").write_text("DAMPING = 1e-2\n")
    changed = kernel_build_key(sources)
    assert changed != first
    (sources / "subpixel" / "gauss_newton.py").rename(sources / "gauss_newton.py")
    assert kernel_build_key(sources) not in (first, changed)  # a file moved is another build
    assert kernel_build_key() != kernel_build_key(sources)  # the package's own sources
