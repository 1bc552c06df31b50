"""Free loopback ports, in one place: for embedded routers, the recorder's viewer, tests and benches."""

from __future__ import annotations

import socket


def free_loopback_port() -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago (bound to port 0, then released).

    Another process may take it before the caller binds it; callers that can, bind port 0 themselves.
    """
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def free_loopback_endpoint() -> str:
    """A Zenoh TCP endpoint on a free loopback port (``tcp/127.0.0.1:PORT``)."""
    return f"tcp/127.0.0.1:{free_loopback_port()}"
