"""A mission's map leaves agora: map_server files (``map.yaml`` + ``map.pgm``) and a picture (``map.png``).

The map_server pair is what ROS tools, Nav2 and ``agora run --floor`` read
(``agora.sim.ros_map``): trinary, black occupied, near-white free, grey where
nothing is known (unmapped or undetermined cells), with the floor's origin and
resolution. The picture is for people: the aggregated map coloured by error
level (the thesis's 2.2.4 encoding), walls nobody has mapped yet, each robot's
true path and where it ended, a 1 m scale bar and a legend.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import cv2
import numpy as np

from agora.agents.recording import render_map, robot_colour
from agora.robot_core.cells import FREE_BASE, MAX_LEVEL, UNDETERMINED, UNMAPPED, is_free, is_occupied
from agora.sim.ros_map import FREE_PIXEL, OCCUPIED_PIXEL, UNKNOWN_PIXEL, write_map_yaml

UNSEEN_WALL_RGB = (96, 96, 150)
"""Walls of the true floor nobody has mapped yet (the picture only: a deployment has no truth)."""
PICTURE_SIDE_PX = 800
"""The picture's map is scaled up by a whole factor to about this many pixels."""


def trinary_image(cells: np.ndarray) -> np.ndarray:
    """An agora cell grid ``[iy, ix]`` as a map_server trinary image (row 0 at the top: largest y)."""
    grid = np.asarray(cells)
    if grid.ndim != 2 or grid.dtype != np.uint8:
        raise ValueError(f"map grid must be a 2D uint8 array, got {grid.dtype} {grid.shape}")
    image = np.full(grid.shape, UNKNOWN_PIXEL, dtype=np.uint8)
    image[is_free(grid)] = FREE_PIXEL
    image[is_occupied(grid)] = OCCUPIED_PIXEL
    return np.ascontiguousarray(image[::-1])


def write_map_server(yaml_path: str | Path, cells: np.ndarray, *, cell_m: float,
                     origin_m: tuple[float, float] = (0.0, 0.0)) -> tuple[Path, Path]:
    """Write ``cells`` as ``<stem>.yaml`` + ``<stem>.pgm``; returns both paths."""
    yaml_path = Path(yaml_path)
    if yaml_path.suffix.lower() not in (".yaml", ".yml"):
        raise ValueError(f"a map_server map is named *.yaml, got {yaml_path.name}")
    image_path = yaml_path.with_suffix(".pgm")
    if not cv2.imwrite(str(image_path), trinary_image(cells)):
        raise ValueError(f"cannot write {image_path}")
    write_map_yaml(yaml_path, image_name=image_path.name, resolution_m=cell_m, origin_m=origin_m)
    return yaml_path, image_path


def map_picture(cells: np.ndarray, *, cell_m: float, truth_occupied: np.ndarray | None = None,
                paths_m: Mapping[str, Sequence[tuple[float, float]]] | None = None,
                ends_m: Mapping[str, tuple[float, float]] | None = None) -> np.ndarray:
    """RGB picture of a map with paths, robots, a scale bar and a legend."""
    grid = np.asarray(cells)
    image = render_map(grid).copy()
    if truth_occupied is not None:
        image[np.asarray(truth_occupied)[::-1] & (grid[::-1] == UNMAPPED)] = UNSEEN_WALL_RGB
    scale = max(1, PICTURE_SIDE_PX // max(image.shape[:2]))
    image = cv2.resize(image, None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST)
    height = image.shape[0]

    def pixel(x_m: float, y_m: float) -> tuple[int, int]:
        return int(x_m / cell_m * scale), height - 1 - int(y_m / cell_m * scale)

    for rid, path in sorted((paths_m or {}).items()):
        if len(path) > 1:
            points = np.array([pixel(x, y) for x, y in path], dtype=np.int32)
            cv2.polylines(image, [points], isClosed=False, color=robot_colour(rid), thickness=2, lineType=cv2.LINE_AA)
    for rid, (x_m, y_m) in sorted((ends_m or {}).items()):
        cv2.circle(image, pixel(x_m, y_m), 6, robot_colour(rid), -1, lineType=cv2.LINE_AA)
        cv2.circle(image, pixel(x_m, y_m), 6, (0, 0, 0), 1, lineType=cv2.LINE_AA)
    _scale_bar(image, px_per_m=scale / cell_m)
    legend = _legend(height, rids=sorted(set(paths_m or {}) | set(ends_m or {})),
                     unseen_walls=truth_occupied is not None)
    if legend.shape[0] > height:  # a small map: white below it, so the legend never clips
        image = np.concatenate([image, np.full((legend.shape[0] - height, *image.shape[1:]), 255, np.uint8)])
    return np.concatenate([image, legend], axis=1)


def _scale_bar(image: np.ndarray, *, px_per_m: float) -> None:
    """A 1 m bar in the lower-left corner, on a white box so it reads on any map."""
    length = int(round(px_per_m))
    x0, y0 = 12, image.shape[0] - 14
    cv2.rectangle(image, (x0 - 6, y0 - 24), (x0 + length + 6, y0 + 8), (255, 255, 255), -1)
    cv2.line(image, (x0, y0), (x0 + length, y0), (0, 0, 0), 3)
    for x in (x0, x0 + length):
        cv2.line(image, (x, y0 - 6), (x, y0 + 4), (0, 0, 0), 2)
    cv2.putText(image, "1 m", (x0 + length // 2 - 14, y0 - 9), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 1,
                cv2.LINE_AA)


def _legend(height: int, *, rids: Sequence[str], unseen_walls: bool) -> np.ndarray:
    """A white panel at least ``height`` tall naming every colour the picture uses."""
    lut = render_map(np.array([[0, MAX_LEVEL, FREE_BASE, FREE_BASE + MAX_LEVEL, UNMAPPED, UNDETERMINED]],
                              dtype=np.uint8))[0]
    entries: list[tuple[tuple[int, int, int], str]] = [
        (tuple(int(v) for v in lut[2]), "free, exact"), (tuple(int(v) for v in lut[3]), "free, error at emax"),
        (tuple(int(v) for v in lut[0]), "occupied, exact"), (tuple(int(v) for v in lut[1]), "occupied, error at emax"),
        (tuple(int(v) for v in lut[4]), "unknown"), (tuple(int(v) for v in lut[5]), "undetermined"),
    ]
    if unseen_walls:
        entries.append((UNSEEN_WALL_RGB, "wall not mapped yet"))
    entries += [(robot_colour(rid), f"{rid}: true path, end") for rid in rids]
    panel = np.full((max(height, 30 + 24 * len(entries)), 230, 3), 255, dtype=np.uint8)
    for row, (colour, text) in enumerate(entries):
        y = 20 + 24 * row
        cv2.rectangle(panel, (10, y - 8), (28, y + 8), colour, -1)
        cv2.rectangle(panel, (10, y - 8), (28, y + 8), (0, 0, 0), 1)
        cv2.putText(panel, text, (36, y + 5), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
    return panel


def write_picture(path: str | Path, picture: np.ndarray) -> None:
    if not cv2.imwrite(str(path), cv2.cvtColor(picture, cv2.COLOR_RGB2BGR)):
        raise ValueError(f"cannot write {path}")
