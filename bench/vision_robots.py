"""Robots seeing robots (thesis 5.2.1): table 5.1's colour statistics, fig. 5.3's
relative localisation errors, and the time per frame of rendering and detection.

Models are trained on views of robots r1..r4 (all twelve marker colours) on one
generated office floor and tested on fresh views on another floor, with other
textures and light; each observed robot's broadcast heading (the hint) is its
true relative heading plus Gaussian noise.

    .venv/bin/python bench/vision_robots.py [--train 60] [--test 100] [--seed 0] [--hint-sigma 0.1] [--blur 0]
                                            [--sheet runs/vision_robots.png]
"""

from __future__ import annotations

import argparse
import math
import time

import cv2
import numpy as np

from agora.robot_core.geometry import Pose, wrap_angle
from agora.robot_core.motion import default_robot_file, load_robot_file
from agora.robot_core.vision.camera import CameraModel
from agora.robot_core.vision.robot_detection import RobotModels, detect_robot
from agora.robot_core.vision.robot_faces import (
    FACE_COLOUR_SLOT,
    FACE_NAMES,
    RobotBox,
    marker_colours,
)
from agora.robot_core.vision.robot_training import (
    LabelledView,
    colour_statistics,
    train_robot_models,
)
from agora.sim.appearance import Scene
from agora.sim.camera import render_frame
from agora.sim.floors import generate_floor
from agora.sim.robot_views import robot_views

ROBOTS = ("r1", "r2", "r3", "r4")
THESIS_COV_MM2 = np.array([[457.8740, 112.8287], [112.8287, 536.4766]])


def labelled(scene: Scene, n: int, seed: int, camera: CameraModel) -> list[LabelledView]:
    views = []
    for k, rid in enumerate(ROBOTS):
        for v in robot_views(scene, n, np.random.default_rng([seed, k]), camera=camera, rid=rid):
            views.append(LabelledView(v.frame.rgb, v.frame.colour_index, v.rid, v.relative))
    return views


def colour_table(models: RobotModels, test: list[LabelledView]) -> None:
    print("table 5.1: classification of image cells (9 x 6 px) against the marker colour models")
    print(f"{'colour':>6}  {'robot/face':<14} {'N test cells':>12} {'N incorrect':>11} {'proportion':>10} "
          f"{'false matches':>13} {'avg dist own':>12} {'avg best other':>14}")
    owner = {}
    for rid in ROBOTS:
        for slot, colour in enumerate(marker_colours(rid)):
            faces = "/".join(FACE_NAMES[f] for f in range(4) if FACE_COLOUR_SLOT[f] == slot)
            owner[colour] = f"{rid} {faces}"
    for row in colour_statistics(test, models.colours):
        print(f"{row.colour:>6}  {owner.get(row.colour, '?'):<14} {row.cells:>12} {row.incorrect:>11} "
              f"{row.proportion_incorrect:>10.4f} {row.false_matches:>13} {row.mean_distance:>12.3f} "
              f"{row.mean_best_other:>14.3f}")
    print("thesis (table 5.1): proportion incorrect 0.0008-0.15, avg distance to own colour 1.0, "
          "to the best other 1.6-3.6\n")


def pct(values: np.ndarray, qs: tuple[int, ...] = (50, 90, 95)) -> str:
    return "  ".join(f"{np.percentile(values, q):8.4f}" for q in qs) + f"  {values.max():8.4f}"


