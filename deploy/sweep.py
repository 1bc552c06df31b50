"""``agora sweep FILE.toml``: every combination of a campaign's parameters, over seeds.

A campaign file has a ``[campaign]`` table (name, processes), ``[defaults]``
(MissionConfig fields for every run) and one ``[[sweep]]`` table per experiment
with ``seeds``, a ``base`` (fields for this sweep) and a ``grid`` (field → list of
values; every combination runs, once per seed). It writes ``results.csv`` (one
row per run), ``results.md`` (per sweep, the thesis's columns that apply, as mean ±
spread over seeds) and the figures of ``agora.deploy.sweep_plots`` beside it, and prints the markdown;
``--results-page PATH`` writes the same page (and its figures) there as well (the project keeps its campaign
results under ``docs/results/``). The page opens with the command, the commit of
the code that ran and the date, so that a table can always be traced to what made it. A sweep with
``compare = "FIELD"`` (a grid field of two values, such as ``mode``) also gets a table of the second value
against the first, seed by seed: how much more area it mapped, its map error as a ratio, and on how many
seeds it was ahead.
"""

from __future__ import annotations

import csv
import dataclasses
import itertools
import json
import shlex
import shutil
import signal
import subprocess
import sys
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from agora.agents.runtime.signals import EXIT_INTERRUPTED
from agora.deploy import cli_args
from agora.deploy.mission_config import FILE_FIELDS, MissionConfig, file_digest

DEFAULT_PROCESSES = 2
"""Missions at once when neither --processes nor the campaign's [campaign] processes says."""
COLUMNS = [  # (report key, column title, format)
    ("avg_map_error", "avg map error", "{:.2f}"),
    ("moves", "moves", "{:.0f}"),
    ("area_mapped", "area mapped", "{:.3f}"),
    ("area_per_robot", "area per robot", "{:.3f}"),
    ("wide_area_targets", "wide-area targets", "{:.1f}"),
    ("local_maps", "local maps sold", "{:.1f}"),
    ("distinct_local_maps", "distinct local maps", "{:.1f}"),
    ("avg_local_map_explored", "avg local-map area explored", "{:.3f}"),
    ("path_overlap", "path overlap", "{:.3f}"),
    ("iterations", "iterations", "{:.0f}"),
    ("loop_closes", "loop closes", "{:.1f}"),
    ("avg_error_reduction", "avg error reduction", "{:.2f}"),
    ("scan_error_before_adjustment_m", "scan error before adj. [m]", "{:.3f}"),
    ("scan_error_adjusted_m", "scan error adjusted [m]", "{:.3f}"),
    ("known_start_dead_reckoning_m", "known-start paths: dead reckoning [m]", "{:.3f}"),
    ("known_start_adjusted_m", "known-start paths: adjusted [m]", "{:.3f}"),
    ("known_start_exact_end_m", "known-start paths: end known exactly [m]", "{:.3f}"),
    ("end_dead_reckoning_m", "path end before close [m]", "{:.3f}"),
    ("end_corrected_m", "path end after close [m]", "{:.3f}"),
]


@dataclass
class Sweep:
    name: str
    seeds: list[int]
    base: dict[str, Any]
    grid: dict[str, list[Any]]
    compare: str | None = None
    """A grid field of two values: the results compare the second against the first, seed by seed."""

    def combinations(self) -> list[dict[str, Any]]:
        keys = list(self.grid)
        return [dict(zip(keys, values, strict=True)) for values in itertools.product(*(self.grid[k] for k in keys))]


def run_missions(configs: list[MissionConfig], *, cluster: str | None = None, processes: int, **kwargs: Any) -> Any:
    """``experiments.run_missions`` (local processes) or, with ``cluster``, ``cluster.run_missions`` (a Dask
    scheduler's workers); imported once the campaign has checked out (they pull in the simulator)."""
    if cluster:
        from agora.deploy.cluster import run_missions as on_cluster

        return on_cluster(configs, address=cluster, **kwargs)
    from agora.deploy.experiments import run_missions as run

    return run(configs, processes=processes, **kwargs)


def _table(path: Path, where: str, value: Any) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise ValueError(f"{path}: {where} must be a table, got {value!r}")
    return value


