"""``edge run``: the appliance as a long-running service, with a lifecycle the way uvicorn's is.

:func:`build` wires the parts the configuration names (store, journal, PLC
link, camera, reader, health server, the cell) and enters each into the
:class:`Service`'s ``ExitStack`` as it is made, so whatever was opened is
closed, in reverse, however far start-up got. :meth:`Service.run` then reads
top-down::

    with capture_signals():          # SIGINT/SIGTERM set flags; old handlers restored
        with stack:                  # everything the service owns
            startup()                # health, cell (PLC ready only when every peer answers)
            main_loop()              # cell.tick() until should_exit
            shutdown()               # STOPPING=1; a PLC-side peer stops while the loop turns

The first signal sets ``should_exit``: the running request finishes and the
peers close within ``service.grace_s``. A second signal sets ``force_exit``:
nothing more is waited for (exit status 3). Only when the grace period runs
out does the process end at once (``os._exit``, status 3), since a stuck call
cannot be interrupted from Python.

A separate thread, the *supervisor*, advances the PLC heartbeat and feeds the
systemd watchdog, but only while :meth:`edge.cell.Progress.stalled` says the
cycle makes progress, so a hung stage stops both; it also keeps the grace
period. The service wires nothing of the demo: ``plc_peer`` (the demo's robot)
is whatever the caller wants started once the link listens.

The supervisor sends no ``WATCHDOG=1`` before ``READY=1``: systemd arms the
watchdog with the first ping in whatever state the service is (its
``service_notify_message`` resets the watchdog on every ``WATCHDOG=1``), so
an early ping would start the ``WatchdogSec=`` clock during start-up, which
``TimeoutStartSec=`` guards. A start-up that must compile the detection's
kernels (a cold cache: once per installation, some 40 s, before the cell opens
its PLC link) says so in ``STATUS=`` and asks systemd for
:data:`WARM_UP_BUDGET_S` more with one ``EXTEND_TIMEOUT_USEC=``: one bounded
extension, not a timer that would keep a hung compiler alive.
"""

from __future__ import annotations

import logging
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import AbstractContextManager, ExitStack, contextmanager
from types import FrameType
from typing import Any

from edge.calibration import load_calibration
from edge.camera import make_camera
from edge.cell import Cell
from edge.cellconfig import CellConfig
from edge.health import HealthServer, LastCycle, Metrics, PlcView
from edge.journal import Journal
from edge.kernel_cache import load_kernels
from edge.notify import Notifier
from edge.plc.link import RegisterLink, open_link
from edge.rfid import open_reader
from edge.store import open_store

logger = logging.getLogger(__name__)

HANDLED_SIGNALS = (signal.SIGINT, signal.SIGTERM)  # Ctrl-C, and systemctl stop
EXIT_OK = 0
EXIT_FORCED = 3  # a second signal, or the grace period ran out
# How much longer than TimeoutStartSec= a start-up may take while it compiles the kernels
# (about 20 s on 2 cores here; a slow cabinet PC, several times that).
WARM_UP_BUDGET_S = 300.0

# Something on the PLC's side of the link, started once the link listens and
# stopped while the loop still turns (it may wait for the cell): the demo's robot.
PlcPeer = Callable[[RegisterLink], AbstractContextManager[object]]


