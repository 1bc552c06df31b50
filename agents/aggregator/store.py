"""The Map Aggregator's state and rules, without I/O (3.2.2).

- It buys local maps: for the cells of a submission that improve on what it
  holds (unmapped before, or now with a lower error level) it pays
  km·n·(1 − e/emax), cell by cell. A submission whose scans were taken with an
  error above emax, outside the environment, or malformed, is refused with a
  reason and changes nothing.
- Submissions are idempotent by (robot id, incarnation, sequence number): a
  resent one gets the original receipt and is never paid twice; a restarted
  robot (a new incarnation) counts its seq from 0 again, and that is new data.
- It keeps the global map as compressed local maps (the thesis's set of
  floating local maps), with a decompressed working grid for answering areas.
- For every robot it keeps the bounding box of what others submitted since that
  robot last synced, so the robot can tell cheaply whether its local map is stale.
- Updated submissions (5.2.3): after closing a loop, a robot resubmits the local
  maps redrawn from its adjusted poses, marked ``updated``. Such a submission
  replaces every earlier accepted submission of the same robot that carries any
  of its scan ids: the store wipes the cells those set, takes back what they
  earned, then buys the adjusted data like any other. To wipe without losing
  other robots' data in the same cells, the store remembers per accepted
  submission the cells it offered that differed from the map then (its own
  observations, not the base it had copied from the aggregator), the cells it
  set and what it paid; wiped cells are rebuilt from the remaining submissions'
  offers, in the order they were accepted. An updated submission that names
  nothing to replace, or leaves out scans of one it replaces (their data would
  be lost), is refused. Other robots are not paid again for data of
  theirs that a wipe brings back.
"""

from __future__ import annotations

import hashlib
from collections import deque
from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np

from agora.agents.aggregator import physics
from agora.robot_core import rle
from agora.robot_core.cells import UNMAPPED, decode_error, error_level, merge_cells
from agora.robot_core.economy import cells_revenue
from agora.robot_core.local_map import MapGeometry
from agora.schemas.compute import Economy
from agora.schemas.mapping import LocalMapSubmission, ScanRecord, SubmissionReceipt


DEDUP_WINDOW = 4096
"""Receipts kept per run of a robot (robot id, incarnation): a resend of one of the run's last
DEDUP_WINDOW accepted submissions gets its original receipt; an older one is below the run's latest
seq and refused as ``backwards`` by the actor (a robot resends only what it has no answer for, a
handful). So a flood of valid submissions under one identity keeps no more receipts than this."""


@dataclass
class Refusal(Exception):
    code: str
    reason: str


@dataclass
class Contribution:
    """What one accepted submission did to the map, so an updated one can undo it (5.2.3)."""

    rid: str
    incarnation: int
    seq: int
    index: tuple[int, int]
    scan_ids: frozenset[int]
    scans: list[ScanRecord]
    offered_rle: bytes
    """Its cells where they differed from the map when it was accepted, UNMAPPED elsewhere."""
    set_bits: bytes
    """np.packbits of the cells it changed."""
    revenue: float
    revoked_by: int | None = None
    """Sequence number of the updated submission that replaced it."""


