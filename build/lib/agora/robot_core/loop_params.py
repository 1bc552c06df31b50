"""Loop-closing and relative-localisation parameters of a robot platform (5.2.1, 5.2.3).

Two tables of the robot file (``deploy/robots/default.toml``):

- ``[relative_localisation]``: the covariance of a robot's estimate of another
  robot's relative location, in the observer's frame (x forward, y left) [mm²];
  the thesis's test system gave [[457.87, 112.83], [112.83, 536.48]] (5.2.1).
- ``[loop_closing]``: the covariance of the map-adjustment error added per move
  back along a path, in the frame of the heading during the move [mm²]; learnt
  from simulated paths by ``agora calibrate-loop`` as the thesis learnt it from
  its logs (5.2.3).
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np

MM2_PER_M2 = 1e6


@dataclass(frozen=True)
class LoopParams:
    relative_cov_m2: np.ndarray
    """2x2 relative-localisation covariance, observer's frame [m²]."""
    step_cov_m2: np.ndarray
    """2x2 adjustment-error covariance per move, frame of the move's heading [m²]."""


def _matrix(table: dict[str, Any], section: str, key: str) -> np.ndarray:
    node = table.get(section)
    if not isinstance(node, dict):
        raise ValueError(f"robot file: missing section [{section}]"
                         + ("; run `agora calibrate-loop --write`" if section == "loop_closing" else ""))
    if key not in node:
        raise ValueError(f"robot file: missing key {section}.{key}")
    value = node[key]
    try:
        cov = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"robot file: {section}.{key} must be a 2x2 array of numbers, got {value!r}") from None
    if cov.shape != (2, 2) or not np.all(np.isfinite(cov)) or any(isinstance(v, bool) for row in value for v in row):
        raise ValueError(f"robot file: {section}.{key} must be a 2x2 array of finite numbers, got {value!r}")
    if not math.isclose(cov[0, 1], cov[1, 0], rel_tol=1e-9, abs_tol=1e-12):
        raise ValueError(f"robot file: {section}.{key} must be symmetric, got {value!r}")
    if np.linalg.eigvalsh(cov).min() <= 0.0:
        raise ValueError(f"robot file: {section}.{key} must be positive definite, got {value!r}")
    cov = cov / MM2_PER_M2
    cov.setflags(write=False)  # shared through the cache
    return cov


@lru_cache(maxsize=8)
def parse_loop_params(robot_toml: str) -> LoopParams:
    """The ``[relative_localisation]`` and ``[loop_closing]`` tables of a robot file.

    Raises ValueError naming the missing or invalid key.
    """
    try:
        table = tomllib.loads(robot_toml)
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"robot file: {exc}") from exc
    return LoopParams(relative_cov_m2=_matrix(table, "relative_localisation", "cov_mm2"),
                      step_cov_m2=_matrix(table, "loop_closing", "step_cov_mm2"))


def parse_relative_cov(robot_toml: str) -> np.ndarray:
    """Only the ``[relative_localisation]`` covariance [m²] (needs no calibration)."""
    try:
        table = tomllib.loads(robot_toml)
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"robot file: {exc}") from exc
    return _matrix(table, "relative_localisation", "cov_mm2")
