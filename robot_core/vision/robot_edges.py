"""The edges of a robot face in an image, projected to the floor (thesis 5.2.1, fig. 5.2: estimateRobotFacePose).

"As each face is known to have straight edges, a Hough transform is used to fit
lines to blob edges, with the initial slope estimate used to cut down the
search space." For one face's blob: the bottom edge (where the face meets the
floor) is fitted with a Hough transform restricted to angles around the slope
the robot's broadcast heading predicts, refined by a total-least-squares fit
to the Hough inliers, and projected to the floor with the camera model: a
floor line, accurate along the face normal. A vertical edge at a corner is
fitted the same way; where it meets the bottom edge is the corner, whose
bearing from the camera is accurate across the line of sight. Each comes with
its σ from the calibrated pixel error (:class:`EdgeErrors`) propagated through
the camera geometry.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np

from agora.robot_core.geometry import wrap_angle
from agora.robot_core.vision.camera import CameraModel
from agora.robot_core.vision.robot_blobs import ColourBlob
from agora.robot_core.vision.robot_faces import FACE_NORMAL_RAD, RobotBox

HOUGH_WINDOW_RAD = 0.25
"""Hough angles searched either side of the slope the heading hint predicts."""
INLIER_PX = 1.5
"""Edge points this close to the Hough line are refitted."""
MIN_EDGE_POINTS = 8
QUANTISATION_PX = 0.29
"""Scatter of a sharp straight edge's boundary points about their line on the pixel grid (1/√12 px)."""
BORDER_PX = 3
"""Edges this close to the image border may be the border itself."""
CORNER_MATCH_PX = 3.0
"""A vertical edge is a corner only if it passes this close to the end of the bottom edge."""
FACE_CHOICE_MARGIN = 0.5
"""Faces whose facing (cosine to the camera) is this close to the best stay candidates."""
OCCLUSION_PROBE_PX = 3.0
"""How far beyond an edge to look for an occluder [px]."""
MIN_EDGE_M = 0.015
"""Shorter bottom edges (slivers of a face) say too little about its direction to be used."""


@dataclass(frozen=True)
class EdgeErrors:
    """Calibrated edge errors (the thesis's test system's output) [px].

    An edge fitted to n points has, across itself at its end, the error
    σ(n)² = (2·σ_point/√n)² + σ_systematic²: the fit's noise, which averages
    out over the points, plus what does not (pixel quantisation along the
    edge, a face boundary bitten by noise).
    """

    bottom_point_px: float = 1.0
    """σ of one bottom-edge point across the edge."""
    bottom_systematic_px: float = 0.3
    """σ of the bottom edge that does not average out over its points."""
    vertical_point_px: float = 1.0
    """σ of one vertical-edge point across the edge."""
    vertical_systematic_px: float = 0.3
    """σ of a vertical edge that does not average out."""

    def bottom_px(self, n_points: float) -> float:
        """σ across a bottom edge fitted to ``n_points`` points, at its ends."""
        return math.hypot(2.0 * self.bottom_point_px / math.sqrt(n_points), self.bottom_systematic_px)

    def vertical_px(self, n_points: float) -> float:
        """σ across a vertical edge fitted to ``n_points`` points."""
        return math.hypot(2.0 * self.vertical_point_px / math.sqrt(n_points), self.vertical_systematic_px)

@dataclass(frozen=True)
class FaceEdges:
    """What one face's blob showed."""

    face: int
    """Face index (robot_faces.FRONT ...)."""
    colour: int
    """Palette index of its blob."""
    blob_px: int
    """Pixels in its filled blob."""
    bottom_m: np.ndarray | None
    """(2, 2) floor end points of the bottom edge in the observer's frame [m], None if not seen."""
    bottom_sigma_m: np.ndarray | None
    """(2,) σ of each end point along the face normal [m]."""
    corner_bearings_rad: tuple[tuple[int, float, float], ...] = ()
    """(side, bearing from the camera, σ) per seen vertical edge; side +1 = the image-left corner."""
    bottom_points: float = 0.0
    """Effective edge points the bottom edge was fitted to (fewer than the inliers if they scatter)."""
    corner_points: tuple[float, ...] = ()
    """Effective edge points of each vertical edge (same order as corner_bearings_rad)."""
    alternatives: tuple[int, ...] = ()
    """Other faces of the same colour that this blob may be (the fit decides)."""



