"""Labelled frames for the obstacle classifier (thesis 4.2.3): the dataset folder format, and frames
rendered and labelled by the simulator.

A dataset is a folder of ``NAME.png`` RGB frames, each with a labels file ``NAME.txt``
(one character per 9 x 6-pixel cell, see ``agora vision --help``), and for
simulated frames a ``dataset.json`` recording where each was taken.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from agora.robot_core.geometry import Pose
from agora.robot_core.motion import parse_robot_file
from agora.robot_core.vision import model_file
from agora.robot_core.vision.camera import CameraModel
from agora.robot_core.vision.classifier import ObstacleModel
from agora.robot_core.vision.features import (
    FREE,
    OBSTACLE,
    UNCLASSIFIED,
    CellGrid,
    cell_labels,
)

def load_model(path: str | Path) -> ObstacleModel:
    """An obstacle model file; ModelFileError (a ValueError) says why one cannot be used."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise model_file.ModelFileError(f"cannot read obstacle model {path}: {exc.strerror}") from exc
    return model_file.loads(data, source=str(path))


def save_model(model: ObstacleModel, path: str | Path) -> None:
    Path(path).write_bytes(model_file.dumps(model))


SHIPPED_MODEL = Path(__file__).resolve().parent / "models" / "obstacles.msgpack"
"""The model that ships and camera missions load by default: trained with `agora vision` on 40 generated office
scenes (seeds 0-39, see the README)."""
DATASET_FORMAT = "agora-vision-dataset"
_CHARS = {(FREE, True): ".", (OBSTACLE, True): "#", (FREE, False): "-", (OBSTACLE, False): "+"}
_PARSE = {".": (FREE, True), "#": (OBSTACLE, True), "-": (FREE, False), "+": (OBSTACLE, False),
          "?": (UNCLASSIFIED, False)}
NEAR_OBSTACLE_SHARE = 0.6
"""Share of simulated frames taken facing a nearby obstacle (the rest from anywhere free)."""


# ------------------------------------------------------------------ labels files


def labels_text(classes: np.ndarray, confident: np.ndarray) -> str:
    lines = []
    for row_c, row_k in zip(classes, confident, strict=True):
        lines.append("".join(_CHARS.get((int(c), bool(k)), "?") for c, k in zip(row_c, row_k, strict=True)))
    return "\n".join(lines) + "\n"


def parse_labels(text: str, grid: CellGrid, *, source: str) -> tuple[np.ndarray, np.ndarray]:
    """(classes, confident) from a labels file; a clear error naming the line if it is malformed."""
    lines = [line.rstrip("\r") for line in text.splitlines() if line.strip()]
    if len(lines) != grid.rows:
        raise ValueError(f"{source}: {len(lines)} rows of labels, a {grid.width_px} x {grid.height_px} px frame "
                         f"has {grid.rows}")
    classes = np.full(grid.shape, UNCLASSIFIED, np.uint8)
    confident = np.zeros(grid.shape, bool)
    for r, line in enumerate(lines):
        if len(line) != grid.cols:
            raise ValueError(f"{source}: line {r + 1} has {len(line)} cells, expected {grid.cols}")
        for c, ch in enumerate(line):
            if ch not in _PARSE:
                raise ValueError(f"{source}: line {r + 1} column {c + 1}: unknown label {ch!r} "
                                 f"(use one of {''.join(_PARSE)})")
            classes[r, c], confident[r, c] = _PARSE[ch]
    return classes, confident


@dataclass(frozen=True)
class LabelledFrame:
    name: str
    rgb: np.ndarray
    classes: np.ndarray
    confident: np.ndarray


def read_rgb(path: Path) -> np.ndarray:
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise ValueError(f"{path}: not a readable image")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def read_dataset(folder: Path) -> Iterator[LabelledFrame]:
    """Every ``NAME.png`` with its ``NAME.txt`` in ``folder``, in name order."""
    folder = Path(folder)
    if not folder.is_dir():
        raise ValueError(f"dataset {folder} is not a folder")
    images = sorted(folder.glob("*.png"))
    if not images:
        raise ValueError(f"dataset {folder} holds no .png frames")
    for image in images:
        labels = image.with_suffix(".txt")
        if not labels.exists():
            raise ValueError(f"{image}: no labels file {labels.name} beside it")
        rgb = read_rgb(image)
        grid = CellGrid(width_px=rgb.shape[1], height_px=rgb.shape[0])
        classes, confident = parse_labels(labels.read_text(encoding="utf-8"), grid, source=str(labels))
        yield LabelledFrame(name=image.stem, rgb=rgb, classes=classes, confident=confident)


# ------------------------------------------------------------------ simulated frames


