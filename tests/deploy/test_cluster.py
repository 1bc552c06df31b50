"""`agora sweep --cluster` on a real Dask cluster (issue 33): a scheduler and two worker processes on
loopback, started here as a user starts them (`dask scheduler`, `dask worker ADDRESS`), one of them
killed mid-campaign; the outputs and map hashes against a local sweep of the same campaign."""

from __future__ import annotations

import csv
import os
import signal
import subprocess
import sys
import threading
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from agora.deploy import sweep
from agora.deploy.cluster import land, run_shipped, ship
from agora.deploy.mission_config import MissionConfig
from agora.deploy.map_export import write_map_server
from agora.robot_core.cells import encode_cells
from agora.robot_core.motion import default_robot_file
from agora.sim.floors import generate_floor
from agora.agents.runtime.ports import free_loopback_port

distributed = pytest.importorskip("distributed")
pytestmark = [pytest.mark.slow, pytest.mark.timeout(300)]


def _floor_file(folder: Path, *, blocked: bool = False) -> Path:
    """The generated office written as a map_server map (a floor the workers only get as bytes)."""
    truth = generate_floor(np.random.default_rng(3)).occupied
    cells = encode_cells(np.ones_like(truth) if blocked else truth, 0.0, error_scale=40.0)
    folder.mkdir(parents=True, exist_ok=True)
    yaml, _ = write_map_server(folder / ("walls.yaml" if blocked else "office.yaml"), cells, cell_m=0.02)
    return yaml


CAMPAIGN = """
[campaign]
name = "on-a-cluster"

[defaults]
steps = 5
workers = 0
floor = "{floor}"
robot_file = "{robot}"

[[sweep]]
name = "robots"
seeds = [0, 1]
grid = {{ robots = [1, 2] }}

[[sweep]]
name = "nowhere to stand"
seeds = [0]
base = {{ floor = "{walls}" }}
"""


@pytest.fixture
def campaign(tmp_path: Path) -> Path:
    files = tmp_path / "inputs"
    robot = files / "my-robot.toml"
    files.mkdir()
    robot.write_bytes(default_robot_file().read_bytes())
    path = tmp_path / "campaign.toml"
    path.write_text(CAMPAIGN.format(floor=_floor_file(files), walls=_floor_file(files, blocked=True), robot=robot))
    return path


def test_a_shipped_mission_needs_only_the_bytes_it_carries(tmp_path: Path) -> None:
    robot = tmp_path / "elsewhere" / "robot.toml"
    robot.parent.mkdir()
    robot.write_bytes(default_robot_file().read_bytes())
    cfg = MissionConfig(robots=1, steps=4, workers=0, record=False, floor=str(_floor_file(tmp_path / "maps")),
                        robot_file=robot, out=tmp_path / "out")
    shipped = ship(cfg)
    for path in (robot, tmp_path / "maps" / "office.yaml", tmp_path / "maps" / "office.pgm"):
        path.unlink()  # the worker's host has none of the submitter's files
    result = run_shipped(shipped)
    assert {"metrics.json", "map.png", "map.yaml", "map.pgm"} <= set(result["files"])
    assert result["report"]["iterations"] == 4
    robot.write_bytes(default_robot_file().read_bytes())  # the submitter's files, as they still are there
    report = land(cfg, result)
    assert (cfg.out / "map.png").exists() and report["config"]["robot_file"] == str(robot)
    done = sweep.finished(cfg)  # --resume takes the landed mission as done, as it takes a local one
    assert done is not None and done["map_sha256"] == report["map_sha256"]


class Cluster:
    """`dask scheduler` and `dask worker` processes on loopback."""

    def __init__(self, folder: Path) -> None:
        self.address = f"tcp://127.0.0.1:{free_loopback_port()}"
        self.folder = folder
        self.scheduler = self._start("scheduler", "distributed.cli.dask_scheduler", "--host", "127.0.0.1",
                                     "--port", self.address.rsplit(":", 1)[1], "--no-dashboard")
        self.workers = [self._start(f"worker{n}", "distributed.cli.dask_worker", self.address, "--nthreads", "1",
                                    "--no-dashboard", "--name", f"w{n}") for n in (1, 2)]
        with distributed.Client(self.address, timeout=60) as client:
            client.wait_for_workers(2, timeout=120)

    def _start(self, name: str, module: str, *args: str) -> subprocess.Popen[bytes]:
        log = (self.folder / f"{name}.log").open("wb")
        return subprocess.Popen([sys.executable, "-m", module, *args], stdout=log, stderr=subprocess.STDOUT,
                                env={**os.environ, "PYTHONUNBUFFERED": "1"})

    def close(self) -> None:
        for proc in [*self.workers, self.scheduler]:
            if proc.poll() is None:
                proc.kill()
            proc.wait(timeout=30)


