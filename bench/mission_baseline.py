"""The CPU a whole `agora run` mission costs, this work tree beside a baseline commit, in one bench run (issue 28).

Each mission runs as its own process, `python -m agora.deploy.cli run ...`, the baseline from the commit's tree
(`git archive` into a temporary folder, put first on PYTHONPATH) and the work tree from the installed package,
alternating baseline / new ``--repeats`` times. CPU is the child process's user + system time (every thread:
robots, worker, aggregator, world, Zenoh), over robots × iterations; the map hash must be the same for a
change that keeps the answers.

    .venv/bin/python bench/mission_baseline.py [--baseline main] [--steps 100] [--robots 4] [--repeats 1]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

from results_doc import write_section

ROOT = Path(__file__).resolve().parent.parent
FOLDERS = ("schemas", "robot_core", "agents", "drivers", "sim", "deploy")
"""The folders pyproject maps to agora.<name>."""


def export_baseline(ref: str, into: Path) -> tuple[Path, str]:
    """The baseline's tree under ``into`` as an importable ``agora`` namespace; (PYTHONPATH entry, short commit)."""
    commit = subprocess.run(["git", "rev-parse", "--short", ref], cwd=ROOT, capture_output=True, text=True,
                            check=True).stdout.strip()
    archive = into / "tree.tar"
    subprocess.run(["git", "archive", "-o", str(archive), commit], cwd=ROOT, check=True)
    source = into / "tree"
    with tarfile.open(archive) as tar:
        tar.extractall(source, filter="data")
    package = into / "pkg" / "agora"
    package.mkdir(parents=True)
    for folder in FOLDERS:
        (package / folder).symlink_to(source / folder, target_is_directory=True)
    return into / "pkg", commit


def run_once(label: str, pythonpath: str | None, *, robots: int, steps: int, out: Path) -> dict[str, object]:
    env = dict(os.environ)
    if pythonpath is None:
        env.pop("PYTHONPATH", None)
    else:
        env["PYTHONPATH"] = pythonpath
    where = subprocess.run([sys.executable, "-c", "import agora.deploy.cli as c; print(c.__file__)"], env=env,
                           capture_output=True, text=True, check=True).stdout.strip()
    command = [sys.executable, "-m", "agora.deploy.cli", "run", "--robots", str(robots), "--steps", str(steps),
               "--no-record", "--quiet", "--out", str(out)]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    started = time.perf_counter()
    subprocess.run(command, env=env, check=True, stdout=subprocess.DEVNULL)
    wall = time.perf_counter() - started
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    metrics = json.loads((out / "metrics.json").read_text())
    return {"label": label, "cpu_s": cpu, "wall_s": wall, "iterations": int(metrics["iterations"]),
            "map": str(metrics["map_sha256"])[:12], "area": float(metrics["area_mapped"]), "from": where}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline", default="main", help="git ref of the baseline (default: main)")
    parser.add_argument("--steps", type=int, default=100)
    parser.add_argument("--robots", type=int, default=4)
    parser.add_argument("--repeats", type=int, default=1)
    args = parser.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        pythonpath, commit = export_baseline(args.baseline, Path(tmp))
        for n in range(args.repeats):
            for label, path in ((f"baseline {args.baseline} ({commit})", str(pythonpath)), ("this tree", None)):
                rows.append(run_once(label, path, robots=args.robots, steps=args.steps,
                                     out=Path(tmp) / f"run-{n}-{len(rows)}"))
    lines = [f"{'mission (' + str(args.robots) + ' robots, ' + str(args.steps) + ' steps)':<34} {'CPU s':>7} "
             f"{'wall s':>7} {'iters':>5} {'CPU ms/robot-iter':>17} {'area':>6} {'map sha256':>12}"]
    for row in rows:
        per = float(row["cpu_s"]) / max(int(row["iterations"]) * args.robots, 1) * 1e3  # type: ignore[arg-type]
        lines.append(f"{row['label']:<34} {row['cpu_s']:>7.1f} {row['wall_s']:>7.1f} {row['iterations']:>5} "
                     f"{per:>17.1f} {row['area']:>6.3f} {row['map']:>12}")
    same = len({row["map"] for row in rows}) == 1
    lines.append(f"same map in every run: {'yes' if same else 'NO'}")
    lines.append("CPU: the mission process's user + system time (all threads), `agora run --no-record`; "
                 "goal (issue 28): <= 5 ms CPU per robot-iteration")
    text = "\n".join(lines)
    print(text)
    write_section("mission_baseline", "A whole mission's CPU, this tree beside a baseline commit "
                  "(bench/mission_baseline.py)", text)


if __name__ == "__main__":
    main()
