"""The control socket: protocol, bounded work, and abuse while the daemon runs."""

from __future__ import annotations

import dataclasses
import json
import socket
import time

import pytest

from medportd.config import Config
from medportd.devices.control import ControlServer, request


@pytest.fixture
def server(tmp_path):
    config = dataclasses.replace(Config().control, socket=str(tmp_path / "sub" / "c.sock"),
                                 max_clients=3, max_line_bytes=256, max_bytes_per_tick=1024)
    srv = ControlServer(config, lambda req: {"ok": True, "cmd": req["cmd"]})
    srv.open()
    yield srv
    srv.close()


def _client(srv):
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    sock.connect(str(srv.path))
    sock.settimeout(2)
    return sock


def _serve(srv, ticks=5):
    for k in range(ticks):
        srv.receive(k)
        srv.flush()


def _reply(srv, sock, ticks=5):
    _serve(srv, ticks)
    data = b""
    while not data.endswith(b"\n"):
        chunk = sock.recv(65536)
        if not chunk:
            break
        data += chunk
    return [json.loads(line) for line in data.splitlines()]


def test_socket_is_created_with_mode_in_a_new_directory(server):
    import stat
    assert server.path.is_socket()
    assert stat.S_IMODE(server.path.stat().st_mode) == 0o660


def test_well_formed_request_gets_its_reply(server):
    sock = _client(server)
    sock.sendall(b'{"cmd": "status"}\n')
    assert _reply(server, sock) == [{"ok": True, "cmd": "status"}]


@pytest.mark.parametrize("line,reason", [
    (b"garbage\n", "not valid JSON"),
    (b"\xff\xfe\x00binary\n", "not UTF-8"),
    (b"[1, 2]\n", "JSON object"),
    (b'{"command": "status"}\n', "JSON object"),
])
def test_malformed_request_gets_an_error_reply_and_the_connection_stays(server, line, reason):
    sock = _client(server)
    sock.sendall(line)
    [reply] = _reply(server, sock)
    assert reply["ok"] is False and reason in reply["error"]
    sock.sendall(b'{"cmd": "status"}\n')
    assert _reply(server, sock) == [{"ok": True, "cmd": "status"}]
    assert server.counters.errors == 1


def test_oversized_line_is_refused_and_closed(server):
    sock = _client(server)
    sock.sendall(b"x" * 300)
    replies = _reply(server, sock)
    assert replies[0]["ok"] is False and "too long" in replies[0]["error"]
    assert sock.recv(10) == b""       # closed
    assert server.counters.closed_oversize == 1


def test_bytes_read_per_tick_are_bounded(server):
    sock = _client(server)
    sock.sendall(b'{"cmd":"status"}\n' * 200)      # 3400 bytes
    server.receive(0)
    assert server.counters.requests <= 1024 // 17 + 1
    server.receive(1)
    assert server.counters.requests <= 2 * (1024 // 17 + 1)


def test_requests_answered_per_tick_are_bounded(server):
    from medportd.devices.control import MAX_REQUESTS_PER_TICK
    sock = _client(server)
    server.receive(0)                  # accepts
    sock.sendall(b"1\n" * 100)
    server.receive(0)
    assert server.counters.requests == MAX_REQUESTS_PER_TICK
    for k in range(1, 20):          # the rest is answered on later ticks without new data
        server.receive(k)
        server.flush()
    assert server.counters.requests == 100


def test_idle_connections_cannot_lock_out_a_new_client(server):
    idle = [_client(server) for _ in range(5)]
    _serve(server, 3)
    assert server.client_count == 3 and server.counters.evicted == 2
    sock = _client(server)
    sock.sendall(b'{"cmd": "status"}\n')
    assert _reply(server, sock) == [{"ok": True, "cmd": "status"}]
    for s in idle:
        s.close()


def test_a_client_that_never_reads_is_closed(server):
    sock = _client(server)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    sock.setblocking(False)
    sent = 0
    for k in range(3000):
        try:
            sent += sock.send(b'{"cmd":"status"}\n' * 8)
        except BlockingIOError:
            pass
        server.receive(k)
        server.flush()
        if server.counters.closed_unread:
            break
    assert server.counters.closed_unread == 1


def test_close_is_idempotent_and_removes_the_socket(server):
    server.close()
    server.close()
    assert not server.path.exists()


def test_abuse_does_not_disturb_the_running_daemon(daemon):
    d = daemon()
    time.sleep(0.5)
    before = d.status()
    # garbage, 1 MB lines, 200 idle connections, clients that never read
    garbage = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    garbage.connect(str(d.socket))
    garbage.sendall(bytes(range(256)) * 64 + b"\n")
    big = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    big.connect(str(d.socket))
    big.settimeout(5)
    try:
        big.sendall(b"{" * (1 << 20) + b"\n")
    except (BrokenPipeError, ConnectionResetError):
        pass                                    # the daemon closes it part-way: that is right
    idle = []
    for _ in range(200):
        s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        s.connect(str(d.socket))
        idle.append(s)
    deaf = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    deaf.connect(str(d.socket))
    deaf.setblocking(False)
    for _ in range(2000):
        try:
            deaf.send(b'{"cmd":"status"}\n' * 16)
        except (BlockingIOError, BrokenPipeError, ConnectionResetError):
            time.sleep(0.001)
    time.sleep(1.0)
    after = d.status()
    assert after["ok"] and after["state"] == "disarmed"
    assert after["ticks"] > before["ticks"] + 200
    assert after["overruns"] == before["overruns"]
    assert after["faults"] == 0 and after["gc_collections"] == 0
    counters = after["control"]
    assert counters["evicted"] >= 190
    assert counters["closed_oversize"] >= 1
    for s in idle + [garbage, big, deaf]:
        s.close()
    rc, _, err = d.stop()
    assert rc == 0, err


def test_medportctl_status_arm_abort_json(daemon, capsys):
    from medportd.cli.ctl import main as ctl
    d = daemon()
    assert ctl(["status", "--json", "--socket", str(d.socket)]) == 0
    status = json.loads(capsys.readouterr().out)
    for key in ("state", "ticks", "overruns", "gc_collections"):
        assert key in status
    assert status["state"] == "disarmed" and status["gc_collections"] == 0
    assert ctl(["arm", "--json", "--socket", str(d.socket)]) == 1
    arm = json.loads(capsys.readouterr().out)
    assert arm["ok"] is False and "refused" in arm["error"]
    assert ctl(["abort", "--json", "--socket", str(d.socket)]) == 0
    assert json.loads(capsys.readouterr().out)["ok"] is True
    # the abort dumped the flight recorder
    deadline = time.monotonic() + 5
    while not list(d.dump_dir.glob("flight-*-abort_command.bin")) and time.monotonic() < deadline:
        time.sleep(0.05)
    [dump] = d.dump_dir.glob("flight-*-abort_command.bin")
    from medportd.rt.recorder import read_records
    header, records = read_records(dump)
    assert len(records) > 0 and (records["tick"][1:] - records["tick"][:-1] == 1).all()


def test_medportctl_without_daemon_says_so(tmp_path, capsys):
    from medportd.cli.ctl import main as ctl
    assert ctl(["status", "--socket", str(tmp_path / "none.sock")]) == 2
    assert "no answer from the daemon" in capsys.readouterr().err