def sample_view(floor, rng: np.random.Generator, *, radius_m: float, near_obstacle: bool) -> Pose | None:  # noqa: ANN001
    """A free pose: anywhere, or 0.2-0.5 m from an obstacle and roughly facing it. None if the draw failed."""
    if near_obstacle:
        iy, ix = np.nonzero(floor.occupied)
        k = int(rng.integers(iy.size))
        ox, oy = (ix[k] + 0.5) * floor.cell_m, (iy[k] + 0.5) * floor.cell_m
        away = rng.uniform(-math.pi, math.pi)
        dist = rng.uniform(0.2, 0.5)
        x, y = ox + dist * math.cos(away), oy + dist * math.sin(away)
        theta = away + math.pi + rng.normal(0.0, 0.25)
    else:
        x, y = rng.uniform(0.0, floor.size_m, 2)
        theta = rng.uniform(-math.pi, math.pi)
    if not (0.0 < x < floor.size_m and 0.0 < y < floor.size_m) or not floor.is_free_disc(x, y, radius_m):
        return None
    return Pose(float(x), float(y), float(math.atan2(math.sin(theta), math.cos(theta))))


def simulated_frames(floor_spec: str, *, frames: int, seed: int, camera: CameraModel, radius_m: float,
                     max_tick: int = 2000, view_seed: int | None = None) -> Iterator[tuple[dict, object]]:
    """(record, sim.camera.Frame) pairs: the floor of ``seed`` (as ``agora run --seed`` builds it), dressed
    by the scene of that seed, seen from free poses at ticks drawn from ``view_seed`` (default ``seed``)."""
    from agora.sim.appearance import Scene
    from agora.sim.camera import render_frame
    from agora.sim.floors import floor_from_spec

    floor = floor_from_spec(floor_spec, np.random.default_rng(seed))
    scene = Scene.create(floor, seed=seed)
    rng = np.random.default_rng([seed if view_seed is None else view_seed, 0x7615])
    made = 0
    while made < frames:
        pose = sample_view(floor, rng, radius_m=radius_m, near_obstacle=rng.random() < NEAR_OBSTACLE_SHARE)
        if pose is None:
            continue
        tick = int(rng.integers(0, max_tick))
        frame = render_frame(scene, pose, camera=camera, tick=tick, rng=rng)
        yield {"floor": floor_spec, "seed": seed, "tick": tick, "pose": [pose.x_m, pose.y_m, pose.theta_rad]}, frame
        made += 1


def truth_of_frame(labels: np.ndarray, grid: CellGrid) -> tuple[np.ndarray, np.ndarray]:
    """Per-cell truth of a simulated frame: the majority of its pixels' labels (sim.camera LABEL_*)."""
    from agora.sim.camera import LABEL_FREE, LABEL_OBSTACLE

    return cell_labels(labels, grid, free_label=LABEL_FREE, obstacle_label=LABEL_OBSTACLE)


def write_dataset(out: Path, *, floor: str, frames: int, seed: int, robot_file: Path,
                  progress: Callable[[int, int], None] | None = None) -> int:
    """Render and label ``frames`` frames into ``out``; returns how many were written."""
    if frames < 1:
        raise ValueError(f"--frames must be at least 1, got {frames}")
    motion = parse_robot_file(Path(robot_file).read_text(encoding="utf-8"), source=str(robot_file))
    camera = CameraModel.from_motion(motion)
    grid = CellGrid(width_px=camera.width_px, height_px=camera.height_px)
    out.mkdir(parents=True, exist_ok=True)
    records = []
    for n, (record, frame) in enumerate(simulated_frames(floor, frames=frames, seed=seed, camera=camera,
                                                        radius_m=motion.body_radius_m)):
        name = f"{seed:04d}_{n:05d}"
        cv2.imwrite(str(out / f"{name}.png"), cv2.cvtColor(frame.rgb, cv2.COLOR_RGB2BGR))
        classes, confident = truth_of_frame(frame.labels, grid)
        (out / f"{name}.txt").write_text(labels_text(classes, confident), encoding="utf-8")
        records.append({"name": name, **record})
        if progress:
            progress(n + 1, frames)
    manifest = out / "dataset.json"
    previous = json.loads(manifest.read_text(encoding="utf-8"))["frames"] if manifest.exists() else []
    kept = [r for r in previous if r["name"] not in {x["name"] for x in records}]
    manifest.write_text(json.dumps({"format": DATASET_FORMAT, "version": 1, "width_px": camera.width_px,
                                    "height_px": camera.height_px, "frames": kept + records}, indent=1) + "\n",
                        encoding="utf-8")
    return len(records)


def scene_keys(folder: Path, frames: list[LabelledFrame]) -> list[str]:
    """What each frame was taken of: the simulated seed from dataset.json, else the frame itself."""
    manifest = Path(folder) / "dataset.json"
    seeds: dict[str, str] = {}
    if manifest.exists():
        seeds = {r["name"]: f"{r.get('floor')}/{r.get('seed')}" for r in json.loads(manifest.read_text())["frames"]}
    return [seeds.get(f.name, f.name) for f in frames]


def split_held_out(frames: list[LabelledFrame], keys: list[str], *, every: int = 5
                   ) -> tuple[list[LabelledFrame], list[LabelledFrame]]:
    """(train, held out): every ``every``-th scene held out whole (every ``every``-th frame if one scene)."""
    unique = sorted(set(keys))
    if len(unique) >= every:
        held = set(unique[every - 1::every])
        pick = [k in held for k in keys]
    else:
        pick = [(i % every) == every - 1 for i in range(len(frames))]
    return ([f for f, p in zip(frames, pick, strict=True) if not p],
            [f for f, p in zip(frames, pick, strict=True) if p])
