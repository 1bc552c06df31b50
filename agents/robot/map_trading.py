"""The robot actor's map trading (2.2.4, 3.2.2), as a mixin of RobotActor.

It sells the local map the robot leaves (kept until a receipt comes back, and
resent), books the revenue to the behaviours that earned it, fetches the local
map it enters, asks whether its local map is stale, and builds the navigation
map FOLLOW_PATH plans over (in a coalition, with the ground driven since the
last known pose marked free: the way back to the supervisor). A robot that
cannot reach the aggregator keeps exploring alone: nothing here raises for a
missing aggregator.
"""

from __future__ import annotations

import dataclasses
import logging
from typing import TYPE_CHECKING

from agora.agents.runtime import keys
from agora.agents.runtime.bus import BusError, RemoteError
from agora.robot_core.cells import is_mapped
from agora.robot_core.local_map import LocalMap
from agora.robot_core.map_keeping import (
    mark_disc_occupied,
    mark_path_free,
    neighbourhood,
    overlay,
    submission_of,
)
from agora.schemas.mapping import (
    MapAreaRequest,
    MapPatch,
    SubmissionReceipt,
    SyncRequest,
    SyncStatus,
    WideAreaGrid,
    WideAreaRequest,
)

if TYPE_CHECKING:
    from agora.agents.robot.actor import RobotActor

log = logging.getLogger(__name__)
BUMP_RADIUS_M = 0.04
"""Radius of the obstacle a bump marks on the maps a robot plans on."""
TRAIL_MARGIN_M = 0.15
"""Unmapped ground this far beyond the body along the trail counts as free for the way back."""
NAV_MAPS = 9
"""Side of the navigation map FOLLOW_PATH plans over, in local-map grid steps (9 × 28 cells ≈ 5 m)."""


