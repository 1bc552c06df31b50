"""A behaviour from another package: the example plug-in under examples/agora-wander.

The plug-in is installed as pip installs any package (built from its own
pyproject, no network), into a folder of the test's own that is put on the
mission's PYTHONPATH: the robots find WANDER only through the installed
package's ``agora.behaviours`` entry point. A real ``agora run`` then selects it
by name in a mission file, and the recording shows every robot adopting it.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from importlib import metadata
from pathlib import Path

import pytest
from rerun.chunk import RrdReader

REPO = Path(__file__).resolve().parents[2]
PLUGIN = REPO / "examples" / "agora-wander"

pytestmark = [pytest.mark.slow, pytest.mark.timeout(240)]


def _agora(*args: str, pythonpath: Path | None = None) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ)
    if pythonpath is not None:
        env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(pythonpath), env.get("PYTHONPATH")]))
    return subprocess.run([sys.executable, "-m", "agora.deploy.cli", *args], capture_output=True, text=True,
                          timeout=200, env=env, cwd=REPO)


def behaviour_logs(recording: Path) -> dict[str, list[str]]:
    """Per robot, the behaviours the recording's behaviour log shows, in order of ticks."""
    logs: dict[str, list[tuple[int, str]]] = {}
    for chunk in RrdReader(recording).stream():
        parts = chunk.entity_path.strip("/").split("/")
        if len(parts) != 3 or parts[0] != "robots" or parts[2] != "behaviour":
            continue
        batch = chunk.to_record_batch()
        ticks, texts = batch.column("tick").to_pylist(), batch.column("TextLog:text").to_pylist()
        logs.setdefault(parts[1], []).extend((t, text[0]) for t, text in zip(ticks, texts, strict=True) if text)
    return {rid: [text for _, text in sorted(entries)] for rid, entries in logs.items()}


def test_an_installed_plugin_behaviour_is_selected_by_name_and_adopted(tmp_path):
    mission = PLUGIN / "wander.toml"
    out = tmp_path / "run"
    # Not installed yet, the mission is refused by name (unless someone installed the example into this very
    # environment, as docs/writing-a-behaviour.md shows: then there is nothing to refuse).
    if not any(ep.value.startswith("agora_wander") for ep in metadata.entry_points(group="agora.behaviours")):
        refused = _agora("run", "--config", str(mission), "--steps", "30", "--out", str(out))
        assert refused.returncode == 2 and "unknown behaviours ['WANDER']" in refused.stderr

    source, target = tmp_path / "agora-wander", tmp_path / "site"
    shutil.copytree(PLUGIN, source, ignore=shutil.ignore_patterns("build", "*.egg-info"))  # builds leave files
    subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--no-index",
                    "--no-build-isolation", "--target", str(target), str(source)], check=True, timeout=200)
    entry_points = next(target.glob("agora_wander-*.dist-info")) / "entry_points.txt"
    assert "[agora.behaviours]" in entry_points.read_text()

    proc = _agora("run", "--config", str(mission), "--steps", "30", "--seed", "3", "--out", str(out),
                  pythonpath=target)
    assert proc.returncode == 0, proc.stderr
    report = json.loads((out / "metrics.json").read_text())
    assert report["config"]["behaviours"] == ["WANDER"]
    # WANDER is the only behaviour these robots have that moves them (AVAILABLE stands still) ...
    assert set(report["moves_per_robot"]) == {"r1", "r2"} and min(report["moves_per_robot"].values()) > 0
    assert report["area_mapped"] > 0
    # ... and the viewer's behaviour log shows each robot adopting it.
    logs = behaviour_logs(out / "recording.rrd")
    assert set(logs) == {"r1", "r2"}
    for rid, behaviours in logs.items():
        assert "WANDER" in behaviours, (rid, behaviours)
        assert set(behaviours) <= {"AVAILABLE", "WANDER"}, (rid, behaviours)
