"""The synthetic camera (4.2.3, 5.2.1): labels where the geometry says, robots in their colours, determinism."""

from __future__ import annotations

import math

import numpy as np
import pytest

from agora.robot_core.geometry import Pose
from agora.robot_core.motion import default_robot_file, load_robot_file
from agora.robot_core.vision.camera import CameraModel
from agora.robot_core.vision.robot_faces import LEFT, PALETTE_RGB, REAR, face_colour_index
from agora.sim.appearance import WALL_HEIGHT_M, Scene
from agora.sim.camera import LABEL_FREE, LABEL_OBSTACLE, LABEL_ROBOT, render_frame
from agora.sim.floors import generate_floor, generate_open_floor, start_poses
from agora.sim.footprint import footprint_reading

CAMERA = CameraModel.from_motion(load_robot_file(default_robot_file()))
OPEN = generate_open_floor(np.random.default_rng(0))
OPEN_SCENE = Scene.create(OPEN, seed=5)
OFFICE = generate_floor(np.random.default_rng(11))
OFFICE_SCENE = Scene.create(OFFICE, seed=11)
WALL_FACE_X_M = 4 * OPEN.cell_m  # the open floor's west wall is 4 cells thick


def _ground_world(pose: Pose) -> np.ndarray:
    """(H, W, 2) world floor point under every pixel."""
    v, u = np.mgrid[0 : CAMERA.height_px, 0 : CAMERA.width_px]
    g = CAMERA.ground_of_pixels(u, v)
    c, s = math.cos(pose.theta_rad), math.sin(pose.theta_rad)
    return np.stack([pose.x_m + g[..., 0] * c - g[..., 1] * s, pose.y_m + g[..., 0] * s + g[..., 1] * c], -1)


def test_an_empty_floor_is_all_free() -> None:
    frame = render_frame(OPEN_SCENE, Pose(5.0, 5.0, 0.7), camera=CAMERA, tick=0, rng=np.random.default_rng(1))
    assert frame.rgb.shape == (143, 176, 3) and frame.rgb.dtype == np.uint8
    assert frame.labels.shape == (143, 176)
    assert (frame.labels == LABEL_FREE).all()


def test_a_wall_ahead_is_labelled_where_the_geometry_puts_it() -> None:
    # Facing the west wall, slightly askew: ground beyond the wall face is hidden by the wall.
    pose = Pose(0.38, 5.0, math.pi - 0.2)
    frame = render_frame(OPEN_SCENE, pose, camera=CAMERA, tick=0, rng=np.random.default_rng(1))
    ground_x = _ground_world(pose)[..., 0]
    behind_wall = ground_x < WALL_FACE_X_M
    assert 0.2 < behind_wall.mean() < 0.9  # the test sees both floor and wall
    clear = np.abs(ground_x - WALL_FACE_X_M) > 0.01  # away from the 5 mm sampling of the face
    assert (frame.labels[clear & behind_wall] == LABEL_OBSTACLE).all()
    assert (frame.labels[clear & ~behind_wall] == LABEL_FREE).all()
    # The wall looks different from the floor in front of it.
    wall_mean = frame.rgb[behind_wall & clear].mean(axis=0)
    floor_mean = frame.rgb[~behind_wall & clear].mean(axis=0)
    assert np.abs(wall_mean - floor_mean).max() > 5


