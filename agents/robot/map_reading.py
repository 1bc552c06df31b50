"""What the robot reads of the shared map (2.2.4, 4.2.5): local maps, staleness, the wide-area grid, routes.

It fetches the local map the robot enters (an empty one when the aggregator does not
answer: the robot keeps exploring alone), asks whether its local map is stale
(``map/sync``, which also brings receipts of submissions staged at the barrier), keeps
the latest wide-area grid, and builds the navigation map FOLLOW_PATH plans over: the
neighbourhood from the aggregator with the robot's own unsold data on top, and in a
coalition the ground driven since the last known pose marked free (the way back to the
supervisor).
"""

from __future__ import annotations

from collections.abc import Iterable

from agora.agents.robot.services import ServiceClient, Unanswered
from agora.agents.runtime import keys
from agora.robot_core.local_map import LocalMap, MapGeometry
from agora.robot_core.map_keeping import mark_disc_occupied, mark_path_free, neighbourhood, overlay
from agora.schemas.mapping import (
    MapAreaRequest,
    MapPatch,
    SyncRequest,
    SyncStatus,
    WideAreaGrid,
    WideAreaRequest,
)

BUMP_RADIUS_M = 0.04
"""Radius of the obstacle a bump marks on the maps a robot plans on."""
TRAIL_MARGIN_M = 0.15
"""Unmapped ground this far beyond the body along the trail counts as free for the way back."""
NAV_MAPS = 9
"""Side of the navigation map FOLLOW_PATH plans over, in local-map grid steps (9 × 28 cells ≈ 5 m)."""


class MapReader:
    """One robot's reads of the aggregator's map."""

    def __init__(self, client: ServiceClient, *, rid: str, terrain_routes: bool) -> None:
        self.client = client
        self.rid = rid
        self.terrain_routes = terrain_routes
        """Ask for the wide-area grid with the aggregator's terrain cells (``routes = "terrain"``)."""
        self.wide_area: WideAreaGrid | None = None
        """The latest wide-area grid the aggregator sent (kept when it does not answer)."""

    async def fetch(self, geometry: MapGeometry, index: tuple[int, int]) -> LocalMap:
        """The local map at ``index`` as the aggregator has it; empty when it does not answer."""
        ox, oy = geometry.origin_cells(index)
        side = geometry.local_cells
        patch = await self.client.ask("map_area", keys.MAP_AREA,
                                      MapAreaRequest(ix0=ox, iy0=oy, ix1=ox + side, iy1=oy + side),
                                      expected=MapPatch, then="starting this local map empty")
        if isinstance(patch, Unanswered):
            return LocalMap.empty(geometry, index)
        return LocalMap.from_base(geometry, index, patch.cells)

    async def sync(self, local_map: LocalMap) -> SyncStatus | None:
        """Whether the local map is stale, with the receipts that came meanwhile; None: no answer."""
        index = (int(local_map.index[0]), int(local_map.index[1]))
        status = await self.client.ask("map_sync", keys.map_sync(self.rid), SyncRequest(rid=self.rid, index=index),
                                       expected=SyncStatus, then="exploring alone")
        return None if isinstance(status, Unanswered) else status

    async def refresh_wide_area(self) -> None:
        grid = await self.client.ask("wide_area", keys.MAP_WIDE_AREA,
                                     WideAreaRequest(rid=self.rid, terrain=self.terrain_routes),
                                     expected=WideAreaGrid, then="keeping the last one")
        if not isinstance(grid, Unanswered):
            self.wide_area = grid

    async def navigation_map(self, local_map: LocalMap, *, trail_m: list[tuple[float, float]],
                             bumps_m: Iterable[tuple[float, float]], others_m: Iterable[tuple[float, float]],
                             body_radius_m: float) -> LocalMap | None:
        """The neighbourhood of the local map (NAV_MAPS local maps a side) from the aggregator, with this
        robot's own unsold data on top: what FOLLOW_PATH plans over; None when the aggregator does not answer.

        trail_m: in a coalition, the ground driven since the last known pose (marked free);
        bumps_m: where the bumper found obstacles; others_m: the other robots' reported positions.
        """
        geometry = local_map.geometry
        wide, index = neighbourhood(geometry, (int(local_map.index[0]), int(local_map.index[1])), maps=NAV_MAPS)
        ox, oy = wide.origin_cells(index)
        side = wide.local_cells
        patch = await self.client.ask("map_area", keys.MAP_AREA,
                                      MapAreaRequest(ix0=ox, iy0=oy, ix1=ox + side, iy1=oy + side),
                                      expected=MapPatch, then="no navigation map this iteration")
        if isinstance(patch, Unanswered):
            return None
        cells = patch.cells.copy()
        overlay(cells, (ox, oy), local_map.grid, geometry.origin_cells(local_map.index))
        nav = LocalMap.from_base(wide, index, cells)
        if trail_m:
            mark_path_free(nav, trail_m, radius_m=body_radius_m + geometry.cell_m, margin_m=TRAIL_MARGIN_M)
        for bump in bumps_m:
            mark_disc_occupied(nav, bump, radius_m=BUMP_RADIUS_M)
        # Other robots are obstacles too, where they last reported themselves (a supervisor stands still).
        for other in others_m:
            mark_disc_occupied(nav, other, radius_m=2 * body_radius_m)
        return nav
