"""Speed and accuracy of the obstacle classifier (thesis 4.2.3, eq. 4.5, fig. 4.7).

Renders frames of held-out floors and seeds with the synthetic camera, then
times, per 176 x 143 frame: the features of eqs. 4.1-4.2, the classification of
eq. 4.5 (features included; target <= 2 ms), and the whole robot-side step
(classification + scan points). It then prints fig. 4.7's six counts for the
model on those frames. The thesis: ~100 ms per image on the robots' ARM.

    .venv/bin/python bench/vision_classify.py [--model deploy/models/obstacles.msgpack]
        [--seeds 900 901 902] [--frames 40] [--repeat 20]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from deploy.vision import SHIPPED_MODEL, LabelledFrame, Outcomes, simulated_frames, truth_of_frame
from robot_core.vision import model_file
from robot_core.vision.camera import CameraModel
from robot_core.vision.classifier import classify
from robot_core.vision.features import cell_features, image_features
from robot_core.vision.to_scan import FrameToScan


def timed(fn, frames: list[np.ndarray], repeat: int) -> tuple[float, float]:  # noqa: ANN001
    """(median, p95) ms per frame over ``repeat`` passes."""
    per_frame = []
    for _ in range(repeat):
        for rgb in frames:
            t0 = time.perf_counter()
            fn(rgb)
            per_frame.append((time.perf_counter() - t0) * 1e3)
    return float(np.median(per_frame)), float(np.percentile(per_frame, 95))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", type=Path, default=SHIPPED_MODEL)
    parser.add_argument("--seeds", type=int, nargs="+", default=[900, 901, 902])
    parser.add_argument("--frames", type=int, default=40, help="frames per seed")
    parser.add_argument("--repeat", type=int, default=20)
    args = parser.parse_args()
    model = model_file.load(args.model)
    camera = CameraModel()
    frames: list[LabelledFrame] = []
    for seed in args.seeds:
        for n, (_, f) in enumerate(simulated_frames("office", frames=args.frames, seed=seed, camera=camera,
                                                    radius_m=0.06)):
            classes, confident = truth_of_frame(f.labels, model.grid)
            frames.append(LabelledFrame(name=f"{seed}_{n}", rgb=f.rgb, classes=classes, confident=confident))
    rgbs = [f.rgb for f in frames]
    pipeline = FrameToScan.create(model, camera)
    rows = [
        ("cell + image features (eqs. 4.1, 4.2)", lambda rgb: image_features(cell_features(rgb, model.grid))),
        ("classification incl. features (eq. 4.5)", lambda rgb: classify(model, rgb)),
        ("robot step: classify + scan points", pipeline),
    ]
    print(f"model {args.model.name}: {model.n_groups} lighting groups, {model.prototypes.shape[0]} appearances, "
          f"k = {model.params.k_nearest}, confidence {model.params.confidence:.3f}; "
          f"{len(frames)} frames of seeds {' '.join(map(str, args.seeds))}")
    print(f"{'step':42s}{'median ms':>11s}{'p95 ms':>9s}")
    for name, fn in rows:
        med, p95 = timed(fn, rgbs, args.repeat)
        print(f"{name:42s}{med:11.3f}{p95:9.3f}")
    print("thesis (4.2.3): the entire image processing step ~100 ms on the robots")
    outcomes = Outcomes.empty()
    for f in frames:
        outcomes.add(f.classes, f.confident, classify(model, f.rgb).classes)
    print()
    print("fig. 4.7 on these frames")
    print(outcomes.table())
    print("thesis fig. 4.7: 40515 / 3192 / 3 confident correct / not classified / incorrect; "
          "237 / 1038 / 26 not confident")


if __name__ == "__main__":
    main()
