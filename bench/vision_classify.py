"""Speed and accuracy of the obstacle classifier, and the speed of camera missions (thesis 4.2.3, eq. 4.5, fig. 4.7).

Renders frames with the synthetic camera, then times, per 176 x 143 frame: the
features of eqs. 4.1-4.2, the classification of eq. 4.5 (features included;
target <= 2 ms), and the whole robot-side step (classification + scan points).
It then prints fig. 4.7's counts for the model on floors and seeds it never
saw: generated office floors (``--seeds``), generated open floors
(``--open-seeds``) and floor images such as ROS maps (``--floor-files``), one
row per scene and fig. 4.7's six counts over all of them. Last, it runs the
same short mission with ``--sensor ideal`` and ``--sensor camera`` (the model
given) and prints their ticks per second (``--mission-steps 0``: skip). The
thesis: ~100 ms per image on the robots' ARM.

    PYTHONPATH=. .venv/bin/python bench/vision_classify.py [--model deploy/models/obstacles.msgpack]
        [--seeds 900 901 902 903 904] [--open-seeds 905 906] [--floor-files FLOORS/*.pgm]
        [--frames 40] [--repeat 5] [--mission-steps 100 --mission-seed 907]
"""

from __future__ import annotations

import argparse
import asyncio
import tempfile
import time
from pathlib import Path

import numpy as np

from agora.deploy.mission import MissionConfig, run_mission
from agora.deploy.vision import Outcomes
from agora.deploy.vision_data import SHIPPED_MODEL, LabelledFrame, load_model, simulated_frames, truth_of_frame
from agora.robot_core.vision.camera import CameraModel
from agora.robot_core.vision.classifier import ObstacleModel, classify
from agora.robot_core.vision.features import cell_features, image_features
from agora.robot_core.vision.to_scan import FrameToScan


def timed(fn, frames: list[np.ndarray], repeat: int) -> tuple[float, float]:  # noqa: ANN001
    """(median, p95) ms per frame over ``repeat`` passes."""
    per_frame = []
    for _ in range(repeat):
        for rgb in frames:
            t0 = time.perf_counter()
            fn(rgb)
            per_frame.append((time.perf_counter() - t0) * 1e3)
    return float(np.median(per_frame)), float(np.percentile(per_frame, 95))


def labelled_views(floor: str, seed: int, *, frames: int, model: ObstacleModel, camera: CameraModel
                   ) -> list[LabelledFrame]:
    """``frames`` labelled views of the scene of ``floor`` and ``seed`` (as ``agora run --floor --seed`` builds it)."""
    out = []
    for n, (_, f) in enumerate(simulated_frames(floor, frames=frames, seed=seed, camera=camera, radius_m=0.06)):
        classes, confident = truth_of_frame(f.labels, model.grid)
        out.append(LabelledFrame(name=f"{seed}_{n}", rgb=f.rgb, classes=classes, confident=confident))
    return out


def accuracy_row(name: str, seed: int | str, outcomes: Outcomes, views: int) -> str:
    scored = sum(outcomes.counts.values())
    d = outcomes.as_dict()
    return (f"{name:24s}{seed!s:>6s}{views:>7d}{outcomes.classified / max(scored, 1):>12.3f}"
            f"{d['confident_correct_of_classified']:>10.3f}{d['confident_incorrect_of_classified']:>10.3f}")


