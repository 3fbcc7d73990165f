"""The O3D201 driver: an XML-RPC session, a heartbeat, software-triggered frames.

Session (on :meth:`O3D201Camera.open` and on every reconnection):
``MDAXMLDisconnectCP`` (clears a stale session of ours) → ``MDAXMLConnectCP``
with the watchdog flag → ``MDAXMLSetWorkingMode(1)`` → ``MDAXMLSetProgram(0, 0,
7)`` (live image) → ``MDAXMLSetTrigger(0, 0, 4)`` (software trigger) → the
front-end settings and filters, read back and compared → the image channel.
Per frame: ``MDAXMLTriggerImage``, then ``Dixyz`` on the image channel.
Closing: ``q``, ``MDAXMLDisconnectCP``.

One background thread (the *keeper*) calls ``MDAXMLHeartbeat`` every
``heartbeat_period_s`` while the session is up. When a heartbeat fails the
session is marked lost and the keeper re-establishes it, pausing
``reconnect_backoff_s``, then twice as long each time, up to
``reconnect_backoff_max_s``. A grab that finds the session lost reconnects at
once (a grab is a demand), and a grab whose connection fails part-way
reconnects and tries again, ``grab_attempts`` times in all. Every call has a
timeout, so every method returns or raises in bounded time.
"""

from __future__ import annotations

import logging
import socket
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass

from edge.camera import codec
from edge.camera.base import CameraContext, CameraInfo
from edge.camera.channel import ImageChannel
from edge.camera.config import CameraConfig
from edge.camera.rpc import RpcClient
from edge.errors import (
    CameraError,
    CameraFrameError,
    CameraInitError,
    CameraReplyError,
    CameraTimeoutError,
    EdgeError,
)
from edge.frame import Frame

logger = logging.getLogger(__name__)

LIVE_IMAGE_PROGRAM = 7
SOFTWARE_TRIGGER = 4
IMAGE_SERVER_ON = 1
# Calls in one connection attempt (handshake, settings, read-back), for the
# longest time a grab may wait while the keeper is reconnecting.
CONNECT_CALLS = 16


@dataclass
class _Session:
    """One established camera session: its XML-RPC client, image channel and identity."""

    rpc: RpcClient
    channel: ImageChannel | None
    client_ip: str
    info: CameraInfo
    lost: EdgeError | None = None  # set by the keeper when a heartbeat fails

    def close(self, polite: bool) -> None:
        """End the session; ``polite`` sends ``q`` and ``MDAXMLDisconnectCP`` first."""
        if self.channel is not None:
            self.channel.close(send_quit=polite)
            self.channel = None
        if polite:
            disconnect(self.rpc, self.client_ip)
        self.rpc.close()


