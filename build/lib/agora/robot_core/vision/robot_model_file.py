"""The robot-recognition models as a versioned data file (thesis 5.2.1, table 5.1, fig. 5.3).

The thesis's training application described "the colours attached to each
robot" and its test system calibrated the localisation error of every edge;
the robots carried both. Here that content — the colour Gaussians of every
marker colour (over cells and over pixels), the calibrated edge errors, the
box every robot knows the size of and the covariance scale — is a msgpack
data file, next to the obstacle model (:mod:`robot_core.vision.model_file`):

    {"format": "agora-robot-model", "version": 1, "info": {...},
     "colours": {"cells": {index: [mean, cov, count]}, "pixels": {...}},
     "edges": {...}, "box": {...}, "cov_scale": s}

A file of another format, an unknown version or with malformed contents is
refused with :class:`~robot_core.vision.model_file.ModelFileError`. Pure:
``dumps``/``loads`` turn models into bytes and back; files are the caller's.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import msgpack
import numpy as np

from agora.robot_core.vision.colour_model import ColourModels, Gaussian
from agora.robot_core.vision.model_file import ModelFileError, open_document
from agora.robot_core.vision.robot_detection import RobotModels
from agora.robot_core.vision.robot_edges import EdgeErrors
from agora.robot_core.vision.robot_faces import RobotBox

FORMAT = "agora-robot-model"
VERSION = 1
SUPPORTED_VERSIONS = (1,)


def _gaussians(models: dict[int, Gaussian]) -> dict[int, list[Any]]:
    return {int(c): [[float(v) for v in g.mean], [[float(v) for v in row] for row in g.cov], int(g.count)]
            for c, g in sorted(models.items())}


def dumps(models: RobotModels, *, info: dict[str, Any] | None = None) -> bytes:
    """The file's bytes; ``info`` (plain data) records how the models were trained."""
    doc = {
        "format": FORMAT,
        "version": VERSION,
        "info": dict(info or {}),
        "colours": {"cells": _gaussians(models.colours.cells), "pixels": _gaussians(models.colours.pixels)},
        "edges": dataclasses.asdict(models.edges),
        "box": dataclasses.asdict(models.box),
        "cov_scale": float(models.cov_scale),
    }
    return msgpack.packb(doc, use_bin_type=True)


def _gaussian(colour: Any, entry: Any) -> Gaussian:
    mean_values, cov_values, count = entry
    mean = np.array(mean_values, dtype=np.float64)
    cov = np.array(cov_values, dtype=np.float64)
    if mean.shape != (3,) or cov.shape != (3, 3) or not (np.isfinite(mean).all() and np.isfinite(cov).all()):
        raise ValueError(f"colour {colour}: expected a (3,) mean and a (3, 3) covariance, "
                         f"got {mean.shape} and {cov.shape}")
    try:
        return Gaussian(mean=mean, cov=cov, count=int(count))
    except np.linalg.LinAlgError as exc:
        raise ValueError(f"colour {colour}: covariance is not positive definite") from exc


def _positive(name: str, value: Any) -> float:
    number = float(value)
    if not number > 0.0 or not np.isfinite(number):
        raise ValueError(f"{name} must be a positive number, got {value!r}")
    return number


def loads_with_info(data: bytes, *, source: str = "robot model") -> tuple[RobotModels, dict[str, Any]]:
    """The models of a file and its ``info``; ModelFileError says why a file cannot be used."""
    doc = open_document(data, source=source, kind="robot model", format_name=FORMAT,
                        versions=SUPPORTED_VERSIONS, retrain="agora vision robots-train")
    try:
        colours = doc["colours"]
        cells = {int(c): _gaussian(c, e) for c, e in colours["cells"].items()}
        pixels = {int(c): _gaussian(c, e) for c, e in colours["pixels"].items()}
        if not pixels or set(cells) != set(pixels):
            raise ValueError(f"cell models of colours {sorted(cells)} but pixel models of {sorted(pixels)}")
        edges = EdgeErrors(**{k: float(v) for k, v in doc["edges"].items()})
        box = RobotBox(**{k: _positive(f"box {k}", v) for k, v in doc["box"].items()})
        models = RobotModels(colours=ColourModels(cells=cells, pixels=pixels), edges=edges, box=box,
                             cov_scale=_positive("cov_scale", doc["cov_scale"]))
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        raise ModelFileError(f"{source}: malformed robot model: {exc}") from exc
    return models, dict(doc.get("info") or {})


def loads(data: bytes, *, source: str = "robot model") -> RobotModels:
    """The models of a file's bytes (see :func:`loads_with_info`)."""
    return loads_with_info(data, source=source)[0]
