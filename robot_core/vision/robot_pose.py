"""Fusing the edges of a robot's faces into one relative pose (thesis 5.2.1, fig. 5.2: updateRobotPose).

"Horizontal edges typically provide estimates with low error along the normal
to the face, while vertical edges provide low lateral error relative to the
robot's orientation. Thus, combining covariances from more than one edge can
provide a more accurate localisation estimate." Every edge measurement (the two
floor end points of each bottom edge, the bearing of each seen corner) is a
residual whitened by its σ; a Gauss–Newton solution over the observed robot's
(x, y, θ) fuses them, and the inverse of the information matrix JᵀJ is the
fused covariance. A face without any seen corner adds a weak constraint along
itself (its centre lies where the visible stretch allows). Measurements more
than GATE_SIGMA from the first solution are dropped once and the pose solved
again.
"""

from __future__ import annotations

import math

import numpy as np

from agora.robot_core.geometry import wrap_angle
from agora.robot_core.vision.camera import CameraModel
from agora.robot_core.vision.robot_edges import (
    FaceEdges,
    face_geometry,
    floor_bearing,
    rotation,
)
from agora.robot_core.vision.robot_faces import RobotBox

GAUSS_NEWTON_STEPS = 6
GATE_SIGMA = 4.0
"""Edge measurements further than this (whitened) from the fused pose are dropped as outliers."""



def _residuals(q: np.ndarray, faces: list[FaceEdges], camera: CameraModel, box: RobotBox,
               corner_of: dict[tuple[int, int], int], use: dict[tuple[int, int], bool]) -> np.ndarray:
    """Whitened residuals of every edge measurement for the pose q = (x, y, θ)."""
    return _residuals_and_jacobian(q, faces, camera, box, corner_of, use)[0]


def _residuals_and_jacobian(q: np.ndarray, faces: list[FaceEdges], camera: CameraModel, box: RobotBox,
                            corner_of: dict[tuple[int, int], int], use: dict[tuple[int, int], bool]
                            ) -> tuple[np.ndarray, np.ndarray]:
    """Whitened residuals of every edge measurement for the pose q = (x, y, θ), and their Jacobian.

    ``use`` switches single measurements off, keyed (face, k): k = 0, 1 the
    bottom end points, k = 2 + side for a corner; a switched-off measurement
    contributes a zero residual. The normal n and tangent t of a face turn with
    θ as dn/dθ = t, dt/dθ = −n, which gives the Jacobian in closed form.
    """
    rows: list[float] = []
    jac: list[tuple[float, float, float]] = []
    p = q[:2]
    rot = rotation(q[2])
    off = camera.forward_offset_m
    for fe in faces:
        normal, tangent, depth, half = face_geometry(box, fe.face)
        n_w, t_w = rot @ normal, rot @ tangent
        assert fe.bottom_m is not None and fe.bottom_sigma_m is not None
        for k in (0, 1):
            rel = fe.bottom_m[k] - p
            if use[(fe.face, k)]:
                sigma = fe.bottom_sigma_m[k]
                rows.append((rel @ n_w - depth) / sigma)
                jac.append((-n_w[0] / sigma, -n_w[1] / sigma, (rel @ t_w) / sigma))
            else:
                rows.append(0.0)
                jac.append((0.0, 0.0, 0.0))
        for side, bearing, sigma in fe.corner_bearings_rad:
            m = corner_of[(fe.face, side)]
            corner = p + depth * n_w + m * half * t_w
            if not use[(fe.face, 2 + side)]:
                rows.append(0.0)
                jac.append((0.0, 0.0, 0.0))
                continue
            dx, dy = corner[0] - off, corner[1]
            rho2 = dx * dx + dy * dy
            grad = np.array([-dy / rho2, dx / rho2])  # of the predicted bearing, by the corner
            d_theta = depth * t_w - m * half * n_w
            rows.append(wrap_angle(bearing - floor_bearing(camera, corner)) / sigma)
            jac.append((-grad[0] / sigma, -grad[1] / sigma, -(grad @ d_theta) / sigma))
        if not any(use[(fe.face, 2 + side)] for side, _, _ in fe.corner_bearings_rad):
            # No corner seen: the face centre lies somewhere the visible stretch allows.
            mid = 0.5 * (fe.bottom_m[0] + fe.bottom_m[1]) - p
            span = fe.bottom_m[1] - fe.bottom_m[0]
            along = mid @ t_w
            seen = span @ t_w
            room = half - 0.5 * abs(seen)
            spread = max(room, 0.005) / math.sqrt(3.0)
            d_spread = (-0.5 * math.copysign(1.0, seen) * (span @ -n_w) / math.sqrt(3.0)) if room > 0.005 else 0.0
            d_along = mid @ -n_w
            rows.append(along / spread)
            jac.append((-t_w[0] / spread, -t_w[1] / spread, (d_along * spread - along * d_spread) / spread**2))
    return np.array(rows), np.array(jac).reshape(-1, 3)


