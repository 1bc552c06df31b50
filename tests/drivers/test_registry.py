"""Choosing a robot's driver (drivers/registry.py): ``sim`` built in, other schemes from installed packages'
``agora.drivers`` entry points, a ``driver`` key in the robot file, ``agora agent robot --driver SPEC``."""

from __future__ import annotations

import os
import re
import textwrap
from pathlib import Path

import pytest

from agora.drivers.registry import DriverSpecError, choose_spec, driver_factory, known_schemes
from agora.drivers.sim_driver import SimDriver
from tests.deploy.procs import Mesh

PLUGIN = '''
import sys

from agora.drivers.sim_driver import SimDriver


def factory(bus, rid, argument):
    print(f"plug-in driver for {rid}: {argument}", file=sys.stderr, flush=True)
    return SimDriver(bus, rid)
'''


@pytest.fixture
def plugin(tmp_path, monkeypatch) -> Path:
    """A package installed as pip would leave it: a module and a dist-info advertising scheme ``bench``."""
    site = tmp_path / "site"
    (site / "bench_driver-0.1.dist-info").mkdir(parents=True)
    (site / "bench_driver.py").write_text(PLUGIN)
    (site / "bench_driver-0.1.dist-info" / "METADATA").write_text("Metadata-Version: 2.1\nName: bench-driver\n"
                                                                  "Version: 0.1\n")
    (site / "bench_driver-0.1.dist-info" / "entry_points.txt").write_text(
        "[agora.drivers]\nbench = bench_driver:factory\n")
    monkeypatch.syspath_prepend(str(site))
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join(filter(None, [str(site), os.environ.get("PYTHONPATH")])))
    return site


def test_sim_is_built_in_and_takes_no_argument():
    factory, argument = driver_factory("sim")
    assert isinstance(factory(None, "r1", argument), SimDriver)  # type: ignore[arg-type]
    with pytest.raises(DriverSpecError, match="the sim driver takes no argument"):
        driver_factory("sim:/dev/ttyUSB0")


@pytest.mark.parametrize("spec, complaint", [
    ("serial:/dev/ttyUSB0", "unknown driver 'serial' in 'serial:/dev/ttyUSB0'; known: sim"),
    (":x", "expected SCHEME or SCHEME:ARGUMENT"),
])
def test_an_unknown_scheme_is_one_line_naming_the_known_ones(spec, complaint):
    with pytest.raises(DriverSpecError, match=complaint) as caught:
        driver_factory(spec)
    assert "\n" not in str(caught.value)


def test_the_flag_wins_over_the_robot_file_which_wins_over_sim():
    assert choose_spec(None, "[body]\nradius_m = 0.1\n", source="r.toml") == "sim"
    assert choose_spec(None, 'driver = "bench:x"\n[body]\n', source="r.toml") == "bench:x"
    assert choose_spec("sim", 'driver = "bench:x"\n', source="r.toml") == "sim"
    with pytest.raises(DriverSpecError, match="r.toml: driver must be a driver spec"):
        choose_spec(None, "driver = 3\n", source="r.toml")


def test_a_driver_from_another_package_is_found_by_its_entry_point(plugin):
    assert "bench" in known_schemes()
    factory, argument = driver_factory("bench:/dev/ttyS1")
    assert argument == "/dev/ttyS1" and factory.__module__ == "bench_driver"


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_a_robot_daemon_runs_on_the_driver_its_robot_file_names(plugin, tmp_path):
    robot_file = tmp_path / "robot.toml"
    shipped = Path(__file__).resolve().parents[2] / "deploy" / "robots" / "default.toml"
    robot_file.write_text('driver = "bench:lab-base"\n' + shipped.read_text(encoding="utf-8"))
    mission = tmp_path / "mission.toml"
    mission.write_text(textwrap.dedent(f"""\
        [mission]
        robots = 1
        robot_file = "{robot_file}"
        """))
    with Mesh("drivers") as mesh:
        mesh.start_router().wait_line("agora router ", timeout_s=90)
        world = mesh.start_agent("world", "--mission", str(mission))
        world.wait_line("world: running", timeout_s=90)
        robot = mesh.start_agent("robot", "--mission", str(mission), "--period", "0.02", "--heartbeat", "1",
                                 actor_id="r1")
        assert "driver bench:lab-base" in robot.wait_line("robot r1: running", timeout_s=90)
        robot.wait_line("plug-in driver for r1: lab-base", timeout_s=10)
        # The robot runs on it: its heartbeat counts iterations.
        robot.wait_line("; tick ", timeout_s=120, when=lambda line: int(re.search(r"; tick (\d+)", line)[1]) > 0)
        for daemon in (robot, world):
            daemon.interrupt()
            assert daemon.wait_exit(timeout_s=30) == 0, daemon.report()
