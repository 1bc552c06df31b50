"""Training the robot-recognition models from labelled views (thesis 5.2.1, table 5.1, fig. 5.3).

The thesis's training application learns the colour descriptions of every
robot from classified training images, and its test system, run on images at
known relative poses, outputs the localisation error "used to generate a
covariance for each estimate". :func:`train_robot_models` does both: colour
models from the frames' ground-truth colour labels, then the pixel error of
bottom and vertical edges from the same views' known poses, so that the
covariance of every edge (and of the fused pose) matches the errors actually
made. :func:`colour_statistics` is table 5.1.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from agora.robot_core.geometry import Pose, wrap_angle
from agora.robot_core.vision.camera import CameraModel
from agora.robot_core.vision.colour_model import ColourModels, cell_means, train_colour_models
from agora.robot_core.vision.robot_blobs import CELL_CHI2, score_cells
from agora.robot_core.vision.robot_detection import RobotModels, detect_robot, observe_faces
from agora.robot_core.vision.robot_edges import (
    EdgeErrors,
    face_geometry,
    floor_bearing,
    rotation,
)
from agora.robot_core.vision.robot_faces import RobotBox


@dataclass(frozen=True)
class LabelledView:
    """A training or test image of robot ``rid`` at a known pose in the observer's frame."""

    rgb: np.ndarray
    """(H, W, 3) uint8 image."""
    colour_index: np.ndarray
    """(H, W) palette index of the marker colour at each pixel, −1 elsewhere (ground truth)."""
    rid: str
    relative: Pose
    """The robot's true pose in the observer's frame."""


