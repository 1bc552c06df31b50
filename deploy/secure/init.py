"""``agora secure init DIR --robots N``: a CA, the router's certificate, credentials and every config.

Writes into DIR (docs/deploying-securely.md shows how to use them):

- ``ca.pem`` / ``ca-key.pem``: the mesh's certificate authority (keep the key off the robots);
- ``router-cert.pem`` / ``router-key.pem``: the router's TLS server certificate and key;
- ``credentials.txt``: ``user:password`` per actor, random passwords (the router's dictionary);
- ``router.json5``: TLS listener, user/password authentication, default-deny ACL;
- ``NAME.json5`` per actor (world, map-aggregator, coalition-arbiter, w1.., recorder, conductor,
  r1..rN): a client config with the CA inline and the actor's own credentials.

Files holding a secret (keys, credentials, client configs with a password) are mode 0600 and
DIR itself 0700. An existing DIR with anything in it is left alone unless ``--force``.
"""

from __future__ import annotations

import argparse
import os
import secrets
import sys
from pathlib import Path

from agora.agents.runtime import keys
from agora.deploy.secure.acl import Actor, mesh_actors
from agora.deploy.secure.configs import client_config, json5_text, router_config, tls_endpoint
from agora.deploy.secure.pki import make_ca, make_server_cert

DEFAULT_PORT = 7447
DEFAULT_HOSTS = ("localhost", "127.0.0.1")
PASSWORD_BYTES = 24

SECRET = 0o600
PUBLIC = 0o644


def _write(path: Path, data: str | bytes, *, mode: int) -> None:
    """Write ``data`` to ``path`` with ``mode`` from the first byte on (no window where a secret is readable)."""
    raw = data.encode("utf-8") if isinstance(data, str) else data
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, mode)
    try:
        os.fchmod(fd, mode)  # an existing file (--force) keeps its old mode through O_CREAT
        os.write(fd, raw)
    finally:
        os.close(fd)


def _prepare(out_dir: Path, *, force: bool) -> None:
    if out_dir.exists():
        if not out_dir.is_dir():
            raise ValueError(f"{out_dir} exists and is not a folder")
        if any(out_dir.iterdir()) and not force:
            raise ValueError(f"{out_dir} already holds files; choose another folder or pass --force to overwrite")
    out_dir.mkdir(parents=True, exist_ok=True)
    os.chmod(out_dir, 0o700)


def secure_init(out_dir: Path, *, robots: int, workers: int = 1, mission: str = "sim",
                hosts: list[str] | None = None, port: int = DEFAULT_PORT, bind: str = "0.0.0.0",
                force: bool = False) -> list[Actor]:
    """Write a secured mesh's files into ``out_dir``; the actors it made credentials for."""
    keys.prefix(mission)  # refuses a mission name that is no single key chunk
    hosts = list(hosts or DEFAULT_HOSTS)
    if not 0 < port < 65536:
        raise ValueError(f"--port must be within 1..65535, got {port}")
    actors = mesh_actors(robots=robots, workers=workers)
    _prepare(out_dir, force=force)
    out_dir = out_dir.resolve()

    ca = make_ca(f"agora {mission} CA")
    server = make_server_cert(ca, hosts)
    _write(out_dir / "ca-key.pem", ca.key_pem, mode=SECRET)
    _write(out_dir / "ca.pem", ca.cert_pem, mode=PUBLIC)
    _write(out_dir / "router-key.pem", server.key_pem, mode=SECRET)
    _write(out_dir / "router-cert.pem", server.cert_pem, mode=PUBLIC)

    passwords = {actor.name: secrets.token_urlsafe(PASSWORD_BYTES) for actor in actors}
    _write(out_dir / "credentials.txt", "".join(f"{name}:{pw}\n" for name, pw in passwords.items()), mode=SECRET)

    router = router_config(actors, mission=mission, listen=tls_endpoint(bind, port),
                           certificate=out_dir / "router-cert.pem", private_key=out_dir / "router-key.pem",
                           credentials=out_dir / "credentials.txt")
    _write(out_dir / "router.json5", json5_text(router, comment=(
        f"The router of mission {mission!r}, made by `agora secure init`: TLS only, user/password\n"
        "authentication, access control denying what it does not allow. Start: agora router --config THIS")),
        mode=PUBLIC)
    connect = tls_endpoint(hosts[0], port)
    for actor in actors:
        config = client_config(connect=connect, ca_pem=ca.cert_pem, user=actor.name, password=passwords[actor.name])
        _write(out_dir / f"{actor.name}.json5", json5_text(config, comment=(
            f"{actor.kind} {actor.actor_id} of mission {mission!r}, made by `agora secure init`. Holds its\n"
            f"password: keep it mode 0600, on {actor.actor_id}'s machine only.")), mode=SECRET)
    return actors


def _command(actor: Actor, out_dir: Path, *, mission: str, robots: int) -> str:
    """The ``agora agent`` line starting ``actor`` ("" for the conductor, which runs no daemon)."""
    if actor.kind == "conductor":
        return ""
    extra = {"worker": f" --id {actor.actor_id}", "robot": f" --id {actor.actor_id}",
             "world": f" --robots {robots}"}.get(actor.kind, "")
    return f"agora agent {actor.kind}{extra} --mission {mission} --config {out_dir / actor.name}.json5"


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="agora secure", description="make a secured Zenoh mesh for a mission")
    sub = parser.add_subparsers(dest="action", required=True)
    p = sub.add_parser("init", help="write a CA, the router's certificate, credentials and every actor's config")
    p.add_argument("dir", type=Path, metavar="DIR", help="folder to write (made if missing)")
    p.add_argument("--robots", type=int, required=True, metavar="N", help="robots r1..rN")
    p.add_argument("--workers", type=int, default=1, metavar="W", help="compute workers w1..wW (default 1)")
    p.add_argument("--mission", default="sim", help="mission name the ACL covers (agora/{mission}/..., default sim)")
    p.add_argument("--host", action="append", metavar="NAME|ADDRESS",
                   help="a name or address the actors reach the router by (repeatable; the first is the one "
                        f"the configs connect to; default {' and '.join(DEFAULT_HOSTS)})")
    p.add_argument("--port", type=int, default=DEFAULT_PORT, help=f"router's TLS port (default {DEFAULT_PORT})")
    p.add_argument("--bind", default="0.0.0.0", help="address the router listens on (default 0.0.0.0)")
    p.add_argument("--force", action="store_true", help="overwrite the files of an existing DIR")
    return parser


def main(argv: list[str]) -> int:
    args = build_parser().parse_args(argv)
    actors = secure_init(args.dir, robots=args.robots, workers=args.workers, mission=args.mission,
                         hosts=args.host, port=args.port, bind=args.bind, force=args.force)
    out_dir = args.dir.resolve()
    print(f"wrote a secured mesh for mission {args.mission!r} in {out_dir}: CA, router certificate, "
          f"credentials for {len(actors)} actors, router.json5 and {', '.join(a.name + '.json5' for a in actors)}")
    print("start the router, then each actor (on its own machine, with its own file):")
    print(f"  agora router --config {out_dir / 'router.json5'}")
    for actor in actors:
        command = _command(actor, out_dir, mission=args.mission, robots=args.robots)
        if command:
            print(f"  {command}")
    print("Keep ca-key.pem off the mesh; copy each NAME.json5 (mode 0600) to that actor's machine only.",
          file=sys.stderr)
    return 0
