"""systemd's notify protocol, through our own socket code and through systemd-python."""

from __future__ import annotations

import os
import socket
from collections.abc import Iterator
from pathlib import Path

import pytest

from edge import notify
from edge.notify import Notifier


@pytest.fixture
def listener(tmp_path: Path) -> Iterator[socket.socket]:
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(str(tmp_path / "notify"))
    sock.settimeout(2.0)
    yield sock
    sock.close()


def received(sock: socket.socket) -> list[str]:
    return sock.recv(4096).decode().split("\n")


def test_fallback_sends_the_protocol_fields(listener: socket.socket) -> None:
    env = {"NOTIFY_SOCKET": listener.getsockname(), "WATCHDOG_USEC": "4000000"}
    n = Notifier(env, use_library=False)
    assert n.via == "notify socket" and n.watchdog_period_s == 2.0
    assert n.ready("3 cycles")
    assert received(listener) == ["READY=1", "STATUS=3 cycles"]
    assert n.watchdog()
    assert received(listener) == ["WATCHDOG=1"]
    assert n.extend_timeout(300, "compiling")
    assert received(listener) == ["EXTEND_TIMEOUT_USEC=300000000", "STATUS=compiling"]
    assert n.stopping()
    assert received(listener) == ["STOPPING=1"]


def test_abstract_socket_address() -> None:
    name = f"edge-test-{os.getpid()}"
    with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM) as sock:
        sock.bind("\0" + name)
        sock.settimeout(2.0)
        assert Notifier({"NOTIFY_SOCKET": "@" + name}, use_library=False).status("hello")
        assert received(sock) == ["STATUS=hello"]


def test_watchdog_only_when_asked_for_this_process(listener: socket.socket) -> None:
    address = listener.getsockname()
    assert not Notifier({"NOTIFY_SOCKET": address}, use_library=False).watchdog()
    other = {"NOTIFY_SOCKET": address, "WATCHDOG_USEC": "1000000", "WATCHDOG_PID": "1"}
    assert Notifier(other, use_library=False).watchdog_period_s is None
    mine = dict(other, WATCHDOG_PID=str(os.getpid()))
    assert Notifier(mine, use_library=False).watchdog()
    assert received(listener) == ["WATCHDOG=1"]


def test_outside_systemd_nothing_is_sent() -> None:
    n = Notifier({}, use_library=False)
    assert not n.enabled and n.via == "none"
    assert not n.ready() and not n.watchdog() and not n.stopping()


def test_a_gone_manager_is_a_warning_not_a_crash(tmp_path: Path) -> None:
    n = Notifier({"NOTIFY_SOCKET": str(tmp_path / "nobody")}, use_library=False)
    assert not n.ready()


def test_through_systemd_python(listener: socket.socket, monkeypatch: pytest.MonkeyPatch) -> None:
    if notify._sd_daemon is None:
        if os.environ.get("CI"):
            pytest.fail("systemd-python is not installed (.ci/run installs the systemd extra)")
        pytest.skip("systemd-python is not installed (pip install -e '.[systemd]')")
    monkeypatch.setenv("NOTIFY_SOCKET", listener.getsockname())
    monkeypatch.setenv("WATCHDOG_USEC", "2000000")
    monkeypatch.delenv("WATCHDOG_PID", raising=False)
    n = Notifier()
    assert n.via == "systemd-python"
    assert n.ready("up")
    assert received(listener) == ["READY=1", "STATUS=up"]
    assert n.watchdog()
    assert received(listener) == ["WATCHDOG=1"]