def load_campaign(path: Path) -> tuple[dict[str, Any], dict[str, Any], list[Sweep]]:
    """The campaign, defaults and sweeps of a campaign file; ValueError naming the file and key otherwise."""
    try:
        with Path(path).open("rb") as f:
            table = tomllib.load(f)
    except OSError as exc:
        raise ValueError(f"{path}: cannot read the campaign file ({exc.strerror})") from None
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{path}: not valid TOML: {exc}") from None
    known = {f.name for f in dataclasses.fields(MissionConfig)}
    campaign = _table(path, "[campaign]", table.get("campaign", {}))
    defaults = _table(path, "[defaults]", table.get("defaults", {}))
    processes = campaign.get("processes", DEFAULT_PROCESSES)
    if not isinstance(processes, int) or isinstance(processes, bool) or processes < 1:
        raise ValueError(f"{path}: [campaign] processes must be an integer of at least 1, got {processes!r}")
    raw_sweeps = table.get("sweep", [])
    if not isinstance(raw_sweeps, list):
        raise ValueError(f"{path}: sweep must be [[sweep]] tables, got {raw_sweeps!r}")
    sweeps = [_sweep(path, i, raw, defaults=defaults, known=known) for i, raw in enumerate(raw_sweeps)]
    if not sweeps:
        raise ValueError(f"{path}: no [[sweep]] tables")
    return campaign, defaults, sweeps


def _sweep(path: Path, i: int, raw: Any, *, defaults: dict[str, Any], known: set[str]) -> Sweep:
    """The ``i``-th ``[[sweep]]`` table, checked against the mission fields ``known``."""
    raw = _table(path, f"[[sweep]] {i + 1}", raw)
    name = raw.get("name", f"sweep {i + 1}")
    where = f"{path}: sweep {name!r}"
    seeds, grid = raw.get("seeds", [0]), _table(path, f"sweep {name!r}: grid", raw.get("grid", {}))
    if not isinstance(seeds, list) or not seeds or not all(
            isinstance(x, int) and not isinstance(x, bool) and x >= 0 for x in seeds):
        raise ValueError(f"{where}: seeds must be a list of integers of 0 or more, got {seeds!r}")
    for key, values in grid.items():
        if not isinstance(values, list) or not values:
            raise ValueError(f"{where}: grid {key} must be a list of values, got {values!r}")
    compare = raw.get("compare")
    if compare is not None and not isinstance(compare, str):
        raise ValueError(f"{where}: compare must name a grid field, got {compare!r}")
    sweep = Sweep(name=str(name), seeds=list(seeds), base=dict(_table(path, f"sweep {name!r}: base",
                                                                        raw.get("base", {}))),
                  grid={k: list(v) for k, v in grid.items()}, compare=compare)
    for key in [*defaults, *sweep.base, *sweep.grid]:
        if key not in known:
            raise ValueError(f"{path}: sweep {sweep.name!r}: unknown mission field {key!r}")
    if sweep.compare is not None and len(sweep.grid.get(sweep.compare, [])) != 2:
        raise ValueError(f"{path}: sweep {sweep.name!r}: compare = {sweep.compare!r} must name a grid field "
                         f"with two values (the grid has {', '.join(map(repr, sweep.grid)) or 'none'})")
    return sweep


def _spread(values: list[float]) -> tuple[float, float]:
    import numpy as np

    arr = np.asarray(values, dtype=float)
    return float(arr.mean()), float(arr.std(ddof=1)) if arr.size > 1 else 0.0


def markdown(sweep: Sweep, rows: list[dict[str, Any]], figures: Sequence[str] = ()) -> str:
    """The sweep's table (the columns that apply to it: a metric no mission of it has is left out), its
    comparison for a ``compare`` sweep, and links to its ``figures`` (file names beside the page)."""
    from agora.deploy.sweep_plots import applies

    keys = list(sweep.grid)
    columns = [c for c in COLUMNS if applies(c[0], rows)] or COLUMNS
    lines = [f"### {sweep.name}", "", f"{len(sweep.seeds)} seeds per row; mean ± standard deviation.", "",
             "| " + " | ".join(keys + [title for _, title, _ in columns]) + " |",
             "|" + "---|" * (len(keys) + len(columns))]
    for combo in sweep.combinations():
        mine = [r for r in rows if all(r[k] == combo[k] for k in keys)]
        cells = [str(combo[k]) for k in keys]
        if len(mine) != len(sweep.seeds):
            cells[-1 if cells else 0:] = [f"{cells[-1] if cells else ''} ({len(mine)} of {len(sweep.seeds)} seeds)"]
        for key, _, fmt in columns:
            if not mine:  # every mission of this combination failed
                cells.append("–")
                continue
            mean, sd = _spread([float(r.get(key, 0.0)) for r in mine])
            cells.append(f"{fmt.format(mean)} ± {fmt.format(sd)}")
        lines.append("| " + " | ".join(cells) + " |")
    if sweep.compare is not None:
        lines += ["", *comparison(sweep, rows)]
    if figures:
        lines += ["", *(f"![{sweep.name}: {Path(name).stem}]({name})" for name in figures)]
    return "\n".join(lines) + "\n"


