"""True robot motion in the simulator: calibrated noise and contact (thesis Appendix C).

A simulated move is the calibrated mean change of pose (fig. B.2) plus
zero-mean Gaussian noise with the calibrated covariance; the normals come from
the Box–Muller method of Appendix C (eqs. C.2–C.3). Moves are then swept
against the floor and the other robots so a robot stops at the first contact.
"""

from __future__ import annotations

import math

import numpy as np

from agora.robot_core.geometry import Pose, wrap_angle
from agora.robot_core.motion import MotionParams, Move
from agora.sim.floors import Floor


def box_muller(rng: np.random.Generator, n: int) -> np.ndarray:
    """``n`` independent standard normals from uniforms by eqs. C.2–C.3.

    X1 = sqrt(−2 ln U1) cos 2πU2,  X2 = sqrt(−2 ln U1) sin 2πU2.
    U1 is drawn from (0, 1] (as 1 − U, U in [0, 1)) so ln U1 is finite.
    """
    if n < 0:
        raise ValueError(f"n must be >= 0, got {n}")
    pairs = (n + 1) // 2
    u1 = 1.0 - rng.random(pairs)
    u2 = rng.random(pairs)
    radius = np.sqrt(-2.0 * np.log(u1))
    angle = 2.0 * math.pi * u2
    return np.concatenate([radius * np.cos(angle), radius * np.sin(angle)])[:n]


def sample_move(params: MotionParams, pose: Pose, move: Move, rng: np.random.Generator) -> Pose:
    """The true pose after ``move``: calibrated mean plus calibrated Gaussian noise.

    Forward/lateral noise is the Cholesky factor of the 2x2 covariance times two
    Box–Muller normals; heading noise is independent with the orientation variance.
    """
    cal = params.calibration(move)
    z = box_muller(rng, 3)
    chol = np.linalg.cholesky(cal.cov_fwd_lat_m2)
    d_fwd_m, d_lat_m = np.array([cal.delta_fwd_m, cal.delta_lat_m]) + chol @ z[:2]
    d_orient_rad = cal.delta_orient_rad + math.sqrt(cal.var_orient_rad2) * z[2]
    return pose.moved(forward_m=float(d_fwd_m), lateral_m=float(d_lat_m), dtheta_rad=float(d_orient_rad))


def _is_clear(
    floor: Floor,
    x_m: float,
    y_m: float,
    *,
    radius_m: float,
    others: list[tuple[float, float]],
    other_radius_m: float,
) -> bool:
    reach2 = (radius_m + other_radius_m) ** 2
    for ox, oy in others:
        if (x_m - ox) ** 2 + (y_m - oy) ** 2 < reach2:
            return False
    return floor.is_free_disc(x_m, y_m, radius_m)


def resolve_contact(
    floor: Floor,
    start: Pose,
    end: Pose,
    *,
    radius_m: float,
    others: list[tuple[float, float]],
    other_radius_m: float,
) -> tuple[Pose, bool]:
    """Sweep the body disc from ``start`` to ``end``; stop at the last clear position.

    Steps are at most half a cell. Returns the reached pose (always with the
    end orientation: the wheels turn even when the body is blocked) and whether
    contact happened. A start that is already in contact does not move.
    """
    dx, dy = end.x_m - start.x_m, end.y_m - start.y_m
    steps = max(1, int(math.ceil(math.hypot(dx, dy) / (0.5 * floor.cell_m))))
    last_x, last_y = start.x_m, start.y_m
    contact = False
    if not _is_clear(floor, last_x, last_y, radius_m=radius_m, others=others, other_radius_m=other_radius_m):
        contact = True
    else:
        for k in range(1, steps + 1):
            x, y = start.x_m + dx * k / steps, start.y_m + dy * k / steps
            if not _is_clear(floor, x, y, radius_m=radius_m, others=others, other_radius_m=other_radius_m):
                contact = True
                break
            last_x, last_y = x, y
    if not contact:
        last_x, last_y = end.x_m, end.y_m
    return Pose(x_m=last_x, y_m=last_y, theta_rad=end.theta_rad), contact


def compass_reading(true_theta_rad: float, rng: np.random.Generator, *, sigma_rad: float) -> float:
    """A compass heading: the true heading plus Gaussian noise, wrapped to (−π, π]."""
    return wrap_angle(true_theta_rad + sigma_rad * float(box_muller(rng, 1)[0]))
