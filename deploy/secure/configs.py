"""The Zenoh configurations of a secured mesh: one router, one client per actor.

The router listens on TLS only, knows every actor's user name and password
(a dictionary file) and enforces the ACL of :mod:`.acl`. Each client file is
self-contained: it carries the CA certificate inline (base64 of the PEM, Zenoh's
``root_ca_certificate_base64``), its own user name and password, the router's
endpoint, and multicast scouting off; it is the one file an actor's machine needs.
"""

from __future__ import annotations

import base64
import json
from pathlib import Path
from typing import Any

from agora.deploy.secure.acl import Actor, access_control


def tls_endpoint(host: str, port: int) -> str:
    """A Zenoh TLS locator (IPv6 addresses bracketed)."""
    return f"tls/[{host}]:{port}" if ":" in host else f"tls/{host}:{port}"


def router_config(actors: list[Actor], *, mission: str, listen: str, certificate: Path, private_key: Path,
                  credentials: Path) -> dict[str, Any]:
    """The router: TLS listener, user/password authentication, default-deny access control."""
    return {
        "mode": "router",
        "listen": {"endpoints": [listen]},
        # Nobody to scout for with multicast off: open at once instead of waiting scouting/delay.
        "scouting": {"delay": 0, "multicast": {"enabled": False}, "gossip": {"enabled": False}},
        "transport": {
            "link": {"protocols": ["tls"],
                     "tls": {"listen_certificate": str(certificate), "listen_private_key": str(private_key)}},
            "auth": {"usrpwd": {"dictionary_file": str(credentials)}},
        },
        "access_control": access_control(actors, mission=mission),
    }


def client_config(*, connect: str, ca_pem: bytes, user: str, password: str) -> dict[str, Any]:
    """One actor's client session: TLS to the router checked against the mesh's CA, its own credentials."""
    return {
        "mode": "client",
        "connect": {"endpoints": [connect]},
        "scouting": {"multicast": {"enabled": False}},
        "transport": {
            "link": {"tls": {"root_ca_certificate_base64": base64.b64encode(ca_pem).decode("ascii")}},
            "auth": {"usrpwd": {"user": user, "password": password}},
        },
    }


def json5_text(config: dict[str, Any], *, comment: str) -> str:
    """A config as a JSON5 file (JSON is JSON5) with a ``//`` comment on top."""
    lines = [f"// {line}".rstrip() for line in comment.splitlines()]
    return "\n".join(lines) + "\n" + json.dumps(config, indent=2) + "\n"
