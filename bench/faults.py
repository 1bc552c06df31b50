"""Faults (issue 26, point 11): how fast the team notices a dead or frozen robot, what hostile
traffic the aggregator handles per second, and the flood slowdown of bench/flood.py.

Real processes on loopback, each with the shipped Zenoh configs (deploy/zenoh/router.json5
for ``agora router``, client.json5 for every daemon: a 1 s lease): a router, the world, the
Map Aggregator, the Coalition Arbiter, and one ``agora agent robot`` daemon per trial. In
each trial the robot is made the supervisor of a coalition (this script proposes on its key
and bids as a partner of its own), then it is SIGKILLed (or SIGSTOPped); the script times,
from the signal, the aggregator's ``team/events`` naming it gone and the arbiter's
``coalitions/events`` dissolving its coalition. Then it sends malformed requests and
schema-valid requests the aggregator refuses, a window of them in flight, and counts the
typed answers per second of wall time and of the aggregator's CPU time.

Prints a table and writes it to docs/results/faults.md (commit, date and command on top).

    .venv/bin/python bench/faults.py [--trials 5] [--hostile 3000] [--flood-steps 120]
"""

from __future__ import annotations

import argparse
import asyncio
import datetime
import os
import signal
import statistics
import subprocess
import sys
import threading
import time
from collections import Counter
from pathlib import Path

import numpy as np
import zenoh

from agora.agents.runtime import keys
from agora.agents.runtime.bus import Bus, BusError, RemoteError
from agora.agents.runtime.zenoh_config import client_config
from agora.schemas import SchemaError, decode
from agora.schemas.coalition import Bid, CoalitionEvent, CoalitionReceipt, CoalitionRegion, Proposal, ViewRequest
from agora.schemas.common import Ack, ErrorReply, PoseData
from agora.schemas.mapping import LocalMapSubmission, MapAreaRequest, ScanRecord, TeamState

REPO = Path(__file__).resolve().parents[1]
RESULTS = REPO / "docs" / "results" / "faults.md"
MISSION = "faults"
WAIT_S = 30.0
WINDOW = 32


class Daemon:
    """``python -m agora.deploy.cli ARGS`` with stderr drained; ``started`` once it prints ``running``."""

    def __init__(self, *args: str) -> None:
        self.proc = subprocess.Popen([sys.executable, "-m", "agora.deploy.cli", *args], cwd=REPO,
                                     stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                     stderr=subprocess.PIPE, text=True, start_new_session=True)
        self.started = threading.Event()
        self.lines: list[str] = []
        threading.Thread(target=self._drain, daemon=True).start()

    def _drain(self) -> None:
        for line in self.proc.stderr:  # type: ignore[union-attr]
            self.lines.append(line.rstrip())
            if "running" in line:
                self.started.set()

    def wait_started(self) -> None:
        if not self.started.wait(WAIT_S):
            raise RuntimeError(f"{self.proc.args[3:]} did not start: {self.lines[-5:]}")

    def cpu_s(self) -> float:
        fields = Path(f"/proc/{self.proc.pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")

    def end(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGCONT)
            self.proc.terminate()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()


class Watch:
    """The script's own view of the mesh: team and coalition events, with arrival times."""

    def __init__(self, bus: Bus) -> None:
        self.gone_at: dict[str, float] = {}
        self.dissolved_at: dict[str, float] = {}
        self.formed: dict[str, asyncio.Event] = {}
        self.changed = asyncio.Event()
        bus.subscribe(keys.TEAM_EVENTS, self._team, expected=TeamState)
        bus.subscribe(keys.COALITION_EVENTS, self._coalition, expected=CoalitionEvent)

    def _team(self, _key: str, team: TeamState) -> None:
        now = time.perf_counter()
        for rid in team.gone:
            self.gone_at.setdefault(rid, now)
        self.changed.set()

    def _coalition(self, _key: str, event: CoalitionEvent) -> None:
        now = time.perf_counter()
        if event.kind == "formed":
            self.formed.setdefault(event.supervisor, asyncio.Event()).set()
        if event.kind == "dissolved" and event.cause:
            self.dissolved_at.setdefault(event.cause, now)
        self.changed.set()

    async def until(self, done) -> None:
        deadline = time.monotonic() + WAIT_S
        while not done():
            self.changed.clear()
            await asyncio.wait_for(self.changed.wait(), max(deadline - time.monotonic(), 0.01))


def _proposal(rid: str, seq: int, expiry: int) -> Proposal:
    return Proposal(supervisor=rid, seq=seq, pose=PoseData(x_m=2.0, y_m=3.0, theta_rad=0.0),
                    cov_xy_m2=np.diag([1e-4, 1e-4]), error_cells2=1.0,
                    region=CoalitionRegion(centre_x_m=2.52, centre_y_m=2.52), expiry_tick=expiry,
                    supervisor_cost=1.0)