@pytest.mark.slow
def test_labels_agree_with_the_ideal_footprint_sensor() -> None:
    params = load_robot_file(default_robot_file())
    candidates = start_poses(OFFICE, 300, np.random.default_rng(4), radius_m=0.06, clearance_m=0.1)
    agree = total = occupied_seen = views = obstacle_hits = 0
    rng = np.random.default_rng(2)
    for pose in candidates:
        points, occupied = footprint_reading(OFFICE, pose, near_m=params.camera_near_m, far_m=params.camera_far_m,
                                             fov_rad=params.camera_fov_rad, sample_m=OFFICE.cell_m / 2)
        if occupied.size == 0 or occupied.mean() < 0.05:
            continue  # keep views with walls or furniture in them
        views += 1
        uv = CAMERA.pixels_of_ground(points.astype(np.float64))
        seen = CAMERA.in_image(uv)
        u = np.rint(uv[seen, 0]).astype(int)
        v = np.rint(uv[seen, 1]).astype(int)
        labels = render_frame(OFFICE_SCENE, pose, camera=CAMERA, tick=0, rng=rng).labels[v, u]
        agree += int(((labels == LABEL_OBSTACLE) == occupied[seen]).sum())
        obstacle_hits += int((labels[occupied[seen]] == LABEL_OBSTACLE).sum())
        total += int(seen.sum())
        occupied_seen += int(occupied[seen].sum())
    assert views >= 20 and occupied_seen > 200  # enough views with obstacles in them
    print(f"{views} views, {total} points, agreement {agree / total:.4f}, "
          f"obstacles {obstacle_hits / occupied_seen:.3f}")
    assert agree / total >= 0.95
    assert obstacle_hits / occupied_seen >= 0.9  # the first obstacle on each ray is seen as one


def test_walls_are_taller_than_the_view_and_furniture_lower_than_the_camera() -> None:
    heights = OFFICE_SCENE.height_m[OFFICE.occupied]
    assert (heights > 0).all()
    assert (heights == WALL_HEIGHT_M).any()
    furniture = heights[heights < WALL_HEIGHT_M]
    assert furniture.size > 0 and furniture.max() < CAMERA.height_m
    assert OFFICE_SCENE.n_regions >= 4  # rooms


def test_another_robot_ahead_shows_in_its_face_colours() -> None:
    me = Pose(5.0, 5.0, 0.3)
    rng = np.random.default_rng(3)
    # Same heading, 0.33 m ahead: its rear faces us.
    ahead = me.moved(forward_m=0.33)
    frame = render_frame(OPEN_SCENE, me, camera=CAMERA, tick=0, rng=rng, robots={"r2": ahead})
    robot = frame.labels == LABEL_ROBOT
    assert robot.sum() > 500
    rear = face_colour_index("r2", REAR)
    assert frame.colour_index is not None
    assert (frame.colour_index[robot] == rear).mean() > 0.95
    seen = frame.rgb[robot & (frame.colour_index == rear)].mean(axis=0)
    expected = PALETTE_RGB[rear].astype(float)
    # Lit by the room's light: the same hue, scaled.
    assert np.corrcoef(seen, expected)[0, 1] > 0.95
    # Turned 90 degrees right it shows its right side (both sides wear the same colour).
    turned = Pose(ahead.x_m, ahead.y_m, ahead.theta_rad - math.pi / 2)
    side = render_frame(OPEN_SCENE, me, camera=CAMERA, tick=0, rng=rng, robots={"r2": turned})
    assert (side.colour_index[side.labels == LABEL_ROBOT] == face_colour_index("r2", LEFT)).mean() > 0.95
    # Whatever way the observer faces, a robot straight ahead looks the same.
    counts = []
    for heading in np.linspace(-math.pi, math.pi, 7):
        observer = Pose(5.0, 5.0, float(heading))
        view = render_frame(OPEN_SCENE, observer, camera=CAMERA, tick=0, rng=rng,
                            robots={"r2": observer.moved(forward_m=0.33, dtheta_rad=0.4)})
        counts.append(int((view.labels == LABEL_ROBOT).sum()))
    assert min(counts) > 500 and max(counts) - min(counts) <= 0.01 * max(counts)
    # Out of view: nothing.
    behind = me.moved(forward_m=-0.5)
    assert not (render_frame(OPEN_SCENE, me, camera=CAMERA, tick=0, rng=rng, robots={"r2": behind}).labels
                == LABEL_ROBOT).any()


