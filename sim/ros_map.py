"""The ROS ``map_server`` map format: a YAML file naming an image, read and written.

A map_server map is an image (PGM or PNG) and a small YAML file beside it::

    image: depot.pgm          # relative to the YAML file
    mode: trinary             # trinary | scale | raw
    resolution: 0.05          # metres per pixel
    origin: [-12.0, -5.5, 0]  # pose of the lower-left pixel: x [m], y [m], yaw [rad]
    negate: 0
    occupied_thresh: 0.65
    free_thresh: 0.196

In ``trinary`` and ``scale`` modes a pixel's occupancy probability is
``(255 - value) / 255`` (``value / 255`` with ``negate``): above
``occupied_thresh`` it is occupied, below ``free_thresh`` free, otherwise unknown
(``scale`` keeps the in-between values as a grade, which a floor does not need).
In ``raw`` mode the pixel value is the occupancy in percent, 0 to 100, and any
other value is unknown.

The YAML is flat (``key: value``, one flow list for ``origin``), so it is read
here without a YAML library; every error names the file and line.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

MapMode = Literal["trinary", "scale", "raw"]
MODES: tuple[MapMode, ...] = ("trinary", "scale", "raw")

OCCUPIED_PIXEL = 0
"""Trinary pixel values agora writes: black occupied, near-white free, the map_server grey for unknown."""
FREE_PIXEL = 254
UNKNOWN_PIXEL = 205
DEFAULT_OCCUPIED_THRESH = 0.65
DEFAULT_FREE_THRESH = 0.196


@dataclass(frozen=True)
class MapYaml:
    """What a map_server YAML says."""

    image: Path
    """The image, resolved against the YAML's folder."""
    resolution_m: float
    """Side of one pixel [m]."""
    origin_m: tuple[float, float] = (0.0, 0.0)
    """Map-frame position of the lower-left corner of the lower-left pixel [m]."""
    origin_yaw_rad: float = 0.0
    negate: bool = False
    occupied_thresh: float = DEFAULT_OCCUPIED_THRESH
    free_thresh: float = DEFAULT_FREE_THRESH
    mode: MapMode = "trinary"


_NUMBERS = ("resolution", "negate", "occupied_thresh", "free_thresh")
_KNOWN = {"image", "mode", "origin", *_NUMBERS}


def _number(where: str, key: str, text: str) -> float:
    try:
        value = float(text.strip().strip("'\""))
    except ValueError:
        raise ValueError(f"{where}: {key} must be a number, got {text.strip()!r}") from None
    if not math.isfinite(value):
        raise ValueError(f"{where}: {key} must be finite, got {text.strip()!r}")
    return value


def _origin(where: str, text: str) -> tuple[float, float, float]:
    body = text.strip()
    if not (body.startswith("[") and body.endswith("]")):
        raise ValueError(f"{where}: origin must be a list [x, y, yaw], got {body!r}")
    parts = [p for p in body[1:-1].split(",") if p.strip()]
    if len(parts) != 3:
        raise ValueError(f"{where}: origin must have 3 numbers [x, y, yaw], got {len(parts)}")
    x, y, yaw = (_number(where, "origin", p) for p in parts)
    return x, y, yaw


def _flag(where: str, key: str, text: str) -> float:
    word = text.strip().strip("'\"").lower()
    if word in ("true", "yes"):
        return 1.0
    if word in ("false", "no"):
        return 0.0
    return _number(where, key, text)


def _entries(path: Path) -> dict[str, tuple[str, str]]:
    """The known ``key: value`` lines of a map_server YAML: key → (file:line, value text)."""
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise ValueError(f"cannot read map file {path}: {exc}") from None
    entries: dict[str, tuple[str, str]] = {}
    for line_no, raw in enumerate(lines, start=1):
        key, colon, value = raw.split("#", 1)[0].strip().partition(":")
        if colon and key.strip() in _KNOWN:  # map_server ignores keys it does not know; so do we
            entries[key.strip()] = (f"{path}:{line_no}", value.strip())
    return entries


def read_map_yaml(path: str | Path, *, image_path: Path | None = None) -> MapYaml:
    """Parse a map_server YAML. ``image_path``: the image to use whatever the YAML's ``image``
    says (for an image given with its sibling YAML); without it ``image`` is required."""
    path = Path(path)
    entries = _entries(path)
    numbers = {key: (_flag if key == "negate" else _number)(where, key, text)
               for key, (where, text) in entries.items() if key in _NUMBERS}
    mode = entries.get("mode", ("", "trinary"))[1].strip("'\"")
    if mode not in MODES:
        raise ValueError(f"{entries['mode'][0]}: mode must be one of {', '.join(MODES)}, got {mode!r}")
    origin = _origin(*entries["origin"]) if "origin" in entries else (0.0, 0.0, 0.0)
    image = entries.get("image", ("", ""))[1].strip("'\"")
    if "resolution" not in numbers:
        raise ValueError(f"{path}: no 'resolution:' (metres per pixel)")
    if not numbers["resolution"] > 0:
        raise ValueError(f"{path}: resolution must be > 0, got {numbers['resolution']}")
    if image_path is None and not image:
        raise ValueError(f"{path}: no 'image:' naming the map's picture")
    meta = MapYaml(image=image_path if image_path is not None else path.parent / image,
                   resolution_m=numbers["resolution"], origin_m=origin[:2], origin_yaw_rad=origin[2],
                   negate=bool(numbers.get("negate", 0.0)),
                   occupied_thresh=numbers.get("occupied_thresh", DEFAULT_OCCUPIED_THRESH),
                   free_thresh=numbers.get("free_thresh", DEFAULT_FREE_THRESH), mode=mode)  # type: ignore[arg-type]
    if not 0.0 <= meta.free_thresh <= meta.occupied_thresh <= 1.0:
        raise ValueError(f"{path}: need 0 <= free_thresh <= occupied_thresh <= 1, "
                         f"got {meta.free_thresh} and {meta.occupied_thresh}")
    return meta


def free_pixels(image: np.ndarray, meta: MapYaml) -> np.ndarray:
    """bool, image-shaped: the pixels map_server would call free (occupancy 0) under ``meta``'s mode."""
    pixels = np.asarray(image)
    if meta.mode == "raw":
        return pixels.astype(np.float64) / 100.0 < meta.free_thresh  # values above 100 are unknown
    grey = pixels.astype(np.float64) / 255.0
    probability = grey if meta.negate else 1.0 - grey
    return probability < meta.free_thresh


def write_map_yaml(path: str | Path, *, image_name: str, resolution_m: float,
                   origin_m: tuple[float, float] = (0.0, 0.0)) -> None:
    """A trinary map_server YAML for an image written with the ``*_PIXEL`` values."""
    x, y = origin_m
    Path(path).write_text(
        f"image: {image_name}\nmode: trinary\nresolution: {resolution_m:g}\norigin: [{x:g}, {y:g}, 0]\n"
        f"negate: 0\noccupied_thresh: {DEFAULT_OCCUPIED_THRESH}\nfree_thresh: {DEFAULT_FREE_THRESH}\n",
        encoding="utf-8")
