"""`medportd systemd-dropin`: the unit's allow lists, written from the config.

The unit (`systemd/medportd.service`) denies every IP address (`IPAddressDeny=any`) and every
device but the standard pseudo devices (`DevicePolicy=closed`). This command writes the drop-in
that opens exactly what the config names, so the kernel too hears only the configured peers:

- `IPAddressAllow=` the QTM computer (`devices.qtm.host`) and the controller (`devices.yrc.host`),
  plus the host of a serial link given as `socket://HOST:PORT` or `rfc2217://HOST:PORT`;
- `DeviceAllow=` the serial links `devices.imu.port` and `devices.gripper.port` (`rw`).

Host names are resolved here, once (the unit takes addresses). It refuses the packaged default
config (whose peers are the development machine's). Run it again, then
`systemctl daemon-reload && systemctl restart medportd`, after changing any of these keys.
"""

from __future__ import annotations

import ipaddress
import socket
import sys
from pathlib import Path
from urllib.parse import urlsplit

DROPIN_NAME = "peers.conf"
NETWORK_SCHEMES = ("socket", "rfc2217")


class DropinError(ValueError):
    """A config value the drop-in cannot be written from; the message names the key."""


def add_arguments(parser) -> None:
    parser.add_argument("--output", metavar="DIR",
                        help=f"write DIR/{DROPIN_NAME} (e.g. "
                             "/etc/systemd/system/medportd.service.d) instead of printing it")


def addresses(key: str, host: str) -> list[str]:
    """The IP addresses of `host` (an address is taken as it is; a name is resolved)."""
    try:
        return [str(ipaddress.ip_address(host))]
    except ValueError:
        pass
    try:
        infos = socket.getaddrinfo(host, None, proto=socket.IPPROTO_TCP)
    except (OSError, UnicodeError) as exc:
        raise DropinError(f"{key}: cannot resolve {host!r} to an IP address ({exc})") from None
    return sorted({info[4][0] for info in infos})


def serial_link(key: str, url: str) -> tuple[str | None, str | None]:
    """(device path, network host) of a pyserial URL: a path is a device; socket:// and
    rfc2217:// name a host; anything else cannot be allowed precisely and is refused."""
    if url.startswith("/"):
        return url, None
    parts = urlsplit(url)
    if parts.scheme in NETWORK_SCHEMES and parts.hostname:
        return None, parts.hostname
    raise DropinError(f"{key}: cannot derive a device path or a host from {url!r} (expected "
                      "/dev/... or socket://HOST:PORT)")


def dropin_text(config, source: str = "") -> str:
    """The drop-in for `config` (`source`: the config file it came from, for the comment)."""
    devices = config.devices
    allow_ip: list[str] = []
    for key, host in (("devices.qtm.host", devices.qtm.host),
                      ("devices.yrc.host", devices.yrc.host)):
        allow_ip += addresses(key, host)
    allow_dev: list[str] = []
    for key, url in (("devices.imu.port", devices.imu.port),
                     ("devices.gripper.port", devices.gripper.port)):
        path, host = serial_link(key, url)
        if path is not None:
            allow_dev.append(path)
        else:
            allow_ip += addresses(key, host)
    allow_ip = list(dict.fromkeys(allow_ip))
    allow_dev = list(dict.fromkeys(allow_dev))
    lines = [
        "# Written by `medportd systemd-dropin`"
        + (f" from {source}" if source else "") + ": the configured peers, nothing else.",
        "# Re-run after changing devices.qtm.host, devices.yrc.host, devices.imu.port or",
        "# devices.gripper.port, then: systemctl daemon-reload && systemctl restart medportd",
        "[Service]",
        "# The unit denies every address (IPAddressDeny=any); these are heard and reached.",
        "IPAddressAllow=",
        "IPAddressAllow=" + " ".join(allow_ip),
        "# The unit allows no device but the pseudo devices (DevicePolicy=closed); these are",
        "# the serial links (IMU modem, gripper).",
        "DeviceAllow=",
    ]
    lines += [f"DeviceAllow={path} rw" for path in allow_dev]
    return "\n".join(lines) + "\n"


def run(args, config) -> int:
    from medportd.config import resolve_config_path

    path, packaged_note = resolve_config_path(getattr(args, "config", None))
    if packaged_note:
        print(f"medportd systemd-dropin: --config: {packaged_note.split(';')[0]}: the drop-in "
              "is written from the station's config, never from the packaged default",
              file=sys.stderr)
        return 2
    try:
        text = dropin_text(config, str(path))
    except DropinError as exc:
        print(f"medportd systemd-dropin: {exc}", file=sys.stderr)
        return 2
    if not args.output:
        sys.stdout.write(text)
        return 0
    target = Path(args.output) / DROPIN_NAME
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_text(text)
    except OSError as exc:
        print(f"medportd systemd-dropin: --output: cannot write {target}: {exc.strerror}",
              file=sys.stderr)
        return 2
    print(f"medportd systemd-dropin: wrote {target}; now systemctl daemon-reload && "
          "systemctl restart medportd", file=sys.stderr)
    return 0
