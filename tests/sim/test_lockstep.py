"""Lockstep determinism (docs/architecture.md): same seed and configuration ⇒ same map and metrics,
however many workers answer and however messages interleave."""

from __future__ import annotations

import pytest

from agora.deploy.mission import MissionConfig, run_mission

pytestmark = [pytest.mark.slow, pytest.mark.timeout(180)]


def _config(tmp_path, *, workers: int, seed: int = 3, robots: int = 2, steps: int = 30) -> MissionConfig:
    return MissionConfig(robots=robots, steps=steps, workers=workers, seed=seed, out=tmp_path / f"w{workers}s{seed}",
                         record=False, metrics_every=10)


_reports: dict[tuple[int, int], dict] = {}
"""Reports of the missions several tests look at, run once per session, by (workers, seed)."""


async def _report(tmp_path_factory, *, workers: int, seed: int) -> dict:
    if (workers, seed) not in _reports:
        out = tmp_path_factory.mktemp("lockstep")
        _reports[workers, seed] = (await run_mission(_config(out, workers=workers, seed=seed))).report
    return _reports[workers, seed]


def _fingerprint(report: dict) -> tuple:
    return (report["map_sha256"], report["area_mapped"], report["avg_map_error"],
            report["avg_position_error_cells"], report["occupancy_agreement"], report["moves"],
            report["local_maps_submitted"], tuple(sorted(report["revenue"].items())))


async def test_same_seed_same_map_with_0_1_3_workers(tmp_path_factory):
    reports = {w: await _report(tmp_path_factory, workers=w, seed=3) for w in (0, 1, 3)}
    assert reports[0]["moves"] > 0 and reports[0]["area_mapped"] > 0
    assert reports[0]["profit_offloaded"] == 0 and reports[0]["profit_local"] > 0
    assert reports[3]["profit_offloaded"] > 0
    assert _fingerprint(reports[0]) == _fingerprint(reports[1]) == _fingerprint(reports[3])


async def test_rerunning_a_seed_repeats_it_and_another_seed_differs(tmp_path, tmp_path_factory):
    first = await _report(tmp_path_factory, workers=1, seed=3)  # the run the test above compared, if it ran
    again = (await run_mission(_config(tmp_path, workers=1, seed=3))).report  # a fresh run of the same
    other = (await run_mission(_config(tmp_path, workers=1, seed=6))).report
    assert _fingerprint(first) == _fingerprint(again)
    assert other["map_sha256"] != first["map_sha256"]


async def test_four_robots_map_clearly_more_than_one_in_the_same_steps(tmp_path):
    # 60 steps: four robots map about four times what one does (0.074 against 0.019 of the floor, seed 1).
    one = (await run_mission(_config(tmp_path, workers=1, robots=1, steps=60, seed=1))).report
    four = (await run_mission(_config(tmp_path, workers=1, robots=4, steps=60, seed=1))).report
    assert four["area_mapped"] > 2.0 * one["area_mapped"] > 0
    assert four["avg_map_error"] < four["config"]["emax"]
