"""MAVLink connection strings, checked before anything opens them.

pymavlink accepts ``udpout:HOST:PORT``, ``udpin:HOST:PORT`` (``udp:`` is ``udpin:``),
``udpbcast:HOST:PORT``, ``tcp:HOST:PORT``, ``tcpin:HOST:PORT`` and a serial device path; it
finds out that a string is wrong only when it opens it, or, for a port out of range, at the
first send. `check_url` says so at start, in one line.
"""

from __future__ import annotations

import ipaddress
import re

from avoid.errors import RadarAvoidError

_NETWORK = ("udpout", "udpin", "udp", "udpbcast", "tcp", "tcpin")
_FORMS = "udpout:HOST:PORT, udpin:HOST:PORT, tcp:HOST:PORT or a serial device path[,BAUD]"


def is_loopback_host(host: str) -> bool:
    """Whether a host names this computer only: ``localhost``, 127.0.0.0/8 or ::1.

    >>> [is_loopback_host(h) for h in ("127.0.0.1", "127.3.2.1", "::1", "0.0.0.0", "box")]
    [True, True, True, False, False]
    """
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


class UrlError(RadarAvoidError, ValueError):
    """A MAVLink connection string that can never be opened."""


def check_url(url: str) -> None:
    """Raise `UrlError` unless ``url`` is a connection string pymavlink can open.

    Examples
    --------
    >>> check_url("udpout:127.0.0.1:14550")
    >>> check_url("udpout:127.0.0.1:99999")
    Traceback (most recent call last):
    ...
    mavlink.url.UrlError: port 99999 of 'udpout:127.0.0.1:99999' is not in 1..65535
    """
    if not isinstance(url, str) or not url.strip():
        raise UrlError(f"empty MAVLink URL; expected {_FORMS}")
    kind, sep, rest = url.partition(":")
    if sep and kind in _NETWORK:
        if rest.startswith("["):
            raise UrlError(
                f"{url!r}: IPv6 addresses are not supported by pymavlink; use an "
                "IPv4 address or a host name"
            )
        host, sep, port = rest.rpartition(":")
        if not sep or not host:
            raise UrlError(f"{url!r} needs a host and a port: {kind}:HOST:PORT")
        if ":" in host:
            raise UrlError(f"{url!r}: too many ':' (IPv6 is not supported); {kind}:HOST:PORT")
        if not re.fullmatch(r"[0-9]+", port):
            raise UrlError(f"port {port!r} of {url!r} is not a number")
        if not 1 <= int(port) <= 65535:
            raise UrlError(f"port {int(port)} of {url!r} is not in 1..65535")
        return
    if url.startswith("/") or re.fullmatch(r"COM[0-9]+(,.*)?", url):
        device, sep, baud = url.partition(",")
        if sep and not (re.fullmatch(r"[0-9]+", baud) and int(baud) > 0):
            raise UrlError(f"baud {baud!r} of {url!r} is not a positive integer")
        return
    raise UrlError(f"{url!r} is not a MAVLink URL; expected {_FORMS}")


def remote_host(url: str) -> str | None:
    """The host of a network URL (a checked one, `check_url`) when it is not loopback; None
    for a loopback host or a serial device.

    >>> [remote_host(u) for u in ("udpout:127.0.0.1:14550", "udpin:0.0.0.0:14550",
    ...                           "tcp:192.168.1.5:5760", "/dev/ttyAMA0,921600")]
    [None, '0.0.0.0', '192.168.1.5', None]
    """
    kind, sep, rest = url.partition(":")
    if not (sep and kind in _NETWORK):
        return None
    host = rest.rpartition(":")[0]
    return None if is_loopback_host(host) else host
