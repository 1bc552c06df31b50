"""A collaboration mission end to end (5.2.2, 5.2.3): a coalition forms over the arbiter, the
explorer closes its loop on the standing supervisor, and its adjusted data replaces the preliminary."""

import asyncio

import pytest

from agora.agents.recording import read_entity_paths
from agora.deploy.mission import MissionConfig, run_mission
from agora.deploy.run_command import summary_table

pytestmark = pytest.mark.slow


def test_a_collaboration_mission_forms_a_coalition_and_closes_a_loop(tmp_path):
    # Deployed together, partners are near: with dead reckoning as accurate as it believes itself, an
    # explorer scattered far away would not need its loop closed within 300 steps. (In 200 steps two
    # coalitions form, but no explorer has closed its loop yet.)
    cfg = MissionConfig(robots=4, steps=300, emax=20.0, seed=0, start="together", record=True, log_scans=False,
                        workers=0, mode="collaboration", out=tmp_path)
    result = asyncio.run(run_mission(cfg))
    report = result.report
    assert report["coalitions"]["formed"] >= 1
    assert report["loop_closes"] >= 1
    assert report["avg_error_reduction"] > 0.0  # the explorer's error after the close is below its error before
    assert report["scans_adjusted"] > 0  # updated submissions replaced preliminary data at the aggregator
    assert report["local_maps_refused"] == 0
    # The first close adjusts a path from the exactly known start (table 5.2's sequences): the adjusted
    # poses beat dead reckoning, so does spreading the true end offset, and the landmark put the path's
    # end nearer the truth.
    assert 0.0 < report["known_start_adjusted_m"] < report["known_start_dead_reckoning_m"]
    assert 0.0 < report["known_start_exact_end_m"] < report["known_start_dead_reckoning_m"]
    assert 0.0 < report["end_corrected_m"] < report["end_dead_reckoning_m"]
    # The recording shows coalitions (areas, supervisor-explorer links) and the loop close (fig. 5.8).
    paths = read_entity_paths(tmp_path / "recording.rrd")
    assert any(p.startswith("coalitions/") and p.endswith("/links") for p in paths)
    assert {"loop_closes/0/map_before", "loop_closes/0/map_after"} <= paths
    assert any(p.endswith("/loop_close/after") for p in paths)
    # The summary `agora run` prints says so too.
    row = next(line for line in summary_table([result]).splitlines() if line.startswith("coalitions formed"))
    assert row.split()[-3:] == [str(report["coalitions"]["formed"]), "/", str(report["loop_closes"])]
