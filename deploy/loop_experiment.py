"""One loop close from start to finish, against a real Map Aggregator store (5.2.3, fig. 5.18).

A robot drives a random dead-reckoned path over a floor of pillars (true motion
with the calibrated noise, the ideal footprint sensor seeing the truth), draws
each scan at its estimated pose and sells every local map it leaves. At the end
it sees a supervisor through the noisy relative sensor (5.2.1), adjusts the
path (``robot_core.loop_closing``), redraws the local maps it sold and offers
them again as ``updated``. The result compares the aggregator's map and scans
before and after, as table 5.6 and fig. 5.18 do. ``bench/loop_closing.py``
prints it over seeds; the tests check it.

There is no CLOSE_LOOP behaviour here: the robot does not choose when or where to
close the loop, the path simply ends beside the supervisor.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from agora.agents.aggregator.store import MapStore
from agora.deploy.calibrate_loop import noisy_views, simulate_path
from agora.robot_core.geometry import Pose, error_magnitude_cells2
from agora.robot_core.local_map import LocalMap, MapGeometry, SensorReading
from agora.robot_core.loop_closing import (
    adjust_path,
    corrected_pose_from_views,
    redraw_local_maps,
    relative_pose,
    updated_submission,
)
from agora.robot_core.loop_params import parse_loop_params
from agora.robot_core.map_keeping import submission_of
from agora.robot_core.motion import default_robot_file, parse_robot_file
from agora.robot_core.wire import pose_data
from agora.schemas.compute import Economy
from agora.schemas.mapping import MapSummary, SubmissionReceipt
from agora.schemas.sim import WorldTruth
from agora.sim.floors import Floor
from agora.sim.footprint import footprint_reading
from agora.sim.metrics import loop_closing_metrics, map_metrics


def pillar_floor(*, size_cells: int = 504, pitch_cells: int = 16, side_cells: int = 4) -> Floor:
    """Square pillars on a regular grid: every position error shows in the map."""
    occupied = np.zeros((size_cells, size_cells), dtype=bool)
    on_grid = (np.arange(size_cells) % pitch_cells) < side_cells
    occupied[np.ix_(on_grid, on_grid)] = True
    return Floor(name="pillars", occupied=occupied)


@dataclass(frozen=True)
class LoopCloseResult:
    sold: list[tuple[int, int]]
    """Local maps sold before the loop close, in order."""
    changed: list[tuple[int, int]]
    """Local maps the redraw changed."""
    receipts: list[SubmissionReceipt]
    """Receipts of the updated submissions."""
    before: dict[str, float]
    """map_metrics and revenue before the loop close."""
    after: dict[str, float]
    """The same after."""
    scans: dict[str, float]
    """loop_closing_metrics: scans adjusted, their true error before and after [m]."""


def close_a_loop(seed: int, *, moves: int = 350, emax: float = 40.0, supervisor_error_m: float = 1e-3,
                 robot_toml: str | None = None) -> LoopCloseResult:
    """Map along a path of ``moves`` random moves from the floor's centre, then close the loop."""
    text = default_robot_file().read_text(encoding="utf-8") if robot_toml is None else robot_toml
    params, loop = parse_robot_file(text), parse_loop_params(text)
    geometry = MapGeometry()
    floor = pillar_floor(size_cells=geometry.env_cells)
    rng = np.random.default_rng(seed)
    centre_m = geometry.env_m / 2
    path = simulate_path(params, moves=moves, rng=rng, start=Pose(centre_m, centre_m, 0.0))
    store = MapStore(geometry, Economy(emax=emax))
    sold: list[LocalMap] = []
    local: LocalMap | None = None
    seq = 0
    for scan_id, (estimate, true, cov) in enumerate(zip(path.estimated, path.true, path.covs_m2, strict=True)):
        index = geometry.index_for(estimate.x_m, estimate.y_m)
        if local is None or tuple(local.index) != index:
            if local is not None and (offer := submission_of(local, rid="r1", seq=seq, emax=emax)):
                if store.submit(offer).status == "accepted":
                    sold.append(local)
                seq += 1
            local = LocalMap.from_base(geometry, index, store.local_map(index))
        points, occupied = footprint_reading(floor, true, near_m=params.camera_near_m, far_m=params.camera_far_m,
                                             fov_rad=params.camera_fov_rad)
        local.integrate(SensorReading(scan_id=scan_id, pose=estimate, error_cells2=error_magnitude_cells2(cov),
                                      points_robot_m=points, occupied=occupied), error_scale=emax)
    side = geometry.env_cells
    before = map_metrics(store.area(0, 0, side, side), floor.occupied, error_scale=emax)
    before["revenue"] = store.revenue.get("r1", 0.0)

    supervisor_true = path.true[-1].moved(forward_m=0.3)
    noise = supervisor_error_m * rng.standard_normal(2)
    supervisor = Pose(supervisor_true.x_m + float(noise[0]), supervisor_true.y_m + float(noise[1]),
                      supervisor_true.theta_rad)
    views = noisy_views(relative_pose(path.true[-1], supervisor_true), loop.relative_cov_m2, path.estimated[-1], rng)
    pose, cov = corrected_pose_from_views(supervisor, np.eye(2) * supervisor_error_m ** 2, views,
                                          now=path.estimated[-1])
    adjusted = adjust_path(path.estimated, path.covs_m2, pose, cov, step_cov_m2=loop.step_cov_m2)
    redrawn = redraw_local_maps(sold, adjusted.by_scan(list(range(len(path.estimated)))), error_scale=emax)
    receipts = []
    for m in redrawn.for_sale:
        offer = updated_submission(m, rid="r1", seq=seq, emax=emax)
        if offer is not None:
            receipts.append(store.submit(offer))
            seq += 1
    after = map_metrics(store.area(0, 0, side, side), floor.occupied, error_scale=emax)
    after["revenue"] = store.revenue.get("r1", 0.0)
    truth = WorldTruth(occupied=floor.occupied, cell_m=geometry.cell_m, poses={}, moves={},
                       scan_poses={k: pose_data(p) for k, p in enumerate(path.true)})
    summary = MapSummary(submissions=0, accepted=0, refused=0, duplicates=0, bad_requests=0, scans=store.scans,
                         replaced_scans=store.replaced_scans())
    return LoopCloseResult(sold=[tuple(m.index) for m in sold], changed=redrawn.changed, receipts=receipts,
                           before=before, after=after, scans=loop_closing_metrics(summary, truth))
