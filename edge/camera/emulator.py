"""A protocol-faithful O3D201 on loopback: XML-RPC server, image server, fault injection.

It speaks the wire protocol of ``shared/protocols/o3d201.md``: XML-RPC on one
port (``/RPC2`` or ``/``, server ``XMLRPC++ 0.7``, every reply an array led by
a return code, unknown methods fault -1), and the image channel on another
(one block per letter, big-endian float32, 94- or 103-float headers). One
client at a time: ``MDAXMLConnectCP`` answers ``[-120]`` while a session is
up. With the watchdog flag, a session whose ``MDAXMLHeartbeat`` lapses for
``heartbeat_timeout_s`` is dropped, its image connection closed. In
software-trigger mode each ``MDAXMLTriggerImage`` captures a new frame, and an
upper-case letter waits for one.

Frames come from whoever starts it: a callable ``frames(n) -> Frame`` (the CLI
wires the simulator; :class:`~edge.camera.replay.FrameFolder` serves
recordings). It never imports :mod:`edge.sim`.

Everything runs in one thread around a selector, so nothing here blocks
without a bound and :meth:`CameraEmulator.close` always returns. Return codes
the public sources do not document are the emulator's own:
:data:`NO_SESSION`, :data:`BAD_ARGUMENT`, :data:`NO_IMAGE`.
"""

from __future__ import annotations

import collections
import logging
import selectors
import socket
import threading
import time
import xmlrpc.client
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any
from xmlrpc.server import SimpleXMLRPCRequestHandler, SimpleXMLRPCServer

import numpy as np

from edge.camera import codec
from edge.errors import DeviceInitError, EdgeError
from edge.frame import Frame

logger = logging.getLogger(__name__)

ALREADY_CONNECTED = -120
NO_SESSION = -100  # emulator's own: a call that needs a session, without one
BAD_ARGUMENT = -101  # emulator's own: a value out of range
NO_IMAGE = -102  # emulator's own: the frame source failed
UNKNOWN_METHOD_FAULT = -1
INJECTED_FAULT = -9  # the fault code of Fault.XMLRPC_FAULT
INVALID_IMAGE_ERROR = 3  # ErrorCode of a block sent with Fault.INVALID_IMAGE
TRUNCATE_BYTES = 800  # pixel bytes left out by Fault.TRUNCATED_BLOCK
HEADER_SIZE_LIE = 36  # bytes Fault.WRONG_HEADER_SIZE adds to HeaderSize
SPEED_OF_LIGHT = 299_792_458.0
MODULATION_HZ = {0: 23.0e6, 1: 20.4e6, 2: 20.6e6, 3: 2.6e6}  # 3: the two channels' beat
POLL_S = 0.02
SEND_TIMEOUT_S = 2.0
FACTORY_FRONTEND = (0, 1, 0, 0, 500, 1500, 20, 20)

FrameSource = Callable[[int], Frame]


class Fault(StrEnum):
    """Faults :meth:`CameraEmulator.inject` can arm (the CLI takes the values)."""

    CLOSE_MID_BLOCK = "close-mid-block"  # send half of a block, then close the image connection
    STALL = "stall"  # stop answering image requests on this connection
    TRUNCATED_BLOCK = "truncated-block"  # a block 800 pixel bytes short, then the next one
    WRONG_HEADER_SIZE = "wrong-header-size"  # HeaderSize says 36 bytes more than sent
    INVALID_IMAGE = "invalid-image"  # ValidImage = 0, ErrorCode = 3
    XMLRPC_FAULT = "xmlrpc-fault"  # an XML-RPC call answers with fault -9
    XMLRPC_STALL = "xmlrpc-stall"  # an XML-RPC call is answered only after stall_s


BLOCK_FAULTS = (
    Fault.CLOSE_MID_BLOCK,
    Fault.STALL,
    Fault.TRUNCATED_BLOCK,
    Fault.WRONG_HEADER_SIZE,
    Fault.INVALID_IMAGE,
)
CALL_FAULTS = (Fault.XMLRPC_FAULT, Fault.XMLRPC_STALL)