async def mission_rates(model: Path, *, steps: int, seed: int) -> list[tuple[str, dict]]:
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for sensor in ("ideal", "camera"):
            cfg = MissionConfig(robots=2, steps=steps, seed=seed, sensor=sensor, record=False,
                                obstacle_model=model if sensor == "camera" else None, out=Path(tmp) / sensor)
            rows.append((sensor, (await run_mission(cfg)).report))
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", type=Path, default=SHIPPED_MODEL)
    parser.add_argument("--seeds", type=int, nargs="*", default=[900, 901, 902, 903, 904],
                        help="held-out office floors (seeds)")
    parser.add_argument("--open-seeds", type=int, nargs="*", default=[905, 906], help="held-out open floors (seeds)")
    parser.add_argument("--floor-files", nargs="*", default=[], help="floor images (ROS map_server PGM + YAML)")
    parser.add_argument("--file-seed", type=int, default=908, help="scene seed for the floor images")
    parser.add_argument("--frames", type=int, default=40, help="views per scene")
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--mission-steps", type=int, default=100, help="steps of the ideal/camera missions (0: none)")
    parser.add_argument("--mission-seed", type=int, default=907)
    args = parser.parse_args()
    model = load_model(args.model)
    camera = CameraModel()
    scenes = ([("office", s) for s in args.seeds] + [("open", s) for s in args.open_seeds]
              + [(f, args.file_seed) for f in args.floor_files])
    views = {(floor, seed): labelled_views(floor, seed, frames=args.frames, model=model, camera=camera)
             for floor, seed in scenes}
    trained_on = set(model.info.get("trained_on", []))
    seen = [f"{floor}/{seed}" for floor, seed in scenes if f"{floor}/{seed}" in trained_on]
    if seen:
        print(f"warning: the model was trained on {', '.join(seen)}; those rows are not held out")

    rgbs = [f.rgb for frames in views.values() for f in frames][:120]
    pipeline = FrameToScan.create(model, camera)
    print(f"model {args.model.name}: {model.n_groups} lighting groups, {model.prototypes.shape[0]} appearances, "
          f"k = {model.params.k_nearest}, confidence {model.params.confidence:.3f}, trained on "
          f"{len(trained_on)} scenes; timed on {len(rgbs)} frames")
    print(f"{'step':42s}{'median ms':>11s}{'p95 ms':>9s}")
    for name, fn in (("cell + image features (eqs. 4.1, 4.2)",
                      lambda rgb: image_features(cell_features(rgb, model.grid))),
                     ("classification incl. features (eq. 4.5)", lambda rgb: classify(model, rgb)),
                     ("robot step: classify + scan points", pipeline)):
        med, p95 = timed(fn, rgbs, args.repeat)
        print(f"{name:42s}{med:11.3f}{p95:9.3f}")
    print("thesis (4.2.3): the entire image processing step ~100 ms on the robots")

    print()
    print("held-out floors and seeds: classified = share of the scored cells classified; correct / wrong =")
    print("confident-and-correct / confident-and-incorrect cells as shares of the classified cells")
    print(f"{'floor':24s}{'seed':>6s}{'views':>7s}{'classified':>12s}{'correct':>10s}{'wrong':>10s}")
    total = Outcomes.empty()
    for (floor, seed), frames in views.items():
        outcomes = Outcomes.empty()
        for f in frames:
            got = classify(model, f.rgb).classes
            outcomes.add(f.classes, f.confident, got)
            total.add(f.classes, f.confident, got)
        print(accuracy_row(Path(floor).name, seed, outcomes, len(frames)))
    print(accuracy_row("all", "", total, sum(len(v) for v in views.values())))
    print()
    print("fig. 4.7 over all of them")
    print(total.table())
    print("thesis fig. 4.7: 40515 / 3192 / 3 confident correct / not classified / incorrect; "
          "237 / 1038 / 26 not confident")

    if args.mission_steps > 0:
        print()
        print(f"2 robots, {args.mission_steps} steps, office seed {args.mission_seed}, no recording")
        print(f"{'sensor':8s}{'ticks/s':>9s}{'wall s':>8s}{'step ms':>9s}{'area':>8s}{'correct':>9s}{'wrong':>8s}")
        for sensor, r in asyncio.run(mission_rates(args.model, steps=args.mission_steps, seed=args.mission_seed)):
            c = r.get("classification", {})
            correct = f"{c['confident_correct_of_classified']:9.3f}" if c else f"{'-':>9s}"
            wrong = f"{c['confident_incorrect_of_classified']:8.3f}" if c else f"{'-':>8s}"
            print(f"{sensor:8s}{r['ticks_per_s']:9.1f}{r['wall_s']:8.1f}{r['robot_step_ms_mean']:9.2f}"
                  f"{r['area_mapped']:8.4f}{correct}{wrong}")


if __name__ == "__main__":
    main()
