"""Map Aggregator messages (3.2.2): submissions, receipts, areas, sync, team."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from agora.schemas.codec import message, spec
from agora.schemas.common import PoseData
from agora.schemas.robot import RobotState


@message
@dataclass(frozen=True)
class ScanRecord:
    """Where one scan in a local map was taken from, as the robot believed."""

    scan_id: int = spec("scan id", lo=0)
    pose: PoseData = spec("estimated pose at capture")
    error_cells2: float = spec("error magnitude at capture [cells^2]", lo=0.0)


@message
@dataclass(frozen=True)
class LocalMapSubmission:
    """A robot's local map offered for sale (2.2.4, 3.2.2). Idempotent by (rid, incarnation, seq)."""

    rid: str = spec("submitting robot (must be the robot of the key map/submit/{rid})")
    seq: int = spec("robot's submission sequence number, counted from 0 in each run", lo=0)
    index: tuple[int, int] = spec("local map index (i along x, j along y)")
    cells_rle: bytes = spec("run-length-compressed 84x84 uint8 grid")
    scans: list[ScanRecord] = spec("scans drawn into this map", default_factory=list)
    updated: bool = spec("replaces this robot's earlier submissions carrying any of these scan ids, after a "
                         "loop close (5.2.3)", default=False)
    incarnation: int = spec("the run of the robot that sent it: a nonzero id the robot draws at start, so that a "
                            "restarted robot's seq 0 is new data, not a resend; 0: the sender does not say",
                            lo=0, default=0)


@message
@dataclass(frozen=True)
class SubmissionReceipt:
    """The aggregator's answer to one submission."""

    rid: str = spec("robot")
    seq: int = spec("sequence number", lo=0)
    status: str = spec("'accepted', 'staged' (lockstep: committed at the barrier) or 'refused'")
    revenue: float = spec("net revenue: paid for this data less what was taken back (updated submissions)",
                          default=0.0)
    cells_accepted: int = spec("cells that improved the global map", lo=0, default=0)
    reason: str = spec("why refused", default="")
    tick: int = spec("tick at which it was committed", lo=0, default=0)
    revoked: list[int] = spec("sequence numbers of this robot's earlier submissions an updated one replaced "
                              "(5.2.3)", default_factory=list)
    revenue_revoked: float = spec("revenue taken back for the replaced submissions", lo=0.0, default=0.0)
    cells_revoked: int = spec("cells of the replaced submissions wiped from the global map", lo=0, default=0)
    incarnation: int = spec("the run of the robot the submission came from", lo=0, default=0)


@message
@dataclass(frozen=True)
class MapAreaRequest:
    """Ask for the committed global map over a cell rectangle [ix0, ix1) x [iy0, iy1)."""

    ix0: int = spec("first column", lo=0)
    iy0: int = spec("first row", lo=0)
    ix1: int = spec("end column (exclusive)", lo=0)
    iy1: int = spec("end row (exclusive)", lo=0)


@message
@dataclass(frozen=True)
class MapPatch:
    """A rectangle of the global map."""

    ix0: int = spec("first column", lo=0)
    iy0: int = spec("first row", lo=0)
    cells: np.ndarray = spec("uint8 cells [iy, ix]", dtype="|u1", shape=(None, None))


@message
@dataclass(frozen=True)
class SyncRequest:
    """Is my local map stale? Also collects receipts of staged submissions."""

    rid: str = spec("robot")
    index: tuple[int, int] = spec("the robot's current local map index")
    since_tick: int = spec("last tick the robot synced", lo=0, default=0)


@message
@dataclass(frozen=True)
class SyncStatus:
    """The answer to a SyncRequest (3.2.2: bounding box of submissions since the last sync)."""

    stale: bool = spec("the robot should fetch its local map again")
    bbox: tuple[int, int, int, int] | None = spec("cells changed by others since last sync", default=None)
    receipts: list[SubmissionReceipt] = spec("receipts of submissions committed since", default_factory=list)
    tick: int = spec("tick of the aggregator's committed state", lo=0, default=0)


