"""The control socket: line-delimited JSON over a UNIX stream socket, served inside the tick.

Requests are one JSON object per line, `{"cmd": "status" | "arm" | "abort"}`; each gets one JSON
reply line, `{"ok": true|false, "cmd": ..., ...}` (an error reply has `"error": "reason"`).

Everything is non-blocking and bounded per tick, so no client can cost the loop a deadline:
- a time budget: the socket's work in one tick (accepting, reading, answering, closing) stops
  for this tick once `max_us_per_tick` is spent (what is left waits in the kernel or in the
  client's buffer for the next tick; `budget_stops` counts the ticks it happened);
- at most `ACCEPTS_PER_TICK` new connections are accepted per tick (`ACCEPTS_BEFORE_READING`
  of them before the connected clients are read, the rest after, within the budget: a flood of
  connections can neither starve the connected clients nor keep a new one out for long); when
  `max_clients` connections are open, the one idle longest is closed to make room (so idle
  connections can never lock out the operator), and counted as `evicted`;
- at most `max_bytes_per_tick` bytes are read from all clients together per tick, at most
  `MAX_REQUESTS_PER_TICK` requests are answered per tick and at most one per client (clients
  take turns first; the rest wait in the client's buffer for the next tick);
- a line longer than `max_line_bytes` gets an error reply and the connection is closed;
- non-UTF-8, non-JSON or malformed requests get an error reply; the connection stays open; a
  line longer than `MAX_REQUEST_BYTES` is refused without being parsed (no request is that
  long, and parsing 4 KB of nested brackets costs the tick ~100 us);
- replies queue in a bounded output buffer; a client that does not read its replies and lets
  more than `MAX_PENDING_REPLY_BYTES` pile up is closed (`closed_unread`);
- at most `CLOSES_PER_TICK` connections are closed per tick (closing one frees whatever its
  peer queued, up to the peer's send buffer: ~200 KB); the rest are closed on later ticks.

What the abuse of issue 9 §9 cost, and what bounds it, is measured by
`benchmarks/control_abuse.py` (figures in the README, section Control socket).

The socket file is created with the configured mode (and group), in a directory created if
missing. `close()` is idempotent and removes the socket file.
"""

from __future__ import annotations

import errno
import grp
import json
import os
import select
import socket
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

ACCEPTS_PER_TICK = 8
ACCEPTS_BEFORE_READING = 4       # the first accepts of a tick come before the reads
MAX_PENDING_REPLY_BYTES = 65536
RECV_CHUNK = 4096
MAX_REQUESTS_PER_TICK = 4
MAX_REQUEST_BYTES = 512          # the longest line that is parsed as a request
CLOSES_PER_TICK = 4


class SocketInUseError(FileExistsError):
    """`open()` found another daemon answering on the socket (filename: its path)."""


@dataclass
class ControlCounters:
    accepted: int = 0
    evicted: int = 0
    requests: int = 0
    errors: int = 0            # malformed requests answered with an error
    closed_oversize: int = 0   # closed for a line longer than max_line_bytes
    closed_unread: int = 0     # closed for not reading replies
    closed_by_peer: int = 0
    budget_stops: int = 0      # ticks whose work stopped at max_us_per_tick


class _Client:
    __slots__ = ("sock", "inbuf", "outbuf", "last_active_ns", "closing")

    def __init__(self, sock: socket.socket, now_ns: int):
        self.sock = sock
        self.inbuf = bytearray()
        self.outbuf = bytearray()
        self.last_active_ns = now_ns
        self.closing = False


def _plain(value):
    """JSON fallback for numpy scalars and arrays in replies."""
    if hasattr(value, "tolist"):
        return value.tolist()
    raise TypeError(f"{type(value).__name__} is not JSON serialisable")


def _error(cmd, reason: str) -> dict:
    return {"ok": False, "cmd": cmd, "error": reason}


_TOO_LONG_TO_PARSE = _error(None, f"request is not valid JSON for the control protocol: longer "
                                  f"than {MAX_REQUEST_BYTES} bytes (not parsed)")
_now = time.perf_counter_ns