class MapTrading:
    """Methods RobotActor uses to trade and fetch map data."""

    def _submit_local_map(self: RobotActor) -> None:
        """Queue the local map being left for sale (sent by _resend_unacked)."""
        assert self.local_map is not None
        submission = submission_of(self.local_map, rid=self.id, seq=self.seq, emax=self.config.economy.emax)
        if submission is None:
            return
        submission = dataclasses.replace(submission, incarnation=self.incarnation)
        self.submitted_fraction[self.seq] = float(is_mapped(self.local_map.grid).mean())
        self.unacked[self.seq] = (-1, submission)
        self.seq += 1

    async def _resend_unacked(self: RobotActor) -> None:
        for seq in sorted(self.unacked):
            sent_tick, submission = self.unacked[seq]
            if sent_tick >= 0 and self.tick - sent_tick < self.config.resend_after_ticks:
                continue
            try:
                receipt = await self.bus.ask(keys.map_submit(self.id), submission, expected=SubmissionReceipt,
                                             timeout_s=self.config.ask_timeout_s)
            except RemoteError as exc:
                if exc.error.code == "busy":
                    log.info("%s: submission %d: aggregator busy; kept for resending", self.id, seq)
                    return
                # A typed refusal is final (the aggregator changed nothing and will not change its mind):
                # resending it would hold back every later submission.
                log.warning("%s: submission %d refused: %s", self.id, seq, exc)
                self.unacked.pop(seq, None)
                self.refused_submissions[exc.error.code] += 1
                continue
            except BusError as exc:
                log.info("%s: submission %d not delivered (%s); kept for resending", self.id, seq, exc)
                return
            self.unacked[seq] = (self.tick, submission)
            self._take_receipt(receipt)

    def _take_receipt(self: RobotActor, receipt: SubmissionReceipt) -> None:
        if receipt.status == "staged" or receipt.seq not in self.unacked or receipt.incarnation != self.incarnation:
            return  # (a receipt of an earlier run of this robot is not for us)
        _, submission = self.unacked.pop(receipt.seq)
        self.revenue += receipt.revenue
        if receipt.cells_accepted > 0:
            self.sold_maps.append((tuple(submission.index), self.submitted_fraction.get(receipt.seq, 0.0)))
        # Revenue goes to the behaviour that earned it, less what others are owed (4.2.5).
        allocation = {"LOCAL_AREA_EXPLORATION": receipt.revenue}
        self.handlers.emit("profit_allocated", allocation, tuple(submission.index))
        for name, amount in allocation.items():
            self.revenue_by_behaviour[name] = self.revenue_by_behaviour.get(name, 0.0) + amount
        if receipt.status == "refused" and submission.updated:
            log.info("%s: update %d refused (%s); offering it as new data", self.id, receipt.seq, receipt.reason)
            self._resubmit_plain(submission)
        elif receipt.status == "refused":
            log.warning("%s: submission %d refused: %s", self.id, receipt.seq, receipt.reason)

    async def _refresh_wide_area(self: RobotActor) -> None:
        try:
            self.wide_area = await self.bus.ask(
                keys.MAP_WIDE_AREA, WideAreaRequest(rid=self.id, terrain=self.config.routes == "terrain"),
                expected=WideAreaGrid, timeout_s=self.config.ask_timeout_s)
        except BusError as exc:
            log.debug("%s: no wide-area grid (%s)", self.id, exc)

    async def _navigation_map(self: RobotActor) -> LocalMap | None:
        """The neighbourhood of the local map (NAV_MAPS local maps a side) from the aggregator,
        with this robot's own unsold data on top: what FOLLOW_PATH plans over."""
        assert self.geometry is not None and self.local_map is not None
        wide, index = neighbourhood(self.geometry, tuple(self.local_map.index), maps=NAV_MAPS)
        ox, oy = wide.origin_cells(index)
        side = wide.local_cells
        try:
            patch = await self.bus.ask(keys.MAP_AREA, MapAreaRequest(ix0=ox, iy0=oy, ix1=ox + side, iy1=oy + side),
                                       expected=MapPatch, timeout_s=self.config.ask_timeout_s)
        except BusError:
            return None
        cells = patch.cells.copy()
        overlay(cells, (ox, oy), self.local_map.grid, self.geometry.origin_cells(self.local_map.index))
        nav = LocalMap.from_base(wide, index, cells)
        if self.member is not None and self.member.trail:
            # The way back to the supervisor: the ground driven since the last known pose.
            mark_path_free(nav, [(p.pose.x_m, p.pose.y_m) for p in self.member.trail],
                           radius_m=self.motion.body_radius_m + self.geometry.cell_m, margin_m=TRAIL_MARGIN_M)
        for bump in self.bumps:
            mark_disc_occupied(nav, bump, radius_m=BUMP_RADIUS_M)
        # Other robots are obstacles too, where they last reported themselves (a supervisor stands still).
        for rid, state in self.team_states.items():
            if rid != self.id:
                mark_disc_occupied(nav, (state.pose.x_m, state.pose.y_m), radius_m=2 * self.motion.body_radius_m)
        return nav

    async def _fetch_local_map(self: RobotActor, index: tuple[int, int]) -> LocalMap:
        assert self.geometry is not None
        g = self.geometry
        ox, oy = g.origin_cells(index)
        try:
            patch = await self.bus.ask(keys.MAP_AREA, MapAreaRequest(ix0=ox, iy0=oy, ix1=ox + g.local_cells,
                                                                     iy1=oy + g.local_cells),
                                       expected=MapPatch, timeout_s=self.config.ask_timeout_s)
        except BusError as exc:
            log.info("%s: no map from the aggregator (%s); starting this local map empty", self.id, exc)
            return LocalMap.empty(g, index)
        return LocalMap.from_base(g, index, patch.cells)

    async def _sync(self: RobotActor) -> None:
        assert self.local_map is not None and self.geometry is not None
        try:
            status = await self.bus.ask(keys.map_sync(self.id),
                                        SyncRequest(rid=self.id, index=tuple(self.local_map.index)),
                                        expected=SyncStatus, timeout_s=self.config.ask_timeout_s)
        except BusError as exc:
            log.debug("%s: sync failed (%s); exploring alone", self.id, exc)
            return
        for receipt in status.receipts:
            self._take_receipt(receipt)
        if status.stale:
            fresh = await self._fetch_local_map(tuple(self.local_map.index))
            self.local_map.rebase(fresh.base, error_scale=self.config.economy.emax)
