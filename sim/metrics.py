"""Ground-truth metrics of a simulated mission (the figures of tables 4.2–5.6).

- ``area_mapped``: fraction of the environment's cells that are mapped, as the
  thesis reports it (1 robot ≈ 0.09 of its 504² floor in table 4.5);
- ``avg_map_error``: mean error magnitude encoded in the mapped cells [cells²];
- ``avg_position_error_cells``: mean distance between the true and the
  estimated pose of the scans the aggregator accepted [cells];
- ``scan_position_error``: the same in metres over any scans, e.g. the scans a
  loop close adjusted, before and after (5.2.3, table 5.6, fig. 5.18);
- ``loop_close_path_errors``: the same over the paths loop closes adjusted, split
  as the thesis's table 5.2 measured it (paths from a known start, the end
  offset taken as known exactly and spread uniformly) and into how far off the
  landmark put the path's end;
- ``occupancy_agreement``: fraction of mapped cells whose occupied/free state
  matches the ground truth.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Protocol

import numpy as np

from agora.robot_core.cells import decode_error, is_mapped, is_occupied
from agora.robot_core.geometry import Pose
from agora.robot_core.loop_closing import spread_exact
from agora.schemas.common import PoseData
from agora.schemas.mapping import MapSummary, ScanRecord
from agora.schemas.sim import WorldTruth


def map_metrics(global_map: np.ndarray, truth_occupied: np.ndarray, *, error_scale: float) -> dict[str, float]:
    mapped = is_mapped(global_map)
    n_mapped = int(np.count_nonzero(mapped))
    if n_mapped == 0:
        return {"area_mapped": 0.0, "avg_map_error": 0.0, "occupancy_agreement": 0.0, "mapped_cells": 0.0}
    errors = decode_error(global_map[mapped], error_scale=error_scale)
    agree = is_occupied(global_map[mapped]) == truth_occupied[mapped]
    return {
        "area_mapped": n_mapped / global_map.size,
        "avg_map_error": float(np.mean(errors)),
        "occupancy_agreement": float(np.mean(agree)),
        "mapped_cells": float(n_mapped),
    }


def position_error_cells(scans: list[ScanRecord], true_poses: dict[int, PoseData], *, cell_m: float) -> float:
    """Mean true offset of the poses the accepted scans were drawn from [cells]."""
    offsets = [math.hypot(s.pose.x_m - true_poses[s.scan_id].x_m, s.pose.y_m - true_poses[s.scan_id].y_m)
               for s in scans if s.scan_id in true_poses]
    return float(np.mean(offsets)) / cell_m if offsets else 0.0


class _Located(Protocol):
    x_m: float
    y_m: float


def scan_position_error(scan_poses_true: Mapping[int, _Located], scan_poses_estimated: Mapping[int, _Located]) -> float:
    """Mean distance between the true and the estimated pose of every scan in both [m].

    Keyed by scan id; poses are anything with ``x_m`` and ``y_m`` (PoseData, Pose).
    Scans without a true pose are left out; 0.0 when no scan is in both.
    """
    offsets = [math.hypot(est.x_m - scan_poses_true[sid].x_m, est.y_m - scan_poses_true[sid].y_m)
               for sid, est in scan_poses_estimated.items() if sid in scan_poses_true]
    return float(np.mean(offsets)) if offsets else 0.0


def loop_closing_metrics(summary: MapSummary, truth: WorldTruth) -> dict[str, float]:
    """Scans adjusted by loop closing and their true position error before and after [m] (table 5.6)."""
    before = {s.scan_id: s.pose for s in summary.replaced_scans}
    after = {s.scan_id: s.pose for s in summary.scans if s.scan_id in before}
    return {"scans_adjusted": float(len(after)),
            "scan_error_before_adjustment_m": scan_position_error(truth.scan_poses, before),
            "scan_error_adjusted_m": scan_position_error(truth.scan_poses, after)}


class _Trail(Protocol):
    scan_ids: list[int]
    dead_reckoned_m: list[tuple[float, float]]
    adjusted_m: list[tuple[float, float]]
    from_exact_start: bool


def loop_close_path_errors(trails: list[_Trail], scan_poses_true: Mapping[int, _Located]) -> dict[str, float]:
    """True position errors along the paths loop closes adjusted [m].

    - ``known_start_dead_reckoning_m`` / ``known_start_adjusted_m``: over the paths that
      started at a pose known exactly, as the thesis's table 5.2 sequences did, the mean
      error of the dead-reckoned poses and of the poses the loop close adjusted them to:
      the thesis's 17.99 → 9.65 cm;
    - ``known_start_exact_end_m``: the same paths with the true end offset spread uniformly
      along them (``spread_exact``), the assumption the thesis learnt the adjustment error
      under: what the spread alone leaves, the landmark's own error taken away;
    - ``end_dead_reckoning_m`` / ``end_corrected_m``: over every close, the mean error of
      the path's last pose before and after the landmark corrected it: how much of the
      error a loop close can take away at best.
    Poses without a true scan pose (the start of a path) are left out; 0.0 when none.
    """
    def off(p: tuple[float, float], sid: int) -> float:
        t = scan_poses_true[sid]
        return math.hypot(p[0] - t.x_m, p[1] - t.y_m)

    dr, adjusted, exact, end_dr, end_after = [], [], [], [], []
    for trail in trails:
        end = trail.scan_ids[-1]
        if end not in scan_poses_true:
            continue
        end_dr.append(off(trail.dead_reckoned_m[-1], end))
        end_after.append(off(trail.adjusted_m[-1], end))
        if not trail.from_exact_start:
            continue
        t = scan_poses_true[end]
        spread = spread_exact([Pose(x, y, 0.0) for x, y in trail.dead_reckoned_m], Pose(t.x_m, t.y_m, 0.0))
        for sid, p, a, q in zip(trail.scan_ids, trail.dead_reckoned_m, trail.adjusted_m, spread, strict=True):
            if sid in scan_poses_true:
                dr.append(off(p, sid))
                adjusted.append(off(a, sid))
                exact.append(off((q.x_m, q.y_m), sid))

    def mean(values: list[float]) -> float:
        return float(np.mean(values)) if values else 0.0

    return {"known_start_dead_reckoning_m": mean(dr), "known_start_adjusted_m": mean(adjusted),
            "known_start_exact_end_m": mean(exact),
            "end_dead_reckoning_m": mean(end_dr), "end_corrected_m": mean(end_after)}


def path_overlap(visited: dict[str, list[int]]) -> float:
    """Fraction of the places robots drove through that more than one robot drove through (fig. 4.24)."""
    counts: dict[int, int] = {}
    for cells in visited.values():
        for cell in set(cells):
            counts[cell] = counts.get(cell, 0) + 1
    if not counts:
        return 0.0
    return sum(1 for c in counts.values() if c > 1) / len(counts)
