"""A small campaign on a local Dask cluster of 1 and of 2 worker processes, side by side (issue 33).

Each row runs the same campaign (``--missions`` missions of ``--robots`` robots and ``--steps`` steps,
one seed each) through ``agora sweep --cluster local:N``, and reports the wall time, the CPU time of
this process and of the cluster's worker processes, and the speed-up against one worker. On a 2-core
machine two workers can at best halve the wall time; the map hashes of the rows must agree.

Prints a table and writes it to its section of docs/results/performance.md (commit, date, command).
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import io
import os
import resource
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from results_doc import write_section  # noqa: E402 - the bench folder is not a package

from agora.deploy import sweep  # noqa: E402

CAMPAIGN = """
[campaign]
name = "bench-cluster"

[defaults]
steps = {steps}
robots = {robots}
workers = 0

[[sweep]]
name = "seeds"
seeds = {seeds}
"""


def _cpu_s() -> tuple[float, float]:
    own = resource.getrusage(resource.RUSAGE_SELF)
    children = resource.getrusage(resource.RUSAGE_CHILDREN)  # the cluster's workers, once they have ended
    return own.ru_utime + own.ru_stime, children.ru_utime + children.ru_stime


def run(campaign: Path, out: Path, workers: int) -> tuple[float, float, float, list[str]]:
    own0, kids0 = _cpu_s()
    t0 = time.perf_counter()
    with contextlib.redirect_stdout(io.StringIO()):  # the sweep prints its results page; the table is ours
        code = sweep.main([str(campaign), "--out", str(out), "--cluster", f"local:{workers}", "--no-plots"])
    wall = time.perf_counter() - t0
    own1, kids1 = _cpu_s()
    if code != 0:
        raise SystemExit(f"the sweep on local:{workers} failed (exit {code})")
    with (out / "results.csv").open() as f:
        hashes = [row["map_sha256"] for row in csv.DictReader(f)]
    return wall, own1 - own0, kids1 - kids0, hashes


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--missions", type=int, default=6)
    parser.add_argument("--robots", type=int, default=2)
    parser.add_argument("--steps", type=int, default=40)
    parser.add_argument("--no-write", action="store_true", help="print only; leave docs/results/performance.md")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as scratch:
        folder = Path(scratch)
        campaign = folder / "campaign.toml"
        campaign.write_text(CAMPAIGN.format(steps=args.steps, robots=args.robots,
                                            seeds=list(range(args.missions))))
        rows = {n: run(campaign, folder / f"local-{n}", n) for n in (1, 2)}
    base = rows[1][0]
    lines = [f"{args.missions} missions of {args.robots} robots x {args.steps} steps; "
             f"{os.cpu_count()} cores, load average {' '.join(f'{x:.1f}' for x in os.getloadavg())} at the end",
             "", f"{'cluster':<10} {'wall s':>8} {'speed-up':>9} {'CPU s (sweep)':>14} {'CPU s (workers)':>16}"]
    for n, (wall, own, kids, _) in rows.items():
        lines.append(f"{f'local:{n}':<10} {wall:>8.1f} {base / wall:>8.2f}x {own:>14.1f} {kids:>16.1f}")
    same = rows[1][3] == rows[2][3]
    lines += ["", f"map hashes of the two runs {'agree' if same else 'DIFFER'}"]
    print("\n".join(lines))
    if not args.no_write:
        write_section("cluster-sweep", "A campaign on a Dask cluster (bench/cluster_sweep.py)", "\n".join(lines))
    if not same:
        raise SystemExit(1)


if __name__ == "__main__":
    main()
