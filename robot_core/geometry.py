"""Poses, dead-reckoning covariance and localisation error magnitude.

Implements the location state of thesis section 2.2.3 ("State Representation
for Computationally Constrained Robots"): the heading is taken as known, the
location ``[x, y]`` carries a 2x2 covariance that grows with every move as
``C(t+1) = C(t) + J C_move Jᵀ`` (eqs. 2.3-2.5). The scalar error magnitude used
to price map data (3.2.2, 4.3.1) is the area of the 1σ error ellipse divided by
π, in cells².

Frames: world x to the right, y up, theta counter-clockwise from +x; the robot
frame has x forward and y to the left.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from agora.schemas import defaults

CELL_M = defaults.CELL_M
"""Side of one occupancy cell [m] (2.2.4)."""


def wrap_angle(theta_rad: float) -> float:
    """Wrap an angle [rad] into the half-open interval (-pi, pi]."""
    wrapped = math.remainder(float(theta_rad), 2.0 * math.pi)
    if wrapped <= -math.pi:
        wrapped += 2.0 * math.pi
    return wrapped


@dataclass(frozen=True, slots=True)
class Pose:
    """A planar pose in the world frame."""

    x_m: float
    """Position along world +x [m]."""
    y_m: float
    """Position along world +y [m]."""
    theta_rad: float
    """Heading, counter-clockwise from world +x [rad]."""

    def moved(self, *, forward_m: float, lateral_m: float = 0.0, dtheta_rad: float = 0.0) -> Pose:
        """The pose after translating in the robot frame, then turning.

        forward_m: translation along the robot's heading [m].
        lateral_m: translation to the robot's left [m].
        dtheta_rad: rotation applied after the translation [rad].
        """
        cos_t = math.cos(self.theta_rad)
        sin_t = math.sin(self.theta_rad)
        return Pose(
            x_m=self.x_m + forward_m * cos_t - lateral_m * sin_t,
            y_m=self.y_m + forward_m * sin_t + lateral_m * cos_t,
            theta_rad=wrap_angle(self.theta_rad + dtheta_rad),
        )

    def as_tuple(self) -> tuple[float, float, float]:
        """``(x_m, y_m, theta_rad)``."""
        return (self.x_m, self.y_m, self.theta_rad)


def move_jacobian(*, distance_m: float, heading_rad: float) -> np.ndarray:
    """Jacobian of the dead-reckoning step (eq. 2.3) w.r.t. the move ``[d, θ]`` (eq. 2.4).

    Returns ``[[cos θ, -d sin θ], [sin θ, d cos θ]]`` as a 2x2 float array.
    """
    cos_t = math.cos(heading_rad)
    sin_t = math.sin(heading_rad)
    return np.array(
        [[cos_t, -distance_m * sin_t], [sin_t, distance_m * cos_t]], dtype=np.float64
    )


def propagate_covariance(
    cov_xy_m2: np.ndarray, *, distance_m: float, heading_rad: float, move_cov: np.ndarray
) -> np.ndarray:
    """Location covariance after one move (eq. 2.5): ``C + J C_move Jᵀ``.

    cov_xy_m2: 2x2 covariance of the location ``[x, y]`` before the move [m²].
    distance_m: distance driven [m].
    heading_rad: heading during the move [rad].
    move_cov: 2x2 covariance of the move ``[d, θ]`` [m², m·rad; m·rad, rad²].
    Returns a new, exactly symmetric 2x2 array; the input is not modified.
    """
    cov = np.asarray(cov_xy_m2, dtype=np.float64)
    move = np.asarray(move_cov, dtype=np.float64)
    if cov.shape != (2, 2) or move.shape != (2, 2):
        raise ValueError(
            f"cov_xy_m2 and move_cov must be 2x2, got {cov.shape} and {move.shape}"
        )
    jac = move_jacobian(distance_m=distance_m, heading_rad=heading_rad)
    out = cov + jac @ move @ jac.T
    symmetric: np.ndarray = 0.5 * (out + out.T)
    return symmetric


def error_magnitude_cells2(cov_xy_m2: np.ndarray, *, cell_m: float = CELL_M) -> float:
    """Area of the 1σ error ellipse divided by π, in cells²: ``sqrt(det C) / cell_m²``.

    cell_m: side of one cell [m]. Tiny negative determinants from rounding count as 0.
    """
    c = np.asarray(cov_xy_m2, dtype=np.float64)
    det = float(c[0, 0] * c[1, 1] - c[0, 1] * c[1, 0])  # a 2x2 determinant, without LAPACK's overhead
    return math.sqrt(max(det, 0.0)) / (cell_m * cell_m)


def error_ellipse(cov_xy_m2: np.ndarray) -> tuple[float, float, float]:
    """The 1σ error ellipse for viewing: ``(semi_major_m, semi_minor_m, angle_rad)``.

    angle_rad is the direction of the major axis, counter-clockwise from +x,
    wrapped into (-pi/2, pi/2].
    """
    cov = np.asarray(cov_xy_m2, dtype=np.float64)
    eigvals, eigvecs = np.linalg.eigh(0.5 * (cov + cov.T))
    eigvals = np.clip(eigvals, 0.0, None)
    major = eigvecs[:, 1]
    angle = math.atan2(major[1], major[0])
    if angle <= -math.pi / 2:
        angle += math.pi
    elif angle > math.pi / 2:
        angle -= math.pi
    return (math.sqrt(eigvals[1]), math.sqrt(eigvals[0]), angle)


def in_square(point_m: tuple[float, float], square: tuple[float, float, float]) -> bool:
    """Whether a point lies in a square given as (centre x, centre y, side) [m]."""
    cx, cy, side = square
    return abs(point_m[0] - cx) <= side / 2 and abs(point_m[1] - cy) <= side / 2
