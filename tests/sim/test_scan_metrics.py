"""True position error of scans, and of the scans a loop close adjusted (5.2.3, table 5.6)."""

from __future__ import annotations

import numpy as np
import pytest

from agora.agents.aggregator.store import MapStore
from agora.agents.robot.coalition_member import ClosedTrail
from agora.robot_core.geometry import Pose
from agora.robot_core.local_map import MapGeometry
from agora.robot_core.rle import compress
from agora.schemas.common import PoseData
from agora.schemas.compute import Economy
from agora.schemas.mapping import LocalMapSubmission, MapSummary, ScanRecord
from agora.schemas.sim import WorldTruth
from agora.sim.metrics import loop_close_path_errors, loop_closing_metrics, scan_position_error


def test_scan_position_error_is_the_mean_distance_over_shared_scans():
    true = {1: PoseData(x_m=0.0, y_m=0.0, theta_rad=0.0), 2: PoseData(x_m=1.0, y_m=1.0, theta_rad=0.0)}
    estimated = {1: Pose(0.03, 0.04, 1.0), 2: Pose(1.0, 1.1, 0.0), 3: Pose(9.0, 9.0, 0.0)}  # scan 3: no truth
    assert scan_position_error(true, estimated) == pytest.approx((0.05 + 0.1) / 2)
    assert scan_position_error(true, {}) == 0.0


def test_the_mission_metrics_compare_adjusted_scans_with_their_first_estimates():
    store = MapStore(MapGeometry(env_cells=168), Economy(emax=40.0))
    cells = np.full((84, 84), 130, dtype=np.uint8)

    def submit(seq: int, scans: dict[int, float], *, updated: bool) -> None:
        records = [ScanRecord(scan_id=k, pose=PoseData(x_m=x, y_m=1.0, theta_rad=0.0), error_cells2=2.0)
                   for k, x in scans.items()]
        store.submit(LocalMapSubmission(rid="r1", seq=seq, index=(0, 0), cells_rle=compress(cells), scans=records,
                                        updated=updated))

    submit(0, {1: 1.2, 2: 1.3}, updated=False)   # preliminary, 0.2 and 0.3 m off
    submit(1, {3: 1.0}, updated=False)          # never adjusted
    submit(2, {1: 1.02, 2: 0.97}, updated=True)  # after the loop close
    summary = MapSummary(submissions=3, accepted=3, refused=0, duplicates=0, bad_requests=0, scans=store.scans,
                         replaced_scans=store.replaced_scans())
    truth = WorldTruth(occupied=np.zeros((168, 168), bool), cell_m=0.02, poses={}, moves={},
                       scan_poses={k: PoseData(x_m=1.0, y_m=1.0, theta_rad=0.0) for k in (1, 2, 3)})
    metrics = loop_closing_metrics(summary, truth)
    assert metrics == pytest.approx({"scans_adjusted": 2.0, "scan_error_before_adjustment_m": 0.25,
                                     "scan_error_adjusted_m": 0.025})


def test_loop_close_paths_are_measured_as_table_5_2_did_and_at_their_corrected_end():
    on_x_axis = {k: PoseData(x_m=0.1 * k, y_m=0.0, theta_rad=0.0) for k in range(1, 5)}
    # From the exact start (no scan there), dead reckoning drifts 1 cm per move to the left;
    # the landmark puts the end 0.5 cm off.
    first = ClosedTrail(scan_ids=[-1, 1, 2, 3, 4], dead_reckoned_m=[(0.1 * k, 0.01 * k) for k in range(5)],
                        adjusted_m=[(0.1 * k, 0.005 * k / 4) for k in range(5)], from_exact_start=True)
    # A later path starts at a corrected pose: it counts for the end only.
    later = ClosedTrail(scan_ids=[4, 3], dead_reckoned_m=[(0.4, 0.0), (0.3, 0.03)],
                        adjusted_m=[(0.4, 0.0), (0.3, 0.0)], from_exact_start=False)
    errors = loop_close_path_errors([first, later], on_x_axis)
    assert errors["known_start_dead_reckoning_m"] == pytest.approx((0.01 + 0.02 + 0.03 + 0.04) / 4)
    assert errors["known_start_adjusted_m"] == pytest.approx(0.005 * (1 + 2 + 3 + 4) / 4 / 4)
    # Drift that grows uniformly is removed completely by spreading the true end offset.
    assert errors["known_start_exact_end_m"] == pytest.approx(0.0, abs=1e-12)
    assert errors["end_dead_reckoning_m"] == pytest.approx((0.04 + 0.03) / 2)
    assert errors["end_corrected_m"] == pytest.approx((0.005 + 0.0) / 2)
    assert loop_close_path_errors([], on_x_axis) == {"known_start_dead_reckoning_m": 0.0, "known_start_adjusted_m": 0.0,
                                                    "known_start_exact_end_m": 0.0, "end_dead_reckoning_m": 0.0,
                                                    "end_corrected_m": 0.0}
