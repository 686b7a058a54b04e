"""The control socket: protocol, bounded work, and abuse while the daemon runs."""

from __future__ import annotations

import dataclasses
import json
import socket
import time

import pytest

from medportd.config import Config
from medportd.devices.control import ControlServer
from readme_contract import assert_documented


@pytest.fixture
def server(tmp_path):
    config = dataclasses.replace(Config().control, socket=str(tmp_path / "sub" / "c.sock"),
                                 max_clients=3, max_line_bytes=256, max_bytes_per_tick=1024,
                                 max_us_per_tick=4000.0)   # counts, not the clock, bound these tests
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


def test_bytes_read_per_tick_are_bounded(tmp_path):
    config = dataclasses.replace(Config().control, socket=str(tmp_path / "c.sock"),
                                 max_line_bytes=8192, max_bytes_per_tick=1024)
    srv = ControlServer(config, lambda req: {"ok": True, "cmd": req["cmd"]})
    srv.open()
    sock = _client(srv)
    srv.receive(0)                                  # accepts
    sock.sendall(b"x" * 5000)                       # one long line, not yet ended
    for tick in range(1, 5):
        srv.receive(tick)
        assert len(srv._clients[0].inbuf) == 1024 * tick
    srv.close()


def test_a_client_that_sends_a_burst_and_leaves_costs_nothing(server):
    sock = _client(server)
    _serve(server, 1)
    sock.sendall(b'{"cmd":"status"}\n' * 50)
    sock.close()
    for tick in range(30):                          # must never raise
        server.receive(tick)
        server.flush()
    assert server.client_count == 0


def test_deeply_nested_json_gets_an_error_reply(server):
    sock = _client(server)
    sock.sendall(b"[" * 250 + b"\n")
    [reply] = _reply(server, sock)
    assert reply["ok"] is False


def test_deeply_nested_json_within_the_line_limit(tmp_path):
    config = dataclasses.replace(Config().control, socket=str(tmp_path / "c.sock"))
    srv = ControlServer(config, lambda req: {"ok": True, "cmd": req["cmd"]})
    srv.open()
    sock = _client(srv)
    sock.sendall(b"[" * 4000 + b"\n")
    [reply] = _reply(srv, sock)
    assert reply["ok"] is False and "not valid JSON" in reply["error"]
    srv.close()


def test_a_reply_that_cannot_be_serialised_becomes_an_error_reply(tmp_path):
    import numpy as np
    config = dataclasses.replace(Config().control, socket=str(tmp_path / "c.sock"))
    replies = {"status": {"ok": True, "value": np.float64(1.5), "q": np.zeros(2)},
               "arm": {"ok": True, "thing": object()}}
    srv = ControlServer(config, lambda req: replies[req["cmd"]])
    srv.open()
    sock = _client(srv)
    sock.sendall(b'{"cmd": "status"}\n')
    assert _reply(srv, sock) == [{"ok": True, "value": 1.5, "q": [0.0, 0.0]}]
    sock.sendall(b'{"cmd": "arm"}\n')
    [reply] = _reply(srv, sock)
    assert reply["ok"] is False and "not serialisable" in reply["error"]
    srv.close()


def test_a_second_server_on_a_live_socket_is_refused_and_leaves_it(server):
    other = ControlServer(server.config, lambda req: {})
    with pytest.raises(FileExistsError, match="another daemon"):
        other.open()
    sock = _client(server)
    sock.sendall(b'{"cmd": "status"}\n')
    assert _reply(server, sock) == [{"ok": True, "cmd": "status"}]


def test_a_file_that_is_not_a_socket_is_never_removed(tmp_path):
    precious = tmp_path / "medport.yaml"
    precious.write_text("rt: {}\n")
    config = dataclasses.replace(Config().control, socket=str(precious))
    with pytest.raises(FileExistsError):
        ControlServer(config, lambda req: {}).open()
    assert precious.read_text() == "rt: {}\n"


def test_a_stale_socket_file_is_replaced(tmp_path):
    path = tmp_path / "c.sock"
    dead = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    dead.bind(str(path))
    dead.close()                                    # the file stays, nobody listens
    config = dataclasses.replace(Config().control, socket=str(path))
    srv = ControlServer(config, lambda req: {"ok": True, "cmd": req["cmd"]})
    srv.open()
    sock = _client(srv)
    sock.sendall(b'{"cmd": "status"}\n')
    assert _reply(srv, sock) == [{"ok": True, "cmd": "status"}]
    srv.close()


