"""The synthetic camera: 176 × 143 frames of a dressed floor and of other robots (4.2.3, 5.2.1).

Every pixel's ray is cast from the robot's camera (:class:`CameraModel`) into
the floor grid. The horizontal projection of a pixel's ray is a ray on the
floor from the point under the camera, so all pixels share one polar sampling
of the floor: bearings across the view × ranges every 5 mm. A pixel whose ray
descends ``κ`` metres per metre travelled hits, at range r, anything of height
≥ ``h − κ r`` (h: camera height); with the floor itself as height 0 that is the
first sample where ``(h − height) / r ≤ κ``. A running minimum of that ratio
along each bearing makes the first hit of every pixel one ``searchsorted``.
Free floor is hit exactly (at ``h / κ``); obstacles within the 5 mm step.
Other robots are boxes of known size, intersected exactly per pixel (over the
image rectangle each can cover); their front, sides and rear wear their marker
colours (:mod:`robot_core.vision.robot_faces`).

Appearance comes from the :class:`~sim.appearance.Scene` (textures per room,
wall paint, furniture colours and tops, room lighting drifting with ``tick``),
an optional lens blur, and Gaussian sensor noise from the injected generator. Labels (what each pixel
truly sees) and marker colour indices are ground truth for training and tests;
robots never get them.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np

from agora.robot_core.geometry import Pose
from agora.robot_core.vision.camera import CameraModel
from agora.robot_core.vision.robot_faces import (
    FACE_COLOUR_SLOT,
    PALETTE_RGB,
    RobotBox,
    marker_colours,
)
from agora.sim.appearance import Scene

LABEL_FREE, LABEL_OBSTACLE, LABEL_ROBOT, LABEL_NONE = 0, 1, 2, 3
"""What each pixel sees."""
RANGE_STEP_M = 0.005
"""Spacing of the polar floor samples along each bearing [m]."""
BEARING_BINS = 360
"""Polar bearings across the camera's view."""
MAX_RANGE_M = 3.0
"""Rays that reach no floor within this range see nothing (LABEL_NONE)."""
TOP_BRIGHTNESS = 1.15
"""Horizontal tops (furniture, robots) catch more light than faces."""
ROBOT_TOP_RGB = (70.0, 70.0, 75.0)
FACE_SHADE = (1.0, 0.88, 0.95, 0.88)
"""Brightness of a robot's front, left, rear, right faces (the light comes from above and ahead)."""
_CLIP = 1e3
_ROW_OFFSET = 4e3


@dataclass(frozen=True)
class Frame:
    """One camera frame and its ground truth."""

    rgb: np.ndarray
    """(H, W, 3) uint8 image, row 0 at the top."""
    labels: np.ndarray
    """(H, W) uint8 LABEL_* per pixel (ground truth, never given to robots)."""
    colour_index: np.ndarray | None = None
    """(H, W) int8 palette index of the robot marker colour each pixel shows, −1 elsewhere (ground truth)."""


@dataclass(frozen=True, eq=False)
class _PixelRays:
    """Per-pixel ray geometry of one camera, computed once."""

    bearing_rad: np.ndarray  # (H, W) direction of the ray's floor projection, robot frame
    kappa: np.ndarray  # (H, W) descent per metre of horizontal travel
    horizontal: np.ndarray  # (H, W, 2) unit floor direction in the robot frame
    floor_range_m: np.ndarray  # (H, W) horizontal range to the floor from the camera foot
    bin_of_pixel: np.ndarray  # (H, W) index into bearings_rad
    bearings_rad: np.ndarray  # (K,)
    ranges_m: np.ndarray  # (J,)
    query: np.ndarray  # (H*W,) searchsorted keys


