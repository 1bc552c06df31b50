"""Zenoh configurations: the shipped JSON5 files and the command-line flags.

Every program takes the same flags (``--mode --connect --listen --config
--cfg KEY:VALUE``, as zenoh-python's examples do), added by :func:`add_zenoh_args`.
Zenoh itself is imported only where a configuration is built: a command line that
refuses a bad flag never loads it (issue 26, point 9: fast one-line errors).
"""

from __future__ import annotations

import argparse
import json
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import zenoh

CONFIG_DIR = Path(str(resources.files("agora.deploy") / "zenoh"))


def shipped_config(name: str) -> Path:
    """Path of a shipped config: 'embedded', 'router', 'peer', 'client' (a secured mesh's come from
    ``agora secure init``)."""
    path = CONFIG_DIR / f"{name}.json5"
    if not path.exists():
        names = sorted(p.stem for p in CONFIG_DIR.glob("*.json5"))
        raise ValueError(f"no shipped Zenoh config {name!r}; there are {names}")
    return path


def build_config(*, config: str | Path | None = None, mode: str | None = None,
                 connect: list[str] | None = None, listen: list[str] | None = None,
                 overrides: list[str] | None = None) -> zenoh.Config:
    """A zenoh.Config from a file (or the shipped client default) plus flags.

    Multicast scouting is off unless a file or override turns it on, so nothing
    leaves the machine by accident.
    """
    import zenoh

    if config is None:
        conf = zenoh.Config()
        conf.insert_json5("scouting/multicast/enabled", "false")
    else:
        path = Path(config)
        if not path.exists():
            path = shipped_config(str(config))
        conf = zenoh.Config.from_file(str(path))
    if mode:
        conf.insert_json5("mode", json.dumps(mode))
    if connect:
        conf.insert_json5("connect/endpoints", json.dumps(connect))
    if listen:
        conf.insert_json5("listen/endpoints", json.dumps(listen))
    for item in overrides or []:
        key, sep, value = item.partition(":")
        if not sep:
            raise ValueError(f"--cfg takes KEY:VALUE, got {item!r}")
        conf.insert_json5(key, value)
    return conf


def client_config(endpoint: str) -> zenoh.Config:
    """A client session connecting to one router endpoint, multicast off."""
    return build_config(mode="client", connect=[endpoint])


def router_config(endpoint: str) -> zenoh.Config:
    """The embedded default's router: the shipped ``embedded`` config listening on ``endpoint``.

    With multicast off there is nobody to scout for, so the router does not wait for peers when it opens.
    """
    return build_config(config="embedded", listen=[endpoint])


def add_zenoh_args(parser: argparse.ArgumentParser) -> None:
    """The shared Zenoh flags."""
    group = parser.add_argument_group("zenoh")
    group.add_argument("--mode", choices=["peer", "client", "router"], help="session mode")
    group.add_argument("--connect", "-e", action="append", metavar="ENDPOINT", help="endpoint to connect to")
    group.add_argument("--listen", "-l", action="append", metavar="ENDPOINT", help="endpoint to listen on")
    group.add_argument("--config", "-c", metavar="FILE|NAME", help="a JSON5 config file or a shipped name")
    group.add_argument("--cfg", action="append", metavar="KEY:VALUE", help="override a config key (JSON5 value)")


def config_from_args(args: argparse.Namespace) -> zenoh.Config:
    return build_config(config=args.config, mode=args.mode, connect=args.connect,
                        listen=args.listen, overrides=args.cfg)