@dataclass
class MapStore:
    geometry: MapGeometry
    economy: Economy
    grid: np.ndarray = field(init=False)
    compressed: dict[tuple[int, int], bytes] = field(default_factory=dict)
    receipts: dict[tuple[str, int, int], SubmissionReceipt] = field(default_factory=dict)
    """By submission_key: (robot id, incarnation, seq)."""
    last_seq: dict[tuple[str, int], int] = field(default_factory=dict)
    """The highest seq accepted per (robot id, incarnation): a run's seq never goes backwards."""
    window: dict[tuple[str, int], deque[int]] = field(default_factory=dict)
    """Per run, the seqs whose receipts are kept, oldest first (at most :data:`DEDUP_WINDOW`)."""
    sync_boxes: dict[str, tuple[int, int, int, int] | None] = field(default_factory=dict)
    scans: list[ScanRecord] = field(default_factory=list)
    revenue: dict[str, float] = field(default_factory=dict)
    contributions: list[Contribution] = field(default_factory=list)
    counts: dict[str, int] = field(default_factory=lambda: {"submissions": 0, "accepted": 0, "refused": 0,
                                                             "duplicates": 0})
    limits: physics.Limits | None = None
    """What the robots' sensors reach (physics.Limits.of_robot); None: the shipped robot file's."""

    def __post_init__(self) -> None:
        side = self.geometry.env_cells
        self.grid = np.full((side, side), UNMAPPED, dtype=np.uint8)
        if self.limits is None:
            self.limits = physics.default_limits(self.geometry.cell_m)

    @property
    def physical_limits(self) -> physics.Limits:
        assert self.limits is not None  # set in __post_init__
        return self.limits

    @property
    def error_scale(self) -> float:
        return self.economy.emax

    # ------------------------------------------------------------ submissions

    def _validate(self, sub: LocalMapSubmission) -> np.ndarray:
        if not self.geometry.contains(tuple(sub.index)):
            raise Refusal("out_of_bounds", f"local map {tuple(sub.index)} is outside the "
                          f"{self.geometry.maps_per_axis}x{self.geometry.maps_per_axis} grid")
        side = self.geometry.local_cells
        try:
            cells = rle.decompress(sub.cells_rle, shape=(side, side))
        except ValueError as exc:
            raise Refusal("malformed", f"cells_rle: {exc}") from exc
        worst = max((s.error_cells2 for s in sub.scans), default=0.0)
        if worst > self.economy.emax:
            raise Refusal("too_inaccurate", f"scan error {worst:.2f} cells^2 is above emax "
                          f"{self.economy.emax:g}; such data earns nothing")
        if sub.updated:
            self._check_update(sub)
        return cells

    def physical_problem(self, sub: LocalMapSubmission) -> physics.Problem | None:
        """What no robot on this floor could have sent (agents/aggregator/physics.py): scans off the
        floor, or cells that would improve the committed map and that the submission's own scans do
        not support. Checked before a submission is staged or logged; it changes nothing."""
        if problem := physics.scans_problem(sub.scans, self.geometry, limits=self.physical_limits):
            return problem
        side = self.geometry.local_cells
        try:
            cells = rle.decompress(sub.cells_rle, shape=(side, side))
        except ValueError:
            return None  # malformed: submit() refuses it with a receipt, as before
        _, improved = merge_cells(self.grid[self.geometry.slice_of(tuple(sub.index))], cells)
        return physics.unsupported_cells(cells, improved, list(sub.scans), geometry=self.geometry,
                                         index=tuple(sub.index), error_scale=self.error_scale,
                                         limits=self.physical_limits)

    def submit(self, sub: LocalMapSubmission, *, tick: int = 0) -> SubmissionReceipt:
        """Apply one submission and return its receipt (the original one for a resend)."""
        key = submission_key(sub)
        if key in self.receipts:
            self.counts["duplicates"] += 1
            return self.receipts[key]
        self.counts["submissions"] += 1
        try:
            incoming = self._validate(sub)
        except Refusal as refusal:
            self.counts["refused"] += 1
            # Not kept, nor its seq: a refusal changes nothing, and a resend is judged afresh.
            return SubmissionReceipt(rid=sub.rid, seq=sub.seq, status="refused", reason=refusal.reason, tick=tick,
                                     incarnation=sub.incarnation)
        index = tuple(sub.index)
        region = self.geometry.slice_of(index)
        replaced = self._replaced_by(sub) if sub.updated else []
        before = self.grid.copy() if replaced else None
        wiped = self._wipe(replaced) if replaced else 0
        current = self.grid[region]
        merged, improved = merge_cells(current, incoming)
        errors = decode_error(incoming[improved], error_scale=self.error_scale)
        revenue = cells_revenue(errors, km=self.economy.km, emax=self.economy.emax)
        n = int(np.count_nonzero(improved))
        changed = merged != current  # improvements, and undetermined cells filling unmapped ones
        offered = (incoming != current) & (incoming != UNMAPPED)
        self.grid[region] = merged
        taken_back = 0.0
        for old in replaced:
            old.revoked_by = sub.seq
            taken_back += old.revenue
        self.contributions.append(Contribution(
            rid=sub.rid, incarnation=sub.incarnation, seq=sub.seq, index=index,
            scan_ids=frozenset(s.scan_id for s in sub.scans),
            scans=list(sub.scans), offered_rle=rle.compress(np.where(offered, incoming, UNMAPPED).astype(np.uint8)),
            set_bits=np.packbits(changed).tobytes(), revenue=revenue))
        if before is not None:
            moved = self.grid != before
            if moved.any():
                self._mark_box(sub.rid, _bbox(np.nonzero(moved), (0, 0)))
            for refreshed in {index, *(old.index for old in replaced)}:
                self._recompress_around(refreshed)
            self.scans = [scan for c in self.contributions if c.revoked_by is None for scan in c.scans]
        else:
            if changed.any():
                self._mark_changed(sub.rid, index, changed)
                self._recompress_around(index)
            self.scans.extend(sub.scans)
        net = revenue - taken_back
        self.revenue[sub.rid] = self.revenue.get(sub.rid, 0.0) + net
        self.counts["accepted"] += 1
        receipt = SubmissionReceipt(rid=sub.rid, seq=sub.seq, status="accepted", revenue=net,
                                    cells_accepted=n, tick=tick, revoked=[old.seq for old in replaced],
                                    revenue_revoked=taken_back, cells_revoked=wiped, incarnation=sub.incarnation)
        self._keep(key, receipt)
        return receipt

    def _keep(self, key: tuple[str, int, int], receipt: SubmissionReceipt) -> None:
        """Keep an accepted submission's receipt for resends, within its run's window."""
        rid, incarnation, seq = key
        run = (rid, incarnation)
        self.last_seq[run] = max(self.last_seq.get(run, -1), seq)
        self.receipts[key] = receipt
        kept = self.window.setdefault(run, deque())
        kept.append(seq)
        while len(kept) > DEDUP_WINDOW:
            self.receipts.pop((rid, incarnation, kept.popleft()), None)

    # ------------------------------------------------------------ updated submissions (5.2.3)

    def _replaced_by(self, sub: LocalMapSubmission) -> list[Contribution]:
        """The robot's live accepted submissions that share a scan with an updated one."""
        scan_ids = {s.scan_id for s in sub.scans}
        return [c for c in self.contributions
                if c.rid == sub.rid and c.incarnation == sub.incarnation and c.revoked_by is None
                and c.scan_ids & scan_ids]

    def _check_update(self, sub: LocalMapSubmission) -> None:
        if not sub.scans:
            raise Refusal("nothing_to_replace", "an updated submission must carry the scans it replaces; it has none")
        replaced = self._replaced_by(sub)
        if not replaced:
            raise Refusal("nothing_to_replace", f"updated submission: no earlier accepted submission of "
                          f"{sub.rid!r} carries any of its scans ({_ids(s.scan_id for s in sub.scans)}); "
                          f"submit it as new data instead")
        carried = {s.scan_id for s in sub.scans}
        for old in replaced:
            if missing := old.scan_ids - carried:
                raise Refusal("incomplete_update", f"updated submission replaces submission {old.seq}, whose "
                              f"scans {_ids(missing)} it does not carry; their data would be lost (submit the "
                              f"whole redrawn local map)")

    def _wipe(self, replaced: list[Contribution]) -> int:
        """Remove the cells the replaced submissions set, rebuilding them from every other
        live submission's offers in acceptance order. Returns how many cells were wiped."""
        side = self.geometry.local_cells
        affected = np.zeros(self.grid.shape, dtype=bool)
        for old in replaced:
            bits = np.unpackbits(np.frombuffer(old.set_bits, dtype=np.uint8), count=side * side)
            affected[self.geometry.slice_of(old.index)] |= bits.reshape(side, side).astype(bool)
        gone = {id(old) for old in replaced}
        rebuilt = self.grid.copy()
        rebuilt[affected] = UNMAPPED
        for c in self.contributions:
            if c.revoked_by is not None or id(c) in gone:
                continue
            region = self.geometry.slice_of(c.index)
            mask = affected[region]
            if not mask.any():
                continue
            offered = rle.decompress(c.offered_rle, shape=(side, side))
            merged, _ = merge_cells(rebuilt[region], np.where(mask, offered, UNMAPPED).astype(np.uint8))
            won = merged != rebuilt[region]
            if won.any():  # it holds these cells now: a later update of its own must wipe them too
                bits = np.unpackbits(np.frombuffer(c.set_bits, dtype=np.uint8), count=side * side).astype(bool)
                c.set_bits = np.packbits(bits | won.ravel()).tobytes()
            rebuilt[region] = merged
        self.grid = rebuilt
        return int(np.count_nonzero(affected))

    def _mark_changed(self, rid: str, index: tuple[int, int], improved: np.ndarray) -> None:
        self._mark_box(rid, _bbox(np.nonzero(improved), self.geometry.origin_cells(index)))

    def _mark_box(self, rid: str, box: tuple[int, int, int, int]) -> None:
        for other in self.sync_boxes:
            if other != rid:
                self.sync_boxes[other] = union(self.sync_boxes.get(other), box)

    def _recompress_around(self, index: tuple[int, int]) -> None:
        """Refresh the compressed local maps that overlap the changed one."""
        i, j = index
        reach = self.geometry.local_cells // self.geometry.step_cells - 1
        for di in range(-reach, reach + 1):
            for dj in range(-reach, reach + 1):
                neighbour = (i + di, j + dj)
                if self.geometry.contains(neighbour):
                    self.compressed[neighbour] = rle.compress(self.grid[self.geometry.slice_of(neighbour)])

    # ------------------------------------------------------------ reads

    def replaced_scans(self) -> list[ScanRecord]:
        """The scans updated submissions replaced, as first submitted (before any adjustment),
        for those scans the map still holds; in scan-id order."""
        live = {scan.scan_id for scan in self.scans}
        first: dict[int, ScanRecord] = {}
        for c in self.contributions:
            if c.revoked_by is not None:
                for scan in c.scans:
                    if scan.scan_id in live:
                        first.setdefault(scan.scan_id, scan)
        return [first[k] for k in sorted(first)]

    def register(self, rid: str) -> None:
        """Start tracking sync for a robot (everything already mapped is news to it)."""
        if rid not in self.sync_boxes:
            mapped = np.nonzero(error_level(self.grid) >= 0)
            if mapped[0].size:
                self.sync_boxes[rid] = (int(mapped[1].min()), int(mapped[0].min()),
                                        int(mapped[1].max()) + 1, int(mapped[0].max()) + 1)
            else:
                self.sync_boxes[rid] = None

    def sync(self, rid: str, index: tuple[int, int]) -> tuple[bool, tuple[int, int, int, int] | None]:
        """Is the robot's local map stale? Clears its box when it is (the robot re-fetches now)."""
        self.register(rid)
        box = self.sync_boxes.get(rid)
        if box is None or not self.geometry.contains(tuple(index)):
            return False, None
        ox, oy = self.geometry.origin_cells(tuple(index))
        side = self.geometry.local_cells
        if intersects(box, (ox, oy, ox + side, oy + side)):
            self.sync_boxes[rid] = None
            return True, box
        return False, box

    def local_map(self, index: tuple[int, int]) -> np.ndarray:
        """The committed cells of one local map (decompressed from the store)."""
        data = self.compressed.get(tuple(index))
        side = self.geometry.local_cells
        if data is None:
            return np.full((side, side), UNMAPPED, dtype=np.uint8)
        return rle.decompress(data, shape=(side, side))

    def area(self, ix0: int, iy0: int, ix1: int, iy1: int) -> np.ndarray:
        side = self.geometry.env_cells
        if not (0 <= ix0 < ix1 <= side and 0 <= iy0 < iy1 <= side):
            raise ValueError(f"area [{ix0},{ix1})x[{iy0},{iy1}) is outside the {side}x{side} map")
        return self.grid[iy0:iy1, ix0:ix1].copy()

    def target_stats(self, index: tuple[int, int]) -> np.ndarray:
        n, t = self.geometry.targets_per_axis, self.geometry.target_cells
        cells = self.local_map(index)
        return (error_level(cells) >= 0).reshape(n, t, n, t).mean(axis=(1, 3)).astype(np.float32)

    def wide_area(self) -> tuple[np.ndarray, np.ndarray]:
        """Mapped and occupied fractions per local map, from the target statistics (4.2.5).

        The environment's 14x14-cell targets are counted first; each local map is
        the 6x6 block of targets it covers.
        """
        g = self.geometry
        t, n_targets = g.target_cells, g.env_cells // g.target_cells
        level = error_level(self.grid)
        mapped = (level >= 0).reshape(n_targets, t, n_targets, t).sum(axis=(1, 3))
        occupied = ((level >= 0) & (self.grid < UNMAPPED)).reshape(n_targets, t, n_targets, t).sum(axis=(1, 3))
        per_map, step = g.targets_per_axis, g.step_cells // t
        n = g.maps_per_axis
        mapped_maps = np.zeros((n, n), dtype=np.float32)
        occupied_maps = np.zeros((n, n), dtype=np.float32)
        for j in range(n):
            for i in range(n):
                block = (slice(j * step, j * step + per_map), slice(i * step, i * step + per_map))
                m = mapped[block].sum()
                mapped_maps[j, i] = m / (g.local_cells * g.local_cells)
                occupied_maps[j, i] = occupied[block].sum() / m if m else 0.0
        return mapped_maps, occupied_maps

    def map_sha256(self) -> str:
        return hashlib.sha256(self.grid.tobytes()).hexdigest()


def submission_key(sub: LocalMapSubmission) -> tuple[str, int, int]:
    """What makes a submission the same one: (robot id, incarnation, seq)."""
    return (sub.rid, sub.incarnation, sub.seq)


def _ids(ids: Iterable[int]) -> str:
    ordered = sorted(ids)
    return ", ".join(map(str, ordered[:5])) + (", ..." if len(ordered) > 5 else "")


def _bbox(nonzero: tuple[np.ndarray, np.ndarray], origin: tuple[int, int]) -> tuple[int, int, int, int]:
    iy, ix = nonzero
    ox, oy = origin
    return (int(ix.min()) + ox, int(iy.min()) + oy, int(ix.max()) + ox + 1, int(iy.max()) + oy + 1)


def union(a: tuple[int, int, int, int] | None, b: tuple[int, int, int, int]) -> tuple[int, int, int, int]:
    if a is None:
        return b
    return (min(a[0], b[0]), min(a[1], b[1]), max(a[2], b[2]), max(a[3], b[3]))


def intersects(a: tuple[int, int, int, int], b: tuple[int, int, int, int]) -> bool:
    return a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]