def localisation(models: RobotModels, test: list[LabelledView], camera: CameraModel, hint_sigma: float
                 ) -> list[float]:
    rng = np.random.default_rng(7)
    errors, m2, times_ms, faces = [], [], [], []
    for view in test:
        hint = view.relative.theta_rad + rng.normal(0.0, hint_sigma)
        started = time.process_time()
        seen = detect_robot(view.rgb, camera=camera, models=models, rid=view.rid, observed_heading_hint_rad=hint)
        times_ms.append((time.process_time() - started) * 1e3)
        if seen is None:
            continue
        q, p = view.relative, seen.pose_robot
        e = np.array([p.x_m - q.x_m, p.y_m - q.y_m, wrap_angle(p.theta_rad - q.theta_rad)])
        errors.append([math.hypot(p.x_m, p.y_m) - math.hypot(q.x_m, q.y_m),
                       wrap_angle(math.atan2(p.y_m, p.x_m) - math.atan2(q.y_m, q.x_m)), e[2], e[0], e[1]])
        m2.append(float(e @ np.linalg.solve(seen.cov, e)))
        faces.append(len(seen.faces))
    err = np.abs(np.array(errors))
    m2a = np.array(m2)
    print(f"fig. 5.3: relative localisation errors ({len(errors)} of {len(test)} views detected, "
          f"{100 * len(errors) / len(test):.1f} %; 1 face {faces.count(1)}, 2 faces {faces.count(2)}; "
          f"hint noise {hint_sigma} rad)")
    print(f"{'|error|':<22} {'p50':>8}  {'p90':>8}  {'p95':>8}  {'max':>8}")
    print(f"{'range [m]':<22} {pct(err[:, 0])}")
    print(f"{'bearing [rad]':<22} {pct(err[:, 1])}")
    print(f"{'heading [rad]':<22} {pct(err[:, 2])}")
    print(f"{'position [m]':<22} {pct(np.hypot(err[:, 3], err[:, 4]))}")
    cov_mm2 = np.cov(np.array(errors)[:, 3:5].T) * 1e6
    print(f"covariance of position errors [mm^2]: [[{cov_mm2[0, 0]:.3f}, {cov_mm2[0, 1]:.3f}], "
          f"[{cov_mm2[1, 0]:.3f}, {cov_mm2[1, 1]:.3f}]]")
    print(f"thesis (5.2.1, physical robots): [[{THESIS_COV_MM2[0, 0]}, {THESIS_COV_MM2[0, 1]}], "
          f"[{THESIS_COV_MM2[1, 0]}, {THESIS_COV_MM2[1, 1]}]]")
    print(f"consistency: mean squared Mahalanobis distance {m2a.mean():.2f} (3 if the covariances are right), "
          f"median {np.median(m2a):.2f} (2.37), inside the 95 % ellipsoid {100 * (m2a < 7.815).mean():.1f} %\n")
    return times_ms


def _box_outline_px(camera: CameraModel, pose: Pose, box: RobotBox) -> np.ndarray:
    """The box's footprint on the floor, as pixels of the observer's image (for drawing)."""
    c, s = math.cos(pose.theta_rad), math.sin(pose.theta_rad)
    corners = [(sx * 0.5 * box.length_m, sy * 0.5 * box.width_m) for sx, sy in ((1, 1), (1, -1), (-1, -1), (-1, 1))]
    floor = np.array([(pose.x_m + c * a - s * b, pose.y_m + s * a + c * b) for a, b in corners])
    return camera.pixels_of_ground(floor)