class Service:
    """What ``edge run`` keeps running; :func:`build` makes one from the configuration.

    Parameters
    ----------
    hard_exit
        Ends the process when the grace period runs out (``os._exit``; a test
        passes its own).
    """

    def __init__(
        self,
        config: CellConfig,
        cell: Cell,
        link: RegisterLink,
        *,
        stack: ExitStack | None = None,
        notifier: Notifier | None = None,
        health: HealthServer | None = None,
        plc_peer: PlcPeer | None = None,
        printer: Callable[[str], None] | None = None,
        hard_exit: Callable[[int], object] = os._exit,
    ) -> None:
        self.config = config
        self.cell = cell
        self.link = link
        self.stack = stack if stack is not None else ExitStack()
        self.notifier = notifier or Notifier()
        self.health = health
        self.plc_peer = plc_peer
        self.printer = printer
        self._hard_exit = hard_exit
        self.should_exit = False
        self.force_exit = False
        self.started = False
        self.stalled: str | None = None
        self._signals: list[int] = []
        self._exit_asked: float | None = None  # when the first signal came
        self._force_told = False
        self._out_of_grace = False
        self._done = threading.Event()  # the supervisor's end (set from the main thread only)
        self._supervisor: threading.Thread | None = None
        self._peer: ExitStack | None = None

    # ------------------------------------------------------------------ top-down

    def run(self) -> int:
        """Start, turn the loop until a signal, stop; the exit status."""
        with self.capture_signals():
            return self.serve()

    def serve(self) -> int:
        self._start_supervisor()  # first and last: it keeps the grace period throughout
        try:
            with self.stack:
                self.startup()
                if not self.should_exit:
                    self.main_loop()
                self.shutdown()
        finally:
            self._stop_supervisor()
        logger.info("edge stopped")
        return EXIT_FORCED if self.force_exit else EXIT_OK

    def startup(self) -> None:
        """Health server, the kernels, then the cell; the PLC-side peer; READY=1, the banner.

        The kernels come before the cell: once the cell has started, the PLC sees the state
        READY and may trigger, and a cold compile (about 40 s) would keep it waiting.
        """
        if self.health is not None:
            self.health.start()
        self.warm_up()
        if self.should_exit:  # a signal while the kernels compiled
            return
        self.cell.start()
        if self.should_exit:  # a signal while the peers were checked: stop, announce nothing
            return
        if self.plc_peer is not None:
            self._peer = self.stack.enter_context(ExitStack())
            self._peer.enter_context(self.plc_peer(self.link))
        self.notifier.ready(status_line(self.cell.health()))
        self.started = True  # only now: the supervisor's first WATCHDOG=1 follows READY=1
        logger.info(
            "edge running: PLC %s, settings %s, notify via %s",
            self.link.describe(),
            self.config.version,
            self.notifier.via,
        )
        if self.printer is not None:
            self.printer(self.banner())

    def warm_up(self) -> None:
        """The detection's compiled kernels, loaded (or compiled, once per install) before
        READY=1, so that no cycle pays for it; a missing kernel leaves the numpy path."""
        if self.config.detection.method != "edge":
            return
        self.notifier.extend_timeout(
            WARM_UP_BUDGET_S,
            "loading the detection's kernels (compiling them if their cache is cold)",
        )
        started = time.perf_counter()
        kernels = load_kernels(self.config)
        took = time.perf_counter() - started
        logger.info("detection kernels: %s (%.2f s)", kernels.describe(), took)

    def main_loop(self) -> None:
        tick = self.config.cycle.tick_s
        while not self.should_exit:
            self.cell.tick()
            self.link.wait(tick)  # a PLC write ends the pause: a trigger waits for no tick

    def shutdown(self) -> None:
        """Tell systemd, then stop the PLC-side peer while the loop turns (unless forced).

        The rest (cell, health server, journal, ...) closes as the stack unwinds.
        """
        if self._signals:
            grace = self.config.service.grace_s
            logger.warning("%s: stopping (grace period %g s)", self._signal_name(0), grace)
        else:
            logger.info("stopping")
        self.notifier.stopping("stopping")
        if self._peer is None:
            return
        stopper = threading.Thread(target=self._peer.close, name="edge-peer-stop", daemon=True)
        stopper.start()
        while stopper.is_alive() and not self.force_exit:
            self.cell.tick()
            stopper.join(self.config.cycle.tick_s)
        if stopper.is_alive():
            logger.warning("stopping without waiting for the PLC-side peer")

    def banner(self) -> str:
        """What a person at the terminal needs: where to look, where the state is, how to stop."""
        lines = [f"edge running (settings {self.config.version})"]
        if self.health is not None:
            lines.append(f"  health  {self.health.url}/health")
        lines.append(f"  PLC     {self.link.describe()}")
        lines.append(f"  state   {self.config.state_path}")
        lines.append("Ctrl-C to stop.")
        return "\n".join(lines)

    # ------------------------------------------------------------------ signals

    @contextmanager
    def capture_signals(self) -> Iterator[None]:
        """Handle SIGINT and SIGTERM while inside; the handlers before are restored after.

        Signals can only be handled in the main thread; elsewhere (a test) this
        does nothing and :meth:`handle_exit` is called directly.
        """
        if threading.current_thread() is not threading.main_thread():
            yield
            return
        original = {sig: signal.signal(sig, self.handle_exit) for sig in HANDLED_SIGNALS}
        try:
            yield
        finally:
            for sig, handler in original.items():
                signal.signal(sig, handler)

    def handle_exit(self, sig: int, frame: FrameType | None) -> None:
        """The signal handler: it only sets flags (the main loop and the supervisor act on them)."""
        self._signals.append(sig)
        if self.should_exit:
            self.force_exit = True
        else:
            self.should_exit = True
            self._exit_asked = time.monotonic()  # the grace period starts now

    # ------------------------------------------------------------------ supervisor

    def _start_supervisor(self) -> None:
        thread = threading.Thread(target=self.supervise, name="edge-supervisor", daemon=True)
        thread.start()
        self._supervisor = thread

    def _stop_supervisor(self) -> None:
        self._done.set()
        if self._supervisor is not None:
            self._supervisor.join(2.0)

    def supervise(self) -> None:
        """The supervisor thread: the grace period, and heartbeat and watchdog while progressing."""
        period = min(self.config.plc.heartbeat_period_s, self.notifier.watchdog_period_s or 1.0)
        status_due = 0.0
        while not self._done.wait(period / 2):
            if self.should_exit:
                self._keep_grace()
            elif self.started:
                status_due = self._feed(status_due)

    def _keep_grace(self) -> None:
        grace = self.config.service.grace_s
        now = time.monotonic()
        if self._exit_asked is None:  # should_exit set by a caller, not by a signal
            self._exit_asked = now
        if self.force_exit and not self._force_told:
            self._force_told = True
            logger.error("%s again: stopping without waiting", self._signal_name(-1))
        if now - self._exit_asked > grace and not self._out_of_grace:
            self._out_of_grace = True
            logger.error("shutdown took longer than %g s: exiting", grace)
            self._hard_exit(EXIT_FORCED)

    def _signal_name(self, which: int) -> str:
        return signal.Signals(self._signals[which]).name if self._signals else "exit"

    def _feed(self, status_due: float) -> float:
        """Heartbeat, watchdog and STATUS= while the cycle makes progress; the next status time."""
        reason = self.cell.progress.stalled()
        if bool(reason) != bool(self.stalled):  # log the change, not every look
            if reason:
                logger.error("cycle stalled: %s; heartbeat and watchdog held", reason)
            else:
                logger.warning("cycle makes progress again")
            self.stalled = reason
        if reason:
            self.notifier.status(f"stalled: {reason}")
            return status_due
        try:
            self.link.progress()
        except Exception as err:  # the PLC is told nothing this time; the supervisor goes on
            logger.warning("heartbeat not advanced: %s", err)
        self.notifier.watchdog()
        now = time.monotonic()
        if now >= status_due:
            self.notifier.status(status_line(self.cell.health()))
            status_due = now + self.config.service.status_interval_s
        return status_due