@dataclass
class _Armed:
    remaining: int | None  # None: until cleared
    method: str | None = None  # call faults: only this method (None: any)


@dataclass
class _Session:
    client_ip: str
    watchdog: bool
    last_heartbeat: float


@dataclass
class _ImageClient:
    sock: socket.socket
    pending: bytearray = field(default_factory=bytearray)
    stalled: bool = False


class _Handler(SimpleXMLRPCRequestHandler):
    rpc_paths = ("/", "/RPC2")
    server_version = "XMLRPC++ 0.7"
    sys_version = ""
    timeout = 2.0  # a client that connects and sends nothing cannot hold the emulator

    def version_string(self) -> str:
        return self.server_version

    def log_message(self, format: str, *args: Any) -> None:  # noqa: A002 (stdlib signature)
        logger.debug("xmlrpc %s: " + format, self.client_address[0], *args)


class _Server(SimpleXMLRPCServer):
    allow_reuse_address = True
    request_queue_size = 16

    def handle_error(self, request: Any, client_address: Any) -> None:
        logger.debug("xmlrpc request from %s failed", client_address, exc_info=True)


class CameraEmulator:
    """An O3D201 on ``host`` serving ``frames``; start with :meth:`start` or ``with``.

    Parameters
    ----------
    frames
        ``frames(n)`` returns the n-th frame to capture (n = 0, 1, ...);
        64 x 50 frames in the spec's camera frame.
    host, xmlrpc_port, data_port
        Where to listen; port 0 picks a free port (read :attr:`xmlrpc_port`
        and :attr:`data_port` after :meth:`start`).
    header_floats
        94 (most firmware) or 103 floats per block header.
    heartbeat_timeout_s
        A watchdog session without ``MDAXMLHeartbeat`` for this long is dropped.
    axis_map
        The camera's axes as the driver's ``axis_map`` would undo them
        (default: the camera's x/y/z are the spec's).
    stall_s
        How long :attr:`Fault.XMLRPC_STALL` holds a call.
    """

    def __init__(
        self,
        frames: FrameSource,
        *,
        host: str = "127.0.0.1",
        xmlrpc_port: int = 0,
        data_port: int = 0,
        header_floats: int = 94,
        heartbeat_timeout_s: float = 10.0,
        axis_map: tuple[str, str, str] = ("x", "y", "z"),
        device: str = "O3D201AB",
        firmware: str = "4041",
        stall_s: float = 5.0,
    ) -> None:
        codec.make_header(codec.ImageType.DISTANCE, header_floats)  # validates header_floats
        codec.parse_axis_map(axis_map)
        self.host = host
        self.xmlrpc_port = xmlrpc_port
        self.data_port = data_port
        self.header_floats = header_floats
        self.heartbeat_timeout_s = heartbeat_timeout_s
        self.axis_map = axis_map
        self.device = device
        self.firmware = firmware
        self.stall_s = stall_s
        self.calls: collections.Counter[str] = collections.Counter()  # XML-RPC calls by method
        self.served: collections.deque[Frame] = collections.deque(maxlen=64)  # captured frames
        self._frames = frames
        self._faults: dict[Fault, _Armed] = {}
        self._faults_lock = threading.Lock()
        self._reboot_request: float | None = None
        self._down_until: float | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._selector = selectors.DefaultSelector()
        self._rpc_server: _Server | None = None
        self._listener: socket.socket | None = None
        self._client: _ImageClient | None = None
        self._session: _Session | None = None
        self._started = time.monotonic()
        self._reset_state()
        self._methods: dict[str, Callable[..., list[Any]]] = {
            "MDAXMLConnectCP": self._connect,
            "MDAXMLDisconnectCP": self._disconnect,
            "MDAXMLHeartbeat": self._heartbeat,
            "MDAXMLSetWorkingMode": self._set_working_mode,
            "MDAXMLGetWorkingMode": lambda: [0, self._working_mode],
            "MDAXMLGetTCPPortCP": lambda: [0, self.data_port],
            "MDAXMLSetProgram": self._setter("_program", lambda v: v >= 0, arity=3),
            "MDAXMLGetProgram": lambda: [0, self._program],
            "MDAXMLSetTrigger": self._setter("_trigger_mode", lambda v: v in (3, 4), arity=3),
            "MDAXMLGetTrigger": lambda: [0, self._trigger_mode],
            "MDAXMLSetFrontendData": self._set_frontend,
            "MDAXMLGetFrontendData": lambda: [0, *self._frontend],
            "MDAXMLSetMedianFilterStatus": self._setter("_median", lambda v: v in (0, 1), arity=1),
            "MDAXMLGetMedianFilterStatus": lambda: [0, self._median],
            "MDAXMLSetMeanFilterStatus": self._setter("_mean", lambda v: v in (0, 1), arity=1),
            "MDAXMLGetMeanFilterStatus": lambda: [0, self._mean],
            "MDAXMLSetAverageDetermination": self._setter(
                "_average", lambda v: 1 <= v <= 100, arity=3
            ),
            "MDAXMLGetAverageDetermination": lambda: [0, self._average],
            "MDAXMLTriggerImage": self._trigger,
        }

    # ------------------------------------------------------------------ control

    @property
    def address(self) -> str:
        return f"{self.host}:{self.xmlrpc_port}"

    @property
    def session_ip(self) -> str | None:
        """The connected client's IP (as it gave it), or ``None``."""
        session = self._session
        return session.client_ip if session is not None else None

    def start(self) -> CameraEmulator:
        """Listen on both ports and serve in a background thread; returns ``self``."""
        if self._thread is not None:
            return self
        self._listen()
        self._thread = threading.Thread(target=self._run, name="edge-camera-emulator", daemon=True)
        self._thread.start()
        logger.info(
            "camera emulator: XML-RPC on %s:%d, images on %s:%d",
            self.host,
            self.xmlrpc_port,
            self.host,
            self.data_port,
        )
        return self

    def inject(self, fault: Fault | str, times: int | None = 1, method: str | None = None) -> None:
        """Arm ``fault`` for the next ``times`` blocks or calls (``None``: until cleared).

        ``method`` limits a call fault to one XML-RPC method.
        """
        fault = Fault(fault)
        if method is not None and fault not in CALL_FAULTS:
            raise ValueError(f"{fault.value}: only XML-RPC faults take a method")
        if times is not None and times < 1:
            raise ValueError(f"times must be at least 1 (or None), got {times}")
        with self._faults_lock:
            self._faults[fault] = _Armed(times, method)

    def clear_faults(self) -> None:
        with self._faults_lock:
            self._faults.clear()

    def reboot(self, down_s: float) -> None:
        """Act as if power-cycled: drop everything, refuse connections for ``down_s`` seconds."""
        self._reboot_request = down_s

    def close(self) -> None:
        """Stop serving and close every socket; idempotent."""
        self._stop.set()
        thread, self._thread = self._thread, None
        if thread is not None:
            thread.join(5.0 + self.stall_s)
            if thread.is_alive():
                logger.error("camera emulator thread did not stop")
        self._unlisten()
        self._selector.close()

    def __enter__(self) -> CameraEmulator:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------ loop

    def _run(self) -> None:
        try:
            while not self._stop.is_set():
                self._housekeeping()
                for key, _ in self._selector.select(POLL_S):
                    if key.data == "rpc" and self._rpc_server is not None:
                        self._rpc_server.handle_request()
                    elif key.data == "listen":
                        self._accept()
                    elif key.data == "client":
                        self._receive()
                self._answer_letters()
        except Exception:  # a bug: say so, do not hang the tests
            logger.exception("camera emulator stopped by an error")
        finally:
            self._unlisten()

    def _housekeeping(self) -> None:
        now = time.monotonic()
        if self._reboot_request is not None:
            down_s, self._reboot_request = self._reboot_request, None
            logger.info("camera emulator: rebooting, down for %.2f s", down_s)
            self._unlisten()
            self._reset_state()
            self._down_until = now + down_s
        if self._down_until is not None and now >= self._down_until:
            try:
                self._listen()
                self._down_until = None
                logger.info("camera emulator: back up")
            except DeviceInitError as err:
                logger.warning("%s; retrying", err)
                self._down_until = now + 0.2
        session = self._session
        if (
            session is not None
            and session.watchdog
            and now - session.last_heartbeat > self.heartbeat_timeout_s
        ):
            logger.info(
                "camera emulator: heartbeat of %s lapsed, session dropped", session.client_ip
            )
            self._end_session()

    def _listen(self) -> None:
        try:
            server = _Server(
                (self.host, self.xmlrpc_port), requestHandler=_Handler, logRequests=False
            )
        except OSError as err:
            raise DeviceInitError(
                f"camera emulator: cannot listen on {self.host}:{self.xmlrpc_port}: {err}"
            ) from err
        server.timeout = 0
        server.register_introspection_functions()
        server.register_instance(_Dispatcher(self))
        try:
            listener = socket.create_server((self.host, self.data_port), reuse_port=False)
        except OSError as err:
            server.server_close()
            raise DeviceInitError(
                f"camera emulator: cannot listen on {self.host}:{self.data_port}: {err}"
            ) from err
        listener.setblocking(False)
        self.xmlrpc_port = server.server_address[1]
        self.data_port = listener.getsockname()[1]
        self._rpc_server, self._listener = server, listener
        self._selector.register(server.socket, selectors.EVENT_READ, "rpc")
        self._selector.register(listener, selectors.EVENT_READ, "listen")

    def _unlisten(self) -> None:
        self._drop_client()
        server, self._rpc_server = self._rpc_server, None
        listener, self._listener = self._listener, None
        for sock in (server.socket if server else None, listener):
            if sock is not None and sock.fileno() >= 0:
                self._selector.unregister(sock)
        if server is not None:
            server.server_close()
        if listener is not None:
            listener.close()

    def _reset_state(self) -> None:
        self._end_session()
        self._program = 0
        self._trigger_mode = 3
        self._frontend = list(FACTORY_FRONTEND)
        self._median = self._mean = 0
        self._average = 1
        self._counter = 0
        self._images: dict[codec.ImageType, np.ndarray] | None = None
        self._fresh = False
        self._captured_at = 0.0

    def _end_session(self) -> None:
        self._session = None
        self._working_mode = 0
        self._drop_client()

    # ------------------------------------------------------------------ image channel

    def _accept(self) -> None:
        assert self._listener is not None
        try:
            sock, peer = self._listener.accept()
        except OSError:
            return
        if self._client is not None or self._session is None or self._working_mode != 1:
            logger.info(
                "camera emulator: image connection from %s refused (%s)",
                peer,
                "one at a time" if self._client else "no session with image server on",
            )
            sock.close()
            return
        sock.setblocking(False)
        self._client = _ImageClient(sock)
        self._selector.register(sock, selectors.EVENT_READ, "client")

    def _receive(self) -> None:
        client = self._client
        if client is None:
            return
        try:
            data = client.sock.recv(4096)
        except BlockingIOError:
            return
        except OSError:
            data = b""
        if not data:
            self._drop_client()
        elif not client.stalled:
            client.pending += data

    def _drop_client(self) -> None:
        client, self._client = self._client, None
        if client is not None:
            self._selector.unregister(client.sock)
            client.sock.close()

    def _answer_letters(self) -> None:
        """Serve requested letters in order, while the frame they need is there."""
        while self._client is not None and self._client.pending and not self._client.stalled:
            client = self._client
            letter = chr(client.pending[0])
            if letter == codec.QUIT.decode():
                self._drop_client()
                return
            kind = codec.LETTERS.get(letter.lower())
            if kind is None:
                logger.info("camera emulator: ignoring request byte %r", letter)
                del client.pending[0]
                continue
            if not self._frame_ready(fresh=letter.isupper()):
                return  # wait for MDAXMLTriggerImage
            del client.pending[0]
            self._send_block(client, kind)

    def _frame_ready(self, fresh: bool) -> bool:
        if self._trigger_mode == 4:
            if fresh and not self._fresh:
                return False
            if fresh:
                self._fresh = False
            return self._images is not None
        if fresh or self._images is None:
            return self._capture()
        return True

    def _send_block(self, client: _ImageClient, kind: codec.ImageType) -> None:
        assert self._images is not None
        fault = self._take(BLOCK_FAULTS)
        fields = self._header_fields()
        header_floats = self.header_floats
        if fault is Fault.WRONG_HEADER_SIZE:
            fields["header_size"] = header_floats * codec.WORD + HEADER_SIZE_LIE
        elif fault is Fault.INVALID_IMAGE:
            fields.update(valid_image=0, error_code=INVALID_IMAGE_ERROR)
        elif fault is Fault.STALL:
            logger.info("camera emulator: stalling the image connection (injected)")
            client.stalled = True
            client.pending.clear()
            return
        data = codec.encode_block(
            codec.make_header(kind, header_floats, **fields), self._images[kind]
        )
        if fault is Fault.TRUNCATED_BLOCK:
            data = data[:-TRUNCATE_BYTES]
        elif fault is Fault.CLOSE_MID_BLOCK:
            data = data[: len(data) // 2]
        try:
            client.sock.settimeout(SEND_TIMEOUT_S)
            client.sock.sendall(data)
            client.sock.setblocking(False)
        except OSError as err:
            logger.info("camera emulator: image client gone: %s", err)
            self._drop_client()
            return
        if fault is Fault.CLOSE_MID_BLOCK:
            logger.info("camera emulator: closed the image connection mid-block (injected)")
            self._drop_client()

    def _header_fields(self) -> dict[str, float]:
        fe = self._frontend
        stamp = self._captured_at - self._started
        return {
            "version": float(self._counter),
            "sampling_mode": fe[2],
            "illu_mode": 3,
            "frequency_mode": fe[1],
            "unambiguous_range": SPEED_OF_LIGHT / 2 / MODULATION_HZ[fe[1]],
            "evaluation_time_ms": 40.0,
            "integration_time_0": fe[4],
            "integration_time_1": fe[5],
            "timestamp_s": float(int(stamp)),
            "timestamp_us": float(int(stamp % 1 * 1e6)),
            "median_filter": self._median,
            "mean_filter": self._mean,
            "trigger_mode": self._trigger_mode,
            "inter_frame_mute": fe[7],
        }

    def _capture(self) -> bool:
        try:
            frame = self._frames(self._counter)
            images = codec.frame_images(frame, self.axis_map)
        except (EdgeError, ValueError, OSError) as err:
            logger.error("camera emulator: frame source failed: %s", err)
            return False
        self._counter += 1
        self._images = images
        self._captured_at = time.monotonic()
        self.served.append(frame)
        return True

    # ------------------------------------------------------------------ XML-RPC

    def _take(self, faults: tuple[Fault, ...], method: str | None = None) -> Fault | None:
        """The first armed fault among ``faults`` that applies, counted down."""
        with self._faults_lock:
            for fault in faults:
                armed = self._faults.get(fault)
                if armed is None or (armed.method is not None and armed.method != method):
                    continue
                if armed.remaining is not None:
                    armed.remaining -= 1
                    if armed.remaining <= 0:
                        del self._faults[fault]
                return fault
        return None

    def dispatch(self, method: str, params: tuple[Any, ...]) -> list[Any]:
        """Answer one XML-RPC call (the server's dispatcher calls this)."""
        self.calls[method] += 1
        fault = self._take(CALL_FAULTS, method)
        if fault is Fault.XMLRPC_FAULT:
            raise xmlrpc.client.Fault(INJECTED_FAULT, f"injected fault in {method}")
        if fault is Fault.XMLRPC_STALL:
            logger.info("camera emulator: holding %s for %.2f s (injected)", method, self.stall_s)
            self._stop.wait(self.stall_s)
        handler = self._methods.get(method)
        if handler is None:
            raise xmlrpc.client.Fault(UNKNOWN_METHOD_FAULT, "unknown method name")
        try:
            return handler(*params)
        except TypeError as err:
            raise xmlrpc.client.Fault(BAD_ARGUMENT, f"{method}: wrong arguments ({err})") from err

    def list_methods(self) -> list[str]:
        return sorted(self._methods)

    def _connect(self, client_ip: str, watchdog: int) -> list[Any]:
        if self._session is not None:
            return [ALREADY_CONNECTED]
        self._session = _Session(str(client_ip), bool(watchdog), time.monotonic())
        logger.info("camera emulator: session for %s (watchdog %s)", client_ip, bool(watchdog))
        return [0, self.firmware, self.device]

    def _disconnect(self, client_ip: str) -> list[Any]:
        if self._session is not None and self._session.client_ip == client_ip:
            logger.info("camera emulator: %s disconnected", client_ip)
            self._end_session()
        return [0]

    def _heartbeat(self) -> list[Any]:
        if self._session is None:
            return [NO_SESSION]
        self._session.last_heartbeat = time.monotonic()
        return [0]

    def _set_working_mode(self, mode: int) -> list[Any]:
        if self._session is None:
            return [NO_SESSION]
        if mode not in (0, 1):
            return [BAD_ARGUMENT]
        self._working_mode = mode
        if mode == 0:
            self._drop_client()
        return [0, self.data_port]

    def _setter(
        self, attribute: str, ok: Callable[[int], bool], arity: int
    ) -> Callable[..., list[Any]]:
        """A ``Set...`` method storing its last argument (``(0, 0, value)`` or ``(value)``)."""

        def set_value(*args: int) -> list[Any]:
            if len(args) != arity:
                raise TypeError(f"takes {arity} argument(s), got {len(args)}")
            if self._session is None:
                return [NO_SESSION]
            if not isinstance(args[-1], int) or not ok(args[-1]):
                return [BAD_ARGUMENT]
            setattr(self, attribute, args[-1])
            return [0]

        return set_value

    def _set_frontend(self, *values: int) -> list[Any]:
        if len(values) != 8:
            raise TypeError(f"takes 8 arguments, got {len(values)}")
        if self._session is None:
            return [NO_SESSION]
        _, mod, sampling, _, int1, int2, _, mute = values
        if not (
            mod in MODULATION_HZ
            and sampling in (0, 1)
            and 1 <= int1 <= 10000
            and 1 <= int2 <= 10000
            and 0 <= mute <= 1000
        ):
            return [BAD_ARGUMENT]
        self._frontend = list(values)
        return [0]

    def _trigger(self) -> list[Any]:
        if self._session is None:
            return [NO_SESSION]
        if self._trigger_mode != 4 or not self._capture():
            return [NO_IMAGE]
        self._fresh = True
        return [0]


class _Dispatcher:
    """What ``SimpleXMLRPCServer.register_instance`` calls into."""

    def __init__(self, emulator: CameraEmulator) -> None:
        self._emulator = emulator

    def _dispatch(self, method: str, params: tuple[Any, ...]) -> list[Any]:
        return self._emulator.dispatch(method, params)

    def _listMethods(self) -> list[str]:  # noqa: N802 (the stdlib's name)
        return self._emulator.list_methods()
