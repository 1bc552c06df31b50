"""``agora calibrate-loop``: learns the map-adjustment error from simulated paths (5.2.3) and
writes it into a robot file's [loop_closing], leaving the rest of the file as it was."""

from __future__ import annotations

import numpy as np
import pytest

from agora.deploy.calibrate_loop import TABLE
from agora.deploy.cli import main
from agora.robot_core.exploration_stats import parse_exploration_stats
from agora.robot_core.loop_params import parse_loop_params
from agora.robot_core.motion import default_robot_file, parse_robot_file

pytestmark = pytest.mark.timeout(60)
DEFAULT = default_robot_file().read_text(encoding="utf-8")
ARGS = ["calibrate-loop", "--paths", "40", "--moves", "80", "--seed", "3"]


def robot_copy(tmp_path, text: str = DEFAULT):
    path = tmp_path / "robot.toml"
    path.write_text(text, encoding="utf-8")
    return path


def test_write_replaces_only_the_loop_closing_table(tmp_path, capsys):
    path = robot_copy(tmp_path)
    assert main([*ARGS, "--robot", str(path), "--write"]) == 0
    out, err = capsys.readouterr()
    assert "[40/40] paths simulated" in err and "wrote [loop_closing]" in err
    assert "dead reckoning" in out and "adjusted (supervisor, fused)" in out
    written = path.read_text(encoding="utf-8")
    # Everything outside the table, comments included, is as it was.
    assert TABLE.sub("", written).strip() == TABLE.sub("", DEFAULT).strip()
    assert written.count("[loop_closing]") == 1 and "20 paths of 80 moves, seed 3" in written
    learnt = parse_loop_params(written).step_cov_m2
    committed = parse_loop_params(DEFAULT).step_cov_m2
    assert not np.array_equal(learnt, committed)
    assert np.diag(learnt) == pytest.approx(np.diag(committed), rel=0.25)  # the same robot, fewer paths
    parse_robot_file(written)
    parse_exploration_stats(written)


@pytest.mark.slow
def test_the_same_seed_writes_the_same_file_and_no_write_changes_nothing(tmp_path, capsys):
    for name in ("a", "b"):
        (tmp_path / name).mkdir()
    a, b = robot_copy(tmp_path / "a"), robot_copy(tmp_path / "b")
    for path in (a, b):
        assert main([*ARGS, "--robot", str(path), "--write"]) == 0
    assert a.read_text() == b.read_text()
    before = a.read_text()
    assert main([*ARGS, "--seed", "4", "--robot", str(a)]) == 0
    out, _ = capsys.readouterr()
    assert a.read_text() == before
    assert "step_cov_mm2 = [[" in out  # printed instead


def test_a_robot_file_without_the_table_gets_it_appended(tmp_path):
    path = robot_copy(tmp_path, TABLE.sub("", DEFAULT))
    with pytest.raises(ValueError, match="calibrate-loop"):
        parse_loop_params(path.read_text())
    assert main([*ARGS, "--robot", str(path), "--write"]) == 0
    assert np.all(np.linalg.eigvalsh(parse_loop_params(path.read_text()).step_cov_m2) > 0)


@pytest.mark.parametrize(("extra", "message"), [(["--paths", "1"], "at least 2"),
                                                (["--supervisor-error", "-1"], "supervisor-error")])
def test_bad_arguments_are_refused_and_write_nothing(tmp_path, capsys, extra, message):
    path = robot_copy(tmp_path)
    assert main([*ARGS, *extra, "--robot", str(path), "--write"]) == 2
    assert message in capsys.readouterr().err
    assert path.read_text() == DEFAULT


def test_a_robot_file_without_relative_localisation_is_refused(tmp_path, capsys):
    text = DEFAULT.replace("[relative_localisation]", "[not_relative_localisation]")
    path = robot_copy(tmp_path, text)
    assert main([*ARGS, "--robot", str(path), "--write"]) == 2
    assert "relative_localisation" in capsys.readouterr().err
    assert path.read_text() == text
