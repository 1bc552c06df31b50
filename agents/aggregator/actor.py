"""The Map Aggregator actor: the team's communication hub (3.2.1, 3.2.2).

Serves ``map/submit/{rid}``, ``map/area``, ``map/sync/{rid}``, ``map/targets``,
``map/wide``, ``map/blocked/{rid}``, ``map/summary``, ``team`` and
``team/report/{rid}``; a request on a robot's key that names another robot is
refused as ``forged`` (agents/runtime/identity.py). In lockstep, submissions and
state reports received during tick k are staged and committed at the barrier in
canonical order (robot id, then sequence number); every read during tick k sees
the state committed at the end of tick k−1. Running free, they apply at once.
Liveliness marks robots gone when their token disappears.
"""

from __future__ import annotations

import logging
from collections import Counter

import numpy as np

from agora.agents.aggregator import physics
from agora.agents.aggregator.journal import Journal, JournalEntry
from agora.agents.aggregator.store import MapStore, submission_key
from agora.agents.runtime import keys
from agora.agents.runtime.actor import Actor
from agora.agents.runtime.transport import Bus
from agora.robot_core.planning.terrain import known_free_terrain, unseen_terrain
from agora.schemas.common import Ack, CommitRequest, ErrorReply
from agora.schemas.mapping import (
    BlockedReport,
    LocalMapSubmission,
    MapAreaRequest,
    MapPatch,
    MapSummary,
    SubmissionReceipt,
    SyncRequest,
    SyncStatus,
    TargetStats,
    TargetStatsRequest,
    TeamState,
    WideAreaGrid,
    WideAreaRequest,
)
from agora.schemas.robot import RobotState

log = logging.getLogger(__name__)

STAGED_PER_ROBOT = 16
"""Submissions of one robot id staged within one tick; more are answered ``busy`` (the robot
keeps them and resends). An honest robot hands in one or two per tick; the bound keeps a
flooding client from filling memory and the commit with work."""

STAGED_TOTAL = 2048
"""Submissions of all robots staged within one tick; more are answered ``busy``. 32 honest robots
handing in everything at the last tick stage at most 32 x STAGED_PER_ROBOT = 512; the bound keeps
a flood under many invented ids (an open mesh lets a client name any robot) from filling memory."""

PENDING_RECEIPTS_PER_ROBOT = 256
"""Receipts kept for a robot until its next sync; older ones are dropped (a robot that never
syncs cannot grow memory; one that missed a receipt resends and gets it again)."""

PENDING_ROBOTS = 1024
"""Robots whose receipts are kept until they sync; the one that synced longest ago is forgotten
first (honest robots sync every tick). Bounds the table however many ids a flood invents."""