def edge_residuals_px(views: Sequence[LabelledView], *, camera: CameraModel, colours: ColourModels,
                      box: RobotBox) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Errors of bottom-edge end points and vertical edges [px], with the point count of each edge.

    Returns (bottom errors, bottom point counts, vertical errors, vertical point counts).
    """
    # With σ_point = 1 px and no systematic part an edge's σ is 2/√n px, so
    # residual / σ · 2/√n is the error in pixels.
    unit = RobotModels(colours=colours, box=box, edges=EdgeErrors(bottom_point_px=1.0, bottom_systematic_px=0.0,
                                                                  vertical_point_px=1.0, vertical_systematic_px=0.0))
    bottom, bottom_n, vertical, vertical_n = [], [], [], []
    for view in views:
        q = view.relative
        for fe in observe_faces(view.rgb, camera=camera, models=unit, rid=view.rid,
                                observed_heading_hint_rad=q.theta_rad):
            normal, tangent, depth, half = face_geometry(box, fe.face)
            rot = rotation(q.theta_rad)
            n_w, t_w = rot @ normal, rot @ tangent
            centre = np.array([q.x_m, q.y_m]) + depth * n_w
            assert fe.bottom_m is not None and fe.bottom_sigma_m is not None
            scale = 2.0 / math.sqrt(fe.bottom_points)
            bottom.extend(((fe.bottom_m - centre) @ n_w) / fe.bottom_sigma_m * scale)
            bottom_n.extend([fe.bottom_points] * 2)
            for (_side, bearing, sigma), n in zip(fe.corner_bearings_rad, fe.corner_points, strict=True):
                # The seen edge is whichever true corner lies nearer in bearing.
                errors = [wrap_angle(bearing - floor_bearing(camera, centre + m * half * t_w)) for m in (1, -1)]
                vertical.append(min(errors, key=abs) / sigma * 2.0 / math.sqrt(n))
                vertical_n.append(n)
    return np.array(bottom), np.array(bottom_n), np.array(vertical), np.array(vertical_n)


def fit_edge_error(errors_px: np.ndarray, points: np.ndarray, *, gate: float = 4.0) -> tuple[float, float]:
    """(σ_point, σ_systematic) [px] maximising the Gaussian likelihood of errors with var 4σp²/n + σs².

    Errors beyond ``gate`` σ of the current fit are left out and the fit
    repeated: the detector drops such measurements itself, so its covariance
    should describe the errors it keeps.
    """
    errors, n = np.asarray(errors_px, float), np.asarray(points, float)
    keep = np.ones(errors.size, bool)
    grid_p = np.geomspace(0.05, 20.0, 60)
    grid_s = np.concatenate([[0.0], np.geomspace(0.01, 10.0, 60)])
    best = (1.0, 0.0)
    for _ in range(5):
        e2, nk = errors[keep] ** 2, n[keep]
        var = 4.0 * grid_p[:, None, None] ** 2 / nk[None, None, :] + grid_s[None, :, None] ** 2
        nll = (np.log(var) + e2[None, None, :] / var).sum(axis=2)
        i, j = np.unravel_index(np.argmin(nll), nll.shape)
        best = (float(grid_p[i]), float(grid_s[j]))
        sigma = np.sqrt(4.0 * best[0] ** 2 / n + best[1] ** 2)
        keep = np.abs(errors) < gate * sigma
    return best


def calibrate_edge_errors(views: Sequence[LabelledView], *, camera: CameraModel, colours: ColourModels,
                          box: RobotBox) -> EdgeErrors:
    """The edge error model fitted to the errors over views at known poses (the thesis's test system)."""
    bottom, bottom_n, vertical, vertical_n = edge_residuals_px(views, camera=camera, colours=colours, box=box)
    if bottom.size < 10 or vertical.size < 10:
        raise ValueError(f"too few edges to calibrate ({bottom.size} bottom, {vertical.size} vertical)")
    bp, bs = fit_edge_error(bottom, bottom_n)
    vp, vs = fit_edge_error(vertical, vertical_n)
    return EdgeErrors(bottom_point_px=bp, bottom_systematic_px=bs, vertical_point_px=vp, vertical_systematic_px=vs)


def train_robot_models(views: Sequence[LabelledView], *, camera: CameraModel, box: RobotBox) -> RobotModels:
    """Colour models from the views' labels, edge errors calibrated on the same views, then the covariance scale.

    The edges of one face are not quite independent (a bottom edge and the
    corner it ends in share pixels), so the fused covariance is scaled to make
    the mean squared Mahalanobis distance of the training views' fused errors
    equal to 3, the state dimension, leaving out gross errors (χ² above the
    0.999 quantile) as the detector's gates would.
    """
    colours = train_colour_models((v.rgb, v.colour_index) for v in views)
    edges = calibrate_edge_errors(views, camera=camera, colours=colours, box=box)
    models = RobotModels(colours=colours, edges=edges, box=box)
    squared = mahalanobis_squared(views, camera=camera, models=models)
    core = squared[squared < CHI2_3DOF_999 * max(float(np.median(squared)) / CHI2_3DOF_MEDIAN, 1.0)]
    if core.size < 10:
        raise ValueError(f"only {core.size} views gave a pose; cannot calibrate the covariance")
    return dataclasses.replace(models, cov_scale=float(core.mean() / 3.0))


CHI2_3DOF_999 = 16.27
CHI2_3DOF_MEDIAN = 2.366


def mahalanobis_squared(views: Sequence[LabelledView], *, camera: CameraModel, models: RobotModels,
                        hint_sigma_rad: float = 0.0, seed: int = 0) -> np.ndarray:
    """Squared Mahalanobis distance of the fused pose error, for every view the robot is detected in.

    The heading hint is the true relative heading plus N(0, hint_sigma_rad) noise.
    """
    rng = np.random.default_rng(seed)
    out = []
    for view in views:
        q = view.relative
        hint = q.theta_rad + (rng.normal(0.0, hint_sigma_rad) if hint_sigma_rad > 0 else 0.0)
        seen = detect_robot(view.rgb, camera=camera, models=models, rid=view.rid, observed_heading_hint_rad=hint)
        if seen is None:
            continue
        error = np.array([seen.pose_robot.x_m - q.x_m, seen.pose_robot.y_m - q.y_m,
                          wrap_angle(seen.pose_robot.theta_rad - q.theta_rad)])
        out.append(float(error @ np.linalg.solve(seen.cov, error)))
    return np.array(out)


@dataclass(frozen=True)
class ColourStats:
    """One row of table 5.1: how the cells of one colour were classified."""

    colour: int
    cells: int
    """Test cells that truly show this colour (≥ 80 % of their pixels)."""
    incorrect: int
    """Of those, cells not matched to it."""
    false_matches: int
    """Cells of anything else (other colours, floor, walls) matched to it."""
    mean_distance: float
    """Mean Mahalanobis distance (not squared) of its cells to its own model."""
    mean_best_other: float
    """Mean distance of its cells to the nearest other colour's model."""

    @property
    def proportion_incorrect(self) -> float:
        return self.incorrect / self.cells if self.cells else math.nan


def colour_statistics(views: Sequence[LabelledView], colours: ColourModels) -> list[ColourStats]:
    """Table 5.1: classify every cell of the test views against the colour models."""
    rows: dict[int, list[float]] = {c: [0, 0, 0, 0.0, 0.0] for c in colours.colours}
    for view in views:
        scores = score_cells(view.rgb, colours)
        distances = colours.cell_distances(cell_means(scores.features))
        for i, c in enumerate(colours.colours):
            truth = cell_means((view.colour_index == c).astype(np.float64)) >= 0.8
            matched = (scores.nearest == c) & (scores.distance2 < CELL_CHI2)
            others = np.delete(distances, i, axis=0).min(axis=0)
            row = rows[c]
            row[0] += int(truth.sum())
            row[1] += int((truth & ~matched).sum())
            row[2] += int((matched & ~truth & (cell_means((view.colour_index == c).astype(np.float64)) < 0.2)).sum())
            row[3] += float(np.sqrt(distances[i][truth]).sum())
            row[4] += float(np.sqrt(others[truth]).sum())
    return [ColourStats(colour=c, cells=int(r[0]), incorrect=int(r[1]), false_matches=int(r[2]),
                        mean_distance=r[3] / r[0] if r[0] else math.nan,
                        mean_best_other=r[4] / r[0] if r[0] else math.nan)
            for c, r in rows.items()]
