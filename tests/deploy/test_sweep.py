"""Campaign files for ``agora sweep`` and the robot-file statistics of ``agora calibrate``.

No mission runs here: the sweep's driver is given reports made up in the test.
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import json
import statistics
import textwrap
from pathlib import Path

import pytest

from agora import deploy
from agora.deploy import calibrate, sweep
from agora.deploy.mission import MissionConfig
from agora.deploy.sweep import COLUMNS, Sweep, load_campaign, markdown
from agora.robot_core.exploration_stats import parse_exploration_stats
from agora.robot_core.motion import default_robot_file, parse_robot_file

CAMPAIGNS = Path(deploy.__file__).parent / "campaigns"
SHIPPED_CAMPAIGN = CAMPAIGNS / "thesis-ch4.toml"

CAMPAIGN = """
[campaign]
name = "small"
processes = 1

[defaults]
steps = 50
floor = "office"

[[sweep]]
name = "error against robots"
seeds = [0, 1, 2]
base = { kb = 0.0 }
grid = { emax = [10.0, 40.0], robots = [1, 2, 4] }

[[sweep]]
name = "share"
seeds = [7]
grid = { ks = [0.1, 0.5] }
"""


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "campaign.toml"
    path.write_text(textwrap.dedent(text))
    return path


# ---------------------------------------------------------------- campaign files


def test_load_campaign_gives_the_full_product_of_the_grid(tmp_path):
    campaign, defaults, sweeps = load_campaign(write(tmp_path, CAMPAIGN))
    assert campaign["name"] == "small" and defaults == {"steps": 50, "floor": "office"}
    errors, share = sweeps
    assert errors.seeds == [0, 1, 2] and errors.base == {"kb": 0.0}
    assert sorted((c["emax"], c["robots"]) for c in errors.combinations()) == [
        (10.0, 1), (10.0, 2), (10.0, 4), (40.0, 1), (40.0, 2), (40.0, 4)]
    assert share.combinations() == [{"ks": 0.1}, {"ks": 0.5}]


@pytest.mark.parametrize("where", ["defaults", "base", "grid"])
def test_an_unknown_mission_field_is_refused_by_name(tmp_path, where):
    text = {
        "defaults": '[defaults]\nrobtos = 2\n[[sweep]]\ngrid = { emax = [10.0] }\n',
        "base": '[[sweep]]\nname = "x"\nbase = { robtos = 2 }\ngrid = { emax = [10.0] }\n',
        "grid": '[[sweep]]\nname = "x"\ngrid = { robtos = [1, 2] }\n',
    }[where]
    with pytest.raises(ValueError, match="robtos"):
        load_campaign(write(tmp_path, text))


def test_a_campaign_without_sweeps_is_refused(tmp_path):
    with pytest.raises(ValueError, match=r"\[\[sweep\]\]"):
        load_campaign(write(tmp_path, '[campaign]\nname = "empty"\n[defaults]\nsteps = 10\n'))


def test_the_shipped_thesis_campaign_loads_with_at_least_five_seeds_per_sweep():
    _, _, sweeps = load_campaign(SHIPPED_CAMPAIGN)
    assert len(sweeps) >= 5
    for s in sweeps:
        assert len(set(s.seeds)) >= 5, s.name
        assert s.combinations(), s.name


def test_the_shipped_collaboration_campaign_compares_both_modes_with_five_seeds():
    _, defaults, sweeps = load_campaign(CAMPAIGNS / "thesis-ch5.toml")
    for s in sweeps:
        assert len(set(s.seeds)) >= 5, s.name
        modes = {c["mode"] for c in s.combinations()}
        assert modes == {"independent", "collaboration"}, s.name
        assert s.compare == "mode" and s.grid["mode"][0] == "independent", s.name  # collaboration against it
        for combination in s.combinations():  # every mission is a valid configuration
            MissionConfig(**{**defaults, **s.base, **combination}, out=Path("unused"))


# ---------------------------------------------------------------- the results table


def fake_report(i: int, **overrides: float) -> dict[str, float]:
    report = {key: float(10 * i + k) for k, (key, _, _) in enumerate(COLUMNS)}
    report.update(overrides)
    return report


def table_rows(text: str) -> list[list[str]]:
    """The body rows of the markdown tables in text, split into cells (headers left out)."""
    lines = text.splitlines()
    body = [line for line, after in zip(lines, lines[1:] + [""], strict=True) if line.startswith("| ") and
            not after.startswith("|---")]
    return [[cell.strip() for cell in line.strip("|").split("|")] for line in body]


def test_markdown_has_one_line_per_combination_with_mean_and_standard_deviation():
    s = Sweep(name="error against robots", seeds=[0, 1, 2], base={}, grid={"emax": [10.0, 40.0], "robots": [1, 2]})
    moves = {0: 100.0, 1: 110.0, 2: 120.0}
    errors = {0: 1.0, 1: 2.0, 2: 4.0}
    rows = [{"emax": c["emax"], "robots": c["robots"], "seed": seed,
             **fake_report(seed, moves=moves[seed] * c["robots"], avg_map_error=errors[seed])}
            for c in s.combinations() for seed in s.seeds]
    text = markdown(s, rows)
    assert "3 seeds per row" in text
    body = table_rows(text)
    assert [row[:2] for row in body] == [["10.0", "1"], ["10.0", "2"], ["40.0", "1"], ["40.0", "2"]]
    titles = [title for _, title, _ in COLUMNS]
    two_robots = dict(zip(titles, body[1][2:], strict=True))
    assert two_robots["moves"] == "220 ± 20"  # 200, 220, 240
    mean, sd = statistics.mean(errors.values()), statistics.stdev(errors.values())
    assert two_robots["avg map error"] == f"{mean:.2f} ± {sd:.2f}" == "2.33 ± 1.53"


def _fake_runs(monkeypatch, *, failing: int | None = None, plots: bool = False) -> list:
    """Run sweep.main with missions replaced by made-up reports; returns the configs it asked for.
    Mission ``failing`` (an index) fails, as a crashed mission does under keep_going. Figures are
    drawn only with ``plots`` (matplotlib takes seconds a figure; the tables are what most tests check)."""
    asked: list = []
    if not plots:
        monkeypatch.setattr(sweep, "write_figures", lambda _campaign, sweeps, *_: {s.name: [] for s in sweeps})

    def run_missions(configs, *, processes, progress, keep_going=False, cluster=None):
        assert keep_going  # one failed mission must not lose the campaign
        asked.extend(configs)
        for i, cfg in enumerate(configs):
            if i == failing:
                yield i, {"error": "DriverError: the world did not spawn the robot"}
                continue
            yield i, {**fake_report(cfg.seed), "map_sha256": "0" * 64, "stop_reason": "steps", "wall_s": 0.1}

    monkeypatch.setattr(sweep, "run_missions", run_missions)
    return asked


def test_the_sweep_writes_one_csv_row_per_mission(tmp_path, monkeypatch, capsys):
    asked = _fake_runs(monkeypatch)
    out = tmp_path / "out"
    assert sweep.main([str(write(tmp_path, CAMPAIGN)), "--out", str(out)]) == 0
    assert len(asked) == 6 * 3 + 2 * 1
    assert {(c.steps, c.floor, c.kb) for c in asked[:18]} == {(50, "office", 0.0)}
    with (out / "results.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 20
    assert {(r["emax"], r["robots"], r["seed"]) for r in rows[:18]} == {
        (str(e), str(n), str(seed)) for e in (10.0, 40.0) for n in (1, 2, 4) for seed in (0, 1, 2)}
    text = (out / "results.md").read_text()
    assert len(table_rows(text)) == 6 + 2
    assert text in capsys.readouterr().out


def test_the_results_table_states_the_number_of_seeds_that_ran(tmp_path, monkeypatch):
    asked = _fake_runs(monkeypatch)
    out = tmp_path / "out"
    sweep.main([str(write(tmp_path, CAMPAIGN)), "--out", str(out), "--seeds", "2", "--only", "robots"])
    assert sorted({c.seed for c in asked}) == [0, 1]
    assert "2 seeds per row" in (out / "results.md").read_text()


def test_a_failed_mission_is_reported_and_the_rest_of_the_campaign_is_kept(tmp_path, monkeypatch):
    _fake_runs(monkeypatch, failing=0)
    out = tmp_path / "out"
    assert sweep.main([str(write(tmp_path, CAMPAIGN)), "--out", str(out)]) == 1
    text = (out / "results.md").read_text()
    assert len(table_rows(text)) == 6 + 2  # every row is still there
    assert "(2 of 3 seeds)" in text and "1 missions failed" in text and "did not spawn" in text
    with (out / "results.csv").open() as f:
        assert len(list(csv.DictReader(f))) == 20


def test_resume_reuses_the_missions_already_run_with_the_same_configuration(tmp_path, monkeypatch):
    asked = _fake_runs(monkeypatch)
    out = tmp_path / "out"
    campaign = write(tmp_path, CAMPAIGN)
    sweep.main([str(campaign), "--out", str(out)])
    first = asked[0]
    report = {**fake_report(99), "map_sha256": "1" * 64, "stop_reason": "steps", "wall_s": 1.0,
              "config": first.as_dict()}
    first.out.mkdir(parents=True)
    (first.out / "metrics.json").write_text(json.dumps(report))
    stale = asked[1]  # a folder from another configuration is run again
    stale.out.mkdir(parents=True)
    (stale.out / "metrics.json").write_text(json.dumps({**report, "config": {**first.as_dict(), "seed": 7}}))
    asked.clear()
    sweep.main([str(campaign), "--out", str(out), "--resume"])
    assert first not in asked and stale in asked and len(asked) == 19
    with (out / "results.csv").open() as f:
        assert any(r["map_sha256"] == "1" * 64 for r in csv.DictReader(f))


def test_resume_from_another_checkout_reuses_missions_whose_robot_file_has_the_same_content(tmp_path, monkeypatch):
    """The stored configuration holds the robot file's path, which differs from one clone of the project to the
    next: a mission is the same when the file says the same, and runs again when it does not."""
    asked = _fake_runs(monkeypatch)
    out = tmp_path / "out"
    campaign = write(tmp_path, CAMPAIGN)
    sweep.main([str(campaign), "--out", str(out)])
    elsewhere = tmp_path / "other-clone" / "default.toml"
    elsewhere.parent.mkdir()
    elsewhere.write_bytes(asked[0].robot_file.read_bytes())
    changed = tmp_path / "changed.toml"
    changed.write_text(asked[1].robot_file.read_text() + "\n# changed\n")
    for cfg, robot_file in ((asked[0], elsewhere), (asked[1], changed)):
        report = {**fake_report(99), "map_sha256": "1" * 64, "stop_reason": "steps", "wall_s": 1.0,
                  "config": {**cfg.as_dict(), "robot_file": str(robot_file)}}
        cfg.out.mkdir(parents=True)
        (cfg.out / "metrics.json").write_text(json.dumps(report))
    first, second = asked[0], asked[1]
    asked.clear()
    sweep.main([str(campaign), "--out", str(out), "--resume"])
    assert first not in asked and second in asked and len(asked) == 19


def test_resume_compares_robot_files_by_the_digest_the_mission_stored(tmp_path, monkeypatch):
    """The checkout a mission ran in may be gone by the time the campaign is resumed, and a robot file may be
    edited where it lies: the digest stored with the mission decides, not the path."""
    asked = _fake_runs(monkeypatch)
    out = tmp_path / "out"
    campaign = write(tmp_path, CAMPAIGN)
    sweep.main([str(campaign), "--out", str(out)])
    gone = tmp_path / "removed-clone" / "default.toml"  # never there now
    edited = tmp_path / "edited.toml"
    edited.write_text(asked[1].robot_file.read_text())
    digest = hashlib.sha256(asked[0].robot_file.read_bytes()).hexdigest()
    for cfg, robot_file in ((asked[0], gone), (asked[1], edited)):
        report = {**fake_report(99), "map_sha256": "1" * 64, "stop_reason": "steps", "wall_s": 1.0,
                  "config": {**cfg.as_dict(), "robot_file": str(robot_file)}, "file_sha256": {"robot_file": digest}}
        cfg.out.mkdir(parents=True)
        (cfg.out / "metrics.json").write_text(json.dumps(report))
    first, second = asked[0], asked[1]
    second_edited = dataclasses.replace(second, robot_file=edited)
    edited.write_text(edited.read_text() + "\n# changed after the mission ran\n")
    assert sweep.finished(second_edited) is None, "the same path, another content: run again"
    asked.clear()
    sweep.main([str(campaign), "--out", str(out), "--resume"])
    assert first not in asked and second not in asked and len(asked) == 18


# ---------------------------------------------------------------- agora calibrate


def record(mapped: float, cells: float, moves: int) -> dict[str, float]:
    return {"local_map_mapped": mapped, "cells_gained": cells, "actual_moves": moves}


def test_bin_targets_averages_each_bin_and_interpolates_the_empty_ones():
    records = ([record(0.12, 100.0, 2)] * 3 + [record(0.18, 120.0, 4)] * 2  # bin 0.1: mean 108, moves 2.8
               + [record(0.5, 60.0, 0)] * 5  # bin 0.5: a move of 0 counts as 1
               + [record(0.95, 10.0, 3)] * 5  # bin 0.9 reaches to 1.0
               + [record(0.31, 999.0, 9)] * 4)  # too few in bin 0.3: ignored, interpolated
    cells, moves, counts = calibrate.bin_targets(records)
    assert counts == [0, 5, 0, 4, 0, 5, 0, 0, 0, 5]
    assert cells[1] == 108.0 and moves[1] == 2.8
    assert cells[5] == 60.0 and moves[5] == 1.0
    assert cells[9] == 10.0 and moves[9] == 3.0
    assert cells[0] == 108.0  # before the first measured bin: its value
    assert cells[3] == 84.0 and moves[3] == 1.9  # half-way between bins 1 and 5
    assert cells[7] == 35.0 and moves[7] == 2.0  # half-way between bins 5 and 9


def test_bin_targets_without_enough_records_is_refused():
    with pytest.raises(ValueError, match="no local-area targets"):
        calibrate.bin_targets([])
    with pytest.raises(ValueError, match="no local-area targets"):
        calibrate.bin_targets([record(0.2, 50.0, 1)] * 4)


def test_new_statistics_replace_the_robot_files_table_and_leave_its_calibration_alone():
    original = default_robot_file().read_text()
    cells = [200.0, 180.0, 160.0, 140.0, 120.0, 100.0, 80.0, 60.0, 40.0, 20.0]
    moves = [1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0, 4.5, 5.0, 5.5]
    table = calibrate.statistics_table(cells, moves, [5] * 10, threshold=0.7, source="a test")
    updated = calibrate.with_statistics(original, table)
    assert updated.count("[exploration_statistics]") == 1
    stats = parse_exploration_stats(updated)
    assert stats.cells_per_target == tuple(cells) and stats.moves_per_target == tuple(moves)
    assert stats.mapped_fraction_bins == tuple(calibrate.BINS) and stats.explored_threshold == 0.7
    assert parse_robot_file(updated) == parse_robot_file(original)
    before, _, _ = original.partition("[exploration_statistics]")
    assert updated.startswith(before)


def test_statistics_in_the_middle_of_a_robot_file_are_replaced_in_place():
    original = default_robot_file().read_text()
    head, _, rest = original.partition("[battery]")
    battery, _, old_table = rest.partition("[exploration_statistics]")
    moved = head + "[exploration_statistics]" + old_table.rstrip() + "\n\n[battery]" + battery
    table = calibrate.statistics_table([50.0] * 10, [2.0] * 10, [5] * 10, threshold=0.6, source="a test")
    updated = calibrate.with_statistics(moved, table)
    assert parse_robot_file(updated) == parse_robot_file(original)  # the battery table survived
    assert parse_exploration_stats(updated).cells_per_target == (50.0,) * 10


def test_a_robot_file_without_statistics_gets_them_appended():
    original = default_robot_file().read_text()
    bare = original.partition("[exploration_statistics]")[0]
    with pytest.raises(ValueError):
        parse_exploration_stats(bare)
    table = calibrate.statistics_table([50.0] * 10, [2.0] * 10, [5] * 10, threshold=0.6, source="a test")
    updated = calibrate.with_statistics(bare, table)
    assert parse_exploration_stats(updated).explored_threshold == 0.6
    assert parse_robot_file(updated) == parse_robot_file(original)


def test_only_picks_the_sweep_of_that_name_before_the_sweeps_whose_names_contain_it(tmp_path, monkeypatch):
    asked = _fake_runs(monkeypatch)
    campaign = write(tmp_path, CAMPAIGN + """
