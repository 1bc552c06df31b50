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

from agora.agents.aggregator.journal import Journal
from agora.agents.aggregator.store import MapStore
from agora.agents.recording import read_entity_paths, read_entity_ticks, read_scalar_series
from agora.robot_core.cells import is_free
from agora.robot_core.local_map import MapGeometry
from agora.schemas.compute import Economy
from agora.sim.floors import load_floor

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
    # map.yaml + map.pgm read back as the aggregator's cells (its journal, replayed, is its map)
    store = MapStore(MapGeometry(), Economy(emax=report["config"]["emax"]))
    for entry in Journal(out / "aggregator.journal").replay():
        store.submit(entry.submission, tick=entry.tick)
    assert store.map_sha256() == report["map_sha256"]
    exported = load_floor(out / "map.yaml")
    free = is_free(store.area(0, 0, 504, 504))
    assert free.any()
    np.testing.assert_array_equal(~exported.occupied, free)
    assert report["iterations"] == 30 and set(report["revenue"]) == {"r1", "r2"}
    assert 0 < report["area_mapped"] < 1 and report["moves"] > 0
    series = report["series"]  # the curves `agora sweep` draws: every 25 ticks and the end
    assert series["tick"] == sorted(series["tick"]) and len(series["tick"]) == 2
    assert series["area_mapped"][-1] == pytest.approx(report["area_mapped"])
    robot_file = Path(report["config"]["robot_file"])  # what `agora sweep --resume` compares
    assert report["file_sha256"] == {"robot_file": hashlib.sha256(robot_file.read_bytes()).hexdigest()}

    _check_bag(out, report)

    entities = read_entity_paths(out / "recording.rrd")
    for rid in ("r1", "r2"):
        assert {f"robots/{rid}/pose/estimated", f"robots/{rid}/pose/true",
                f"robots/{rid}/pose/estimated/covariance", f"robots/{rid}/revenue"} <= entities
    assert {"world/map", "world/truth_floor", "metrics/area_mapped", "metrics/avg_map_error"} <= entities
    # the viewer: robots on the floor from the first tick, the market on the timeline
    assert all(read_entity_ticks(out / "recording.rrd", f"robots/{rid}/pose/true")[0] == 0 for rid in ("r1", "r2"))
    assert "market/log" in entities and {f"market/sales/{rid}" for rid in report["revenue"]
                                          if report["revenue"][rid] > 0} <= entities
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


def _check_bag(out: Path, report: dict) -> None:
    """mission.mcap, read by rosbags (an independent reader) as ROS 2 Humble types: every topic with its
    type, a pose a tick per robot, and the last /map the same cells as map.yaml."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    with AnyReader([out / "mission.mcap"], default_typestore=get_typestore(Stores.ROS2_HUMBLE)) as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
        counts = {c.topic: c.msgcount for c in reader.connections}
        maps = [reader.deserialize(raw, c.msgtype) for c, _, raw in reader.messages()
                if c.topic == "/map"]
    assert types["/map"] == "nav_msgs/msg/OccupancyGrid" and types["/tf"] == "tf2_msgs/msg/TFMessage"
    for rid in ("r1", "r2"):
        assert types[f"/{rid}/pose"] == "geometry_msgs/msg/PoseWithCovarianceStamped"
        assert types[f"/{rid}/true_pose"] == "geometry_msgs/msg/PoseStamped"
        assert types[f"/{rid}/path"] == "nav_msgs/msg/Path"
        assert counts[f"/{rid}/pose"] >= report["iterations"]
    assert types["/metrics/area_mapped"] == "std_msgs/msg/Float64"
    assert counts["/map"] == len(maps) >= 3  # every 10 ticks and the end
    last = maps[-1]
    assert (last.info.width, last.info.height, last.info.resolution) == (504, 504, pytest.approx(0.02))
    exported = load_floor(out / "map.yaml")
    np.testing.assert_array_equal(last.data.reshape(504, 504) == 0, ~exported.occupied)
