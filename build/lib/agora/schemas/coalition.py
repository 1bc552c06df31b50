"""Coalition Arbiter messages (3.2.1, figs. 3.1 and 3.2; 5.2.2, fig. 5.4).

A prospective supervisor posts a :class:`Proposal`; other robots read the open
proposals with a :class:`ViewRequest` and answer with sealed :class:`Bid`\\ s;
the arbiter clears each auction (first-price sealed bid) and announces every
change of a coalition as a :class:`CoalitionEvent` naming the robots it
affects. A :class:`LeaveRequest` leaves a coalition.

Ticks: in lockstep the arbiter's tick is the conductor's (requests during tick
k are staged and applied at the barrier of k, after which the arbiter is at
tick k+1). Running free (no conductor) the arbiter keeps a clock of its own
that advances every ``tick_period_s``; every reply carries the arbiter's
current tick, so a robot picks ``expiry_tick`` as that tick plus the number of
arbiter ticks it is prepared to wait.

Every request carries (robot id, seq); a resend is answered with the original
receipt and changes nothing.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from agora.schemas.codec import message, spec
from agora.schemas.common import PoseData

FIRST_PRICE_SEALED_BID = "first_price_sealed_bid"
ALLOCATION_RULES = (FIRST_PRICE_SEALED_BID,)
"""Allocation rules the arbiter knows (5.2.2: only the first-price sealed-bid auction is built)."""

SUPERVISION_AREA_CELLS = 252
"""Side of a supervision area: three local maps (5.2.2)."""


def _check_id(name: str, value: str) -> None:
    if not value or any(c in value for c in "/*$#?: "):
        raise ValueError(f"{name} {value!r} must be a non-empty robot id without '/', '*', '$', '#', '?', ':' "
                         "or spaces")


def proposal_id(supervisor: str, seq: int) -> str:
    """The id of a proposal, and of the coalition it forms: ``{supervisor}:{seq}``."""
    return f"{supervisor}:{seq}"


@message
@dataclass(frozen=True)
class CoalitionRegion:
    """The supervision area a coalition explores: a square centred on the supervisor's landmark spot."""

    centre_x_m: float = spec("centre of the area, x [m]")
    centre_y_m: float = spec("centre of the area, y [m]")
    side_cells: int = spec("side of the square area [cells]", lo=1, default=SUPERVISION_AREA_CELLS)


CROWDING_SHIFT = 0.3
"""Two supervision areas crowd each other when their centres are closer than this many (mean) sides on both axes:
for areas of 252 cells, 1.51 m, under three local-map steps (0.56 m each). Within that, the local maps the
partners explore overlap: fig. 5.6 prices a partner on the area's middle local map and its neighbours. (Half a
side, 2.52 m, left room for two or three coalitions on the office floor, and 8 robots mostly explored alone.)"""


def crowds(a: CoalitionRegion, b: CoalitionRegion, *, cell_m: float) -> bool:
    """Whether areas ``a`` and ``b`` overlap so much that two coalitions in them would explore the same ground.
    The arbiter fills no proposal whose area crowds a coalition's; SUPERVISION proposes none."""
    reach = CROWDING_SHIFT * 0.5 * (a.side_cells + b.side_cells) * cell_m
    return abs(a.centre_x_m - b.centre_x_m) < reach and abs(a.centre_y_m - b.centre_y_m) < reach


MAX_EXPLORERS = 16
"""Most explorers one proposal may take."""


@message
@dataclass(frozen=True)
class Proposal:
    """Fig. 5.4: a prospective supervisor offers to stand as a landmark in ``region``."""

    supervisor: str = spec("proposing robot (the supervisor)")
    seq: int = spec("the supervisor's request counter; (supervisor, seq) is the proposal id", lo=0)
    pose: PoseData = spec("the supervisor's estimated pose")
    cov_xy_m2: np.ndarray = spec("2x2 location covariance of that pose [m^2]", dtype="<f8", shape=(2, 2))
    error_cells2: float = spec("error magnitude of that pose: 1-sigma ellipse area / pi [cells^2]", lo=0.0)
    region: CoalitionRegion = spec("the supervision area the coalition explores")
    expiry_tick: int = spec("the auction ends at the end of this arbiter tick at the latest; "
                            "must be later than the current tick", lo=0)
    supervisor_cost: float = spec("resources rs the supervisor expects to spend over the coalition", lo=0.0)
    allocation_rule: str = spec(f"how the winner is chosen; accepted: {', '.join(ALLOCATION_RULES)}",
                                default=FIRST_PRICE_SEALED_BID)
    max_explorers: int = spec("explorers the supervisor takes (fig. 3.2 pairs one)", lo=1, hi=MAX_EXPLORERS,
                              default=1)

    def __post_init__(self) -> None:
        _check_id("supervisor", self.supervisor)
        if self.cov_xy_m2[0, 0] < 0 or self.cov_xy_m2[1, 1] < 0:
            raise ValueError("cov_xy_m2 must have non-negative variances")

    @property
    def proposal_id(self) -> str:
        return proposal_id(self.supervisor, self.seq)