@lru_cache(maxsize=8)
def _pixel_rays(camera: CameraModel) -> _PixelRays:
    v, u = np.mgrid[0 : camera.height_px, 0 : camera.width_px]
    rays = camera.rays_of_pixels(u, v)
    flat_len = np.hypot(rays[..., 0], rays[..., 1])
    horizontal = rays[..., :2] / flat_len[..., None]
    kappa = -rays[..., 2] / flat_len
    with np.errstate(divide="ignore"):
        floor_range = np.where(kappa > 0, camera.height_m / kappa, np.inf)
    bearing = np.arctan2(horizontal[..., 1], horizontal[..., 0])
    lo, hi = float(bearing.min()), float(bearing.max())
    bearings = np.linspace(lo, hi, BEARING_BINS)
    bins = np.rint((bearing - lo) / (hi - lo) * (BEARING_BINS - 1)).astype(np.int64)
    reach = min(float(np.nanmax(np.where(np.isfinite(floor_range), floor_range, 0.0))) + 2 * RANGE_STEP_M,
                MAX_RANGE_M)
    if not np.isfinite(floor_range).all():
        reach = MAX_RANGE_M
    ranges = RANGE_STEP_M * np.arange(1, int(math.ceil(reach / RANGE_STEP_M)) + 1)
    query = (bins * _ROW_OFFSET + np.clip(-kappa, -_CLIP, _CLIP)).ravel()
    return _PixelRays(bearing, kappa, horizontal, floor_range, bins, bearings, ranges, query)


def _box_hits(origin_m: np.ndarray, hx: np.ndarray, hy: np.ndarray, kappa: np.ndarray, box_pose: Pose,
              box: RobotBox) -> tuple[np.ndarray, np.ndarray]:
    """Horizontal range to where each pixel's ray enters a robot box (inf if never) and the face entered.

    origin_m: camera centre (x, y, z) in the world; the ray for a pixel is
    origin + r·(hx, hy, −κ) for horizontal range r, (hx, hy) its unit floor
    direction in the world. Face: 0..3 as in
    robot_faces, 4 for the top.
    """
    c, s = math.cos(box_pose.theta_rad), math.sin(box_pose.theta_rad)
    ox, oy = origin_m[0] - box_pose.x_m, origin_m[1] - box_pose.y_m
    # Into the box frame (x along the observed robot's heading).
    bx, by = c * ox + s * oy, -s * ox + c * oy
    dx, dy = c * hx + s * hy, -s * hx + c * hy
    dz = -kappa
    half = (0.5 * box.length_m, 0.5 * box.width_m)
    t_in = np.zeros(dx.shape)
    t_out = np.full(dx.shape, np.inf)
    face = np.full(dx.shape, -1, np.int8)
    with np.errstate(divide="ignore", invalid="ignore"):
        for o, d, lo, hi, neg_face, pos_face in (
                (bx, dx, -half[0], half[0], 2, 0), (by, dy, -half[1], half[1], 3, 1),
                (origin_m[2], dz, 0.0, box.height_m, -1, 4)):
            t1, t2 = (lo - o) / d, (hi - o) / d
            near, far = np.minimum(t1, t2), np.maximum(t1, t2)
            parallel = d == 0
            inside = (o >= lo) & (o <= hi)
            near = np.where(parallel, np.where(inside, -np.inf, np.inf), near)
            far = np.where(parallel, np.where(inside, np.inf, -np.inf), far)
            entered_face = np.where(t1 > t2, pos_face, neg_face)  # coming from the high side hits it first
            later = near > t_in
            face = np.where(later, entered_face, face).astype(np.int8)
            t_in = np.maximum(t_in, near)
            t_out = np.minimum(t_out, far)
    hit = (t_in <= t_out) & (t_in > 0) & (face >= 0)
    return np.where(hit, t_in, np.inf), face