@pytest.fixture(scope="module")
def cluster(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Cluster]:
    """One cluster for the module (it takes seconds to start): the Ctrl-C test leaves it whole, the last
    test kills one of its workers."""
    started = Cluster(tmp_path_factory.mktemp("cluster"))
    try:
        yield started
    finally:
        started.close()


def _tasks_on(address: str) -> int:
    with distributed.Client(address, timeout=30) as client:
        return int(client.run_on_scheduler(lambda dask_scheduler: len(dask_scheduler.tasks)))


def test_ctrl_c_cancels_the_campaigns_tasks_on_the_cluster_and_says_how_to_resume(campaign: Path, cluster: Cluster,
                                                                                  tmp_path: Path) -> None:
    out = tmp_path / "interrupted"
    proc = subprocess.Popen([sys.executable, "-m", "agora.deploy.cli", "sweep", str(campaign), "--out", str(out),
                             "--cluster", cluster.address, "--no-plots"], stderr=subprocess.PIPE, text=True)
    assert proc.stderr is not None
    for line in proc.stderr:  # the sweep's progress: a line a mission
        if line.startswith("["):
            break
    else:
        pytest.fail(f"the sweep ended before a mission finished: exit {proc.wait()}")
    proc.send_signal(signal.SIGINT)
    rest = proc.stderr.read()
    assert proc.wait(timeout=120) == 130, rest
    assert f"agora sweep {campaign} --out {out} --resume" in rest
    deadline = 60 * int(os.environ.get("AGORA_TEST_TIMEOUT_SCALE", "2"))
    for _ in range(deadline * 5):  # cancelled tasks leave the scheduler once it has told the workers
        if _tasks_on(cluster.address) == 0:
            break
        threading.Event().wait(0.2)
    assert _tasks_on(cluster.address) == 0


def _rows(out: Path) -> dict[tuple[str, str, str], dict[str, str]]:
    with (out / "results.csv").open() as f:
        return {(r["sweep"], r.get("robots", ""), r["seed"]): r for r in csv.DictReader(f)}


def test_a_campaign_on_a_cluster_survives_a_dead_worker_and_matches_a_local_sweep(
        campaign: Path, cluster: Cluster, tmp_path: Path) -> None:
    out = tmp_path / "on-cluster"
    first_done = threading.Event()

    def kill_a_worker_once_a_mission_is_back() -> None:
        while not first_done.is_set() and not first_done.wait(0.2):
            if any((out / "missions").glob("*/metrics.json")):
                cluster.workers[0].send_signal(signal.SIGKILL)  # mid-campaign: the other missions are running
                first_done.set()

    killer = threading.Thread(target=kill_a_worker_once_a_mission_is_back, daemon=True)
    killer.start()
    try:
        code = sweep.main([str(campaign), "--out", str(out), "--cluster", cluster.address, "--no-plots"])
    finally:
        first_done.set()
        killer.join()
    assert cluster.workers[0].poll() is not None  # the worker really died mid-campaign
    assert code == 1  # the mission with no free floor failed on every try ...
    text = (out / "results.md").read_text()
    assert "1 missions failed" in text and "nowhere to stand" in text
    remote = _rows(out)
    assert len([r for r in remote.values() if not r.get("error")]) == 4  # ... and the rest kept
    for folder in sorted((out / "missions").iterdir()):
        if (folder / "metrics.json").exists():
            assert (folder / "map.png").exists() and (folder / "map.yaml").exists()

    local = tmp_path / "local"
    assert sweep.main([str(campaign), "--out", str(local), "--processes", "1", "--only", "robots",
                       "--no-plots"]) == 0
    for key, row in _rows(local).items():
        assert remote[key]["map_sha256"] == row["map_sha256"], key  # the same seeds, the same maps