def _hough_line(points: np.ndarray, shape: tuple[int, int], expected_normal_rad: float
                ) -> tuple[np.ndarray, np.ndarray, float, float, float] | None:
    """Fit a line to (N, 2) edge points (u, v) [px] with a restricted Hough transform, then TLS on its inliers.

    Returns (centre, unit direction, lowest and highest inlier offset along it [px], effective
    point count). A perfectly sharp edge on the pixel grid scatters QUANTISATION_PX about its line;
    an edge whose inliers scatter more (a boundary frayed by noise, a dim room) counts as
    proportionally fewer points, so its σ grows with what the image shows.
    """
    if points.shape[0] < MIN_EDGE_POINTS:
        return None
    image = np.zeros(shape, np.uint8)
    iu = np.clip(np.rint(points[:, 0]).astype(int), 0, shape[1] - 1)
    iv = np.clip(np.rint(points[:, 1]).astype(int), 0, shape[0] - 1)
    image[iv, iu] = 255
    theta = expected_normal_rad % math.pi
    lo, hi = theta - HOUGH_WINDOW_RAD, theta + HOUGH_WINDOW_RAD
    candidates = []
    for a, b in ((max(lo, 0.0), min(hi, math.pi)), (lo + math.pi, math.pi), (0.0, hi - math.pi)):
        if b - a > 1e-6:
            found = cv2.HoughLines(image, 1, math.pi / 360, max(4, points.shape[0] // 4), min_theta=a, max_theta=b)
            if found is not None and len(found):
                candidates.append(found[0, 0])
    if not candidates:
        return None
    rho, angle = candidates[0]
    normal = np.array([math.cos(angle), math.sin(angle)])
    inliers = points[np.abs(points @ normal - rho) < INLIER_PX + 0.5]
    if inliers.shape[0] < MIN_EDGE_POINTS:
        return None
    centre = inliers.mean(axis=0)
    _, _, vt = np.linalg.svd(inliers - centre, full_matrices=False)
    direction = vt[0]
    extent = (inliers - centre) @ direction
    if extent.max() - extent.min() < MIN_EDGE_POINTS:
        return None
    scatter_px = float(np.sqrt(np.mean(((inliers - centre) @ vt[1]) ** 2)))
    effective = inliers.shape[0] * (QUANTISATION_PX / max(scatter_px, QUANTISATION_PX)) ** 2
    return centre, direction, float(extent.min()), float(extent.max()), float(effective)


def _bottom_points(mask: np.ndarray) -> np.ndarray:
    """(u, v) of the lower boundary of the mask in every column, where it is not the image border."""
    h = mask.shape[0]
    columns = np.nonzero(mask.any(axis=0))[0]
    lowest = h - 1 - np.argmax(mask[::-1, columns], axis=0)
    keep = lowest < h - 2
    return np.column_stack([columns[keep], lowest[keep] + 0.5]).astype(np.float64)


def _side_points(mask: np.ndarray, side: int, bottom_centre: np.ndarray, bottom_direction: np.ndarray
                 ) -> np.ndarray:
    """(u, v) of the left (+1) or right (−1) boundary of the mask, clear of the image border and ≥ 3 px above
    the bottom edge."""
    w = mask.shape[1]
    rows = np.nonzero(mask.any(axis=1))[0]
    if side > 0:
        edge = np.argmax(mask[rows], axis=1)
        keep = edge >= BORDER_PX
        u = edge - 0.5
    else:
        edge = w - 1 - np.argmax(mask[rows, ::-1], axis=1)
        keep = edge <= w - 1 - BORDER_PX
        u = edge + 0.5
    points = np.column_stack([u, rows]).astype(np.float64)
    # Height above the bottom line (image v grows downwards).
    up = np.array([bottom_direction[1], -bottom_direction[0]])
    if up[1] > 0:
        up = -up
    keep &= (points - bottom_centre) @ up > 3.0
    kept: np.ndarray = points[keep]
    return kept


def _occluded(occluder: Callable[[np.ndarray], np.ndarray], probes: np.ndarray, shape: tuple[int, int],
              *, below_v: float | None = None) -> bool:
    """Is this edge where something in front hides the face?

    More than a quarter of the probe pixels (inside the image) must show an
    occluder. With ``below_v`` (the row where this face's edge meets the floor)
    the occluder must also be nearer: standing on the floor, a nearer thing
    reaches lower in the image, so its pixels go on below that row.
    """
    inside = ((probes[:, 0] >= 0) & (probes[:, 0] <= shape[1] - 1) & (probes[:, 1] >= 0)
              & (probes[:, 1] <= shape[0] - 1))
    if not inside.any():
        return False
    uv = np.rint(probes[inside]).astype(int)
    if float(np.mean(occluder(uv))) <= 0.25:
        return False
    if below_v is None:
        return True
    # Look just below the face's lowest point, in the probe columns.
    row = int(round(below_v)) + 2
    if row > shape[0] - 1:
        return True  # cannot tell: keep away from the edge
    columns = np.unique(uv[:, 0])
    return float(np.mean(occluder(np.column_stack([columns, np.full(columns.size, row)])))) > 0.25


def _distance_to_line(point: np.ndarray, centre: np.ndarray, direction: np.ndarray) -> float:
    offset = point - centre
    return float(abs(offset[0] * direction[1] - offset[1] * direction[0]))


def _corner_bearing(camera: CameraModel, b_centre: np.ndarray, b_dir: np.ndarray, v_centre: np.ndarray,
                    v_dir: np.ndarray) -> float | None:
    """Bearing from the camera foot of the floor point where two image lines cross (None if parallel)."""
    a = np.column_stack([b_dir, -v_dir])
    if abs(np.linalg.det(a)) < 1e-6:
        return None
    s, _ = np.linalg.solve(a, v_centre - b_centre)
    point = b_centre + s * b_dir
    ground = camera.ground_of_pixels(np.array(point[0]), np.array(point[1]))
    if not np.isfinite(ground).all():
        return None
    return floor_bearing(camera, ground)


def floor_bearing(camera: CameraModel, point_m: np.ndarray) -> float:
    return math.atan2(point_m[1], point_m[0] - camera.forward_offset_m)


def face_geometry(box: RobotBox, face: int) -> tuple[np.ndarray, np.ndarray, float, float]:
    """(outward normal, tangent = normal turned +90°, distance of the face from the centre, half its width)
    in the robot frame."""
    angle = FACE_NORMAL_RAD[face]
    normal = np.array([math.cos(angle), math.sin(angle)])
    tangent = np.array([-normal[1], normal[0]])
    depth, half = box.half_extent_m(face)
    return normal, tangent, depth, half


def rotation(theta: float) -> np.ndarray:
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, -s], [s, c]])