class O3D201Camera(CameraContext):
    """An ifm O3D201 (or anything speaking its protocol) as a :class:`~edge.camera.base.Camera`.

    Parameters
    ----------
    config
        Address, ports, timeouts, front-end settings and axis mapping.

    Examples
    --------
    >>> with O3D201Camera(CameraConfig(host="192.168.0.69")) as camera:  # doctest: +SKIP
    ...     frame = camera.grab()
    """

    def __init__(self, config: CameraConfig) -> None:
        self.config = config
        self.address = f"{config.host}:{config.xmlrpc_port}"
        self.last_error: EdgeError | None = None  # the latest fault seen, for health reports
        self._letters = codec.frame_letters(config.xyz_source)
        self._lock = threading.Lock()  # session set-up and tear-down, and grabs
        self._session: _Session | None = None
        self._stop = threading.Event()
        self._keeper: threading.Thread | None = None
        self._opened = False
        self._closed = False
        self._lock_wait_s = CONNECT_CALLS * config.xmlrpc_timeout_s + config.frame_timeout_s

    # ------------------------------------------------------------------ public

    @property
    def connected(self) -> bool:
        session = self._session
        return session is not None and session.lost is None

    @property
    def info(self) -> CameraInfo | None:
        """The device as of the latest connection (``None`` before :meth:`open`)."""
        session = self._session
        return session.info if session is not None else None

    def open(self) -> CameraInfo:
        """Connect and configure, retrying with backoff for up to ``connect_timeout_s``.

        Raises
        ------
        CameraInitError
            No session within ``connect_timeout_s`` (the message says the last
            reason), or the camera refused a setting (not retried).
        """
        with self._locked("open"):
            if self._closed:
                raise CameraInitError(f"camera {self.address}: open() after close()")
            if self._session is None:
                self._session = self._connect_retrying()
            self._opened = True
            info = self._session.info
        if self._keeper is None:
            self._keeper = threading.Thread(
                target=self._keep, name="edge-camera-keeper", daemon=True
            )
            self._keeper.start()
        return info

    def grab(self) -> Frame:
        """Trigger the camera and return one complete frame.

        Raises
        ------
        CameraFrameError
            The camera sent a block that cannot be decoded or that it marks
            invalid (``ValidImage = 0``); never retried, never returned.
        CameraTimeoutError, CameraError
            The connection failed on every attempt (``grab_attempts``).
        CameraInitError
            A reconnection was refused by the camera (a setting, for instance).
        """
        with self._locked("grab"):
            if not self._opened or self._closed:
                raise CameraError(f"camera {self.address}: grab() before open() or after close()")
            attempts = self.config.grab_attempts
            for attempt in range(1, attempts + 1):
                try:
                    session = self._usable_session()
                    frame = self._grab_once(session)
                except (CameraFrameError, CameraInitError) as err:  # a retry would not help
                    self.last_error = err
                    raise
                except CameraError as err:
                    self.last_error = err
                    self._drop_session(err)
                    if attempt == attempts:
                        raise
                    logger.warning(
                        "camera %s: grab attempt %d of %d failed: %s; reconnecting",
                        self.address,
                        attempt,
                        attempts,
                        err,
                    )
                    continue
                self.last_error = None
                return frame
        raise AssertionError("unreachable")  # the loop returns or raises

    def close(self) -> None:
        """Stop the heartbeat, send ``q`` and ``MDAXMLDisconnectCP``; idempotent."""
        self._closed = True
        self._stop.set()
        keeper, self._keeper = self._keeper, None
        if keeper is not None:
            keeper.join(self._lock_wait_s)
            if keeper.is_alive():
                logger.error(
                    "camera %s: keeper thread did not stop within %.1f s",
                    self.address,
                    self._lock_wait_s,
                )
        if not self._lock.acquire(timeout=self._lock_wait_s):
            logger.error(
                "camera %s: close() could not get the session; sockets left to the OS", self.address
            )
            return
        try:
            session, self._session = self._session, None
            if session is not None:
                session.close(polite=session.lost is None)
                logger.info("camera %s: disconnected", self.address)
        finally:
            self._lock.release()

    # ------------------------------------------------------------------ session

    @contextmanager
    def _locked(self, what: str) -> Iterator[None]:
        if not self._lock.acquire(timeout=self._lock_wait_s):
            raise CameraTimeoutError(
                f"camera {self.address}: {what}() waited {self._lock_wait_s:g} s for the session"
            )
        try:
            yield
        finally:
            self._lock.release()

    def _usable_session(self) -> _Session:
        session = self._session
        if session is not None and session.lost is None:
            return session
        if session is not None:
            self._drop_session(session.lost)
        self._session = self._connect()
        logger.info("camera %s: reconnected", self.address)
        return self._session

    def _drop_session(self, reason: BaseException | None) -> None:
        session, self._session = self._session, None
        if session is not None:
            logger.warning("camera %s: session dropped: %s", self.address, reason)
            session.close(polite=False)

    def _connect_retrying(self) -> _Session:
        cfg = self.config
        deadline = time.monotonic() + cfg.connect_timeout_s
        pause = cfg.reconnect_backoff_s
        attempt = 0
        while True:
            attempt += 1
            try:
                return self._connect()
            except CameraInitError:
                raise
            except CameraError as err:
                self.last_error = err
                left = deadline - time.monotonic()
                if left <= pause:
                    raise CameraInitError(
                        f"camera {self.address}: no session after {attempt} attempt(s) in "
                        f"{cfg.connect_timeout_s:g} s: {err}"
                    ) from err
                logger.warning(
                    "camera %s: connection attempt %d failed: %s; next in %.2f s",
                    self.address,
                    attempt,
                    err,
                    pause,
                )
                if self._stop.wait(pause):
                    raise CameraInitError(
                        f"camera {self.address}: closed while connecting"
                    ) from err
                pause = min(2 * pause, cfg.reconnect_backoff_max_s)

    def _connect(self) -> _Session:
        """One connection attempt: handshake, settings, read-back, image channel.

        Raises :class:`CameraInitError` when the camera refuses a setting (a
        retry would not help) and :class:`CameraError` otherwise.
        """
        cfg = self.config
        rpc = RpcClient(cfg.host, cfg.xmlrpc_port, cfg.xmlrpc_timeout_s)
        connected = False
        client_ip = ""
        try:
            client_ip, firmware, device = handshake(rpc, cfg, watchdog=cfg.heartbeat)
            connected = True
            reported_port = self._configure(rpc)
            settings, notes = read_settings(rpc)
            self._verify(settings)
            channel = ImageChannel(cfg.host, cfg.data_port, cfg.xmlrpc_timeout_s)
        except BaseException:
            if connected:
                disconnect(rpc, client_ip)
            rpc.close()
            raise
        info = CameraInfo(device, firmware, self.address, settings, reported_port, (), notes)
        logger.info(
            "camera %s: connected as %s, %s firmware %s", self.address, client_ip, device, firmware
        )
        return _Session(rpc, channel, client_ip, info)

    def _configure(self, rpc: RpcClient) -> int | None:
        """Image server, live-image program, software trigger, front end; the reported port."""
        cfg, fe = self.config, self.config.frontend
        calls: list[tuple[str, tuple[int, ...]]] = [
            ("MDAXMLSetWorkingMode", (IMAGE_SERVER_ON,)),
            ("MDAXMLSetProgram", (0, 0, LIVE_IMAGE_PROGRAM)),
            ("MDAXMLSetTrigger", (0, 0, SOFTWARE_TRIGGER)),
        ]
        if cfg.apply_settings:
            calls += [
                ("MDAXMLSetFrontendData", fe.frontend_args()),
                ("MDAXMLSetMedianFilterStatus", (int(fe.median_filter),)),
                ("MDAXMLSetMeanFilterStatus", (int(fe.mean_filter),)),
                ("MDAXMLSetAverageDetermination", (0, 0, fe.average_determination)),
            ]
        reported: int | None = None
        for method, args in calls:
            try:
                reply = rpc.call(method, *args)
            except CameraReplyError as err:
                raise CameraInitError(f"camera {self.address} refused a setting: {err}") from err
            if method == "MDAXMLSetWorkingMode" and len(reply) > 1 and isinstance(reply[1], int):
                reported = reply[1]
        if reported is not None and reported != cfg.data_port:
            logger.warning(
                "camera %s reports image port %s; using the configured %s",
                self.address,
                reported,
                cfg.data_port,
            )
        return reported

    def _verify(self, settings: dict[str, int]) -> None:
        """Compare what the camera reads back with what it was told (where it tells)."""
        fe = self.config.frontend
        wanted = {"trigger_mode": SOFTWARE_TRIGGER, "program": LIVE_IMAGE_PROGRAM}
        if self.config.apply_settings:
            wanted |= {
                "modulation": fe.modulation,
                "sampling_mode": fe.sampling_mode,
                "integration_time_1": fe.integration_time_1,
                "integration_time_2": fe.integration_time_2,
                "inter_frame_mute": fe.inter_frame_mute,
                "median_filter": int(fe.median_filter),
                "mean_filter": int(fe.mean_filter),
                "average_determination": fe.average_determination,
            }
        wrong = [
            f"{key} = {settings[key]} (set {value})"
            for key, value in wanted.items()
            if key in settings and settings[key] != value
        ]
        if wrong:
            raise CameraInitError(
                f"camera {self.address} did not take the settings; read back: " + ", ".join(wrong)
            )

    def _grab_once(self, session: _Session) -> Frame:
        cfg = self.config
        if session.channel is None or not session.channel.is_open:
            session.channel = ImageChannel(cfg.host, cfg.data_port, cfg.xmlrpc_timeout_s)
        session.rpc.call("MDAXMLTriggerImage")
        blocks = session.channel.fetch(self._letters, cfg.fresh_frames, cfg.frame_timeout_s)
        counter = int(blocks[codec.ImageType.DISTANCE].header.version)
        source = f"<o3d201 {cfg.host} frame {counter}>"
        if cfg.check_frame_counter:
            codec.check_same_frame(blocks, source)
        return codec.assemble_frame(
            {kind: b.pixels for kind, b in blocks.items()}, cfg.axis_map, source
        )

    # ------------------------------------------------------------------ keeper

    def _keep(self) -> None:
        """Heartbeat while connected; reconnect with backoff while not. Never raises."""
        cfg = self.config
        pause = cfg.reconnect_backoff_s
        wait = cfg.heartbeat_period_s
        while not self._stop.wait(wait):
            session = self._session
            if session is not None and session.lost is None:
                wait = cfg.heartbeat_period_s
                if cfg.heartbeat:
                    try:
                        session.rpc.call("MDAXMLHeartbeat")
                    except CameraError as err:
                        logger.warning("camera %s: heartbeat failed: %s", self.address, err)
                        session.lost = self.last_error = err
                        wait = 0.0
                continue
            wait = pause
            if not self._lock.acquire(blocking=False):
                continue  # a grab is under way and reconnects by itself
            try:
                if self._stop.is_set():
                    break
                self._usable_session()
                pause = cfg.reconnect_backoff_s
                wait = cfg.heartbeat_period_s
            except EdgeError as err:
                self.last_error = err
                logger.warning(
                    "camera %s: reconnection failed: %s; next try in %.2f s",
                    self.address,
                    err,
                    pause,
                )
                pause = min(2 * pause, cfg.reconnect_backoff_max_s)
            except Exception:  # a bug: log it, keep the heartbeat alive
                logger.exception("camera %s: keeper error", self.address)
            finally:
                self._lock.release()


