"""The robot's camera: a tilted pinhole over a flat floor (thesis 2.2.4, 4.2.3, fig. 4.3).

The thesis's CMU Cam 2 gives 176 × 143 px images over a ≈ 30° horizontal field
of view; it is mounted high on the robot and tilted down by ≈ 0.49 rad so that
it sees the terrain ≈ 0.22–0.44 m ahead of the robot centre. The thesis does not
state the mounting height and offset exactly (fig. 4.3 sketches them), so
:meth:`CameraModel.from_footprint` *solves* for them: given the tilt and the
field of view, the height and forward offset are the unique ones for which the
centre of the bottom image row meets the floor ``near_m`` ahead of the robot
centre and the centre of the top row ``far_m`` ahead. For the robot file's
defaults that is a camera 0.094 m above the floor, 0.109 m ahead of the robot
centre (fig. 4.3 marks a 109 mm offset).

Frames: the robot frame has x forward, y left, z up, origin on the floor under
the robot centre. Pixels: u to the right (columns), v down (rows), the centre of
pixel (u, v) at integer coordinates, square pixels, principal point at the image
centre.

Pure: no I/O, plain numpy in and out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from agora.robot_core.motion import MotionParams

DEFAULT_WIDTH_PX = 176
DEFAULT_HEIGHT_PX = 143
DEFAULT_HFOV_RAD = 0.5236
DEFAULT_TILT_RAD = 0.49
DEFAULT_NEAR_M = 0.22
DEFAULT_FAR_M = 0.44


def _focal_px(width_px: int, hfov_rad: float) -> float:
    return 0.5 * width_px / math.tan(0.5 * hfov_rad)


def solve_mounting(*, width_px: int, height_px: int, hfov_rad: float, tilt_rad: float,
                   near_m: float, far_m: float) -> tuple[float, float]:
    """(height_m, forward_offset_m) for which the bottom/top image rows meet the floor at near_m/far_m.

    The ray through the centre of a row v is depressed below the horizontal by
    ``tilt + atan((v − c_v) / f)``; over a flat floor it lands ``h / tan(depression)``
    ahead of the camera, which sits ``offset`` ahead of the robot centre.
    """
    if not 0.0 < near_m < far_m:
        raise ValueError(f"camera: need 0 < near_m < far_m, got {near_m}, {far_m}")
    f_px = _focal_px(width_px, hfov_rad)
    c_v = 0.5 * (height_px - 1)
    bottom_rad = tilt_rad + math.atan((height_px - 1 - c_v) / f_px)
    top_rad = tilt_rad - math.atan(c_v / f_px)
    if top_rad <= 0.0 or bottom_rad >= 0.5 * math.pi:
        raise ValueError(f"camera: with tilt {tilt_rad} rad the image does not look at the floor only")
    height_m = (far_m - near_m) / (1.0 / math.tan(top_rad) - 1.0 / math.tan(bottom_rad))
    offset_m = near_m - height_m / math.tan(bottom_rad)
    return height_m, offset_m


_DEFAULT_HEIGHT_M, _DEFAULT_OFFSET_M = solve_mounting(
    width_px=DEFAULT_WIDTH_PX, height_px=DEFAULT_HEIGHT_PX, hfov_rad=DEFAULT_HFOV_RAD,
    tilt_rad=DEFAULT_TILT_RAD, near_m=DEFAULT_NEAR_M, far_m=DEFAULT_FAR_M)


@dataclass(frozen=True)
class CameraModel:
    """Pinhole camera tilted down over a flat floor, in the robot frame (4.2.3)."""

    width_px: int = DEFAULT_WIDTH_PX
    """Image width [px]."""
    height_px: int = DEFAULT_HEIGHT_PX
    """Image height [px]."""
    hfov_rad: float = DEFAULT_HFOV_RAD
    """Horizontal field of view [rad]."""
    tilt_rad: float = DEFAULT_TILT_RAD
    """Downward tilt of the optical axis [rad]."""
    height_m: float = _DEFAULT_HEIGHT_M
    """Height of the optical centre above the floor [m]."""
    forward_offset_m: float = _DEFAULT_OFFSET_M
    """Optical centre ahead of the robot centre [m]."""

    def __post_init__(self) -> None:
        if self.width_px < 2 or self.height_px < 2:
            raise ValueError(f"camera: image must be at least 2x2 px, got {self.width_px}x{self.height_px}")
        if not 0.0 < self.hfov_rad < math.pi:
            raise ValueError(f"camera: hfov_rad must be in (0, pi), got {self.hfov_rad}")
        if not self.height_m > 0.0:
            raise ValueError(f"camera: height_m must be > 0, got {self.height_m}")

    @classmethod
    def from_footprint(cls, *, width_px: int = DEFAULT_WIDTH_PX, height_px: int = DEFAULT_HEIGHT_PX,
                       hfov_rad: float = DEFAULT_HFOV_RAD, tilt_rad: float = DEFAULT_TILT_RAD,
                       near_m: float = DEFAULT_NEAR_M, far_m: float = DEFAULT_FAR_M) -> CameraModel:
        """The camera whose bottom and top rows meet the floor ``near_m`` / ``far_m`` ahead [m]."""
        height_m, offset_m = solve_mounting(width_px=width_px, height_px=height_px, hfov_rad=hfov_rad,
                                            tilt_rad=tilt_rad, near_m=near_m, far_m=far_m)
        return cls(width_px=width_px, height_px=height_px, hfov_rad=hfov_rad, tilt_rad=tilt_rad,
                   height_m=height_m, forward_offset_m=offset_m)

    @classmethod
    def from_motion(cls, params: MotionParams) -> CameraModel:
        """The camera of a robot file's ``[camera]`` section."""
        return cls.from_footprint(width_px=params.camera_width_px, height_px=params.camera_height_px,
                                  hfov_rad=params.camera_fov_rad, tilt_rad=params.camera_tilt_rad,
                                  near_m=params.camera_near_m, far_m=params.camera_far_m)

    # ------------------------------------------------------------------ geometry

    @property
    def focal_px(self) -> float:
        """Focal length [px] (square pixels)."""
        return _focal_px(self.width_px, self.hfov_rad)

    @property
    def principal_px(self) -> tuple[float, float]:
        """(c_u, c_v): the image centre [px]."""
        return 0.5 * (self.width_px - 1), 0.5 * (self.height_px - 1)

    @property
    def centre_robot_m(self) -> np.ndarray:
        """Optical centre (x, y, z) in the robot frame [m]."""
        return np.array([self.forward_offset_m, 0.0, self.height_m])

    def axes_robot(self) -> np.ndarray:
        """Rows: the camera's right, down and forward (optical axis) unit vectors in the robot frame."""
        c, s = math.cos(self.tilt_rad), math.sin(self.tilt_rad)
        return np.array([[0.0, -1.0, 0.0], [-s, 0.0, -c], [c, 0.0, -s]])

    def rays_of_pixels(self, u_px: np.ndarray, v_px: np.ndarray) -> np.ndarray:
        """(..., 3) ray directions (not normalised, unit forward component) in the robot frame."""
        c_u, c_v = self.principal_px
        f = self.focal_px
        a = (np.asarray(u_px, dtype=np.float64) - c_u) / f
        b = (np.asarray(v_px, dtype=np.float64) - c_v) / f
        right, down, forward = self.axes_robot()
        rays: np.ndarray = forward + a[..., None] * right + b[..., None] * down
        return rays

    def ground_of_pixels(self, u_px: np.ndarray, v_px: np.ndarray) -> np.ndarray:
        """(..., 2) floor point (x forward, y left) [m] in the robot frame seen at pixels; NaN if the ray misses."""
        rays = self.rays_of_pixels(u_px, v_px)
        down_z = rays[..., 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            scale = np.where(down_z < 0.0, -self.height_m / down_z, np.nan)
        ground_m: np.ndarray = self.centre_robot_m[:2] + scale[..., None] * rays[..., :2]
        return ground_m

    def pixels_of_points(self, points_robot_m: np.ndarray) -> np.ndarray:
        """(..., 3) points (x, y, z) in the robot frame [m] → (..., 2) pixel (u, v); NaN behind the camera."""
        rel = np.asarray(points_robot_m, dtype=np.float64) - self.centre_robot_m
        cam = rel @ self.axes_robot().T  # (right, down, forward)
        depth = cam[..., 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = np.where(depth > 1e-9, 1.0 / depth, np.nan)
        c_u, c_v = self.principal_px
        f = self.focal_px
        return np.stack([c_u + f * cam[..., 0] * inv, c_v + f * cam[..., 1] * inv], axis=-1)

    def pixels_of_ground(self, points_robot_m: np.ndarray) -> np.ndarray:
        """(..., 2) floor points (x, y) [m] in the robot frame → (..., 2) pixel (u, v)."""
        pts = np.asarray(points_robot_m, dtype=np.float64)
        return self.pixels_of_points(np.concatenate([pts, np.zeros(pts.shape[:-1] + (1,))], axis=-1))

    def in_image(self, uv_px: np.ndarray) -> np.ndarray:
        """bool (...): pixel coordinates that fall inside the image (pixel centres ± 0.5)."""
        uv = np.asarray(uv_px, dtype=np.float64)
        with np.errstate(invalid="ignore"):
            return ((uv[..., 0] >= -0.5) & (uv[..., 0] < self.width_px - 0.5)
                    & (uv[..., 1] >= -0.5) & (uv[..., 1] < self.height_px - 0.5))