# --------------------------------------------------------------------------- wiring


def build(
    config: CellConfig,
    stack: ExitStack,
    *,
    printer: Callable[[str], None] | None = None,
    plc_peer: PlcPeer | None = None,
) -> Service:
    """Open every part the configuration names, each entered into ``stack`` as it is made."""
    config.state_path.mkdir(parents=True, exist_ok=True)
    store = open_store(config.store)
    stack.callback(_quietly, "store", store.close)
    journal = Journal(config.journal, config.state_path)
    stack.callback(_quietly, "journal", journal.close)
    metrics = Metrics()
    calibration = (
        load_calibration(config.in_state(config.range_calibration))
        if config.range_calibration
        else None
    )
    link = open_link(config.plc)
    cell = Cell(
        config,
        camera=make_camera(config.camera),
        open_reader=lambda: open_reader(config.rfid),
        store=store,
        link=link,
        journal=journal,
        metrics=metrics,
        correct=calibration.apply if calibration is not None else None,
        printer=printer if config.cycle.print_cycles else None,
    )
    health = None
    if config.health.enabled:
        health = HealthServer(
            config.health.host,
            config.health.port,
            snapshot=cell.health,
            metrics=metrics,
            last_cycle=lambda: last_cycle(cell),
            journal=journal,
            plc=PlcView(config.plc.calibration, link.regmap.slot_count),
        )
        stack.callback(_quietly, "health server", health.close)
    stack.callback(_quietly, "cell", cell.close)  # the link and the peers, first
    return Service(
        config, cell, link, stack=stack, health=health, plc_peer=plc_peer, printer=printer
    )


def run(
    config: CellConfig,
    printer: Callable[[str], None] | None = None,
    plc_peer: PlcPeer | None = None,
) -> int:
    """Run the appliance until a signal; the exit status."""
    stack = ExitStack()
    with stack:  # closes what build opened if it fails half-way
        service = build(config, stack, printer=printer, plc_peer=plc_peer)
        stack = stack.pop_all()  # from here the service owns it
    return service.run()


def _quietly(name: str, close: Callable[[], Any]) -> None:
    """Close one part; a failure is logged and the others still close."""
    try:
        close()
    except Exception:
        logger.exception("closing %s failed", name)


def last_cycle(cell: Cell) -> LastCycle | None:
    """The cell's last cycle as the health page draws it."""
    cycle, number = cell.last_cycle, cell.last_number
    return None if cycle is None else LastCycle.of(cycle, number or 0)


def status_line(health: dict[str, Any]) -> str:
    """systemd's STATUS=: what ``systemctl status edge`` shows."""
    down = [n for n, c in health["components"].items() if c["state"] == "down"]
    last = health.get("last_cycle") or {}
    text = f"{health['cycles']} cycles"
    if last:
        text += f", last {last['verdict']} (pallet {last['pallet_id']})"
    if down:
        text += f"; down: {', '.join(down)}"
    return text


def setup_logging(level: str, target: str) -> str:
    """Log to journald under systemd (when systemd-python is there), else to stderr."""
    root = logging.getLogger()
    for handler in list(root.handlers):
        root.removeHandler(handler)
    root.setLevel(level)
    # pymodbus logs every frame at DEBUG: too much even for a technician's DEBUG.
    logging.getLogger("pymodbus").setLevel(max(logging.getLevelName(level), logging.INFO))
    use_journal = target == "journald" or (target == "auto" and "JOURNAL_STREAM" in os.environ)
    if use_journal:
        try:
            from systemd.journal import JournalHandler
        except ImportError:
            pass
        else:
            root.addHandler(JournalHandler(SYSLOG_IDENTIFIER="edge"))
            return "journald"
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s"))
    root.addHandler(handler)
    if target == "journald":  # asked for, but not there: said where the log now goes
        logger.warning("systemd-python is not installed; logging to stderr")
    return "stderr"