def comparison(sweep: Sweep, rows: list[dict[str, Any]]) -> list[str]:
    """Markdown lines: the second value of ``sweep.compare`` against the first, over the seeds both ran."""
    name = sweep.compare
    assert name is not None
    base, other = sweep.grid[name]
    keys = [k for k in sweep.grid if k != name]
    import numpy as np

    lines = [f"{other} against {base}, seed by seed (the seeds both ran):", "",
             "| " + " | ".join(keys + ["area mapped", "more area on", "avg map error", "lower error on"]) + " |",
             "|" + "---|" * (len(keys) + 4)]
    for group in dict.fromkeys(tuple(c[k] for k in keys) for c in sweep.combinations()):
        mine = [r for r in rows if all(r[k] == g for k, g in zip(keys, group, strict=True))]
        first = {r["seed"]: r for r in mine if r[name] == base}
        second = {r["seed"]: r for r in mine if r[name] == other}
        seeds = sorted(set(first) & set(second))
        if not seeds:
            continue
        cells = [str(g) for g in group]
        for key, more_is_better, digits in (("area_mapped", True, 3), ("avg_map_error", False, 2)):
            before = float(np.mean([first[s][key] for s in seeds]))
            after = float(np.mean([second[s][key] for s in seeds]))
            better = sum(second[s][key] > first[s][key] if more_is_better else second[s][key] < first[s][key]
                         for s in seeds)
            change = ("n/a" if before <= 0 else f"{100 * (after / before - 1):+.0f} %" if more_is_better
                      else f"{after / before:.2f}×")
            cells += [f"{after:.{digits}f} against {before:.{digits}f} ({change})", f"{better} of {len(seeds)} seeds"]
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def finished(cfg: MissionConfig) -> dict[str, Any] | None:
    """The report of a mission already run into ``cfg.out`` with this very configuration, if any."""
    path = cfg.out / "metrics.json"
    try:
        report = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    stored = report.get("config")
    if not isinstance(stored, dict):
        return None
    wanted = json.loads(json.dumps(cfg.as_dict()))
    defaults = json.loads(json.dumps(MissionConfig(out=cfg.out).as_dict()))
    digests = report.get("file_sha256")
    digests = digests if isinstance(digests, dict) else {}
    # A field the stored mission predates counts as equal when it has its default value now.
    same = all(_same_value(k, stored[k], v, digests.get(k)) if k in stored else v == defaults.get(k)
               for k, v in wanted.items())
    return report if same else None


def _same_value(key: str, stored: Any, wanted: Any, digest: str | None = None) -> bool:
    """Equal values; for a file field, files of the same content, by the digest the mission stored (the
    default robot file of another checkout of the project, say, which may be gone by now: a campaign
    resumed from a fresh clone must not run again, and one whose robot file was edited must)."""
    if key in FILE_FIELDS and digest is not None:
        return file_digest(wanted) == digest
    if stored == wanted:
        return True
    if key not in FILE_FIELDS:
        return False
    before = file_digest(stored)  # a mission that predates the stored digests
    return before is not None and before == file_digest(wanted)


def _raise_interrupt(_signum: int, _frame: object) -> None:
    raise KeyboardInterrupt


def _count(n: int, noun: str) -> str:
    return f"{n} {noun}" + ("" if n == 1 else "s")


def select_sweeps(sweeps: list[Sweep], only: str) -> list[Sweep]:
    """The sweep named ``only``; without one, every sweep whose name contains it.

    Names in a campaign often extend one another ("until exhaustion", "until exhaustion, 8 robots"), so an
    exact name picks that sweep alone. Raises ValueError when nothing matches, naming the sweeps there are."""
    exact = [s for s in sweeps if s.name == only]
    chosen = exact or [s for s in sweeps if only in s.name]
    if not chosen:
        names = ", ".join(repr(s.name) for s in sweeps)
        raise ValueError(f"no sweep is named or contains {only!r}; the campaign has {names}")
    return chosen


