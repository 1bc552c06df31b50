"""Exploration statistics of a robot platform (4.2.5, figs. 4.14–4.18).

For a local map whose mapped fraction is p, how many cells one
LOCAL_AREA_EXPLORATION target maps and how many moves it takes, as measured in
simulated missions (``agora calibrate``). They live in the robot file's
``[exploration_statistics]`` table.
"""

from __future__ import annotations

import bisect
import tomllib
from dataclasses import dataclass
from functools import lru_cache


@dataclass(frozen=True)
class ExplorationStats:
    mapped_fraction_bins: tuple[float, ...]
    cells_per_target: tuple[float, ...]
    moves_per_target: tuple[float, ...]
    explored_threshold: float

    def __post_init__(self) -> None:
        n = len(self.mapped_fraction_bins)
        if n < 2 or len(self.cells_per_target) != n or len(self.moves_per_target) != n:
            raise ValueError("exploration_statistics: bins, cells_per_target and moves_per_target need the same "
                             f"length >= 2, got {n}, {len(self.cells_per_target)}, {len(self.moves_per_target)}")
        if list(self.mapped_fraction_bins) != sorted(self.mapped_fraction_bins):
            raise ValueError("exploration_statistics: mapped_fraction_bins must increase")
        if not 0.0 < self.explored_threshold <= 1.0:
            raise ValueError("exploration_statistics: explored_threshold must be in (0, 1]")

    def per_target(self, mapped_fraction: float) -> tuple[float, float]:
        """(cells mapped, moves taken) by one local-area target at this mapped fraction."""
        bins = self.mapped_fraction_bins
        k = bisect.bisect_right(bins, mapped_fraction) - 1
        if k < 0:
            cells, moves = self.cells_per_target[0], self.moves_per_target[0]
        elif k >= len(bins) - 1:
            cells, moves = self.cells_per_target[-1], self.moves_per_target[-1]
        else:  # linear between bins, as np.interp would, without its per-call overhead
            w = (mapped_fraction - bins[k]) / (bins[k + 1] - bins[k])
            cells = self.cells_per_target[k] + w * (self.cells_per_target[k + 1] - self.cells_per_target[k])
            moves = self.moves_per_target[k] + w * (self.moves_per_target[k + 1] - self.moves_per_target[k])
        return max(cells, 0.0), max(moves, 1.0)


@lru_cache(maxsize=8)
def parse_exploration_stats(robot_toml: str) -> ExplorationStats:
    """The ``[exploration_statistics]`` table of a robot file (ValueError if it is missing)."""
    table = tomllib.loads(robot_toml).get("exploration_statistics")
    if table is None:
        raise ValueError("robot file has no [exploration_statistics] table; run `agora calibrate`")
    try:
        return ExplorationStats(mapped_fraction_bins=tuple(float(v) for v in table["mapped_fraction_bins"]),
                                cells_per_target=tuple(float(v) for v in table["cells_per_target"]),
                                moves_per_target=tuple(float(v) for v in table["moves_per_target"]),
                                explored_threshold=float(table["explored_threshold"]))
    except KeyError as exc:
        raise ValueError(f"robot file: missing key exploration_statistics.{exc.args[0]}") from None