def handshake(
    rpc: RpcClient, cfg: CameraConfig, watchdog: bool, clear_stale: bool = True
) -> tuple[str, str, str]:
    """``MDAXMLConnectCP``; ``(client_ip, firmware, device)``.

    ``clear_stale`` first sends ``MDAXMLDisconnectCP`` with our address, which
    ends a session this machine left behind (after a crash), and also one
    another program on this machine holds.
    """
    client_ip = cfg.client_ip or local_address(cfg.host, cfg.xmlrpc_port)
    if clear_stale:
        try:
            rpc.call("MDAXMLDisconnectCP", client_ip)
        except CameraReplyError as err:
            logger.debug("MDAXMLDisconnectCP before connecting: %s", err)  # no session: fine
    reply = rpc.call("MDAXMLConnectCP", client_ip, int(watchdog))
    firmware = str(reply[1]) if len(reply) > 1 else "?"
    device = str(reply[2]) if len(reply) > 2 else "?"
    return client_ip, firmware, device


def read_settings(rpc: RpcClient) -> tuple[dict[str, int], tuple[str, ...]]:
    """The camera's current settings by name, and notes on what it would not tell."""
    settings: dict[str, int] = {}
    notes: list[str] = []
    readers = {
        "MDAXMLGetFrontendData": {
            "modulation": 2,
            "sampling_mode": 3,
            "integration_time_1": 5,
            "integration_time_2": 6,
            "inter_frame_mute": 8,
        },
        "MDAXMLGetProgram": {"program": 1},
        "MDAXMLGetTrigger": {"trigger_mode": 1},
        "MDAXMLGetWorkingMode": {"working_mode": 1},
        "MDAXMLGetMedianFilterStatus": {"median_filter": 1},
        "MDAXMLGetMeanFilterStatus": {"mean_filter": 1},
        "MDAXMLGetAverageDetermination": {"average_determination": 1},
    }
    for method, fields in readers.items():
        try:
            reply = rpc.call(method)
        except CameraReplyError as err:
            notes.append(str(err))
            continue
        for name, index in fields.items():
            if index < len(reply) and isinstance(reply[index], int | float):
                settings[name] = int(reply[index])
            else:
                notes.append(f"{method}: reply {reply!r} has no {name} at element {index}")
    return settings, tuple(notes)