def code_commit() -> str:
    """The git commit of the checkout this code runs from, with a note if it has uncommitted changes;
    "unknown" for an installed copy that is not a git checkout (or no git)."""
    here = Path(__file__).resolve().parent

    def git(*args: str) -> str:
        return subprocess.run(["git", "-C", str(here), *args], capture_output=True, text=True, check=True,
                              timeout=30).stdout.strip()

    try:
        git("ls-files", "--error-unmatch", Path(__file__).name)  # this very file is tracked: a checkout of agora
        commit = git("rev-parse", "HEAD")
        dirty = git("status", "--porcelain", "--untracked-files=no")
    except (OSError, subprocess.SubprocessError):
        return "unknown (not run from a git checkout)"
    return commit + (" with uncommitted changes" if dirty else "")


def page_header(title: str, *, command: str, missions: int, reused: int, out: Path,
                commit: str | None = None, now: datetime | None = None) -> str:
    """The top of a results page: what wrote it, from which code, when."""
    now = now or datetime.now(UTC)
    lines = [f"# {title}", "",
             "Written by `agora sweep`; do not edit by hand: run the command again to update it.", "",
             f"- command: `{command}`",
             f"- commit: `{commit or code_commit()}`",
             f"- date: {now.strftime('%Y-%m-%d %H:%M UTC')}",
             f"- missions: {missions}"
             + (f" ({reused} reused from {out} by --resume: they ran at the commit checked out then, which this "
                f"page cannot name)" if reused else ""), ""]
    return "\n".join(lines) + "\n"


def _ran(rows: list[dict[str, Any]], sweep: Sweep) -> list[dict[str, Any]]:
    """The sweep's missions that ran to the end."""
    return [r for r in rows if r.get("sweep") == sweep.name and "error" not in r]


def write_figures(campaign: str, sweeps: list[Sweep], rows: list[dict[str, Any]],
                  series: list[dict[str, list[float]]], out: Path) -> dict[str, list[Path]]:
    """Each sweep's figures in ``out``, named after the campaign and the sweep (``agora.deploy.sweep_plots``)."""
    from agora.deploy.sweep_plots import slug, sweep_figures

    made: dict[str, list[Path]] = {}
    for sweep in sweeps:
        mine = [(r, s) for r, s in zip(rows, series, strict=True) if r.get("sweep") == sweep.name and "error" not in r]
        made[sweep.name] = sweep_figures(sweep, [r for r, _ in mine], [s for _, s in mine],
                                         out, prefix=f"{slug(campaign)}-")
    return made


