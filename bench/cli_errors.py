"""How long ``agora`` takes to refuse bad input: wall and CPU time of each bad flag or file value.

Each case is the real command in a new process (``python -m agora.deploy.cli ...``); the table shows its
exit code, the one line it printed and the time it took, with ``agora --help`` (the command line's own
start-up) as the baseline row. Goal (issue 26, point 9): every case within a second.

    .venv/bin/python bench/cli_errors.py [--repeat 3]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def cases(tmp: Path) -> list[tuple[str, list[str]]]:
    def toml(name: str, text: str) -> str:
        path = tmp / name
        path.write_text(text)
        return str(path)

    sweep = '[[sweep]]\nname = "x"\n'
    return [
        ("agora --help (baseline)", ["--help"]),
        ("run --config missing.toml", ["run", "--config", str(tmp / "missing.toml")]),
        ("run --emax nan", ["run", "--emax", "nan"]),
        ("run --robots four", ["run", "--robots", "four"]),
        ('run: robots = "four"', ["run", "--config", toml("four.toml", '[mission]\nrobots = "four"\n')]),
        ("run: steps = 2.5", ["run", "--config", toml("steps.toml", "[mission]\nsteps = 2.5\n")]),
        ("run: robotz = 2 (unknown key)", ["run", "--config", toml("key.toml", "[mission]\nrobotz = 2\n")]),
        ("run --robots 0 (range)", ["run", "--robots", "0"]),
        ("run --floor nofloor.png (registry)", ["run", "--floor", "nofloor.png"]),
        ("agent robot --emax nan", ["agent", "robot", "--emax", "nan"]),
        ("agent world --floor nofloor.png", ["agent", "world", "--floor", "nofloor.png"]),
        ("agent robot --connect notanendpoint", ["agent", "robot", "--connect", "notanendpoint"]),
        ("sweep missing.toml", ["sweep", str(tmp / "missing.toml")]),
        ('sweep: grid robots = ["four"]', ["sweep", toml("s1.toml", sweep + 'grid = { robots = ["four"] }\n')]),
        ("sweep: defaults steps = 2.5", ["sweep", toml("s2.toml", "[defaults]\nsteps = 2.5\n" + sweep +
                                                       "grid = { robots = [1] }\n")]),
    ]


def measure(argv: list[str], cwd: Path) -> tuple[int, str, float, float]:
    """Exit code, last stderr line, wall time [s] and CPU time (user + system) [s] of one run."""
    started = time.perf_counter()
    proc = subprocess.Popen([sys.executable, "-m", "agora.deploy.cli", *argv], cwd=cwd, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)
    assert proc.stderr is not None
    err = proc.stderr.read()
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - started
    proc.returncode = os.waitstatus_to_exitcode(status)
    lines = err.strip().splitlines()
    return proc.returncode, lines[-1] if lines else "", wall, usage.ru_utime + usage.ru_stime


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3, help="runs per case; the table shows the median")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        rows = []
        for name, argv in cases(Path(tmp)):
            runs = sorted((measure(argv, Path(tmp)) for _ in range(args.repeat)), key=lambda r: r[2])
            code, line, wall, cpu = runs[len(runs) // 2]
            rows.append((name, str(code), f"{wall:.2f}", f"{cpu:.2f}", line[:90]))
    headers = ("case", "exit", "wall [s]", "CPU [s]", "stderr (last line)")
    widths = [max(len(r[i]) for r in [headers, *rows]) for i in range(len(headers))]
    for row in [headers, tuple("-" * w for w in widths), *rows]:
        print("  ".join(cell.ljust(w) for cell, w in zip(row, widths, strict=True)))
    print(f"\nload average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores; median of {args.repeat} runs")


if __name__ == "__main__":
    main()
