"""The shipped robot-recognition model and how it is trained (thesis 5.2.1, table 5.1, fig. 5.3).

The thesis trained the colour descriptions of its robots once, from
classified images, and calibrated the edge errors on images at known relative
poses. ``agora vision robots-train`` does the same on simulated views
(:mod:`sim.robot_views`) of robots r1..r4 (every marker colour) on a few
generated office scenes, and writes the file camera collaboration missions
load by default, ``deploy/models/robots.msgpack``.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np

from agora.robot_core.motion import load_robot_file
from agora.robot_core.vision import robot_model_file
from agora.robot_core.vision.camera import CameraModel
from agora.robot_core.vision.model_file import ModelFileError
from agora.robot_core.vision.robot_detection import RobotModels
from agora.robot_core.vision.robot_faces import RobotBox
from agora.robot_core.vision.robot_training import LabelledView, train_robot_models
from agora.sim.appearance import Scene
from agora.sim.floors import generate_floor
from agora.sim.robot_views import robot_views

SHIPPED_ROBOT_MODEL = Path(__file__).resolve().parent / "models" / "robots.msgpack"
"""The robot model camera collaboration missions load by default (``agora vision robots-train``, see the README)."""
TRAINED_ROBOTS = ("r1", "r2", "r3", "r4")
"""Robots whose views train the models: between them they wear all twelve marker colours."""


def load_robot_model(path: str | Path) -> RobotModels:
    """A robot model file; ModelFileError (a ValueError) says why one cannot be used."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise ModelFileError(f"cannot read robot model {path}: {exc.strerror}") from exc
    return robot_model_file.loads(data, source=str(path))


def save_robot_model(models: RobotModels, path: str | Path, *, info: dict[str, Any] | None = None) -> int:
    """Write the file; returns its size [bytes]."""
    data = robot_model_file.dumps(models, info=info)
    Path(path).write_bytes(data)
    return len(data)


def training_views(*, views: int, scenes: int, seed: int, robot_file: Path) -> list[LabelledView]:
    """``views`` labelled views per robot, spread over ``scenes`` generated office scenes."""
    if views < scenes or scenes < 1:
        raise ValueError(f"need at least one view per scene (views {views}, scenes {scenes})")
    motion = load_robot_file(robot_file)
    camera, box = CameraModel.from_motion(motion), RobotBox.from_motion(motion)
    out = []
    for s in range(scenes):
        scene_seed = seed * 1000 + s
        scene = Scene.create(generate_floor(np.random.default_rng([scene_seed, 1])), seed=scene_seed, robot_box=box)
        share = views // scenes + (1 if s < views % scenes else 0)
        for k, rid in enumerate(TRAINED_ROBOTS):
            for v in robot_views(scene, share, np.random.default_rng([scene_seed, k, 0x7B]), camera=camera, rid=rid):
                out.append(LabelledView(v.frame.rgb, v.frame.colour_index, v.rid, v.relative))
    return out


def train_shipped(*, views: int, scenes: int, seed: int, robot_file: Path) -> tuple[RobotModels, dict[str, Any]]:
    """Models trained on simulated views, and the ``info`` recording how."""
    motion = load_robot_file(robot_file)
    camera, box = CameraModel.from_motion(motion), RobotBox.from_motion(motion)
    started = time.perf_counter()
    labelled = training_views(views=views, scenes=scenes, seed=seed, robot_file=robot_file)
    models = train_robot_models(labelled, camera=camera, box=box)
    info = {"views_per_robot": views, "scenes": scenes, "seed": seed, "robots": list(TRAINED_ROBOTS),
            "trained_on": [f"office/{seed * 1000 + s}" for s in range(scenes)],
            "train_s": round(time.perf_counter() - started, 1)}
    return models, info
