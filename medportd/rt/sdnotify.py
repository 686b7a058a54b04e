"""sd_notify without a library: datagrams to $NOTIFY_SOCKET, a no-op outside systemd.

`READY=1` after set-up, `WATCHDOG=1` from the loop only while ticks complete on time,
`STOPPING=1` on shutdown. The socket is non-blocking; a message systemd cannot take right now is
dropped (and counted), never waited for. An address starting with '@' is in the abstract
namespace.
"""

from __future__ import annotations

import os
import socket


class SdNotifier:
    _ready = b"READY=1"
    _watchdog = b"WATCHDOG=1"
    _stopping = b"STOPPING=1"

    def __init__(self, environ=None):
        environ = os.environ if environ is None else environ
        address = environ.get("NOTIFY_SOCKET", "")
        self.address: str | bytes | None = None
        self._sock: socket.socket | None = None
        self.dropped = 0
        watchdog_usec = environ.get("WATCHDOG_USEC", "")
        # systemd recommends pinging at half the watchdog interval; ping at a quarter of it.
        self.watchdog_interval_ns = (int(watchdog_usec) * 1000 // 4
                                     if watchdog_usec.isdigit() and int(watchdog_usec) > 0
                                     else 0)
        if not address:
            return
        self.address = ("\0" + address[1:]) if address.startswith("@") else address
        self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC)
        self._sock.setblocking(False)

    @property
    def enabled(self) -> bool:
        return self._sock is not None

    def _send(self, message: bytes) -> None:
        if self._sock is None:
            return
        try:
            self._sock.sendto(message, self.address)
        except OSError:
            self.dropped += 1

    def ready(self, status: str = "") -> None:
        self._send(self._ready + (f"\nSTATUS={status}".encode() if status else b""))

    def watchdog(self) -> None:
        self._send(self._watchdog)

    def stopping(self) -> None:
        self._send(self._stopping)

    def status(self, text: str) -> None:
        self._send(f"STATUS={text}".encode())

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None