class MapAggregator(Actor):
    kind = "map-aggregator"

    def __init__(self, bus: Bus, store: MapStore, *, lockstep: bool, actor_id: str = "map-aggregator",
                 journal: Journal | None = None) -> None:
        super().__init__(bus, actor_id)
        self.store = store
        self.journal = journal
        self.lockstep = lockstep
        self.tick = 0
        self.staged_submissions: list[LocalMapSubmission] = []
        self._staged_keys: set[tuple[str, int, int]] = set()
        self.staged_states: dict[str, RobotState] = {}
        self.team: dict[str, RobotState] = {}
        self.last_report: dict[str, tuple[int, int]] = {}
        """(incarnation, tick) of each robot's latest accepted state report."""
        self.gone: set[str] = set()
        self.pending_receipts: dict[str, list[SubmissionReceipt]] = {}
        self.bad_requests = 0
        self.refusals: Counter[str] = Counter()
        """Requests refused with a typed error, by code."""
        self.staged_busy = 0
        self.committed_tick = 0
        self._staged_per_robot: dict[str, int] = {}
        self.blocked: set[tuple[int, int]] = set()
        self.staged_blocked: set[tuple[int, int]] = set()
        self._wide_cache: tuple[int, np.ndarray, np.ndarray] | None = None
        self._terrain_cache: tuple[int, np.ndarray, np.ndarray] | None = None

    async def on_start(self) -> None:
        if self.journal is not None:
            replayed = 0
            for entry in self.journal.replay():
                self.store.submit(entry.submission, tick=entry.tick)
                self.tick = max(self.tick, entry.tick)
                replayed += 1
            if replayed:
                log.info("replayed %d submissions; map %s", replayed, self.store.map_sha256()[:12])
        b = self.bus
        b.queryable(keys.map_submit("*"), self._submit, expected=LocalMapSubmission, sender="rid", client_chunk=2)
        b.queryable(keys.MAP_AREA, self._area, expected=MapAreaRequest)
        b.queryable(keys.map_sync("*"), self._sync, expected=SyncRequest, sender="rid", client_chunk=2)
        b.queryable(keys.MAP_TARGETS, self._targets, expected=TargetStatsRequest)
        b.queryable(keys.MAP_SUMMARY, self._summary)
        b.queryable(keys.MAP_WIDE_AREA, self._wide_area, expected=WideAreaRequest)
        b.queryable(keys.map_blocked("*"), self._blocked, expected=BlockedReport, sender="rid", client_chunk=2)
        b.queryable(keys.TEAM, self._team)
        b.queryable(keys.team_report("*"), self._report, expected=RobotState, sender="rid", client_chunk=2)
        b.queryable(keys.clock_commit(self.id), self._commit, expected=CommitRequest)
        # In place, not through the mailbox: a robot is marked gone the moment its token goes, never behind
        # queued requests (issue 26, point 11). Safe: no handler of this actor awaits mid-way.
        b.watch_liveliness(keys.alive_all("robot"), self._robot_liveliness, in_place=True)

    def _refuse(self, code: str, message: str, field: str = "") -> ErrorReply:
        self.bad_requests += 1
        self.refusals[code] += 1
        return ErrorReply(code=code, message=message, field=field)

    async def _submit(self, _key: str, sub: LocalMapSubmission) -> SubmissionReceipt | ErrorReply:
        if not self.store.geometry.contains(tuple(sub.index)):
            return self._refuse("out_of_bounds", f"local map {tuple(sub.index)} is outside the map", "index")
        key = submission_key(sub)
        if key in self.store.receipts:
            return self.store.submit(sub, tick=self.tick)  # a resend: the original receipt
        staged = SubmissionReceipt(rid=sub.rid, seq=sub.seq, status="staged", incarnation=sub.incarnation)
        if key in self._staged_keys:
            return staged
        # Within one lockstep tick, staged submissions may arrive in any order (the barrier sorts them);
        # below what has been decided, a new seq is a run going backwards.
        latest = self.store.last_seq.get((sub.rid, sub.incarnation), -1)
        if sub.seq < latest:
            return self._refuse("backwards", f"seq {sub.seq} of {sub.rid} (run {sub.incarnation}) is new but "
                                f"below its latest {latest}: a run's seq never goes backwards", "seq")
        if self.lockstep and (busy := self._staging_full(sub.rid)) is not None:
            return busy  # before the physical check, the costly part: a flood past its budget costs little
        if problem := self.store.physical_problem(sub):
            return self._refuse("unphysical", problem.message, problem.field)
        if not self.lockstep:
            return self._decide(sub, self.tick)
        self._staged_per_robot[sub.rid] = self._staged_per_robot.get(sub.rid, 0) + 1
        self.staged_submissions.append(sub)
        self._staged_keys.add(key)
        return staged

    def _staging_full(self, rid: str) -> ErrorReply | None:
        """``busy`` if robot ``rid``, or the tick as a whole, has staged all it may this tick."""
        if self._staged_per_robot.get(rid, 0) >= STAGED_PER_ROBOT:
            self.staged_busy += 1
            return ErrorReply(code="busy", message=f"{STAGED_PER_ROBOT} submissions of {rid!r} already "
                              f"staged in tick {self.tick + 1}; resend later", field="rid")
        if len(self.staged_submissions) >= STAGED_TOTAL:
            self.staged_busy += 1
            return ErrorReply(code="busy", message=f"{STAGED_TOTAL} submissions already staged in tick "
                              f"{self.tick + 1}; resend later")
        return None

    async def _area(self, _key: str, request: MapAreaRequest) -> MapPatch | ErrorReply:
        try:
            cells = self.store.area(request.ix0, request.iy0, request.ix1, request.iy1)
        except ValueError as exc:
            return self._refuse("out_of_bounds", str(exc))
        return MapPatch(ix0=request.ix0, iy0=request.iy0, cells=cells)

    async def _sync(self, _key: str, request: SyncRequest) -> SyncStatus | ErrorReply:
        if not self.store.geometry.contains(tuple(request.index)):
            return self._refuse("out_of_bounds", f"local map {tuple(request.index)} is outside the map", "index")
        stale, box = self.store.sync(request.rid, tuple(request.index))
        receipts = self.pending_receipts.pop(request.rid, [])
        return SyncStatus(stale=stale, bbox=box if stale else None, receipts=receipts, tick=self.tick)

    async def _targets(self, _key: str, request: TargetStatsRequest) -> TargetStats | ErrorReply:
        if not self.store.geometry.contains(tuple(request.index)):
            return self._refuse("out_of_bounds", f"local map {tuple(request.index)} is outside the map", "index")
        return TargetStats(index=tuple(request.index), mapped_fraction=self.store.target_stats(tuple(request.index)))

    async def _wide_area(self, _key: str, request: WideAreaRequest) -> WideAreaGrid:
        accepted = self.store.counts["accepted"]
        if self._wide_cache is None or self._wide_cache[0] != accepted:
            self._wide_cache = (accepted, *self.store.wide_area())
        _, mapped, occupied = self._wide_cache
        terrain = unseen = None
        if request.terrain:
            if self._terrain_cache is None or self._terrain_cache[0] != accepted:
                grid = self.store.grid
                self._terrain_cache = (accepted, known_free_terrain(grid), unseen_terrain(grid))
            _, terrain, unseen = self._terrain_cache
        blocked = np.zeros(mapped.shape, dtype=bool)
        for i, j in self.blocked:
            blocked[j, i] = True
        return WideAreaGrid(mapped_fraction=mapped, occupied_fraction=occupied, blocked=blocked, tick=self.tick,
                            terrain=terrain, unseen=unseen)

    async def _blocked(self, _key: str, report: BlockedReport) -> Ack | ErrorReply:
        if not self.store.geometry.contains(tuple(report.index)):
            return self._refuse("out_of_bounds", f"local map {tuple(report.index)} is outside the map", "index")
        if self.lockstep:
            self.staged_blocked.add(tuple(report.index))
        else:
            self.blocked.add(tuple(report.index))
        return Ack()

    def figures(self) -> dict[str, float]:
        c = self.store.counts
        return {"tick": float(self.tick), "submissions": float(c["submissions"]), "accepted": float(c["accepted"]),
                "refused": float(c["refused"]), "duplicates": float(c["duplicates"]),
                "bad_requests": float(self.bad_requests + self.bus.bad_payloads),
                "robots": float(len(self.team)), "gone": float(len(self.gone)),
                **{f"table_{name}": float(n) for name, n in self.table_sizes().items()}}

    def table_sizes(self) -> dict[str, int]:
        """Entries of every table that a client's traffic could grow (bench/flood.py reports them):
        each is bounded, or grows only with data the aggregator accepted (the map's own history)."""
        store = self.store
        return {
            "receipts": len(store.receipts),  # accepted, at most DEDUP_WINDOW per run
            "runs": len(store.last_seq),  # runs with an accepted submission
            "contributions": len(store.contributions),  # accepted: the map's history (5.2.3)
            "contribution_kb": sum(len(c.offered_rle) + len(c.set_bits) for c in store.contributions) // 1024,
            "scans": len(store.scans),  # of accepted submissions
            "staged": len(self.staged_submissions),  # at most STAGED_TOTAL
            "pending_receipts": sum(len(v) for v in self.pending_receipts.values()),
            "team": len(self.team),
            "sync_boxes": len(store.sync_boxes),
            "budget_clients": sum(gate.clients for gate in self.bus.gates.values()),  # at most max_clients each
        }

    def labels(self) -> dict[str, str]:
        return {"map_sha256": self.store.map_sha256()}

    async def _summary(self, _key: str, _request: object) -> MapSummary:
        c = self.store.counts
        return MapSummary(submissions=c["submissions"], accepted=c["accepted"], refused=c["refused"],
                          duplicates=c["duplicates"],
                          bad_requests=self.bad_requests + self.bus.bad_payloads + self.bus.forged,
                          revenue=dict(sorted(self.store.revenue.items())), scans=list(self.store.scans),
                          map_sha256=self.store.map_sha256(), replaced_scans=self.store.replaced_scans(),
                          refusals=self._refusal_counts(), errors=dict(sorted(self.bus.errors.items())),
                          busy=self.bus.busy_replies + self.staged_busy,
                          env_cells=self.store.geometry.env_cells, cell_m=self.store.geometry.cell_m)

    def _refusal_counts(self) -> dict[str, int]:
        counts = Counter(self.refusals)
        counts["malformed"] += self.bus.bad_payloads
        counts["forged"] += self.bus.forged
        return {code: n for code, n in sorted(counts.items()) if n}

    async def _team(self, _key: str, _request: object) -> TeamState:
        return self._team_state()

    def _team_state(self) -> TeamState:
        return TeamState(robots=[self.team[rid] for rid in sorted(self.team)], gone=sorted(self.gone))

    async def _report(self, _key: str, state: RobotState) -> Ack | ErrorReply:
        if problem := physics.state_problem(state, self.store.geometry, limits=self.store.physical_limits):
            return self._refuse("unphysical", problem.message, problem.field)
        incarnation, tick = self.last_report.get(state.rid, (state.incarnation, -1))
        if incarnation == state.incarnation and state.tick < tick:
            return self._refuse("backwards", f"tick {state.tick} of {state.rid} is below its last report's {tick}",
                                "tick")
        self.last_report[state.rid] = (state.incarnation, state.tick)
        if self.lockstep:
            self.staged_states[state.rid] = state
        else:
            self.team[state.rid] = state
        return Ack()

    async def _commit(self, _key: str, request: CommitRequest) -> Ack | ErrorReply:
        if request.tick < self.tick:
            return self._refuse("backwards", f"commit of tick {request.tick}: tick {self.tick} is committed "
                                "already", "tick")
        if request.tick <= self.committed_tick:  # the conductor asking again after a late answer
            return Ack(detail=f"committed {request.tick}")
        self.committed_tick = request.tick
        for sub in sorted(self.staged_submissions, key=submission_key):
            self._pend(self._decide(sub, request.tick))
        self.staged_submissions.clear()
        self._staged_keys.clear()
        self._staged_per_robot.clear()
        for rid in sorted(self.staged_states):
            self.team[rid] = self.staged_states[rid]
        self.staged_states.clear()
        self.blocked |= self.staged_blocked
        self.staged_blocked.clear()
        self.tick = request.tick
        return Ack(detail=f"committed {request.tick}")

    def _pend(self, receipt: SubmissionReceipt) -> None:
        """Keep a receipt for the robot's next sync. A sync takes a robot's list out, so the robots
        that have not synced for longest come first; past PENDING_ROBOTS robots they are forgotten
        (they resend, and get their receipts then)."""
        pending = self.pending_receipts.get(receipt.rid)
        if pending is None:
            while len(self.pending_receipts) >= PENDING_ROBOTS:
                del self.pending_receipts[next(iter(self.pending_receipts))]
            pending = self.pending_receipts[receipt.rid] = []
        pending.append(receipt)
        del pending[:-PENDING_RECEIPTS_PER_ROBOT]

    def _decide(self, sub: LocalMapSubmission, tick: int) -> SubmissionReceipt:
        """Apply, then log what was accepted, before anyone hears of it: what was answered is
        always in the journal. A refusal changed nothing and is not kept (a client sending
        garbage cannot grow the journal)."""
        duplicate = submission_key(sub) in self.store.receipts
        receipt = self.store.submit(sub, tick=tick)
        if self.journal is not None and not duplicate and receipt.status == "accepted":
            self.journal.append(JournalEntry(tick=tick, submission=sub))
        return receipt

    async def on_stop(self) -> None:
        if self.journal is not None:
            self.journal.close()

    def _robot_liveliness(self, key: str, alive: bool) -> None:
        rid = keys.last_chunk(key)
        if alive:
            changed = rid in self.gone
            self.gone.discard(rid)
            self.store.register(rid)
        else:
            changed = rid not in self.gone
            self.gone.add(rid)
            log.info("robot %s is gone", rid)
        if changed:
            self.bus.publish(keys.TEAM_EVENTS, self._team_state())
