"""The ``--foxglove [HOST:]PORT`` address of the Foxglove live server: parsed and checked before
anything starts, so a bad value is one line, not a traceback in a child process.  No ROS or
foxglove import here.
"""

from __future__ import annotations

import errno
import ipaddress
import socket

from gauge_ros.errors import GaugeRosError

#: the host a bare PORT binds: this machine only
DEFAULT_HOST = '127.0.0.1'


def parse_address(text: str) -> tuple[str, int]:
    """``'8765'`` -> ``('127.0.0.1', 8765)``; ``'HOST:PORT'`` -> ``(HOST, PORT)``.

    Args:
        text: ``PORT`` or ``HOST:PORT`` (an IPv6 host in brackets, ``[::1]:8765``).

    Returns:
        (host, port), port in 1..65535.

    Raises:
        GaugeRosError: not of that form, or the port out of range.
    """
    raw = str(text).strip()
    host, sep, port_text = raw.rpartition(':')
    if not sep:
        host = DEFAULT_HOST
    elif host.startswith('[') and host.endswith(']'):
        host = host[1:-1]
    if sep and not host:
        raise GaugeRosError(f'--foxglove {text!r}: empty host (expected [HOST:]PORT, e.g. 8765)')
    if not port_text.isdigit():
        raise GaugeRosError(f'--foxglove {text!r}: expected [HOST:]PORT, e.g. 8765')
    port = int(port_text)
    if not 1 <= port <= 65535:
        raise GaugeRosError(f'--foxglove {text!r}: port {port} is not in 1..65535')
    return host, port


def is_loopback(host: str) -> bool:
    """``host`` is this machine only (127.0.0.0/8, ::1 or ``localhost``)."""
    if host == 'localhost':
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def check_free(host: str, port: int) -> None:
    """Bind ``host:port`` once and release it: a port in use (or a host that is not this
    machine's) is a one-line error now rather than a server that fails to start later.

    Raises:
        GaugeRosError: the address cannot be bound.
    """
    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)
    except socket.gaierror as exc:
        raise GaugeRosError(f'--foxglove {host}:{port}: unknown host ({exc.strerror})') from None
    family, kind, proto, _, addr = infos[0]
    with socket.socket(family, kind, proto) as sock:
        # as the server will: a port in TIME_WAIT is free, one with a listener is not
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            sock.bind(addr)
        except OSError as exc:
            why = 'the port is in use' if exc.errno == errno.EADDRINUSE else exc.strerror
            raise GaugeRosError(f'--foxglove {host}:{port}: cannot listen there ({why})') from None


def foxglove_url(host: str, port: int) -> str:
    """``ws://HOST:PORT`` (an IPv6 host in brackets)."""
    shown = f'[{host}]' if ':' in host else host
    return f'ws://{shown}:{port}'


def warning(host: str) -> str | None:
    """The warning for a server bound beyond this machine, or None for a loopback host."""
    if is_loopback(host):
        return None
    return (
        f'warning: the Foxglove server listens on {host}, not only on this machine: '
        'anyone who can reach it sees the run (use 127.0.0.1 unless you mean it)'
    )