class ControlServer:
    """Serves the control socket. `handle(request: dict) -> dict` produces each reply; it runs
    inside the tick and must be quick."""

    def __init__(self, config, handle: Callable[[dict], dict]):
        self.config = config
        self.path = Path(config.socket)
        self.handle = handle
        self.counters = ControlCounters()
        self._listener: socket.socket | None = None
        self._clients: list[_Client] = []
        self._chunk = bytearray(RECV_CHUNK)
        self._chunk_view = memoryview(self._chunk)
        self._turn = 0
        # One poll set over the listener and every client: a quiet tick costs one poll(0).
        self._poller = select.poll()
        self._ready: set[int] = set()
        self._backlog = False      # some client holds complete lines not yet answered
        self._inode: int | None = None
        self._listener_fd = -1
        self._budget_ns = int(config.max_us_per_tick * 1000)
        self._deadline = 0

    # ---- set-up ---------------------------------------------------------------------------

    def open(self) -> None:
        """Bind and listen (set-up, outside the tick).

        A stale socket file left by a dead daemon is replaced; a socket another daemon still
        answers on, or any file that is not a socket, is refused (FileExistsError) and left as
        it is. Raises OSError (or KeyError for an unknown group)."""
        self.path.parent.mkdir(parents=True, exist_ok=True)
        if self.path.exists() or self.path.is_symlink():
            if not self.path.is_socket():
                raise FileExistsError(f"{self.path} exists and is not a socket")
            probe = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
            try:
                probe.connect(str(self.path))
            except ConnectionRefusedError:
                self.path.unlink()          # stale: nobody listens
            else:
                raise SocketInUseError(errno.EADDRINUSE, "another daemon is listening on it",
                                       str(self.path))
            finally:
                probe.close()
        listener = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM | socket.SOCK_CLOEXEC)
        try:
            listener.bind(str(self.path))
            self._inode = os.stat(self.path).st_ino
            os.chmod(self.path, self.config.mode)
            if self.config.group is not None:
                os.chown(self.path, -1, grp.getgrnam(self.config.group).gr_gid)
            listener.listen(64)
            listener.setblocking(False)
        except BaseException:
            listener.close()
            self._unlink_own()
            raise
        self._listener = listener
        self._listener_fd = listener.fileno()
        self._poller.register(listener.fileno(), select.POLLIN)

    def _unlink_own(self) -> None:
        """Remove the socket file only if it is still the one this server bound."""
        try:
            if self._inode is not None and os.stat(self.path).st_ino == self._inode:
                self.path.unlink()
        except FileNotFoundError:
            pass
        self._inode = None

    def fileno(self) -> int:
        return self._listener.fileno() if self._listener is not None else -1

    @property
    def client_count(self) -> int:
        return len(self._clients)

    # ---- in the tick ----------------------------------------------------------------------

    def receive(self, now_ns: int) -> None:
        """Read phase: accept, read and answer (replies are queued), all bounded (module
        docstring). Never raises on client behaviour."""
        if self._listener is None:
            return
        events = self._poller.poll(0)
        if not events and not self._backlog:
            return
        self._deadline = _now() + self._budget_ns
        ready = self._ready
        ready.clear()
        listener_fd = self._listener_fd
        accept = False
        for fd, _mask in events:
            if fd == listener_fd:
                accept = True
            else:
                ready.add(fd)
        accepted = self._accept(now_ns, ACCEPTS_BEFORE_READING) if accept else -1
        if ready or self._backlog:
            self._read(now_ns)
        if accepted == ACCEPTS_BEFORE_READING and _now() < self._deadline:
            self._accept(now_ns, ACCEPTS_PER_TICK - ACCEPTS_BEFORE_READING)
        if _now() >= self._deadline:
            self.counters.budget_stops += 1

    def flush(self) -> None:
        """Write phase: send queued replies without blocking; close what must go (at most
        CLOSES_PER_TICK, within what is left of the tick's budget)."""
        if self._clients:
            self._flush()

    def _accept(self, now_ns: int, at_most: int) -> int:
        """Accept up to `at_most` connections (fewer when the budget runs out or none wait);
        returns how many."""
        clients = self._clients
        accepted = 0
        while accepted < at_most:
            try:
                sock, _ = self._listener.accept()
            except (BlockingIOError, InterruptedError):
                return accepted
            except OSError:
                return accepted
            sock.setblocking(False)
            if len(clients) >= self.config.max_clients:
                oldest = clients[0]
                for client in clients:        # no key function, no allocation
                    if client.last_active_ns < oldest.last_active_ns:
                        oldest = client
                self._drop(oldest)
                self.counters.evicted += 1
            clients.append(_Client(sock, now_ns))
            self._poller.register(sock.fileno(), select.POLLIN)
            self.counters.accepted += 1
            accepted += 1
            if _now() >= self._deadline:
                return accepted
        return accepted

    def _read(self, now_ns: int) -> None:
        budget = self.config.max_bytes_per_tick
        allowance = MAX_REQUESTS_PER_TICK
        clients = self._clients
        n = len(clients)
        if n == 0:
            self._backlog = False
            return
        start = self._turn % n
        self._turn += 1
        deadline = self._deadline
        ready = self._ready
        for k in range(n):
            if allowance <= 0 or _now() >= deadline:
                break
            client = clients[(start + k) % n]
            if client.closing:
                continue
            if client.inbuf and b"\n" in client.inbuf:
                # lines left over from an earlier tick: this client's turn is spent on them
                allowance -= self._lines(client, 1)
                continue
            if budget <= 0 or client.sock.fileno() not in ready:
                continue
            want = min(budget, RECV_CHUNK)
            try:
                got = client.sock.recv_into(self._chunk_view[:want], want)
            except (BlockingIOError, InterruptedError):
                continue
            except OSError:
                client.closing = True
                client.outbuf.clear()
                continue
            if got == 0:
                client.closing = True
                self.counters.closed_by_peer += 1
                continue
            budget -= got
            client.last_active_ns = now_ns
            client.inbuf += self._chunk_view[:got]
            allowance -= self._lines(client, 1)
        self._backlog = any(b"\n" in c.inbuf for c in clients if not c.closing)

    def _lines(self, client: _Client, allowance: int) -> int:
        """Answer up to `allowance` complete lines of the client's input; returns how many."""
        limit = self.config.max_line_bytes
        handled = 0
        while handled < allowance:
            end = client.inbuf.find(b"\n")
            if end < 0 and len(client.inbuf) <= limit:
                return handled
            if end < 0 or end > limit:
                self._queue(client, _error(None, f"line too long (limit {limit} bytes)"))
                self.counters.closed_oversize += 1
                client.inbuf.clear()
                client.closing = True
                return handled
            if end > MAX_REQUEST_BYTES:
                del client.inbuf[:end + 1]
                self.counters.requests += 1
                self.counters.errors += 1
                self._queue(client, _TOO_LONG_TO_PARSE)
                handled += 1
                continue
            line = bytes(client.inbuf[:end])
            del client.inbuf[:end + 1]
            if line.strip():
                self._queue(client, self._answer(line))
                handled += 1
        return handled

    def _answer(self, line: bytes) -> dict:
        self.counters.requests += 1
        try:
            text = line.decode("utf-8")
        except UnicodeDecodeError:
            self.counters.errors += 1
            return _error(None, "request is not UTF-8 text")
        try:
            request = json.loads(text)
        except (ValueError, RecursionError):   # RecursionError: deeply nested input
            self.counters.errors += 1
            return _error(None, "request is not valid JSON")
        if not isinstance(request, dict) or not isinstance(request.get("cmd"), str):
            self.counters.errors += 1
            return _error(None, 'request must be a JSON object with a string "cmd"')
        try:
            return self.handle(request)
        except Exception as exc:    # a handler bug must not leave the tick through a client
            self.counters.errors += 1
            return _error(request.get("cmd"), f"internal error: {type(exc).__name__}")

    def _queue(self, client: _Client, reply: dict) -> None:
        try:
            line = json.dumps(reply, separators=(",", ":"), default=_plain).encode() + b"\n"
        except (TypeError, ValueError) as exc:
            self.counters.errors += 1
            line = json.dumps(_error(reply.get("cmd") if isinstance(reply, dict) else None,
                                     f"internal error: reply not serialisable ({exc})")
                              ).encode() + b"\n"
        if len(line) > MAX_PENDING_REPLY_BYTES:
            self.counters.errors += 1
            line = json.dumps(_error(reply.get("cmd"), "reply too large")).encode() + b"\n"
        client.outbuf += line
        if len(client.outbuf) > MAX_PENDING_REPLY_BYTES:
            client.outbuf.clear()
            client.closing = True
            self.counters.closed_unread += 1

    def _flush(self) -> None:
        keep = []
        closes = CLOSES_PER_TICK
        deadline = self._deadline
        for client in self._clients:
            if client.outbuf:
                try:
                    sent = client.sock.send(client.outbuf)
                    del client.outbuf[:sent]
                except (BlockingIOError, InterruptedError):
                    pass
                except OSError:
                    client.outbuf.clear()
                    client.closing = True
            # one attempt at the last reply, then it goes (a few per tick: see the docstring)
            if client.closing and closes > 0 and (closes == CLOSES_PER_TICK
                                                  or _now() < deadline):
                closes -= 1
                self._forget(client)
            else:
                keep.append(client)
        self._clients[:] = keep
        if self._backlog:
            self._backlog = any(b"\n" in c.inbuf for c in self._clients)

    def _forget(self, client: _Client) -> None:
        try:
            self._poller.unregister(client.sock.fileno())
        except (KeyError, ValueError):
            pass
        client.sock.close()

    def _drop(self, client: _Client) -> None:
        self._forget(client)
        self._clients.remove(client)

    # ---- shutdown -------------------------------------------------------------------------

    def close(self) -> None:
        for client in self._clients:
            self._forget(client)
        self._clients.clear()
        if self._listener is not None:
            self._poller.unregister(self._listener.fileno())
            self._listener.close()
            self._listener = None
            self._unlink_own()


def request(path: str | os.PathLike, command: str, timeout_s: float = 2.0) -> dict:
    """Client side (medportctl): send one command, return the reply. Raises OSError/ValueError."""
    with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as sock:
        sock.settimeout(timeout_s)
        sock.connect(str(path))
        sock.sendall(json.dumps({"cmd": command}).encode() + b"\n")
        reply = bytearray()
        while not reply.endswith(b"\n"):
            chunk = sock.recv(65536)
            if not chunk:
                break
            reply += chunk
    if not reply:
        raise ValueError("the daemon closed the connection without a reply")
    return json.loads(reply.decode("utf-8"))
