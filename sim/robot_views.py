"""Images of a robot from known relative poses, for training and testing (thesis 5.2.1, fig. 5.3).

The thesis laid a grid out on the floor and photographed robots "at known
relative locations"; this is the simulated equivalent: an observer on a free
spot of a dressed floor, another robot placed at a random relative pose in its
view, the frame rendered by :func:`sim.camera.render_frame`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from agora.robot_core.geometry import Pose
from agora.robot_core.vision.camera import CameraModel
from agora.sim.appearance import Scene
from agora.sim.camera import Frame, render_frame
from agora.sim.floors import free_space_mask

RANGE_M = (0.29, 0.45)
"""Centre of the observed robot from the observer's centre [m]: its bottom edges in view."""


@dataclass(frozen=True)
class RobotView:
    """One rendered view of robot ``rid`` at a known pose relative to the observer."""

    rid: str
    observer: Pose
    """Observer's true pose in the world."""
    relative: Pose
    """Observed robot's pose in the observer's frame (x forward, y left, heading relative)."""
    frame: Frame


def _clear_line(scene: Scene, a_m: tuple[float, float], b_m: tuple[float, float]) -> bool:
    """No occupied cell on the floor between two points (sampled every quarter cell)."""
    floor = scene.floor
    steps = max(2, int(math.hypot(b_m[0] - a_m[0], b_m[1] - a_m[1]) / (0.25 * floor.cell_m)))
    t = np.linspace(0.0, 1.0, steps)
    ix = np.floor((a_m[0] + t * (b_m[0] - a_m[0])) / floor.cell_m).astype(int)
    iy = np.floor((a_m[1] + t * (b_m[1] - a_m[1])) / floor.cell_m).astype(int)
    return not floor.occupied[iy, ix].any()


def robot_views(scene: Scene, n: int, rng: np.random.Generator, *, camera: CameraModel, rid: str = "r2",
                range_m: tuple[float, float] = RANGE_M, tick_span: int = 2000,
                clear_view: bool = True) -> list[RobotView]:
    """``n`` views of ``rid`` at random ranges, bearings inside the field of view and headings.

    Observers stand on free spots; the observed robot's spot is free too, and
    with ``clear_view`` nothing stands between the camera and the robot's
    corners (as on the thesis's test grid). Ticks are random in [0, tick_span)
    so the lighting varies as it would over a mission.
    """
    floor = scene.floor
    radius = 0.5 * math.hypot(scene.robot_box.length_m, scene.robot_box.width_m)
    iy, ix = np.nonzero(free_space_mask(floor, 0.08))
    views: list[RobotView] = []
    for _attempt in range(20 * n):
        if len(views) == n:
            break
        k = int(rng.integers(0, iy.size))
        observer = Pose((ix[k] + 0.5) * floor.cell_m, (iy[k] + 0.5) * floor.cell_m,
                        float(rng.uniform(-math.pi, math.pi)))
        distance = rng.uniform(*range_m)
        bearing = rng.uniform(-0.35, 0.35) * camera.hfov_rad
        relative = Pose(distance * math.cos(bearing), distance * math.sin(bearing),
                        float(rng.uniform(-math.pi, math.pi)))
        placed = observer.moved(forward_m=relative.x_m, lateral_m=relative.y_m, dtheta_rad=relative.theta_rad)
        if not floor.is_free_disc(placed.x_m, placed.y_m, radius):
            continue
        foot = (observer.x_m + camera.forward_offset_m * math.cos(observer.theta_rad),
                observer.y_m + camera.forward_offset_m * math.sin(observer.theta_rad))
        box = scene.robot_box
        corners = [placed.moved(forward_m=sx * 0.5 * box.length_m, lateral_m=sy * 0.5 * box.width_m)
                   for sx in (-1, 1) for sy in (-1, 1)]
        if clear_view and not all(_clear_line(scene, foot, (c.x_m, c.y_m)) for c in corners):
            continue
        frame = render_frame(scene, observer, camera=camera, tick=int(rng.integers(0, tick_span)), rng=rng,
                             robots={rid: placed})
        views.append(RobotView(rid=rid, observer=observer, relative=relative, frame=frame))
    if len(views) < n:
        raise ValueError(f"found free spots for only {len(views)} of {n} views on floor {floor.name!r}")
    return views