async def form_coalition(bus: Bus, watch: Watch, rid: str, partner: str) -> None:
    """Make robot ``rid`` the supervisor of a coalition with ``partner`` (both must be alive)."""
    deadline = time.monotonic() + WAIT_S
    while True:
        tick = (await bus.ask(keys.coalition_request(partner, "view"), ViewRequest(rid=partner),
                              expected=object, timeout_s=5.0)).tick
        try:
            receipt = await bus.ask(keys.coalition_request(rid, "propose"), _proposal(rid, 1, tick + 4),
                                    expected=CoalitionReceipt, timeout_s=5.0)
            break
        except RemoteError as exc:  # the arbiter has not heard of the robot's token yet
            if exc.error.code != "not_alive" or time.monotonic() > deadline:
                raise
            await asyncio.sleep(0.05)
    await bus.ask(keys.coalition_request(partner, "bid"),
                  Bid(bidder=partner, seq=1, proposal_id=receipt.ref, value=0.5, expected_revenue=1.0,
                      error_cells2=1.0), expected=CoalitionReceipt, timeout_s=5.0)
    formed = watch.formed.setdefault(rid, asyncio.Event())
    await asyncio.wait_for(formed.wait(), WAIT_S)


async def trial(bus: Bus, watch: Watch, endpoint: str, rid: str, sig: signal.Signals) -> tuple[float, float]:
    """Seconds from ``sig`` to the robot marked gone, and to its coalition dissolved."""
    robot = Daemon("agent", "robot", "--id", rid, "--mission", MISSION, "--config", "client", "--connect", endpoint)
    partner = Bus.open(client_config(endpoint), mission=MISSION, name=f"partner-of-{rid}")
    try:
        robot.wait_started()
        partner.declare_token(keys.alive("robot", f"p{rid}"))
        await form_coalition(bus, watch, rid, f"p{rid}")
        sent = time.perf_counter()
        robot.proc.send_signal(sig)
        await watch.until(lambda: rid in watch.gone_at and rid in watch.dissolved_at)
        return watch.gone_at[rid] - sent, watch.dissolved_at[rid] - sent
    finally:
        robot.proc.kill()
        robot.end()
        partner.close()


async def _raw_ask(session: zenoh.Session, key: str, payload: bytes) -> bytes | None:
    loop = asyncio.get_running_loop()
    future: asyncio.Future[bytes | None] = loop.create_future()

    def on_reply(reply: zenoh.Reply) -> None:
        data = reply.err.payload.to_bytes() if reply.err is not None else None
        loop.call_soon_threadsafe(lambda: future.done() or future.set_result(data))

    def on_done() -> None:
        loop.call_soon_threadsafe(lambda: future.done() or future.set_result(None))

    session.get(key, zenoh.handlers.Callback(on_reply, on_done, indirect=False), payload=payload, timeout=10.0)
    return await future


def _hostile(n: int) -> tuple[str, object]:
    """The n-th hostile request: (kind, message or raw bytes)."""
    kind = n % 5
    if kind == 0:
        return "malformed", b"\x93\xa1x" + os.urandom(8)  # truncated msgpack
    if kind == 1:
        return "malformed", Ack(detail="not a submission")  # a valid message of the wrong type
    if kind == 2:
        return "refusal", LocalMapSubmission(rid="mallory", seq=n, index=(999, 999), cells_rle=b"")
    if kind == 3:
        scan = ScanRecord(scan_id=n, pose=PoseData(x_m=0.5, y_m=0.5, theta_rad=0.0), error_cells2=1e9)
        return "refusal", LocalMapSubmission(rid="mallory", seq=n, index=(0, 0), cells_rle=b"\x00\x00", scans=[scan])
    return "refusal", MapAreaRequest(ix0=0, iy0=0, ix1=10**6, iy1=10**6)


async def hostile_rate(bus: Bus, aggregator: Daemon, count: int) -> tuple[float, float, Counter[str]]:
    """Hostile requests answered per wall second and per aggregator CPU second, and the answers."""
    answers: Counter[str] = Counter()
    pending: set[asyncio.Task[None]] = set()

    async def one(n: int) -> None:
        kind, msg = _hostile(n)
        suffix = keys.MAP_AREA if isinstance(msg, MapAreaRequest) else keys.map_submit(getattr(msg, "rid", "r1"))
        if isinstance(msg, bytes):
            data = await _raw_ask(bus.session, bus.key(suffix), msg)
            try:
                answers[f"{kind}: {decode(data, ErrorReply).code}" if data else f"{kind}: no answer"] += 1
            except SchemaError:
                answers[f"{kind}: undecodable answer"] += 1
            return
        try:
            reply = await bus.ask(suffix, msg, expected=object, timeout_s=10.0)
            status = getattr(reply, "status", "accepted")  # a submission's refusal is a receipt
            answers[f"{kind}: {'receipt ' + status if status != 'accepted' else 'ACCEPTED'}"] += 1
        except RemoteError as exc:
            answers[f"{kind}: {exc.error.code}"] += 1
        except BusError as exc:
            answers[f"{kind}: {type(exc).__name__}"] += 1

    cpu0, wall0 = aggregator.cpu_s(), time.perf_counter()
    for n in range(count):
        if len(pending) >= WINDOW:
            _, pending = await asyncio.wait(pending, return_when=asyncio.FIRST_COMPLETED)
        pending.add(asyncio.ensure_future(one(n)))
    await asyncio.wait(pending)
    wall_s, cpu_s = time.perf_counter() - wall0, aggregator.cpu_s() - cpu0
    return count / wall_s, count / max(cpu_s, 1e-9), answers