def _mission_configs(campaign: Path, sweeps: list[Sweep], *, defaults: dict[str, Any], out: Path
                     ) -> tuple[list[MissionConfig], list[tuple[int, dict[str, Any], int]]]:
    """Every mission of the sweeps, and for each the (sweep index, grid combination, seed) it runs."""
    configs, owners = [], []
    for s_index, sweep in enumerate(sweeps):
        for combo in sweep.combinations():
            for seed in sweep.seeds:
                settings = {"record": False, **defaults, **sweep.base, **combo, "seed": seed,
                            "out": out / "missions" / f"{s_index}-{len(configs)}"}
                try:
                    configs.append(MissionConfig(**settings))
                except ValueError as exc:
                    raise ValueError(f"{campaign}: sweep {sweep.name!r}: {exc}") from None
                owners.append((s_index, combo, seed))
    return configs, owners


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    parser = cli_args.parser(prog="agora sweep", description=cli_args.plain(__doc__))
    parser.add_argument("campaign", type=Path, help="campaign TOML file")
    parser.add_argument("--out", type=Path, help="output folder (default: runs/<campaign name>)")
    parser.add_argument("--processes", type=cli_args.integer(lo=1),
                        help="missions at once (default: [campaign] processes, else 2)")
    parser.add_argument("--seeds", type=cli_args.integer(lo=1), help="use only the first N seeds of each sweep")
    parser.add_argument("--only", help="run only the sweep of this name, else the sweeps whose name contains it")
    parser.add_argument("--resume", action="store_true",
                        help="reuse the results of missions the output folder already holds (same configuration)")
    parser.add_argument("--cluster", metavar="ADDRESS",
                        help="run the missions on the Dask scheduler at ADDRESS (tcp://HOST:8786), or on a local "
                             "cluster of N processes (local:N); needs pip install 'agora[cluster]'")
    parser.add_argument("--no-plots", action="store_true", help="write the tables only, no figures")
    parser.add_argument("--results-page", type=Path, metavar="PAGE.md",
                        help="also write the results page here (e.g. docs/results/NAME.md); default: only "
                             "OUT/results.md")
    args = parser.parse_args(argv)
    campaign, defaults, sweeps = load_campaign(args.campaign)
    if args.only:
        sweeps = select_sweeps(sweeps, args.only)
    if args.seeds:
        for sweep in sweeps:
            sweep.seeds = sweep.seeds[:args.seeds]
    out = args.out or Path("runs") / campaign.get("name", args.campaign.stem)
    configs, owners = _mission_configs(args.campaign, sweeps, defaults=defaults, out=out)
    out.mkdir(parents=True, exist_ok=True)
    processes = args.processes or campaign.get("processes", DEFAULT_PROCESSES)
    done = {i: report for i, cfg in enumerate(configs) if args.resume and (report := finished(cfg)) is not None}
    todo = [i for i in range(len(configs)) if i not in done]
    where = f"on the Dask cluster {args.cluster}" if args.cluster else f"{processes} at a time"
    print(f"agora sweep: {_count(len(configs), 'mission')} in {_count(len(sweeps), 'sweep')}, {where}"
          + (f"; {len(done)} done already" if done else ""), file=sys.stderr)
    rows: list[dict[str, Any]] = [{} for _ in configs]
    series: list[dict[str, list[float]]] = [{} for _ in configs]
    label = {id(c): f"{sweeps[owners[i][0]].name}: {owners[i][1]} seed={owners[i][2]}" for i, c in enumerate(configs)}
    failed: list[str] = []
    from agora.deploy.experiments import Progress

    ran = ((todo[j], report) for j, report in run_missions(
        [configs[i] for i in todo], processes=processes, progress=Progress(lambda c: label[id(c)]), keep_going=True,
        cluster=args.cluster))
    missions_done = 0
    # ``kill`` on the sweep (SIGTERM to this process alone) stops it as Ctrl-C does: queued missions are
    # dropped and the workers' running missions closed (``run_missions``).
    previous = signal.signal(signal.SIGTERM, _raise_interrupt)
    try:
        for i, report in itertools.chain(done.items(), ran):
            missions_done += 1
            s_index, combo, seed = owners[i]
            robots = configs[i].robots
            if "error" in report:
                failed.append(f"{label[id(configs[i])]}: {report['error']}")
                rows[i] = {"sweep": sweeps[s_index].name, **combo, "seed": seed, "robots": robots,
                           "error": report["error"]}
                continue
            rows[i] = {"sweep": sweeps[s_index].name, **combo, "seed": seed, "robots": robots,
                       **{k: report[k] for k, _, _ in COLUMNS if k in report},
                       "area_per_robot": report["area_mapped"] / robots, "map_sha256": report["map_sha256"],
                       "stop_reason": report["stop_reason"], "wall_s": report["wall_s"]}
            series[i] = report.get("series", {})
    except KeyboardInterrupt:
        print(f"agora sweep: interrupted with {missions_done} of {len(configs)} missions done; "
              f"'agora sweep {args.campaign} --out {out} --resume' carries on", file=sys.stderr)
        return EXIT_INTERRUPTED
    finally:
        signal.signal(signal.SIGTERM, previous)
    fieldnames = list(dict.fromkeys(k for row in rows for k in row))
    with (out / "results.csv").open("w", newline="", encoding="utf-8") as f:
        writer = csv.DictWriter(f, fieldnames=fieldnames)
        writer.writeheader()
        writer.writerows(rows)
    name = campaign.get("name", args.campaign.stem)
    figures = {s.name: [] for s in sweeps} if args.no_plots else write_figures(name, sweeps, rows, series, out)
    text = page_header(name, command=shlex.join(["agora", "sweep", *argv]),
                       missions=len(configs), reused=len(done), out=out) + "\n" + "\n".join(
        markdown(sweep, _ran(rows, sweep), [p.name for p in figures[sweep.name]]) for sweep in sweeps)
    if failed:
        text += f"\n{len(failed)} missions failed and are left out:\n" + "".join(f"- {f}\n" for f in failed)
    (out / "results.md").write_text(text, encoding="utf-8")
    pictures = [p for made in figures.values() for p in made]
    written = [out / "results.csv", out / "results.md", *pictures]
    if args.results_page is not None:
        args.results_page.parent.mkdir(parents=True, exist_ok=True)
        args.results_page.write_text(text, encoding="utf-8")
        for picture in pictures:  # the page links its figures by name: they go beside it too
            shutil.copyfile(picture, args.results_page.parent / picture.name)
        written.append(args.results_page)
    print(text)
    print(f"wrote {', '.join(map(str, written))}", file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