def _box_window(camera: CameraModel, observer: Pose, box_pose: Pose, box: RobotBox
                ) -> tuple[slice, slice] | None:
    """The image rectangle a robot box can cover (its corners' pixels, one pixel margin), None if out of view."""
    c, s = math.cos(box_pose.theta_rad), math.sin(box_pose.theta_rad)
    corners = np.array([(sx * 0.5 * box.length_m, sy * 0.5 * box.width_m, z)
                        for sx in (-1, 1) for sy in (-1, 1) for z in (0.0, box.height_m)])
    wx = box_pose.x_m + c * corners[:, 0] - s * corners[:, 1]
    wy = box_pose.y_m + s * corners[:, 0] + c * corners[:, 1]
    co, so = math.cos(observer.theta_rad), math.sin(observer.theta_rad)
    dx, dy = wx - observer.x_m, wy - observer.y_m
    local = np.column_stack([co * dx + so * dy, -so * dx + co * dy, corners[:, 2]])
    uv = camera.pixels_of_points(local)
    if np.isnan(uv).any():
        # A corner behind the camera plane: the box may cover anything (never in the robots' range).
        return (slice(0, camera.height_px), slice(0, camera.width_px))
    u0, u1 = int(math.floor(uv[:, 0].min())) - 1, int(math.ceil(uv[:, 0].max())) + 2
    v0, v1 = int(math.floor(uv[:, 1].min())) - 1, int(math.ceil(uv[:, 1].max())) + 2
    u0, v0 = max(u0, 0), max(v0, 0)
    u1, v1 = min(u1, camera.width_px), min(v1, camera.height_px)
    if u0 >= u1 or v0 >= v1:
        return None
    return (slice(v0, v1), slice(u0, u1))