@message
@dataclass(frozen=True)
class TeamRequest:
    """Ask for the team state."""

    rid: str = spec("asking robot", default="")


@message
@dataclass(frozen=True)
class TeamState:
    """Every robot's last committed state; gone robots are marked."""

    robots: list[RobotState] = spec("last state of each robot", default_factory=list)
    gone: list[str] = spec("robots whose liveliness token disappeared", default_factory=list)


@message
@dataclass(frozen=True)
class TargetStatsRequest:
    """Ask for local-area target statistics of one local map."""

    index: tuple[int, int] = spec("local map index")


@message
@dataclass(frozen=True)
class TargetStats:
    """Fraction mapped of each 14x14 target of a local map (4.2.4)."""

    index: tuple[int, int] = spec("local map index")
    mapped_fraction: np.ndarray = spec("(6,6) fraction mapped", dtype="<f4", shape=(None, None))


@message
@dataclass(frozen=True)
class MapSummary:
    """Totals the aggregator keeps; asked for by the conductor and the CLI."""

    submissions: int = spec("submissions received", lo=0)
    accepted: int = spec("submissions accepted", lo=0)
    refused: int = spec("submissions refused", lo=0)
    duplicates: int = spec("resent submissions answered from the log", lo=0)
    bad_requests: int = spec("malformed requests", lo=0)
    revenue: dict[str, float] = spec("revenue paid per robot", default_factory=dict)
    scans: list[ScanRecord] = spec("scans of accepted submissions", default_factory=list)
    map_sha256: str = spec("hash of the committed global map", default="")
    replaced_scans: list[ScanRecord] = spec("scans replaced by updated submissions, as first submitted (5.2.3)",
                                            default_factory=list)
    refusals: dict[str, int] = spec("requests refused with a typed error, by code ('forged', 'malformed', "
                                    "'unphysical', 'backwards', 'out_of_bounds', ...)", default_factory=dict)
    errors: dict[str, int] = spec("failures while handling one request, by exception type (the aggregator went "
                                  "on)", default_factory=dict)
    busy: int = spec("requests answered busy: over a client's budget (backpressure)", lo=0, default=0)
    env_cells: int = spec("side of the square global map [cells] (0: not told)", lo=0, default=0)
    cell_m: float = spec("side of one cell [m] (0: not told)", lo=0.0, default=0.0)


@message
@dataclass(frozen=True)
class WideAreaRequest:
    """Ask for the wide-area grid (4.2.5)."""

    rid: str = spec("asking robot", default="")
    terrain: bool = spec("also the terrain cells (routes over known ground)", default=False)


@message
@dataclass(frozen=True)
class WideAreaGrid:
    """Per local map: how much is mapped, how much of that is occupied, and the unreachable bit (4.2.5)."""

    mapped_fraction: np.ndarray = spec("(n,n) [j, i] fraction of cells mapped", dtype="<f4", shape=(None, None))
    occupied_fraction: np.ndarray = spec("(n,n) [j, i] fraction of cells mapped occupied", dtype="<f4",
                                         shape=(None, None))
    blocked: np.ndarray = spec("(n,n) [j, i] a robot found the area unreachable", dtype="|b1", shape=(None, None))
    tick: int = spec("tick of the committed state", lo=0, default=0)
    terrain: np.ndarray | None = spec("[ty, tx] passable terrain cells of the map (robot_core.planning.terrain)",
                                      dtype="|b1", shape=(None, None), default=None)
    unseen: np.ndarray | None = spec("[ty, tx] terrain cells nobody has seen yet (robot_core.planning.terrain), "
                                     "with terrain", dtype="|b1", shape=(None, None), default=None)


@message
@dataclass(frozen=True)
class BlockedReport:
    """A robot found a wide-area target unreachable (4.2.5: one bit per target area)."""

    rid: str = spec("reporting robot")
    index: tuple[int, int] = spec("local map index of the unreachable area")