def contact_sheet(path: str, models: RobotModels, test: list[LabelledView], camera: CameraModel) -> None:
    """Fig. 5.1: test images with the faces found (their bottom edges, white), the robot's true footprint
    (green) and the estimated one (magenta), 2x, 4 x 3 tiles."""
    scale, tiles = 2, []
    for view in test[:: max(1, len(test) // 12)][:12]:
        seen = detect_robot(view.rgb, camera=camera, models=models, rid=view.rid,
                            observed_heading_hint_rad=view.relative.theta_rad)
        image = cv2.resize(view.rgb, None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST)
        image = np.ascontiguousarray(image)

        def draw(points_px: np.ndarray, colour: tuple[int, int, int], closed: bool, image: np.ndarray = image) -> None:
            pts = np.rint(points_px * scale + scale / 2).astype(np.int32)
            cv2.polylines(image, [pts], closed, colour, 1, cv2.LINE_AA)

        draw(_box_outline_px(camera, view.relative, models.box), (0, 255, 0), True)
        if seen is not None:
            draw(_box_outline_px(camera, seen.pose_robot, models.box), (255, 0, 255), True)
            for face in seen.faces:
                if face.bottom_m is not None:
                    draw(camera.pixels_of_ground(face.bottom_m), (255, 255, 255), False)
        tiles.append(image)
    while len(tiles) % 4:
        tiles.append(np.zeros_like(tiles[0]))
    rows = [np.concatenate(tiles[i : i + 4], axis=1) for i in range(0, len(tiles), 4)]
    cv2.imwrite(path, cv2.cvtColor(np.concatenate(rows, axis=0), cv2.COLOR_RGB2BGR))
    print(f"contact sheet (fig. 5.1): {path}\n")


def timing(scene: Scene, camera: CameraModel, detect_ms: list[float], train_s: float) -> None:
    rng = np.random.default_rng(3)
    me = Pose(scene.floor.size_m / 2, scene.floor.size_m / 2, 0.3)
    renders = {}
    for name, robots in (("render, no robot", {}), ("render, one robot", {"r2": me.moved(forward_m=0.33)}),
                         ("render, three robots", {"r2": me.moved(forward_m=0.33), "r3": me.moved(forward_m=0.45),
                                                   "r4": me.moved(forward_m=-0.4)})):
        times = []
        for tick in range(60):
            started = time.process_time()
            render_frame(scene, me, camera=camera, tick=tick, rng=rng, robots=robots)
            times.append((time.process_time() - started) * 1e3)
        renders[name] = np.array(times)
    print("CPU time per frame (this process; the 2-core machine is shared, so wall time varies more)")
    print(f"{'what':<24} {'frames':>6} {'mean ms':>8} {'p50 ms':>8} {'p95 ms':>8}")
    for name, times in list(renders.items()) + [("detect_robot", np.array(detect_ms))]:
        print(f"{name:<24} {times.size:>6} {times.mean():>8.2f} {np.percentile(times, 50):>8.2f} "
              f"{np.percentile(times, 95):>8.2f}")
    print(f"training (colour models, edge errors, covariance scale): {train_s:.1f} s")
    print("targets: detection <= 5 ms per frame; thesis: an image took ~6 s to grab on the robots (4.2.3)")


def main(n_train: int, n_test: int, seed: int, hint_sigma: float, blur_px: float, sheet: str | None) -> None:
    motion = load_robot_file(default_robot_file())
    camera, box = CameraModel.from_motion(motion), RobotBox.from_motion(motion)
    train_scene = Scene.create(generate_floor(np.random.default_rng([seed, 1])), seed=seed * 2 + 1, robot_box=box,
                               blur_px=blur_px)
    test_scene = Scene.create(generate_floor(np.random.default_rng([seed, 2])), seed=seed * 2 + 2, robot_box=box,
                              blur_px=blur_px)
    train = labelled(train_scene, n_train, seed * 2 + 1, camera)
    test = labelled(test_scene, n_test, seed * 2 + 2, camera)
    started = time.perf_counter()
    models = train_robot_models(train, camera=camera, box=box)
    train_s = time.perf_counter() - started
    e = models.edges
    print(f"{len(train)} training views, {len(test)} test views (robots {', '.join(ROBOTS)}), seed {seed}, "
          f"lens blur {blur_px} px")
    print(f"calibrated edge errors [px]: bottom {e.bottom_point_px:.3f} per point + {e.bottom_systematic_px:.3f}, "
          f"vertical {e.vertical_point_px:.3f} per point + {e.vertical_systematic_px:.3f}; "
          f"covariance scale {models.cov_scale:.3f}\n")
    colour_table(models, test)
    detect_ms = localisation(models, test, camera, hint_sigma)
    if sheet:
        contact_sheet(sheet, models, test, camera)
    timing(test_scene, camera, detect_ms, train_s)


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--train", type=int, default=60, help="training views per robot")
    parser.add_argument("--test", type=int, default=100, help="test views per robot")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--hint-sigma", type=float, default=0.1, help="noise of the broadcast heading [rad]")
    parser.add_argument("--blur", type=float, default=0.0, help="lens blur of the synthetic camera, sigma [px]")
    parser.add_argument("--sheet", default=None, help="write a contact sheet of detections (fig. 5.1) to this PNG")
    args = parser.parse_args()
    main(args.train, args.test, args.seed, args.hint_sigma, args.blur, args.sheet)
