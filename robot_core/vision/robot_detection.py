"""Recognising another robot and estimating its relative pose (thesis 5.2.1, figs. 5.1–5.3).

Fig. 5.2's pipeline, for one observed robot ``rid``:

1. score the image cells against the colour models and grow a blob per marker
   colour (:mod:`robot_core.vision.robot_blobs`);
2. identify the RobotFace of each blob: its colour names the face, and the
   robot's broadcast heading (``observed_heading_hint_rad``, relative to the
   observer) says which of the two sides is the one facing the camera;
3. find the visible edges of the blob — the bottom edge, where the face meets
   the floor, and the vertical edges at its corners — and fit a line to each
   with a Hough transform whose angles are restricted around the slope the
   hint predicts ("the initial slope estimate used to cut down the search
   space"), refined by a least-squares fit to the Hough inliers;
4. project the edges to the floor with the camera model: the bottom edge gives
   the face line on the floor (low error along the face normal), a vertical
   edge gives the bearing of a corner from the camera (low lateral error);
5. give every edge a covariance from its calibrated pixel error propagated
   through the camera geometry, and fuse them into one pose (x, y, θ) of the
   observed robot with its 3 × 3 covariance: a Gauss–Newton solution of all the
   edge measurements together, whose inverse information matrix is the fused
   covariance.

The thesis's test system calibrated the error of each edge from images at
known relative poses; :func:`calibrate_edge_errors` does that here.
The box top edge is not used: with the 0.06 m box and this camera it is in view
only when the robot stands closer than the camera's near range.

Pure: numpy and OpenCV on arrays, no I/O.
"""

from __future__ import annotations

import dataclasses
import itertools
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from agora.robot_core.geometry import Pose, wrap_angle
from agora.robot_core.vision.camera import CameraModel
from agora.robot_core.vision.colour_model import ColourModels
from agora.robot_core.vision.robot_blobs import (
    CELL_CHI2,
    PIXEL_CHI2,
    CellScores,
    colour_blob,
    score_cells,
)
from agora.robot_core.vision.robot_edges import (
    EdgeErrors,
    FaceEdges,
    face_edges,
    face_geometry,
    pick_face,
    rotation,
)
from agora.robot_core.vision.robot_faces import RobotBox, faces_of_colour, marker_colours
from agora.robot_core.vision.robot_pose import fuse_faces

HINT_TOLERANCE_RAD = 0.6
"""A fused heading further than this from the broadcast one is refused (a broadcast heading is good to ≈ 0.1 rad)."""


@dataclass(frozen=True)
class RobotModels:
    """Everything one robot knows to recognise the others: colour models, edge errors, the box."""

    colours: ColourModels
    edges: EdgeErrors = EdgeErrors()
    box: RobotBox = RobotBox()
    cov_scale: float = 1.0
    """Factor on the fused covariance, calibrated so that fused errors match it on the training views."""


@dataclass(frozen=True)
class RelativeObservation:
    """Where the observed robot is, in the observer's robot frame (x forward, y left)."""

    rid: str
    pose_robot: Pose
    """Observed robot's position [m] and heading relative to the observer [rad]."""
    cov: np.ndarray
    """(3, 3) covariance of (x, y, θ) [m², m·rad, rad²]."""
    faces: tuple[FaceEdges, ...] = field(default=())
    """The faces the estimate came from."""

def _faces_camera(q: np.ndarray, face: int, camera: CameraModel, box: RobotBox) -> bool:
    """Does the face's outward normal, for the robot at q, point (roughly) towards the camera?"""
    normal, _, depth, _ = face_geometry(box, face)
    n_w = rotation(q[2]) @ normal
    centre = q[:2] + depth * n_w
    to_camera = np.array([camera.forward_offset_m, 0.0]) - centre
    return float(n_w @ to_camera) > -0.05 * float(np.linalg.norm(to_camera))


