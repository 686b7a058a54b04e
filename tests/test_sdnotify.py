"""sd_notify speaks to a bound AF_UNIX datagram socket; READY, WATCHDOG, STOPPING from the daemon."""

from __future__ import annotations

import os
import socket
import time

from medportd.rt.sdnotify import SdNotifier


def _bound(tmp_path):
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    path = tmp_path / "notify.sock"
    sock.bind(str(path))
    sock.settimeout(10)
    return sock, path


def test_no_notify_socket_is_a_no_op():
    notifier = SdNotifier(environ={})
    assert not notifier.enabled
    notifier.ready()
    notifier.watchdog()
    notifier.stopping()


def test_messages_reach_the_socket(tmp_path):
    sock, path = _bound(tmp_path)
    notifier = SdNotifier(environ={"NOTIFY_SOCKET": str(path), "WATCHDOG_USEC": "2000000"})
    assert notifier.watchdog_interval_ns == 500_000_000
    notifier.ready()
    notifier.watchdog()
    notifier.stopping()
    assert [sock.recv(256) for _ in range(3)] == [b"READY=1", b"WATCHDOG=1", b"STOPPING=1"]


def test_abstract_namespace_address(tmp_path):
    name = f"medportd-test-{os.getpid()}"
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind("\0" + name)
    sock.settimeout(5)
    SdNotifier(environ={"NOTIFY_SOCKET": "@" + name}).ready()
    assert sock.recv(64) == b"READY=1"


def test_a_gone_socket_is_counted_not_raised(tmp_path):
    notifier = SdNotifier(environ={"NOTIFY_SOCKET": str(tmp_path / "absent.sock")})
    notifier.watchdog()
    assert notifier.dropped == 1


def test_daemon_says_ready_pings_the_watchdog_and_says_stopping(tmp_path, daemon):
    sock, path = _bound(tmp_path)
    d = daemon(env={"NOTIFY_SOCKET": str(path), "WATCHDOG_USEC": "400000"})
    messages = []
    deadline = time.monotonic() + 10
    while messages.count(b"WATCHDOG=1") < 3 and time.monotonic() < deadline:
        messages.append(sock.recv(256))
    rc, _, err = d.stop()
    assert rc == 0, err
    sock.settimeout(2)
    while True:
        try:
            messages.append(sock.recv(256))
        except TimeoutError:
            break
        if messages[-1] == b"STOPPING=1":
            break
    assert messages[0].startswith(b"READY=1")
    assert messages.count(b"WATCHDOG=1") >= 3
    assert messages[-1] == b"STOPPING=1"