def query_info(config: CameraConfig) -> CameraInfo:
    """Connect without the watchdog, read everything, disconnect; changes no setting.

    One attempt, and no ``MDAXMLDisconnectCP`` first: a running appliance's
    session (even one on this machine) is left alone and this fails with -120.

    Raises
    ------
    CameraInitError
        No session (another client holds the camera, or it does not answer).
    """
    address = f"{config.host}:{config.xmlrpc_port}"
    rpc = RpcClient(config.host, config.xmlrpc_port, config.xmlrpc_timeout_s)
    client_ip = ""
    try:
        client_ip, firmware, device = handshake(rpc, config, watchdog=False, clear_stale=False)
        settings, notes = read_settings(rpc)
        try:
            methods = rpc.call_raw("system.listMethods")
        except CameraReplyError as err:
            methods, notes = [], (*notes, str(err))
    except CameraError as err:
        raise CameraInitError(f"camera {address}: {err}") from err
    finally:
        if client_ip:
            disconnect(rpc, client_ip)
        rpc.close()
    listed = tuple(str(m) for m in methods) if isinstance(methods, list) else ()
    return CameraInfo(device, firmware, address, settings, None, listed, notes)


def disconnect(rpc: RpcClient, client_ip: str) -> None:
    """``MDAXMLDisconnectCP``, best effort: a camera that is gone is not an error here."""
    try:
        rpc.call("MDAXMLDisconnectCP", client_ip)
    except CameraError as err:
        logger.info("MDAXMLDisconnectCP on %s: %s", rpc.address, err)


def local_address(host: str, port: int) -> str:
    """This machine's address on the route to ``host`` (no packet is sent)."""
    try:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
            probe.connect((host, port))
            return str(probe.getsockname()[0])
    except OSError as err:
        raise CameraError(f"camera {host}: no route to it ({err}); set client_ip") from err
