"""``agora vision``: the training and test application of the obstacle classifier (thesis 4.2.3).

    agora vision dataset --floor office --frames N --seed S --out DIR
    agora vision train DIR --out MODEL
    agora vision test MODEL DIR [--sheet PNG]
    agora vision robots-train OUT [--views N] [--scenes K] [--seed S]   (5.2.1: the robot-recognition model)

A dataset is a folder of frames, each an RGB image ``NAME.png`` (any size the
model is trained for; the simulator's are 176 x 143) with a labels file
``NAME.txt`` beside it: one line per row of 9 x 6-pixel image cells, top row
first, one character per cell, left to right:

    .  free floor                 #  obstacle
    -  free floor, not confident  +  obstacle, not confident
    ?  unknown (another robot, nothing seen, not labelled): not learnt, not scored

("not confident": a mixed cell on an edge; the simulator marks a cell so when
fewer than 80 % of its pixels agree.) A 176 x 143 frame has 23 lines of 19
characters; the grid drops the 5 spare pixel rows at the top and the 5 spare
columns 2 left / 3 right. Frames from a real camera need only these two files;
``agora vision dataset`` also writes ``dataset.json`` recording where each
simulated frame was taken.

``train`` groups the images by appearance and prints the grouping quality of
table 4.1; ``test`` prints the six outcomes of fig. 4.7 (confident / not
confident truth x correct / not classified / incorrect) and writes a contact
sheet of frames with the classification drawn over them.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Callable, Iterator
from dataclasses import dataclass, replace
from pathlib import Path

import cv2
import numpy as np

from agora.deploy import cli_args
from agora.deploy.robot_model import save_robot_model, train_shipped
from agora.deploy.vision_data import (  # noqa: F401 - SHIPPED_MODEL is re-exported
    SHIPPED_MODEL,
    LabelledFrame,
    load_model,
    read_dataset,
    save_model,
    scene_keys,
    simulated_frames,
    split_held_out,
    truth_of_frame,
    write_dataset,
)
from agora.robot_core.motion import default_robot_file, parse_robot_file
from agora.robot_core.vision.camera import CameraModel
from agora.robot_core.vision.classifier import (
    ClassifierParams,
    ObstacleModel,
    classify,
    from_trained,
)
from agora.robot_core.vision.features import (
    FREE,
    OBSTACLE,
    UNCLASSIFIED,
    CellGrid,
    cell_features,
)
from agora.robot_core.vision.training import TrainingImage, TrainingParams, train

# ------------------------------------------------------------------ train and test


def train_model(frames: list[LabelledFrame], *, training: TrainingParams, classifier: ClassifierParams,
                source: str) -> tuple[ObstacleModel, str]:
    """The model of a labelled dataset and the grouping-quality table (table 4.1)."""
    if not frames:
        raise ValueError("no frames to train on")
    shapes = {f.rgb.shape for f in frames}
    if len(shapes) > 1:
        raise ValueError(f"frames of several sizes in one dataset: {sorted(shapes)}")
    grid = CellGrid(width_px=frames[0].rgb.shape[1], height_px=frames[0].rgb.shape[0])
    images = [TrainingImage(cells=cell_features(f.rgb, grid),
                            classes=np.where(f.confident, f.classes, UNCLASSIFIED).astype(np.uint8)) for f in frames]
    trained = train(images, training)
    model = from_trained(trained, grid=grid, params=classifier, info={"source": source})
    return model, trained.quality.table()


def calibrate_confidence(model: ObstacleModel, frames: list[LabelledFrame], *, max_incorrect: float
                         ) -> tuple[float, Outcomes]:
    """The smallest margin at which at most ``max_incorrect`` of the classified held-out cells are wrong."""
    margins, truths = [], []
    for f in frames:
        got = classify(model, f.rgb, params=replace(model.params, confidence=0.0))
        scored = f.classes != UNCLASSIFIED
        margins.append(got.margin[scored])
        truths.append(f.classes[scored])
    m, t = np.concatenate(margins), np.concatenate(truths)
    if m.size == 0:
        raise ValueError("the held-out frames have no labelled cells to calibrate the confidence margin on")
    says_obstacle = m > 0
    wrong = says_obstacle != (t == OBSTACLE)
    order = np.argsort(-np.abs(m), kind="stable")
    wrong_share = np.cumsum(wrong[order]) / np.arange(1, m.size + 1)
    ok = np.flatnonzero(wrong_share <= max_incorrect)
    # The most cells classified while the wrong share stays low; the margin is the next |m| below them.
    n = int(ok.max()) + 1 if ok.size else 1
    confidence = float(np.abs(m[order[n]])) if n < m.size else 0.0
    outcomes = Outcomes.empty()
    calibrated = replace(model, params=replace(model.params, confidence=confidence))
    for f in frames:
        outcomes.add(f.classes, f.confident, classify(calibrated, f.rgb).classes)
    return confidence, outcomes


@dataclass(frozen=True)
class Trained:
    model: ObstacleModel
    quality: str
    """Table 4.1 for the training images."""
    calibration: Outcomes | None
    """Fig. 4.7 on the held-out frames the confidence margin was calibrated on (None: margin given)."""
    held_out: int


def train_calibrated(frames: list[LabelledFrame], keys: list[str], *, training: TrainingParams,
                     classifier: ClassifierParams, max_incorrect: float | None, source: str,
                     announce: Callable[[str], None] = lambda _text: None) -> Trained:
    """Train; with ``max_incorrect``, hold out every 5th scene and calibrate the confidence margin on it."""
    held_out: list[LabelledFrame] = []
    if max_incorrect is not None:
        frames, held_out = split_held_out(frames, keys)
        if not frames or not held_out:
            raise ValueError("calibrating the confidence margin needs at least 5 frames (some are held out)")
    announce(f"training on {len(frames)} frames" + (f", {len(held_out)} held out to calibrate the confidence "
                                                    "margin" if held_out else ""))
    model, quality = train_model(frames, training=training, classifier=classifier, source=source)
    if max_incorrect is None:
        return Trained(model=model, quality=quality, calibration=None, held_out=0)
    confidence, outcomes = calibrate_confidence(model, held_out, max_incorrect=max_incorrect)
    model = replace(model, params=replace(model.params, confidence=confidence),
                    info={**model.info, "calibrated_on_frames": len(held_out), "calibration": outcomes.as_dict()})
    return Trained(model=model, quality=quality, calibration=outcomes, held_out=len(held_out))


ENVIRONMENT_TRAINING = TrainingParams(n_image_groups=48)
"""Training of a model for one environment (``agora run --vision-training-frames``)."""


def environment_model(floor: str, *, seed: int, frames: int, robot_file: Path, max_incorrect: float = 0.02
                      ) -> Trained:
    """A model trained on ``frames`` labelled views of one mission's own floor and scene (seed), taken from
    seeded poses of their own (not the robots'), as the thesis trained on images of the environment its
    robots were to explore (4.2.3)."""
    motion = parse_robot_file(Path(robot_file).read_text(encoding="utf-8"), source=str(robot_file))
    camera = CameraModel.from_motion(motion)
    grid = CellGrid(width_px=camera.width_px, height_px=camera.height_px)
    labelled = []
    for n, (_, frame) in enumerate(simulated_frames(floor, frames=frames, seed=seed, camera=camera,
                                                    radius_m=motion.body_radius_m)):
        classes, confident = truth_of_frame(frame.labels, grid)
        labelled.append(LabelledFrame(name=f"{seed:04d}_{n:05d}", rgb=frame.rgb, classes=classes, confident=confident))
    return train_calibrated(labelled, [f.name for f in labelled], training=ENVIRONMENT_TRAINING,
                            classifier=ClassifierParams(confidence=0.0), max_incorrect=max_incorrect,
                            source=f"environment {floor} seed {seed}")


CATEGORIES = [(conf, out) for conf in ("Confident", "Not confident")
              for out in ("correct", "not classified", "incorrect")]


@dataclass
class Outcomes:
    """Fig. 4.7's six counts (truth confident or not x correct / not classified / incorrect)."""

    counts: dict[tuple[str, str], int]

    @classmethod
    def empty(cls) -> Outcomes:
        return cls(counts={c: 0 for c in CATEGORIES})

    def add(self, truth: np.ndarray, confident: np.ndarray, got: np.ndarray) -> None:
        scored = truth != UNCLASSIFIED
        for flag, name in ((True, "Confident"), (False, "Not confident")):
            sel = scored & (confident == flag)
            self.counts[(name, "correct")] += int((sel & (got == truth)).sum())
            self.counts[(name, "not classified")] += int((sel & (got == UNCLASSIFIED)).sum())
            self.counts[(name, "incorrect")] += int((sel & (got != truth) & (got != UNCLASSIFIED)).sum())

    @property
    def classified(self) -> int:
        return sum(v for (_, out), v in self.counts.items() if out != "not classified")

    def share(self, confidence: str, outcome: str) -> float:
        """A count as a share of the classified cells (what reaches the map)."""
        return self.counts[(confidence, outcome)] / self.classified if self.classified else 0.0

    def as_dict(self) -> dict[str, float | int]:
        d: dict[str, float | int] = {f"{c.lower().replace(' ', '_')}_{o.replace(' ', '_')}": v
                                     for (c, o), v in self.counts.items()}
        d["classified_cells"] = self.classified
        d["confident_correct_of_classified"] = self.share("Confident", "correct")
        d["confident_incorrect_of_classified"] = self.share("Confident", "incorrect")
        return d

    def table(self) -> str:
        total = sum(self.counts.values()) or 1
        lines = [f"{'truth':15s}{'classifier':16s}{'cells':>8s}{'of all':>9s}{'of classified':>15s}"]
        for (conf, out), v in self.counts.items():
            of_cls = "" if out == "not classified" else f"{(v / self.classified if self.classified else 0):15.3f}"
            lines.append(f"{conf:15s}{out:16s}{v:8d}{v / total:9.3f}{of_cls}")
        return "\n".join(lines)


_TINT = {FREE: np.array([40, 200, 60]), OBSTACLE: np.array([230, 40, 40])}


def overlay(frame: LabelledFrame, classes: np.ndarray, grid: CellGrid, *, scale: int = 2) -> np.ndarray:
    """The frame with free cells tinted green, obstacle cells red, wrong cells boxed in yellow."""
    img = frame.rgb.astype(np.float32).copy()
    for r in range(grid.rows):
        for c in range(grid.cols):
            cls = int(classes[r, c])
            if cls in _TINT:
                v, u = grid.v0_px + r * grid.cell_h_px, grid.u0_px + c * grid.cell_w_px
                block = img[v:v + grid.cell_h_px, u:u + grid.cell_w_px]
                block[:] = 0.55 * block + 0.45 * _TINT[cls]
    big = cv2.resize(np.clip(img, 0, 255).astype(np.uint8), None, fx=scale, fy=scale,
                     interpolation=cv2.INTER_NEAREST)
    wrong = (frame.classes != UNCLASSIFIED) & (classes != UNCLASSIFIED) & (classes != frame.classes)
    for r, c in zip(*np.nonzero(wrong), strict=True):
        v, u = grid.v0_px + r * grid.cell_h_px, grid.u0_px + c * grid.cell_w_px
        cv2.rectangle(big, (u * scale, v * scale), ((u + grid.cell_w_px) * scale - 1, (v + grid.cell_h_px) * scale - 1),
                      (255, 230, 0), 1)
    cv2.putText(big, frame.name, (3, 12), cv2.FONT_HERSHEY_SIMPLEX, 0.35, (255, 255, 255), 1, cv2.LINE_AA)
    return big


def contact_sheet(tiles: list[np.ndarray], *, columns: int = 6) -> np.ndarray:
    h, w = tiles[0].shape[:2]
    rows = math.ceil(len(tiles) / columns)
    sheet = np.full((rows * (h + 4), columns * (w + 4), 3), 24, np.uint8)
    for i, tile in enumerate(tiles):
        r, c = divmod(i, columns)
        sheet[r * (h + 4):r * (h + 4) + h, c * (w + 4):c * (w + 4) + w] = tile
    return sheet


def test_model(model: ObstacleModel, frames: Iterator[LabelledFrame], *, sheet_frames: int = 24
               ) -> tuple[Outcomes, list[np.ndarray]]:
    outcomes = Outcomes.empty()
    tiles = []
    for frame in frames:
        if frame.rgb.shape[:2] != (model.grid.height_px, model.grid.width_px):
            raise ValueError(f"frame {frame.name} is {frame.rgb.shape[1]} x {frame.rgb.shape[0]} px, the model "
                             f"is for {model.grid.width_px} x {model.grid.height_px}")
        got = classify(model, frame.rgb).classes
        outcomes.add(frame.classes, frame.confident, got)
        if len(tiles) < sheet_frames:
            tiles.append(overlay(frame, got, model.grid))
    return outcomes, tiles


# ------------------------------------------------------------------ command line


def _progress_printer(label: str) -> Callable[[int, int], None]:
    def show(done: int, total: int) -> None:
        if done == total or done % max(1, total // 10) == 0:
            print(f"{label}: {done}/{total} frames", file=sys.stderr, flush=True)
    return show


def build_parser() -> argparse.ArgumentParser:
    doc = cli_args.plain(__doc__)
    parser = cli_args.parser(prog="agora vision", description=doc.split("\n\n")[0], epilog=doc.split("\n\n", 1)[1])
    sub = parser.add_subparsers(dest="action", required=True)
    d = sub.add_parser("dataset", help="render labelled frames from the simulator")
    d.add_argument("--floor", default="office", help="generated floor name or floor image (as agora run --floor)")
    d.add_argument("--frames", type=int, default=200, help="frames to render")
    d.add_argument("--seed", type=int, default=0, help="floor, scene and view seed (as agora run --seed)")
    d.add_argument("--out", type=Path, required=True, help="dataset folder (frames are added to it)")
    d.add_argument("--robot-file", type=Path, default=default_robot_file(), help="robot file with the [camera]")
    t = sub.add_parser("train", help="train an obstacle model on a labelled dataset")
    t.add_argument("dataset", type=Path, help="dataset folder (NAME.png and NAME.txt pairs)")
    t.add_argument("--out", type=Path, required=True, help="model file to write")
    t.add_argument("--image-groups", type=int, default=TrainingParams.n_image_groups,
                   help="lighting groups the images are clustered into (table 4.1)")
    t.add_argument("--cell-groups", type=int, default=TrainingParams.n_cell_groups,
                   help="appearance groups of image cells per lighting group")
    t.add_argument("--k-error", type=float, default=TrainingParams.k_error, help="error coefficient k of eq. 4.4")
    t.add_argument("--k-nearest", type=int, default=ClassifierParams.k_nearest, help="lighting groups compared")
    t.add_argument("--confidence", default="auto",
                   help="margin below which a cell is left unclassified, or 'auto': calibrated on held-out "
                        "scenes (every 5th seed of a simulated dataset) so that at most --max-incorrect of the "
                        "cells classified there are wrong")
    t.add_argument("--max-incorrect", type=float, default=0.02,
                   help="share of wrong cells among classified held-out cells --confidence auto allows")
    t.add_argument("--seed", type=int, default=0, help="seed of the cell subsampling")
    s = sub.add_parser("test", help="test a model on a labelled dataset (fig. 4.7) and draw a contact sheet")
    s.add_argument("model", type=Path, help="model file (agora vision train --out)")
    s.add_argument("dataset", type=Path, help="labelled dataset folder")
    s.add_argument("--sheet", type=Path, help="contact sheet PNG (default: DATASET_classified.png beside the dataset)")
    s.add_argument("--sheet-frames", type=int, default=24, help="frames drawn on the contact sheet")
    s.add_argument("--confidence", type=float, help="override the model's confidence margin")
    r = sub.add_parser("robots-train", help="train the robot-recognition model (5.2.1) on simulated views")
    r.add_argument("out", type=Path, help="model file to write (the shipped one: deploy/models/robots.msgpack)")
    r.add_argument("--views", type=int, default=60, help="labelled views per robot (r1..r4)")
    r.add_argument("--scenes", type=int, default=4, help="generated office scenes the views are spread over")
    r.add_argument("--seed", type=int, default=0, help="scene and view seed")
    r.add_argument("--robot-file", type=Path, default=default_robot_file(), help="robot file with the [camera]")
    return parser


def _robots_train(args: argparse.Namespace) -> int:
    models, info = train_shipped(views=args.views, scenes=args.scenes, seed=args.seed, robot_file=args.robot_file)
    e = models.edges
    print(f"{len(models.colours.colours)} marker colours; calibrated edge errors [px]: bottom "
          f"{e.bottom_point_px:.3f} per point + {e.bottom_systematic_px:.3f}, vertical {e.vertical_point_px:.3f} "
          f"per point + {e.vertical_systematic_px:.3f}; covariance scale {models.cov_scale:.3f}")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    size = save_robot_model(models, args.out, info=info)
    print(f"wrote {args.out} ({size} bytes, trained in {info['train_s']} s)")
    return 0


def main(argv: list[str]) -> int:
    args = build_parser().parse_args(argv)
    if args.action == "robots-train":
        return _robots_train(args)
    if args.action == "dataset":
        n = write_dataset(args.out, floor=args.floor, frames=args.frames, seed=args.seed, robot_file=args.robot_file,
                          progress=_progress_printer("dataset"))
        print(f"wrote {n} labelled frames to {args.out}")
        return 0
    if args.action == "train":
        frames = list(read_dataset(args.dataset))
        auto = str(args.confidence).lower() == "auto"
        result = train_calibrated(
            frames, scene_keys(args.dataset, frames), source=args.dataset.name,
            training=TrainingParams(n_image_groups=args.image_groups, n_cell_groups=args.cell_groups,
                                    k_error=args.k_error, seed=args.seed),
            classifier=ClassifierParams(k_nearest=args.k_nearest, confidence=0.0 if auto else float(args.confidence)),
            max_incorrect=args.max_incorrect if auto else None,
            announce=lambda text: print(text, file=sys.stderr, flush=True))
        model = replace(result.model, info={**result.model.info,
                                            "trained_on": sorted(set(scene_keys(args.dataset, frames)))[:1000]})
        print("grouping of the training images (table 4.1)")
        print(result.quality)
        if result.calibration is not None:
            print(f"confidence margin {model.params.confidence:.3f}, calibrated on {result.held_out} held-out "
                  "frames (fig. 4.7):")
            print(result.calibration.table())
        print(f"{model.n_groups} lighting groups, {int((model.prototype_class == FREE).sum())} free and "
              f"{int((model.prototype_class == OBSTACLE).sum())} obstacle appearances")
        args.out.parent.mkdir(parents=True, exist_ok=True)
        save_model(model, args.out)
        print(f"wrote {args.out} ({args.out.stat().st_size} bytes)")
        return 0
    model = load_model(args.model)
    if args.confidence is not None:
        model = replace(model, params=replace(model.params, confidence=args.confidence))
    outcomes, tiles = test_model(model, read_dataset(args.dataset), sheet_frames=args.sheet_frames)
    print(f"classification of {args.dataset} with {args.model} (fig. 4.7)")
    print(outcomes.table())
    sheet = args.sheet or args.dataset.parent / f"{args.dataset.resolve().name}_classified.png"
    if tiles:
        cv2.imwrite(str(sheet), cv2.cvtColor(contact_sheet(tiles), cv2.COLOR_RGB2BGR))
        print(f"wrote {sheet} (green: free, red: obstacle, yellow box: wrong)")
    return 0
