"""The page ``agora sweep`` writes its results to: what ran, from which code, when.

The missions are made up (as in test_sweep.py); the header and the page are the sweep's own.
"""

from __future__ import annotations

import json
import subprocess
from datetime import UTC, datetime, timedelta
from pathlib import Path

from agora.deploy import sweep
from tests.deploy.test_sweep import CAMPAIGN, _fake_runs, fake_report, table_rows, write

REPO = Path(__file__).resolve().parents[2]


def _header(text: str) -> dict[str, str]:
    """The ``- key: value`` lines at the top of a page."""
    fields = {}
    for line in text.splitlines():
        if line.startswith("### "):
            break
        if line.startswith("- ") and ": " in line:
            key, value = line[2:].split(": ", 1)
            fields[key] = value
    return fields


def test_the_results_page_names_the_command_commit_and_date_and_holds_the_tables(tmp_path, monkeypatch):
    _fake_runs(monkeypatch)
    out, page = tmp_path / "out", tmp_path / "docs" / "results" / "small.md"
    argv = [str(write(tmp_path, CAMPAIGN)), "--out", str(out), "--results-page", str(page)]
    assert sweep.main(argv) == 0
    text = page.read_text()
    assert text == (out / "results.md").read_text()  # the same page in both places
    assert text.startswith("# small\n") and "do not edit by hand" in text
    header = _header(text)
    assert header["command"] == f"`agora sweep {' '.join(argv)}`"
    head = subprocess.run(["git", "-C", str(REPO), "rev-parse", "HEAD"], capture_output=True, text=True,
                          check=True).stdout.strip()
    assert header["commit"].strip("`").split()[0] == head
    written = datetime.strptime(header["date"], "%Y-%m-%d %H:%M UTC").replace(tzinfo=UTC)
    assert abs(datetime.now(UTC) - written) < timedelta(days=1)
    assert header["missions"] == "20"
    assert len(table_rows(text)) == 6 + 2  # every combination's row is there


def test_a_resumed_sweep_says_which_missions_it_did_not_run_itself(tmp_path, monkeypatch):
    asked = _fake_runs(monkeypatch)
    out, campaign = tmp_path / "out", write(tmp_path, CAMPAIGN)
    sweep.main([str(campaign), "--out", str(out)])
    first = asked[0]
    report = {**fake_report(99), "map_sha256": "1" * 64, "stop_reason": "steps", "wall_s": 1.0,
              "config": first.as_dict()}
    first.out.mkdir(parents=True)
    (first.out / "metrics.json").write_text(json.dumps(report))
    page = tmp_path / "page.md"
    sweep.main([str(campaign), "--out", str(out), "--resume", "--results-page", str(page)])
    missions = _header(page.read_text())["missions"]
    assert missions.startswith("20 (1 reused from") and "cannot name" in missions


def test_an_installed_copy_outside_a_checkout_says_its_commit_is_unknown(monkeypatch, tmp_path):
    copy = tmp_path / "sweep.py"
    copy.write_text("")
    monkeypatch.setattr(sweep, "__file__", str(copy))
    assert sweep.code_commit().startswith("unknown")