def render_frame(scene: Scene, pose: Pose, *, camera: CameraModel, tick: int, rng: np.random.Generator,
                 robots: Mapping[str, Pose] = {}) -> Frame:
    """The frame the camera of a robot at ``pose`` captures at ``tick``.

    robots: the OTHER robots' true poses, drawn as marked boxes. Noise is drawn
    from ``rng`` (one normal array per frame), so the same scene, pose, tick and
    generator state give the same bytes.
    """
    rays = _pixel_rays(camera)
    floor = scene.floor
    shape = rays.kappa.shape
    cos_t, sin_t = math.cos(pose.theta_rad), math.sin(pose.theta_rad)
    foot_x = pose.x_m + camera.forward_offset_m * cos_t
    foot_y = pose.y_m + camera.forward_offset_m * sin_t
    h = camera.height_m

    # Polar samples of the floor: (K bearings, J ranges).
    world_bearing = rays.bearings_rad + pose.theta_rad
    sx = foot_x + np.cos(world_bearing)[:, None] * rays.ranges_m[None, :]
    sy = foot_y + np.sin(world_bearing)[:, None] * rays.ranges_m[None, :]
    ix = np.floor(sx / floor.cell_m).astype(np.int64)
    iy = np.floor(sy / floor.cell_m).astype(np.int64)
    n = floor.size_cells
    inside = (ix >= 0) & (ix < n) & (iy >= 0) & (iy < n)
    ixc, iyc = np.clip(ix, 0, n - 1), np.clip(iy, 0, n - 1)
    height = np.where(inside, scene.height_m[iyc, ixc], np.float32(1e3))
    ratio = (h - height) / rays.ranges_m[None, :]
    lowest = np.minimum.accumulate(ratio, axis=1)
    n_bins, n_ranges = lowest.shape
    keys = np.clip(-lowest, -_CLIP, _CLIP) + (np.arange(n_bins) * _ROW_OFFSET)[:, None]
    first = np.searchsorted(keys.ravel(), rays.query, side="left").reshape(shape)
    j_hit = first - rays.bin_of_pixel * n_ranges
    no_hit = j_hit >= n_ranges
    j = np.minimum(j_hit, n_ranges - 1)
    k = rays.bin_of_pixel
    hit_height = height[k, j]
    on_floor = (hit_height == 0) & ~no_hit
    range_m = np.where(on_floor, rays.floor_range_m, rays.ranges_m[j] - 0.5 * RANGE_STEP_M)
    range_m = np.where(no_hit, np.inf, range_m)
    # A hit on a sample of the same height as the previous one came down onto a top.
    previous = height[k, np.maximum(j - 1, 0)]
    on_top = ~on_floor & ~no_hit & (j > 0) & (previous == hit_height) & (hit_height < 10.0)

    # Other robots, exactly.
    hx = rays.horizontal[..., 0] * cos_t - rays.horizontal[..., 1] * sin_t
    hy = rays.horizontal[..., 0] * sin_t + rays.horizontal[..., 1] * cos_t
    origin = np.array([foot_x, foot_y, h])
    robot_range = np.full(shape, np.inf)
    robot_face = np.full(shape, -1, np.int8)
    robot_colour = np.full(shape, -1, np.int8)
    for rid, other in sorted(robots.items()):
        window = _box_window(camera, pose, other, scene.robot_box)
        if window is None:
            continue  # out of view
        hit_range, face = _box_hits(origin, hx[window], hy[window], rays.kappa[window], other, scene.robot_box)
        closer = hit_range < np.minimum(robot_range[window], range_m[window])
        robot_range[window] = np.where(closer, hit_range, robot_range[window])
        robot_face[window] = np.where(closer, face, robot_face[window])
        colours = np.array([marker_colours(rid)[FACE_COLOUR_SLOT[f]] for f in range(4)] + [-1], np.int8)
        robot_colour[window] = np.where(closer, colours[np.maximum(face, 0)], robot_colour[window])
    sees_robot = robot_range < range_m
    range_m = np.where(sees_robot, robot_range, range_m)

    # Hit points in the world.
    r = np.where(np.isfinite(range_m), range_m, 0.0).astype(np.float32)
    wx = np.float32(foot_x) + r * hx.astype(np.float32)
    wy = np.float32(foot_y) + r * hy.astype(np.float32)
    wz = np.where(on_floor, np.float32(0.0), np.float32(h) - rays.kappa.astype(np.float32) * r)
    # Truncation is the floor for the points on the floor (x, y ≥ 0); the clip catches the rest.
    inverse_cell = np.float32(1.0 / floor.cell_m)
    cx = np.clip((wx * inverse_cell).astype(np.int32), 0, n - 1)
    cy = np.clip((wy * inverse_cell).astype(np.int32), 0, n - 1)
    region = scene.region[cy, cx]

    rgb = np.zeros(shape + (3,), np.float32)
    floor_px = on_floor & ~sees_robot
    obstacle_px = ~on_floor & ~no_hit & ~sees_robot
    # Floor: the room's colour and pattern.
    rgb[floor_px] = scene.floor_rgb[region[floor_px]] * scene.floor_shade(
        wx[floor_px], wy[floor_px], region[floor_px])[:, None]
    # Obstacles: the cell's colour; faces textured along (x + y, z), tops brighter.
    jk = (k[obstacle_px], j[obstacle_px])
    base = scene.obstacle_rgb[np.clip(iy[jk], 0, n - 1), np.clip(ix[jk], 0, n - 1)]
    base = np.where(inside[jk][:, None], base, np.float32(40.0))
    grain = scene.noise_at(wx[obstacle_px] + wy[obstacle_px], wz[obstacle_px] * 2.0)
    top = np.where(on_top[obstacle_px], TOP_BRIGHTNESS, 1.0)
    rgb[obstacle_px] = base * (top * (1.0 + 0.12 * grain))[:, None]
    # Robots: marker colours on the sides, a dark top.
    face_px = robot_face[sees_robot]
    marker = np.where(face_px[:, None] < 4, PALETTE_RGB[np.maximum(robot_colour[sees_robot], 0)].astype(np.float32),
                      np.array(ROBOT_TOP_RGB, np.float32))
    shade = np.array(FACE_SHADE + (TOP_BRIGHTNESS,), np.float32)[np.clip(face_px, 0, 4)]
    rgb[sees_robot] = marker * shade[:, None]
    # Light of the room where the ray lands, then sensor noise.
    rgb *= scene.light(np.arange(scene.n_regions), tick).astype(np.float32)[region][..., None]
    rgb[no_hit & ~sees_robot] = 10.0
    if scene.blur_px > 0:
        rgb = cv2.GaussianBlur(rgb, (0, 0), scene.blur_px, borderType=cv2.BORDER_REPLICATE)
    rgb += np.float32(scene.sensor_sigma) * rng.standard_normal(rgb.shape, dtype=np.float32)
    image = np.clip(np.rint(rgb), 0, 255).astype(np.uint8)

    labels = np.full(shape, LABEL_OBSTACLE, np.uint8)
    labels[floor_px] = LABEL_FREE
    labels[no_hit] = LABEL_NONE
    labels[sees_robot] = LABEL_ROBOT
    colour_index = np.where(sees_robot, robot_colour, -1).astype(np.int8)
    return Frame(rgb=image, labels=labels, colour_index=colour_index)
