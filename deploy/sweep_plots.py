"""The figures of a campaign: what ``agora sweep`` draws beside ``results.md``.

For each sweep, as the thesis shows its results (4.3, 5.3):

- ``CAMPAIGN-SWEEP.png``: each metric that applies against the swept value, the mean over
  seeds with its standard deviation as error bars, one line per combination of
  the sweep's other grid fields;
- ``CAMPAIGN-SWEEP-paired.png`` (sweeps with ``compare``): the second value against the
  first, seed by seed, one line a seed, for area mapped and map error;
- ``CAMPAIGN-SWEEP-curves.png``: every mission's area mapped and map error over its
  iterations (the conductor's figures every ``metrics_every`` ticks).

matplotlib draws off screen (the Agg backend); nothing here opens a window.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from agora.deploy.sweep import Sweep

PLOTTED = (  # (row key, axis label)
    ("area_mapped", "area mapped (fraction of floor)"),
    ("avg_map_error", "avg map error [cells²]"),
    ("area_per_robot", "area mapped per robot"),
    ("moves", "moves"),
    ("loop_closes", "loop closes"),
    ("avg_error_reduction", "avg error reduction [cells²]"),
)
CURVES = (("area_mapped", "area mapped"), ("avg_map_error", "avg map error [cells²]"))


def slug(name: str) -> str:
    """A file name for a sweep's name."""
    return re.sub(r"[^a-z0-9]+", "-", name.lower()).strip("-") or "sweep"


def applies(key: str, rows: Sequence[dict[str, Any]]) -> bool:
    """A metric applies to a sweep when some mission of it has a non-zero value (loop closes do not, alone)."""
    return any(float(r.get(key, 0.0) or 0.0) != 0.0 for r in rows)


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _x_axis(sweep: Sweep) -> tuple[str | None, list[str]]:
    """The field on the x axis (the first grid field of several values; the compared one last) and the rest."""
    fields = [k for k in sweep.grid if k != sweep.compare] + ([sweep.compare] if sweep.compare else [])
    several = [k for k in fields if len(sweep.grid[k]) > 1]
    x = several[0] if several else None
    return x, [k for k in sweep.grid if k != x]


def _positions(values: list[Any]) -> tuple[list[float], list[str] | None]:
    """Numeric values on a numeric axis; anything else at 0, 1, 2, ... with the values as tick labels."""
    if all(isinstance(v, int | float) and not isinstance(v, bool) for v in values):
        return [float(v) for v in values], None
    return [float(i) for i in range(len(values))], [str(v) for v in values]


