"""systemd's notify protocol: READY, STATUS, WATCHDOG, STOPPING.

Through systemd-python (``systemd.daemon.notify``) when it is installed (extra
``systemd``), otherwise by writing the same datagram to ``$NOTIFY_SOCKET``
ourselves (the protocol is one ``KEY=VALUE`` line per field on an
``AF_UNIX`` datagram socket; a leading ``@`` is the abstract namespace). Outside
systemd (no ``NOTIFY_SOCKET``) every call does nothing.

The watchdog is only fed by whoever can prove progress (see
:class:`edge.cell.Progress`); :attr:`Notifier.watchdog_period_s` says how often.
"""

from __future__ import annotations

import logging
import os
import socket
from collections.abc import Mapping

logger = logging.getLogger(__name__)

try:  # the optional extra: pip install 'edge[systemd]'
    from systemd import daemon as _sd_daemon
except ImportError:  # pragma: no cover - depends on the machine
    _sd_daemon = None


class Notifier:
    """Talks to the service manager named by the environment (``NOTIFY_SOCKET``)."""

    def __init__(self, env: Mapping[str, str] | None = None, use_library: bool = True) -> None:
        env = os.environ if env is None else env
        self.address = env.get("NOTIFY_SOCKET", "")
        self.use_library = use_library and _sd_daemon is not None and env is os.environ
        usec = env.get("WATCHDOG_USEC", "")
        pid = env.get("WATCHDOG_PID", "")
        enabled = usec.isdigit() and int(usec) > 0 and (not pid or pid == str(os.getpid()))
        # systemd's advice: ping at half the timeout or more often.
        self.watchdog_period_s: float | None = int(usec) / 2e6 if enabled else None

    @property
    def enabled(self) -> bool:
        return bool(self.address)

    @property
    def via(self) -> str:
        if not self.enabled:
            return "none"
        return "systemd-python" if self.use_library else "notify socket"

    def ready(self, status: str = "") -> bool:
        return self._send("READY=1", *([f"STATUS={status}"] if status else []))

    def status(self, status: str) -> bool:
        return self._send(f"STATUS={status}")

    def watchdog(self) -> bool:
        if self.watchdog_period_s is None:
            return False
        return self._send("WATCHDOG=1")

    def extend_timeout(self, seconds: float, status: str = "") -> bool:
        """Ask for ``seconds`` more of the start-up (or stop) timeout (``EXTEND_TIMEOUT_USEC``)."""
        return self._send(
            f"EXTEND_TIMEOUT_USEC={int(seconds * 1e6)}", *([f"STATUS={status}"] if status else [])
        )

    def stopping(self, status: str = "") -> bool:
        return self._send("STOPPING=1", *([f"STATUS={status}"] if status else []))

    def _send(self, *fields: str) -> bool:
        if not self.enabled:
            return False
        message = "\n".join(fields)
        try:
            if self.use_library:
                assert _sd_daemon is not None
                ok = bool(_sd_daemon.notify(message))
            else:
                ok = _send_datagram(self.address, message.encode())
        except OSError as err:
            logger.warning("notify %s failed: %s", fields[0], err)
            return False
        if ok and fields[0] != "WATCHDOG=1":
            logger.debug("notified %s", message.replace("\n", " "))
        return ok


def _send_datagram(address: str, data: bytes) -> bool:
    path = "\0" + address[1:] if address.startswith("@") else address
    with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC) as sock:
        sock.settimeout(1.0)
        sock.sendto(data, path)
    return True
