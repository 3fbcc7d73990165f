"""XML-RPC calls to the camera: one timeout per call, return codes checked, errors translated.

Every O3D2xx reply is an array whose element 0 is the return code (0 = OK).
A non-zero code or an XML-RPC fault becomes :class:`~edge.errors.CameraReplyError`
naming the method and the code; no answer in time becomes
:class:`~edge.errors.CameraTimeoutError`; a refused, reset or garbled
connection becomes :class:`~edge.errors.CameraError`. Nothing from
``xmlrpc`` or ``http`` leaves this module.
"""

from __future__ import annotations

import http.client
import logging
import threading
import xml.parsers.expat
import xmlrpc.client
from typing import Any

from edge.errors import CameraError, CameraReplyError, CameraTimeoutError

logger = logging.getLogger(__name__)

RETURN_CODES = {-120: "already connected: another client holds the camera's session"}


class _TimeoutTransport(xmlrpc.client.Transport):
    """The stdlib transport with a socket timeout on every connection it opens."""

    def __init__(self, timeout_s: float) -> None:
        super().__init__()
        self.timeout_s = timeout_s

    def make_connection(self, host: Any) -> http.client.HTTPConnection:
        conn = super().make_connection(host)
        conn.timeout = self.timeout_s
        return conn


class RpcClient:
    """The camera's XML-RPC interface at ``http://host:port/RPC2``; safe to share between threads.

    Parameters
    ----------
    host, port
        The camera's address and XML-RPC port (8080).
    timeout_s
        Upper bound for connecting and for each wait on the socket in one call.
    """

    def __init__(self, host: str, port: int, timeout_s: float) -> None:
        self.address = f"{host}:{port}"
        self.timeout_s = timeout_s
        self._transport = _TimeoutTransport(timeout_s)
        self._proxy = xmlrpc.client.ServerProxy(
            f"http://{self.address}/RPC2", transport=self._transport
        )
        self._lock = threading.Lock()

    def call(self, method: str, *args: Any) -> list[Any]:
        """Call ``method``; return the reply array (code 0 first) or raise.

        Raises
        ------
        CameraReplyError
            XML-RPC fault or a non-zero return code.
        CameraTimeoutError
            No answer within the timeout.
        CameraError
            Connection refused, reset or closed, or a reply that is not XML-RPC.
        """
        reply = self.call_raw(method, *args)
        if not isinstance(reply, list) or not reply or not isinstance(reply[0], int):
            raise CameraError(
                f"{method} on {self.address}: reply {reply!r} is not an array "
                f"starting with a return code"
            )
        code = reply[0]
        if code != 0:
            meaning = f" ({RETURN_CODES[code]})" if code in RETURN_CODES else ""
            raise CameraReplyError(
                f"{method} on {self.address} returned {code}{meaning}", method=method, code=code
            )
        return reply

    def call_raw(self, method: str, *args: Any) -> Any:
        """Call ``method`` and return its reply unchecked (for ``system.listMethods``)."""
        logger.debug("%s %s%r", self.address, method, args)
        with self._lock:
            try:
                return getattr(self._proxy, method)(*args)
            except xmlrpc.client.Fault as err:
                raise CameraReplyError(
                    f"{method} on {self.address}: XML-RPC fault {err.faultCode} "
                    f"({err.faultString})",
                    method=method,
                    code=err.faultCode,
                ) from err
            except TimeoutError as err:
                self._transport.close()  # a late answer must not be read as the next one
                raise CameraTimeoutError(
                    f"{method} on {self.address}: no answer within {self.timeout_s:g} s"
                ) from err
            except (
                OSError,
                http.client.HTTPException,
                xmlrpc.client.Error,
                xml.parsers.expat.ExpatError,
                ValueError,
            ) as err:
                self._transport.close()
                raise CameraError(f"{method} on {self.address}: {_describe(err)}") from err

    def close(self) -> None:
        """Close the HTTP connection (idempotent)."""
        with self._lock:
            self._transport.close()


def _describe(err: BaseException) -> str:
    if isinstance(err, ConnectionRefusedError):
        return "connection refused (camera off, rebooting or wrong port)"
    if isinstance(err, xmlrpc.client.ProtocolError):
        return f"HTTP {err.errcode} {err.errmsg}"
    if isinstance(err, xml.parsers.expat.ExpatError | xmlrpc.client.ResponseError | ValueError):
        return f"reply is not XML-RPC ({err})"
    return f"{type(err).__name__}: {err}" if str(err) else type(err).__name__
