"""Speed and accuracy of the obstacle classifier (thesis 4.2.3, eq. 4.5, fig. 4.7).

Renders frames with the synthetic camera, then times, per 176 x 143 frame: the
features of eqs. 4.1-4.2, the classification of eq. 4.5 (features included;
target <= 2 ms), and the whole robot-side step (classification + scan points).
It then prints fig. 4.7's six counts for the model on new views of the scene it
was trained on (``--own``, other poses and ticks) and on held-out floors and
seeds (``--seeds``). The thesis: ~100 ms per image on the robots' ARM.

    PYTHONPATH=. .venv/bin/python bench/vision_classify.py [--model deploy/models/obstacles.msgpack]
        [--own 0] [--seeds 900 901 902] [--frames 40] [--repeat 20]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from deploy.vision import Outcomes
from deploy.vision_data import SHIPPED_MODEL, LabelledFrame, load_model, simulated_frames, truth_of_frame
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
    parser.add_argument("--own", type=int, default=0, help="seed of the scene the model was trained on")
    parser.add_argument("--seeds", type=int, nargs="+", default=[900, 901, 902], help="held-out scenes")
    parser.add_argument("--frames", type=int, default=40, help="frames per seed")
    parser.add_argument("--repeat", type=int, default=20)
    args = parser.parse_args()
    model = load_model(args.model)
    camera = CameraModel()

    def render(seed: int, view_seed: int) -> list[LabelledFrame]:
        out = []
        for n, (_, f) in enumerate(simulated_frames("office", frames=args.frames, seed=seed, camera=camera,
                                                    radius_m=0.06, view_seed=view_seed)):
            classes, confident = truth_of_frame(f.labels, model.grid)
            out.append(LabelledFrame(name=f"{seed}_{n}", rgb=f.rgb, classes=classes, confident=confident))
        return out

    own = render(args.own, 10_000 + args.own)
    frames = [f for seed in args.seeds for f in render(seed, seed)]
    rgbs = [f.rgb for f in frames]
    pipeline = FrameToScan.create(model, camera)
    rows = [
        ("cell + image features (eqs. 4.1, 4.2)", lambda rgb: image_features(cell_features(rgb, model.grid))),
        ("classification incl. features (eq. 4.5)", lambda rgb: classify(model, rgb)),
        ("robot step: classify + scan points", pipeline),
    ]
    print(f"model {args.model.name}: {model.n_groups} lighting groups, {model.prototypes.shape[0]} appearances, "
          f"k = {model.params.k_nearest}, confidence {model.params.confidence:.3f}; "
          f"timed on {len(frames)} frames")
    print(f"{'step':42s}{'median ms':>11s}{'p95 ms':>9s}")
    for name, fn in rows:
        med, p95 = timed(fn, rgbs, args.repeat)
        print(f"{name:42s}{med:11.3f}{p95:9.3f}")
    print("thesis (4.2.3): the entire image processing step ~100 ms on the robots")
    for title, subset in ((f"its own scene (office/{args.own}), {len(own)} new views", own),
                          (f"held-out floors and seeds {' '.join(map(str, args.seeds))}, {len(frames)} views",
                           frames)):
        outcomes = Outcomes.empty()
        for f in subset:
            outcomes.add(f.classes, f.confident, classify(model, f.rgb).classes)
        print()
        print(f"fig. 4.7 on {title}")
        print(outcomes.table())
    print("thesis fig. 4.7: 40515 / 3192 / 3 confident correct / not classified / incorrect; "
          "237 / 1038 / 26 not confident")


if __name__ == "__main__":
    main()
