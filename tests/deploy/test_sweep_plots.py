"""The figures `agora sweep` draws beside its tables (issue 30, point 4), from made-up missions:
a metric sweep, a paired comparison, every mission's curves; columns that do not apply left out."""

from __future__ import annotations

import re
from pathlib import Path

import cv2
import numpy as np
import pytest

from agora.deploy import sweep
from tests.deploy.test_sweep import fake_report, table_rows, write

pytestmark = pytest.mark.timeout(120)

CAMPAIGN = """
[campaign]
name = "plotted"
processes = 1

[[sweep]]
name = "emax"
seeds = [0, 1]
grid = { emax = [10.0, 40.0] }

[[sweep]]
name = "modes"
seeds = [0, 1, 2]
compare = "mode"
grid = { mode = ["independent", "collaboration"] }
"""


def _runs(monkeypatch) -> None:
    def run_missions(configs, *, processes, progress, keep_going=False, cluster=None):
        for i, cfg in enumerate(configs):
            together = cfg.mode == "collaboration"
            report = {**fake_report(cfg.seed), "loop_closes": 3.0 if together else 0.0,
                      "avg_error_reduction": 0.0, "map_sha256": "0" * 64, "stop_reason": "steps", "wall_s": 0.1}
            ticks = [25.0, 50.0, 75.0]
            report["series"] = {"tick": ticks, "area_mapped": [0.1 * k * (1 + together) for k in (1, 2, 3)],
                                "avg_map_error": [1.0 + cfg.seed, 2.0, 3.0]}
            yield i, report

    monkeypatch.setattr(sweep, "run_missions", run_missions)


def test_each_sweep_gets_its_figures_beside_the_tables_and_the_page_links_them(tmp_path: Path, monkeypatch) -> None:
    _runs(monkeypatch)
    out, page = tmp_path / "out", tmp_path / "docs" / "page.md"
    assert sweep.main([str(write(tmp_path, CAMPAIGN)), "--out", str(out), "--results-page", str(page)]) == 0
    text = (out / "results.md").read_text()
    linked = re.findall(r"!\[[^]]*\]\(([^)]+)\)", text)
    assert linked == ["plotted-emax.png", "plotted-emax-curves.png",
                      "plotted-modes.png", "plotted-modes-paired.png", "plotted-modes-curves.png"]
    for name in linked:
        for folder in (out, page.parent):  # beside results.md, and beside the results page that links them
            picture = cv2.imread(str(folder / name))
            assert picture is not None and min(picture.shape[:2]) > 200, name
            assert len(np.unique(picture.reshape(-1, 3), axis=0)) > 20, name  # drawn, not blank


def test_a_column_no_mission_of_a_sweep_has_is_left_out_of_its_table(tmp_path: Path, monkeypatch) -> None:
    _runs(monkeypatch)
    out = tmp_path / "out"
    sweep.main([str(write(tmp_path, CAMPAIGN)), "--out", str(out), "--no-plots"])
    text = (out / "results.md").read_text()
    emax_part, modes_part = text.split("### modes")
    headers = [line for line in emax_part.splitlines() if line.startswith("| emax")]
    assert headers and "loop closes" not in headers[0] and "avg error reduction" not in headers[0]
    assert "area mapped" in headers[0]
    mode_header = next(line for line in modes_part.splitlines() if line.startswith("| mode"))
    assert "loop closes" in mode_header  # the collaborating missions closed loops
    assert "avg error reduction" not in mode_header
    assert len(table_rows(text)) >= 4
    assert "![" not in text and not list(out.glob("*.png"))