def metric_figure(sweep: Sweep, rows: list[dict[str, Any]], path: Path) -> Path | None:
    """The metrics against the swept value; None when the sweep sweeps nothing (a single combination)."""
    x_field, others = _x_axis(sweep)
    metrics = [(k, label) for k, label in PLOTTED if applies(k, rows)]
    if x_field is None or not metrics or not rows:
        return None
    plt = _pyplot()
    xs, tick_labels = _positions(sweep.grid[x_field])
    groups = list(dict.fromkeys(tuple(r[k] for k in others) for r in rows))
    columns = min(3, len(metrics))
    rows_of_plots = -(-len(metrics) // columns)
    fig, axes = plt.subplots(rows_of_plots, columns, figsize=(4.2 * columns, 3.4 * rows_of_plots), squeeze=False)
    for ax in axes.flat[len(metrics):]:
        ax.set_visible(False)
    for ax, (key, label) in zip(axes.flat, metrics, strict=False):
        for group in groups:
            mine = [r for r in rows if tuple(r[k] for k in others) == group]
            means, sds, at = [], [], []
            for x, value in zip(xs, sweep.grid[x_field], strict=True):
                values = [float(r[key]) for r in mine if r[x_field] == value]
                if values:
                    at.append(x)
                    means.append(float(np.mean(values)))
                    sds.append(float(np.std(values, ddof=1)) if len(values) > 1 else 0.0)
            name = ", ".join(f"{k}={v}" for k, v in zip(others, group, strict=True)) or None
            ax.errorbar(at, means, yerr=sds, marker="o", capsize=3, label=name)
        ax.set_xlabel(x_field)
        ax.set_ylabel(label)
        if tick_labels is not None:
            ax.set_xticks(xs, tick_labels)
        ax.grid(alpha=0.3)
    if any(g for g in groups):
        axes[0][0].legend(fontsize="small")
    fig.suptitle(f"{sweep.name}: mean ± standard deviation over {len(sweep.seeds)} seeds", fontsize="medium")
    return _save(fig, plt, path)


def paired_figure(sweep: Sweep, rows: list[dict[str, Any]], path: Path) -> Path | None:
    """For a ``compare`` sweep: one line a seed from the first value to the second."""
    if sweep.compare is None or not rows:
        return None
    plt = _pyplot()
    name = sweep.compare
    base, other = sweep.grid[name]
    rest = [k for k in sweep.grid if k != name]
    fig, axes = plt.subplots(1, 2, figsize=(8.4, 3.8), squeeze=False)
    for ax, (key, label) in zip(axes[0], CURVES, strict=True):
        for group in dict.fromkeys(tuple(r[k] for k in rest) for r in rows):
            mine = [r for r in rows if tuple(r[k] for k in rest) == group]
            first = {r["seed"]: float(r[key]) for r in mine if r[name] == base}
            second = {r["seed"]: float(r[key]) for r in mine if r[name] == other}
            seeds = sorted(set(first) & set(second))
            colour = None
            for seed in seeds:
                (line,) = ax.plot([0, 1], [first[seed], second[seed]], marker="o", alpha=0.6, color=colour)
                colour = line.get_color()
            if seeds:
                line.set_label(", ".join(f"{k}={v}" for k, v in zip(rest, group, strict=True)) or None)
        ax.set_xticks([0, 1], [str(base), str(other)])
        ax.set_xlim(-0.3, 1.3)
        ax.set_xlabel(name)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    if rest:
        axes[0][0].legend(fontsize="small")
    fig.suptitle(f"{sweep.name}: {other} against {base}, seed by seed", fontsize="medium")
    return _save(fig, plt, path)


def curves_figure(sweep: Sweep, rows: list[dict[str, Any]], series: list[dict[str, list[float]]],
                  path: Path) -> Path | None:
    """Each mission's area and error over iterations, coloured by combination."""
    runs = [(r, s) for r, s in zip(rows, series, strict=True) if s and len(s.get("tick", [])) > 1]
    if not runs:
        return None
    plt = _pyplot()
    fields = list(sweep.grid)
    combos = list(dict.fromkeys(tuple(r[k] for k in fields) for r, _ in runs))
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    fig, axes = plt.subplots(1, 2, figsize=(9.0, 3.6), squeeze=False)
    for ax, (key, label) in zip(axes[0], CURVES, strict=True):
        labelled: set[tuple[Any, ...]] = set()
        for r, s in runs:
            combo = tuple(r[k] for k in fields)
            colour = colours[combos.index(combo) % len(colours)]
            name = ", ".join(f"{k}={v}" for k, v in zip(fields, combo, strict=True)) if combo not in labelled else None
            labelled.add(combo)
            ax.plot(s["tick"], s.get(key, []), color=colour, alpha=0.55, linewidth=1.2, label=name)
        ax.set_xlabel("iteration")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    if fields:
        axes[0][0].legend(fontsize="small")
    fig.suptitle(f"{sweep.name}: every mission over its iterations", fontsize="medium")
    return _save(fig, plt, path)


def _save(fig: Any, plt: Any, path: Path) -> Path:
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def sweep_figures(sweep: Sweep, rows: list[dict[str, Any]], series: list[dict[str, list[float]]],
                  folder: Path, *, prefix: str = "") -> list[Path]:
    """Every figure of one sweep, written into ``folder`` as ``{prefix}{sweep}*.png``; the paths written."""
    name = prefix + slug(sweep.name)
    made = [metric_figure(sweep, rows, folder / f"{name}.png"),
            paired_figure(sweep, rows, folder / f"{name}-paired.png"),
            curves_figure(sweep, rows, series, folder / f"{name}-curves.png")]
    return [p for p in made if p is not None]
