"""Ground-truth metrics of a simulated mission (the figures of tables 4.2–5.6).

- ``area_mapped``: fraction of the environment's cells that are mapped, as the
  thesis reports it (1 robot ≈ 0.09 of its 504² floor in table 4.5);
- ``avg_map_error``: mean error magnitude encoded in the mapped cells [cells²];
- ``avg_position_error_cells``: mean distance between the true and the
  estimated pose of the scans the aggregator accepted [cells];
- ``scan_position_error``: the same in metres over any scans, e.g. the scans a
  loop close adjusted, before and after (5.2.3, table 5.6, fig. 5.18);
- ``occupancy_agreement``: fraction of mapped cells whose occupied/free state
  matches the ground truth.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Protocol

import numpy as np

from robot_core.cells import decode_error, is_mapped, is_occupied
from schemas.common import PoseData
from schemas.mapping import MapSummary, ScanRecord
from schemas.sim import WorldTruth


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


def path_overlap(visited: dict[str, list[int]]) -> float:
    """Fraction of the places robots drove through that more than one robot drove through (fig. 4.24)."""
    counts: dict[int, int] = {}
    for cells in visited.values():
        for cell in set(cells):
            counts[cell] = counts.get(cell, 0) + 1
    if not counts:
        return 0.0
    return sum(1 for c in counts.values() if c > 1) / len(counts)