[[sweep]]
name = "share, larger floor"
seeds = [7]
base = { floor = "office-large" }
grid = { ks = [0.1] }
""")
    sweep.main([str(campaign), "--out", str(tmp_path / "exact"), "--only", "share"])
    assert [(c.ks, c.floor) for c in asked] == [(0.1, "office"), (0.5, "office")]  # not the larger floor's
    asked.clear()
    sweep.main([str(campaign), "--out", str(tmp_path / "part"), "--only", "shar"])
    assert [(c.ks, c.floor) for c in asked] == [(0.1, "office"), (0.5, "office"), (0.1, "office-large")]
    with pytest.raises(ValueError, match="no sweep is named or contains 'nothing'.*'share, larger floor'"):
        sweep.main([str(campaign), "--out", str(tmp_path / "none"), "--only", "nothing"])


def test_a_compared_sweep_says_how_the_second_mode_does_against_the_first_seed_by_seed():
    s = Sweep(name="modes", seeds=[0, 1, 2], base={}, grid={"robots": [2, 4], "mode": ["independent", "collaboration"]},
              compare="mode")
    area = {("independent", 0): 0.20, ("independent", 1): 0.30, ("independent", 2): 0.40,
            ("collaboration", 0): 0.30, ("collaboration", 1): 0.20, ("collaboration", 2): 0.60}
    rows = [{"robots": c["robots"], "mode": c["mode"], "seed": seed,
             **fake_report(seed, area_mapped=area[(c["mode"], seed)] * c["robots"] / 2,
                           avg_map_error=8.0 if c["mode"] == "independent" else 4.0 + seed)}
            for c in s.combinations() for seed in s.seeds]
    rows = [r for r in rows if not (r["robots"] == 4 and r["seed"] == 2 and r["mode"] == "collaboration")]
    text = markdown(s, rows)
    assert "collaboration against independent, seed by seed" in text
    compared = table_rows(text)[-2:]
    # 2 robots: 0.367 against 0.300 (+22 %), ahead on seeds 0 and 2; error 5.00 against 8.00 on all three
    assert compared[0] == ["2", "0.367 against 0.300 (+22 %)", "2 of 3 seeds", "5.00 against 8.00 (0.62×)",
                           "3 of 3 seeds"]
    # 4 robots: seed 2 did not run collaborating, so only seeds 0 and 1 are paired
    assert compared[1] == ["4", "0.500 against 0.500 (+0 %)", "1 of 2 seeds", "4.50 against 8.00 (0.56×)",
                           "2 of 2 seeds"]


def test_compare_must_name_a_grid_field_of_two_values(tmp_path):
    path = write(tmp_path, '[[sweep]]\nname = "x"\ngrid = { robots = [1, 2, 4] }\ncompare = "robots"\n')
    with pytest.raises(ValueError, match="compare = 'robots' must name a grid field with two values"):
        load_campaign(path)