def test_same_seed_same_bytes_and_the_light_drifts_with_time() -> None:
    pose = Pose(3.1, 2.2, 1.0)
    scene_a, scene_b = Scene.create(OFFICE, seed=7), Scene.create(OFFICE, seed=7)
    a = render_frame(scene_a, pose, camera=CAMERA, tick=5, rng=np.random.default_rng(9))
    b = render_frame(scene_b, pose, camera=CAMERA, tick=5, rng=np.random.default_rng(9))
    assert a.rgb.tobytes() == b.rgb.tobytes() and a.labels.tobytes() == b.labels.tobytes()
    other_noise = render_frame(scene_a, pose, camera=CAMERA, tick=5, rng=np.random.default_rng(10))
    assert other_noise.rgb.tobytes() != a.rgb.tobytes()
    other_scene = render_frame(Scene.create(OFFICE, seed=8), pose, camera=CAMERA, tick=5, rng=np.random.default_rng(9))
    assert other_scene.rgb.tobytes() != a.rgb.tobytes()
    # Slow drift: a few ticks change little, hundreds of ticks change the brightness clearly.
    means = [render_frame(scene_a, pose, camera=CAMERA, tick=t, rng=np.random.default_rng(9)).rgb.mean()
             for t in range(0, 1600, 100)]
    assert max(means) - min(means) > 8
    later = render_frame(scene_a, pose, camera=CAMERA, tick=6, rng=np.random.default_rng(9))
    assert abs(later.rgb.mean() - a.rgb.mean()) < 2
    assert (later.labels == a.labels).all()


def test_rooms_are_lit_differently() -> None:
    gains = OFFICE_SCENE.light(np.arange(OFFICE_SCENE.n_regions), 0)
    assert gains.max() / gains.min() > 1.2


def test_a_negative_sensor_noise_is_refused() -> None:
    with pytest.raises(ValueError, match="sensor_sigma"):
        Scene.create(OPEN, seed=0, sensor_sigma=-1.0)


def test_lens_blur_softens_edges_and_keeps_the_labels() -> None:
    pose = Pose(0.38, 5.0, math.pi - 0.2)  # the wall test's view: a sharp floor/wall boundary
    sharp = render_frame(Scene.create(OPEN, seed=5, sensor_sigma=0.0), pose, camera=CAMERA, tick=0,
                         rng=np.random.default_rng(1))
    soft = render_frame(Scene.create(OPEN, seed=5, sensor_sigma=0.0, blur_px=1.5), pose, camera=CAMERA, tick=0,
                        rng=np.random.default_rng(1))
    assert (soft.labels == sharp.labels).all()
    # Across the boundary, neighbouring rows differ less once blurred.
    def contrast(rgb: np.ndarray) -> float:
        return float(np.abs(np.diff(rgb.astype(float), axis=0)).max())
    assert contrast(soft.rgb) < 0.6 * contrast(sharp.rgb)
    with pytest.raises(ValueError, match="blur_px"):
        Scene.create(OPEN, seed=0, blur_px=-1.0)


@pytest.mark.slow
def test_floors_differ_from_walls_and_furniture_in_colour_in_every_scene_yet_scenes_vary() -> None:
    # Chromaticity (R, G over R + G + B) does not change with the light, so it is what a model
    # trained on some scenes can carry to others (4.2.3): floors never share it with obstacles.
    floors, obstacles = [], []
    for seed in range(100, 120):
        floor = generate_floor(np.random.default_rng(seed))
        scene = Scene.create(floor, seed=seed)
        floors.append(scene.floor_rgb)
        obstacles.append(np.unique(scene.obstacle_rgb[floor.occupied].reshape(-1, 3), axis=0))
    floor_rgb, obstacle_rgb = np.concatenate(floors), np.concatenate(obstacles)

    def chroma(rgb: np.ndarray) -> np.ndarray:
        return rgb[:, :2] / rgb.sum(axis=1, keepdims=True)

    gap = np.abs(chroma(floor_rgb)[:, None] - chroma(obstacle_rgb)[None]).sum(axis=-1)
    assert gap.min() > 0.03
    # Yet every scene has floors of its own: colours spread, rooms of one scene differ, brightness overlaps walls'.
    assert (chroma(floor_rgb).std(axis=0) > 0.015).all()
    assert len({tuple(np.round(f[0], 1)) for f in floors}) == len(floors)
    assert all(len(np.unique(f, axis=0)) == len(f) for f in floors)
    assert (obstacle_rgb.mean(axis=1).min() < floor_rgb.mean(axis=1).max()
            and obstacle_rgb.mean(axis=1).max() > floor_rgb.mean(axis=1).min())