def _stats(values: list[float]) -> str:
    ms = sorted(v * 1e3 for v in values)
    return f"{statistics.median(ms):8.1f} {ms[-1]:8.1f}"


async def measure(args: argparse.Namespace) -> list[str]:
    port = _free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    router = Daemon("router", "--config", "router", "--listen", endpoint)
    router.wait_started()
    common = ("--mission", MISSION, "--config", "client", "--connect", endpoint)
    services = {kind: Daemon("agent", kind, *common, *extra) for kind, extra in
                (("world", ("--robots", str(2 * args.trials))), ("map-aggregator", ()),
                 ("coalition-arbiter", ()))}
    bus = Bus.open(client_config(endpoint), mission=MISSION, name="faults-bench")
    try:
        for daemon in services.values():
            daemon.wait_started()
        watch = Watch(bus)
        killed = [await trial(bus, watch, endpoint, f"r{i + 1}", signal.SIGKILL) for i in range(args.trials)]
        stopped = [await trial(bus, watch, endpoint, f"r{args.trials + i + 1}", signal.SIGSTOP)
                   for i in range(args.trials)]
        wall_rate, cpu_rate, answers = await hostile_rate(bus, services["map-aggregator"], args.hostile)
        alive_after = all(d.proc.poll() is None for d in services.values())
    finally:
        bus.close()
        for daemon in (*services.values(), router):
            daemon.end()
    lease = "1 s lease (deploy/zenoh/client.json5, router.json5)"
    rows = [f"{'measure':<52} {'median':>8} {'max':>8}  goal",
            f"{'SIGKILL robot -> gone in team/events [ms]':<52} {_stats([k[0] for k in killed])}  <= 100",
            f"{'SIGKILL robot -> coalition dissolved [ms]':<52} {_stats([k[1] for k in killed])}  <= 100",
            f"{'SIGSTOP robot -> gone in team/events [ms], ' + lease[:9]:<52} "
            f"{_stats([s[0] for s in stopped])}  <= 1500",
            f"{'SIGSTOP robot -> coalition dissolved [ms]':<52} {_stats([s[1] for s in stopped])}  <= 1500",
            "",
            f"hostile requests to the aggregator: {args.hostile} ({WINDOW} in flight), "
            f"{wall_rate:.0f}/s wall, {cpu_rate:.0f} per aggregator CPU second; services alive after: "
            f"{'yes' if alive_after else 'NO'}",
            "answers: " + ", ".join(f"{k} {v}" for k, v in sorted(answers.items())),
            f"({args.trials} trials each; {lease}; times from the signal to the event's arrival here)"]
    if args.flood_steps:
        sys.path.insert(0, str(Path(__file__).parent))
        import flood

        flood_args = argparse.Namespace(robots=args.flood_robots, steps=args.flood_steps, seed=1, rate=args.flood_rate)
        base, flooded = await flood.measure(flood_args)
        rows += ["", f"flood (bench/flood.py --robots {args.flood_robots} --steps {args.flood_steps} "
                     f"--rate {args.flood_rate:g}):", *flood.table(base, flooded)]
    return rows


def _free_port() -> int:
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def write_results(rows: list[str], argv: list[str]) -> None:
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=REPO, capture_output=True,
                            text=True).stdout.strip() or "unknown"
    dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=REPO,
                           capture_output=True, text=True).stdout.strip()
    date = datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC")
    command = " ".join([".venv/bin/python", "bench/faults.py", *argv])
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(
        "# Faults: detection times, hostile traffic, flood slowdown\n\n"
        f"Written by `bench/faults.py` (do not edit by hand).\n\n"
        f"- commit: `{commit}`{' (with uncommitted changes)' if dirty else ''}\n- date: {date}\n"
        f"- command: `{command}`\n- machine: {os.cpu_count()} cores, load average "
        f"{' '.join(f'{x:.1f}' for x in os.getloadavg())} at the end\n\n"
        "```\n" + "\n".join(rows) + "\n```\n", encoding="utf-8")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=5, help="robots killed, and robots stopped")
    parser.add_argument("--hostile", type=int, default=3000, help="hostile requests sent to the aggregator")
    parser.add_argument("--flood-steps", type=int, default=120, help="steps of bench/flood.py's missions (0: skip)")
    parser.add_argument("--flood-robots", type=int, default=4)
    parser.add_argument("--flood-rate", type=float, default=400.0)
    parser.add_argument("--no-write", action="store_true", help="print only; leave docs/results/faults.md")
    args = parser.parse_args()
    rows = asyncio.run(measure(args))
    print("\n".join(rows))
    if not args.no_write:
        write_results(rows, sys.argv[1:])
        print(f"wrote {RESULTS.relative_to(REPO)}")


if __name__ == "__main__":
    main()