def observe_faces(rgb: np.ndarray, *, camera: CameraModel, models: RobotModels, rid: str,
                  observed_heading_hint_rad: float, scores: CellScores | None = None) -> list[FaceEdges]:
    """Blobs of the robot's colours, their faces and the edges seen on each (steps 1–4 of fig. 5.2).

    scores: the image's cell scores, if already computed (they do not depend on the robot).
    """
    if scores is None:
        scores = score_cells(rgb, models.colours)
    faces: list[FaceEdges] = []
    own = set(marker_colours(rid))
    # Occluders can only wear colours that some cell of the image matched.
    present = set(np.unique(scores.nearest[scores.distance2 < CELL_CHI2]).tolist())
    others = [models.colours.pixels[c] for c in sorted(present - own)]
    features = scores.features

    def occluder(uv: np.ndarray) -> np.ndarray:
        """Pixels that show another robot's colour (which may stand in front of this one)."""
        if not others:
            return np.zeros(uv.shape[0], bool)
        f = features[uv[:, 1], uv[:, 0]]
        closer: np.ndarray = np.min([g.distance2(f) for g in others], axis=0) < PIXEL_CHI2
        return closer

    for colour in sorted(own):
        blob = colour_blob(scores, models.colours, colour)
        if blob is None:
            continue
        face, doubtful = pick_face(faces_of_colour(rid, colour), blob, camera, observed_heading_hint_rad)
        edges = face_edges(blob, face, camera=camera, edges=models.edges, box=models.box,
                           heading_hint_rad=observed_heading_hint_rad, occluder=occluder)
        if edges is not None:
            faces.append(dataclasses.replace(edges, alternatives=doubtful))
    return faces


def _check_image(rgb: np.ndarray, camera: CameraModel) -> np.ndarray:
    image = np.asarray(rgb)
    if image.shape != (camera.height_px, camera.width_px, 3) or image.dtype != np.uint8:
        raise ValueError(f"expected a ({camera.height_px}, {camera.width_px}, 3) uint8 image, "
                         f"got {image.dtype} {image.shape}")
    return image


def detect_robot(rgb: np.ndarray, *, camera: CameraModel, models: RobotModels, rid: str,
                 observed_heading_hint_rad: float) -> RelativeObservation | None:
    """Find robot ``rid`` in an image and estimate its pose in the observer's frame (fig. 5.2).

    observed_heading_hint_rad: the observed robot's broadcast heading minus
    the observer's own, i.e. its expected heading in the observer's frame.
    Returns None when no face of the robot is seen well enough. Raises
    ValueError for an image that is not the camera's (H, W, 3) uint8 frame.
    """
    image = _check_image(rgb, camera)
    return _detect(image, score_cells(image, models.colours), camera, models, rid, observed_heading_hint_rad)


def detect_robots(rgb: np.ndarray, *, camera: CameraModel, models: RobotModels,
                  heading_hints_rad: Mapping[str, float]) -> dict[str, RelativeObservation]:
    """Every robot of ``heading_hints_rad`` (id → expected relative heading) found in the image.

    The cells are scored once for all of them (fig. 5.2's outer loop over colours).
    """
    image = _check_image(rgb, camera)
    scores = score_cells(image, models.colours)
    found = {}
    for rid, hint in sorted(heading_hints_rad.items()):
        seen = _detect(image, scores, camera, models, rid, hint)
        if seen is not None:
            found[rid] = seen
    return found


def _detect(image: np.ndarray, scores: CellScores, camera: CameraModel, models: RobotModels, rid: str,
            observed_heading_hint_rad: float) -> RelativeObservation | None:
    faces = observe_faces(image, camera=camera, models=models, rid=rid,
                          observed_heading_hint_rad=observed_heading_hint_rad, scores=scores)
    if not faces:
        return None
    # Both sides wear one colour: the hint picked the side facing the camera, but near
    # grazing views a noisy hint can pick the wrong one, so the fit decides between them.
    options = [[fe] + [dataclasses.replace(fe, face=f, alternatives=()) for f in fe.alternatives] for fe in faces]
    best: tuple[np.ndarray, np.ndarray, float] | None = None
    chosen: tuple[FaceEdges, ...] = ()
    for combination in itertools.product(*options):
        fused = fuse_faces(list(combination), camera=camera, box=models.box,
                           heading_hint_rad=observed_heading_hint_rad)
        if fused is None or not all(_faces_camera(fused[0], fe.face, camera, models.box) for fe in combination):
            continue  # a face seen must face the camera
        if best is None or fused[2] < best[2]:
            best, chosen = fused, combination
    if best is None:
        return None
    q, cov, _ = best
    if abs(wrap_angle(q[2] - observed_heading_hint_rad)) > HINT_TOLERANCE_RAD:
        return None  # the edges say a heading the robot's own estimate rules out
    return RelativeObservation(rid=rid, pose_robot=Pose(float(q[0]), float(q[1]), float(q[2])),
                               cov=models.cov_scale * cov, faces=chosen)
