"""`agora run` as a user runs it: a real process, its summary, metrics.json and a
recording that Rerun's own reader can read back."""

from __future__ import annotations

import hashlib
import json
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from agora.agents.recording import read_entity_paths, read_scalar_series

pytestmark = [pytest.mark.slow, pytest.mark.timeout(120)]

REPORT_KEYS = {"area_mapped", "avg_map_error", "avg_position_error_cells", "occupancy_agreement", "moves",
               "iterations", "local_maps_submitted", "revenue", "map_sha256", "wall_s"}


def _agora(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "agora.deploy.cli", *args], capture_output=True, text=True,
                          timeout=110)


def test_run_writes_summary_metrics_and_a_readable_recording(tmp_path):
    out = tmp_path / "run"
    proc = _agora("run", "--robots", "2", "--steps", "30", "--seed", "2", "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    assert "mission summary" in proc.stdout and "area mapped" in proc.stdout
    assert "tick" in proc.stderr  # progress was shown
    report = json.loads((out / "metrics.json").read_text())
    assert REPORT_KEYS <= set(report)
    picture = cv2.imread(str(out / "map.png"))
    assert picture is not None and min(picture.shape[:2]) >= 504
    assert len(np.unique(picture.reshape(-1, 3), axis=0)) > 3  # a map, not a blank image
    assert report["iterations"] == 30 and set(report["revenue"]) == {"r1", "r2"}
    assert 0 < report["area_mapped"] < 1 and report["moves"] > 0
    robot_file = Path(report["config"]["robot_file"])  # what `agora sweep --resume` compares
    assert report["file_sha256"] == {"robot_file": hashlib.sha256(robot_file.read_bytes()).hexdigest()}

    entities = read_entity_paths(out / "recording.rrd")
    for rid in ("r1", "r2"):
        assert {f"robots/{rid}/pose/estimated", f"robots/{rid}/pose/true",
                f"robots/{rid}/pose/estimated/covariance", f"robots/{rid}/revenue"} <= entities
    assert {"world/map", "world/truth_floor", "metrics/area_mapped", "metrics/avg_map_error"} <= entities
    area = read_scalar_series(out / "recording.rrd", "metrics/area_mapped")
    assert area and area[-1][1] == pytest.approx(report["area_mapped"])


def test_bad_flags_get_a_clear_error(tmp_path):
    proc = _agora("run", "--robots", "0", "--out", str(tmp_path))
    assert proc.returncode == 2 and "robots must be at least 1" in proc.stderr
    bad_mode = tmp_path / "bad_mode.toml"
    bad_mode.write_text('[mission]\nmode = "swarm"\n')
    proc = _agora("run", "--config", str(bad_mode), "--out", str(tmp_path))
    assert proc.returncode == 2 and "unknown mode 'swarm'" in proc.stderr
    proc = _agora("run", "--floor", str(tmp_path / "missing.png"), "--out", str(tmp_path))
    assert proc.returncode != 0 and "missing.png" in proc.stderr
    proc = _agora("run", "--mode", "collaboration", "--explorers", "0", "--out", str(tmp_path))
    assert proc.returncode == 2 and "explorers must be 1 to 16, got 0" in proc.stderr


def test_a_mission_file_sets_the_mission_and_flags_win(tmp_path):
    mission = tmp_path / "m.toml"
    mission.write_text(f'[mission]\nrobots = 1\nsteps = 15\nseed = 4\nout = "{tmp_path / "out"}"\n')
    proc = _agora("run", "--config", str(mission), "--steps", "12", "--no-record", "--quiet")
    assert proc.returncode == 0, proc.stderr
    report = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert report["iterations"] == 12 and report["config"]["robots"] == 1 and report["config"]["seed"] == 4
    mission.write_text('[mission]\nplanner = "teleport"\n')
    proc = _agora("run", "--config", str(mission))
    assert proc.returncode == 2 and "unknown navigation_type 'teleport'" in proc.stderr
    mission.write_text("[mission]\nrobotz = 2\n")
    proc = _agora("run", "--config", str(mission))
    assert proc.returncode == 2 and "unknown [mission] keys ['robotz']" in proc.stderr


def test_the_shipped_mission_file_is_valid():
    from agora.deploy.mission import MissionConfig

    shipped = MissionConfig.from_toml(Path(__file__).parents[2] / "deploy" / "missions" / "default.toml")
    assert shipped == MissionConfig()