def test_requests_answered_per_tick_are_bounded(server):
    """At most one request per client per tick, at most MAX_REQUESTS_PER_TICK in all; the
    rest is answered on later ticks without new data."""
    from medportd.devices.control import MAX_REQUESTS_PER_TICK
    socks = [_client(server) for _ in range(3)]
    server.receive(0)                  # accepts
    server.receive(0)
    for sock in socks:
        sock.sendall(b"1\n" * 40)
    server.receive(1)
    assert server.counters.requests == 3 <= MAX_REQUESTS_PER_TICK
    for k in range(2, 60):
        server.receive(k)
        server.flush()
    assert server.counters.requests == 120


def test_a_line_too_long_to_be_a_request_is_refused_without_parsing(tmp_path):
    from medportd.devices.control import MAX_REQUEST_BYTES
    config = dataclasses.replace(Config().control, socket=str(tmp_path / "c.sock"))
    srv = ControlServer(config, lambda req: {"ok": True, "cmd": req["cmd"]})
    srv.open()
    sock = _client(srv)
    sock.sendall(b"[" * (MAX_REQUEST_BYTES + 1) + b"\n")
    [reply] = _reply(srv, sock)
    assert reply["ok"] is False and "not parsed" in reply["error"]
    sock.sendall(b'{"cmd": "status"}\n')                  # the connection stays
    assert _reply(srv, sock) == [{"ok": True, "cmd": "status"}]
    srv.close()


def test_the_sockets_work_per_tick_stops_at_its_time_budget(tmp_path):
    """A handler that takes 1 ms: with a 100 us budget, one request is answered per tick, not
    MAX_REQUESTS_PER_TICK, and the tick says it stopped at the budget."""
    config = dataclasses.replace(Config().control, socket=str(tmp_path / "c.sock"),
                                 max_clients=4, max_us_per_tick=100.0)

    def slow(request):
        end = time.perf_counter_ns() + 1_000_000
        while time.perf_counter_ns() < end:
            pass
        return {"ok": True, "cmd": request["cmd"]}
    srv = ControlServer(config, slow)
    srv.open()
    socks = [_client(srv) for _ in range(4)]
    srv.receive(0)
    srv.receive(0)
    for sock in socks:
        sock.sendall(b'{"cmd": "status"}\n')
    srv.receive(1)
    assert srv.counters.requests == 1 and srv.counters.budget_stops >= 1
    for k in range(2, 6):
        srv.receive(k)
        srv.flush()
    assert srv.counters.requests == 4
    srv.close()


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
    nested = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    nested.connect(str(d.socket))
    nested.sendall((b"[" * 3000 + b"\n") * 20)    # within the line limit, past the JSON depth
    burst = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    burst.connect(str(d.socket))
    burst.sendall(b'{"cmd":"status"}\n' * 100)
    burst.close()                               # a burst, then gone without reading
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
    # What the socket costs a tick is its compute time: no tick of the abuse spent even half a
    # period (measured: ~0.35 ms at most). Overruns also count late wake-ups, which on a shared
    # machine come from elsewhere; benchmarks/control_abuse.py compares them with a quiet run.
    from medportd.rt.recorder import load_records
    _, records = load_records(d.recorder)
    abused = records[(records["tick"] >= before["ticks"]) & (records["tick"] < after["ticks"])]
    compute_ns = abused["read_ns"] + abused["update_ns"] + abused["write_ns"]
    assert len(abused) > 200 and int(compute_ns.max()) < 2_000_000, int(compute_ns.max())
    assert after["faults"] == 0 and after["gc_collections"] == 0
    counters = after["control"]
    assert counters["evicted"] >= 190
    assert counters["closed_oversize"] >= 1
    for s in idle + [garbage, big, deaf, nested]:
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
    assert_documented("medportctl status", status, ("dump_counts", "control"))
    assert ctl(["arm", "--json", "--socket", str(d.socket)]) == 1
    arm = json.loads(capsys.readouterr().out)
    assert arm["ok"] is False and "refused" in arm["error"]
    assert_documented("medportctl arm", arm)
    assert ctl(["abort", "--json", "--socket", str(d.socket)]) == 0
    abort = json.loads(capsys.readouterr().out)
    assert abort["ok"] is True
    assert_documented("medportctl abort", abort)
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