def face_edges(blob: ColourBlob, face: int, *, camera: CameraModel, edges: EdgeErrors, box: RobotBox,
               heading_hint_rad: float, occluder: Callable[[np.ndarray], np.ndarray] | None = None
               ) -> FaceEdges | None:
    """The bottom edge and the corners seen on one face's blob; None without a usable bottom edge.

    occluder: tells, for (N, 2) pixels (u, v), which show something that may stand in
    front of this face (another robot). An edge with such pixels just beyond it is where
    the face is hidden, not where it ends, and is not used.
    """
    mask = blob.mask
    shape = mask.shape
    bottom = _bottom_points(mask)
    if bottom.shape[0] < MIN_EDGE_POINTS:
        return None
    if occluder is not None and _occluded(occluder, bottom + np.array([0.0, OCCLUSION_PROBE_PX]), shape):
        return None
    # Expected slope of the bottom edge from the hint: the face's tangent on the floor.
    anchor_px = bottom[np.argsort(bottom[:, 0])[bottom.shape[0] // 2]]
    anchor_m = camera.ground_of_pixels(anchor_px[0], anchor_px[1])
    _, tangent, _, _ = face_geometry(box, face)
    t_hint = rotation(heading_hint_rad) @ tangent
    ends_px = camera.pixels_of_ground(np.stack([anchor_m - 0.03 * t_hint, anchor_m + 0.03 * t_hint]))
    slope = ends_px[1] - ends_px[0]
    line = _hough_line(bottom, shape, math.atan2(slope[1], slope[0]) + 0.5 * math.pi)
    if line is None:
        return None
    centre, direction, s0, s1, n_bottom = line
    ends = np.stack([centre + s0 * direction, centre + s1 * direction])
    ends_m = camera.ground_of_pixels(ends[:, 0], ends[:, 1])
    if not np.isfinite(ends_m).all() or np.linalg.norm(ends_m[1] - ends_m[0]) < MIN_EDGE_M:
        return None
    # σ along the floor normal of the edge, from σ_px across the image line.
    img_normal = np.array([-direction[1], direction[0]])
    moved_m = camera.ground_of_pixels(ends[:, 0] + img_normal[0], ends[:, 1] + img_normal[1])
    floor_dir = ends_m[1] - ends_m[0]
    floor_normal = np.array([-floor_dir[1], floor_dir[0]]) / max(np.linalg.norm(floor_dir), 1e-9)
    # A line fitted to n points of noise σ has σ·2/√n at its ends.
    sigma_m = edges.bottom_px(n_bottom) * np.abs((moved_m - ends_m) @ floor_normal)

    corners: list[tuple[int, float, float]] = []
    corner_points: list[float] = []
    left_first = ends[0, 0] <= ends[1, 0]
    for side in (+1, -1):
        # The bottom edge's end on this side is where the corner's vertical edge must meet it.
        end = 0 if (side > 0) == left_first else 1
        end_px = ends[end]
        if not (BORDER_PX <= end_px[0] <= shape[1] - 1 - BORDER_PX and end_px[1] <= shape[0] - 1 - BORDER_PX):
            continue  # the corner is out of the image: what ends there is the border
        side_pts = _side_points(mask, side, centre, direction)
        if side_pts.shape[0] < MIN_EDGE_POINTS:
            continue
        beyond = side_pts - np.array([side * OCCLUSION_PROBE_PX, 0.0])
        if occluder is not None and _occluded(occluder, beyond, shape, below_v=float(end_px[1])):
            continue
        corner_m = ends_m[end]
        vert_px = camera.pixels_of_points(np.array([[*corner_m, 0.0], [*corner_m, box.height_m]]))
        vslope = vert_px[1] - vert_px[0]
        vline = _hough_line(side_pts, shape, math.atan2(vslope[1], vslope[0]) + 0.5 * math.pi)
        if vline is None:
            continue
        vc, vd, _, _, n_side = vline
        if _distance_to_line(end_px, vc, vd) > CORNER_MATCH_PX:
            continue  # the vertical edge does not meet the bottom edge: not a corner
        # The corner is where the vertical edge meets the bottom edge: its bearing from the camera.
        # (The vertical line alone fixes the bearing only through its far-off crossing of the
        # horizon, above this tilted camera's image, so a tiny slope error would swing it.)
        across = np.array([-vd[1], vd[0]])
        bearing = _corner_bearing(camera, centre, direction, vc, vd)
        shifted = _corner_bearing(camera, centre, direction, vc + across, vd)
        if bearing is None or shifted is None:
            continue
        sigma = edges.vertical_px(n_side) * abs(wrap_angle(shifted - bearing))
        corners.append((side, bearing, max(sigma, 1e-6)))
        corner_points.append(n_side)
    return FaceEdges(face=face, colour=blob.colour, blob_px=blob.pixels, bottom_m=ends_m,
                     bottom_sigma_m=np.maximum(sigma_m, 1e-6), corner_bearings_rad=tuple(corners),
                     bottom_points=n_bottom, corner_points=tuple(corner_points))


def pick_face(candidates: tuple[int, ...], blob: ColourBlob, camera: CameraModel, heading_hint_rad: float
              ) -> tuple[int, tuple[int, ...]]:
    """Of the faces wearing a colour, the one whose normal points most towards the camera.

    Returns (face, the other candidates that face the camera nearly as well): with a
    noisy hint near a grazing view, the choice is not certain and the fit must decide.
    """
    if len(candidates) == 1:
        return candidates[0], ()
    rows, cols = np.nonzero(blob.mask)
    ground = camera.ground_of_pixels(np.array(cols.mean()), np.array(rows.max()))
    view = math.atan2(ground[1], ground[0] - camera.forward_offset_m) if np.isfinite(ground).all() else 0.0
    facing = {f: math.cos(heading_hint_rad + FACE_NORMAL_RAD[f] - (view + math.pi)) for f in candidates}
    best = max(candidates, key=facing.__getitem__)
    doubtful = tuple(f for f in candidates if f != best and facing[best] - facing[f] < FACE_CHOICE_MARGIN)
    return best, doubtful