@message
@dataclass(frozen=True)
class Bid:
    """A sealed bid to join a proposal's coalition as an explorer (5.2.2)."""

    bidder: str = spec("bidding robot (a prospective explorer)")
    seq: int = spec("the bidder's request counter", lo=0)
    proposal_id: str = spec("the proposal bid on, '{supervisor}:{seq}'")
    value: float = spec("bid rs/re (capped at 1 by the bidder): the share of its loop-closing revenue the "
                        "bidder gives the supervisor", lo=0.0, hi=1.0)
    expected_revenue: float = spec("m of the fitness: the map revenue the bidder expects from the coalition",
                                   lo=0.0)
    error_cells2: float = spec("es of the fitness: the error magnitude the bidder expects its map data to carry "
                               "in the coalition [cells^2]", lo=0.0)

    def __post_init__(self) -> None:
        _check_id("bidder", self.bidder)
        if not self.proposal_id:
            raise ValueError("proposal_id must not be empty")


@message
@dataclass(frozen=True)
class LeaveRequest:
    """A robot leaves a coalition (5.2.2 handleFailure / writeLeaveCoalition)."""

    rid: str = spec("leaving robot")
    seq: int = spec("the robot's request counter", lo=0)
    coalition_id: str = spec("the coalition it leaves")

    def __post_init__(self) -> None:
        _check_id("rid", self.rid)


@message
@dataclass(frozen=True)
class ViewRequest:
    """Read the open proposals and the coalitions; the arbiter notes that ``rid`` has viewed them."""

    rid: str = spec("viewing robot")
    considering: bool = spec("the robot is evaluating its behaviours and considers the proposals (counts as "
                             "having viewed them); False: it only reads its coalition", default=True)

    def __post_init__(self) -> None:
        _check_id("rid", self.rid)


@message
@dataclass(frozen=True)
class Coalition:
    """A formed coalition: one supervisor standing as a landmark, explorers closing loops on it."""

    coalition_id: str = spec("id (that of the proposal it came from)")
    supervisor: str = spec("the landmark robot")
    members: list[str] = spec("the explorers, sorted")
    shares: dict[str, float] = spec("per explorer: its winning bid, the share of its loop-closing revenue "
                                    "owed to the supervisor")
    region: CoalitionRegion = spec("the supervision area")
    formed_tick: int = spec("arbiter tick at which it formed", lo=0)


@message
@dataclass(frozen=True)
class OpenProposals:
    """The answer to a view: committed state (in lockstep: as of the end of the previous tick)."""

    tick: int = spec("the arbiter's current tick", lo=0)
    proposals: list[Proposal] = spec("open proposals, sorted by id")
    coalitions: list[Coalition] = spec("current coalitions, sorted by id")


@message
@dataclass(frozen=True)
class CoalitionReceipt:
    """The arbiter took a proposal, bid or leave request."""

    kind: str = spec("'propose', 'bid' or 'leave'")
    rid: str = spec("requesting robot")
    seq: int = spec("its request counter", lo=0)
    ref: str = spec("the proposal id (propose, bid) or coalition id (leave)")
    status: str = spec("'accepted' (applied), or 'staged' (lockstep: applied at the barrier of this tick)")
    tick: int = spec("arbiter tick at which it was taken", lo=0)


@message
@dataclass(frozen=True)
class CoalitionEvent:
    """A change of coalitions, published on ``coalitions/events`` (fig. 3.2: flags alert affected robots).

    ``formed``: an auction allocated a supervisor and explorer; ``joined``: a further
    explorer joined it in the same allocation; ``left``: an explorer left and the
    coalition goes on; ``dissolved``: it ended; ``unfilled``: an auction closed without
    a coalition (``coalition_id`` is the proposal's id).
    """

    kind: Literal["formed", "joined", "left", "dissolved", "unfilled"] = spec("what changed")
    coalition_id: str = spec("coalition (or proposal) id")
    supervisor: str = spec("the supervisor")
    members: list[str] = spec("explorers after the change, sorted")
    region: CoalitionRegion = spec("the supervision area")
    reason: str = spec("why: 'allocated', 'supervisor_left', 'explorer_left', 'robot_gone', "
                       "'joined_another', 'expired', 'all_viewed', 'crowded' (another coalition's area)")
    cause: str = spec("robot whose action or disappearance caused it ('' if none)", default="")
    affected: list[str] = spec("robots to alert, sorted", default_factory=list)
    shares: dict[str, float] = spec("per explorer: the share owed to the supervisor", default_factory=dict)
    tick: int = spec("arbiter tick of the change", lo=0, default=0)


@message
@dataclass(frozen=True)
class ArbiterSummary:
    """What the arbiter did, for the mission report."""

    tick: int = spec("current tick", lo=0)
    proposals: int = spec("proposals accepted", lo=0)
    bids: int = spec("bids accepted", lo=0)
    formed: int = spec("coalitions formed", lo=0)
    dissolved: int = spec("coalitions dissolved", lo=0)
    unfilled: int = spec("auctions closed without a coalition", lo=0)
    crowded: int = spec("of those, auctions whose pairs another coalition's area crowded out",
                        lo=0, default=0)
    refused: dict[str, int] = spec("refused requests by error code", default_factory=dict)
    open_proposals: int = spec("proposals open now", lo=0, default=0)
    coalitions: int = spec("coalitions now", lo=0, default=0)