def _initial_pose(fe: FaceEdges, camera: CameraModel, box: RobotBox, hint_rad: float) -> np.ndarray:
    normal, tangent, depth, _ = face_geometry(box, fe.face)
    assert fe.bottom_m is not None
    d = fe.bottom_m[1] - fe.bottom_m[0]
    line_angle = math.atan2(d[1], d[0])
    # θ makes the face's tangent parallel to the edge; of θ and θ + π, the nearer the hint.
    theta = wrap_angle(line_angle - math.atan2(tangent[1], tangent[0]))
    if math.cos(theta - hint_rad) < 0:
        theta = wrap_angle(theta + math.pi)
    centre = fe.bottom_m.mean(axis=0)
    xy = centre - depth * (rotation(theta) @ normal)
    return np.array([xy[0], xy[1], theta])


def fuse_faces(faces: list[FaceEdges], *, camera: CameraModel, box: RobotBox, heading_hint_rad: float
               ) -> tuple[np.ndarray, np.ndarray, float] | None:
    """Gauss–Newton over all edge measurements: (pose (3,), covariance (3, 3), cost) or None if degenerate.

    cost: the sum of squared whitened residuals, each dropped outlier counted as GATE_SIGMA².
    """
    best = max(faces, key=lambda fe: fe.blob_px)
    q = _initial_pose(best, camera, box, heading_hint_rad)
    corner_of: dict[tuple[int, int], int] = {}
    for fe in faces:
        normal, tangent, depth, half = face_geometry(box, fe.face)
        centre = q[:2] + depth * (rotation(q[2]) @ normal)
        bearings = {s: floor_bearing(camera, centre + s * half * (rotation(q[2]) @ tangent)) for s in (+1, -1)}
        # The image-left corner is the one with the larger bearing.
        left = max(bearings, key=lambda s: bearings[s])
        corner_of[(fe.face, +1)], corner_of[(fe.face, -1)] = left, -left
    use = {(fe.face, k): True for fe in faces for k in (0, 1)}
    use.update({(fe.face, 2 + side): True for fe in faces for side, _, _ in fe.corner_bearings_rad})
    solved = _gauss_newton(q, faces, camera, box, corner_of, use)
    if solved is None:
        return None
    # Gate: measurements more than GATE_SIGMA from the fit are outliers (a blob edge
    # bitten by an obstacle in front, a corner hidden by another face); drop them once.
    q, jac = solved
    r = _residuals(q, faces, camera, box, corner_of, use)
    keys = [k for fe in faces for k in ([(fe.face, 0), (fe.face, 1)]
                                         + [(fe.face, 2 + side) for side, _, _ in fe.corner_bearings_rad]
                                         + ([] if fe.corner_bearings_rad else [None]))]
    outliers = [key for key, value in zip(keys, r, strict=True) if key is not None and abs(value) > GATE_SIGMA]
    if outliers:
        for key in outliers:
            use[key] = False
        if not any(use[(fe.face, 0)] or use[(fe.face, 1)] for fe in faces):
            return None
        solved = _gauss_newton(q, faces, camera, box, corner_of, use)
        if solved is None:
            return None
        q, jac = solved
    cost = float(np.sum(_residuals(q, faces, camera, box, corner_of, use) ** 2)) + GATE_SIGMA**2 * len(outliers)
    return q, np.linalg.inv(jac.T @ jac), cost


def _gauss_newton(q: np.ndarray, faces: list[FaceEdges], camera: CameraModel, box: RobotBox,
                  corner_of: dict[tuple[int, int], int], use: dict[tuple[int, int], bool]
                  ) -> tuple[np.ndarray, np.ndarray] | None:
    """Minimise the whitened residuals from q; (pose, Jacobian at it) or None if unobservable."""
    jac = np.zeros((0, 3))
    for _ in range(GAUSS_NEWTON_STEPS):
        r, jac = _residuals_and_jacobian(q, faces, camera, box, corner_of, use)
        info = jac.T @ jac
        if np.linalg.cond(info) > 1e12:
            return None
        step = np.linalg.solve(info, -jac.T @ r)
        q = q + step
        q[2] = wrap_angle(q[2])
        if np.abs(step).max() < 1e-6:  # a micrometre, a microradian
            break
    if np.linalg.cond(jac.T @ jac) > 1e12:
        return None
    return q, jac
