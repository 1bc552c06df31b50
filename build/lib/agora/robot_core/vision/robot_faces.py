"""How robots are marked for each other's cameras (thesis 5.2.1, fig. 5.2).

"The problem of detecting robots is somewhat simplified by having distinct
colours on each robot ... robots are aware of the exact dimension of other
robots." Every robot is a box of known size (the robot file's ``[body]
box_*_m``) whose four sides carry three colours: one on the front, one on both
sides, one on the rear ("Each physical robot has 3 distinct colours"). The
colours come from one shared palette of 12 hues; robot ``rN`` wears hues
``k, k+4, k+8`` with ``k = (N−1) mod 4`` (a robot's own three colours are 120°
apart), so every robot knows every other robot's colours from its id alone. Up
to 4 robots wear distinct sets; a fifth repeats the first robot's, and only
the broadcast poses can tell the two apart.

Face frame: a face's outward normal in the robot frame is +x (front), +y
(left), −x (rear), −y (right).
"""

from __future__ import annotations

import colorsys
import math
import re
import zlib
from dataclasses import dataclass

import numpy as np

from agora.robot_core.motion import MotionParams

FRONT, LEFT, REAR, RIGHT = 0, 1, 2, 3
FACE_NAMES = ("front", "left", "rear", "right")
FACE_COLOUR_SLOT = (0, 1, 2, 1)
"""Which of a robot's three colours each face wears: front, sides, rear."""
FACE_NORMAL_RAD = (0.0, 0.5 * math.pi, math.pi, -0.5 * math.pi)
"""Direction of each face's outward normal in the robot frame [rad]."""

PALETTE_SIZE = 12
PALETTE_RGB = np.array([
    [round(255 * c) for c in colorsys.hsv_to_rgb(k / PALETTE_SIZE, 0.85, 0.65)] for k in range(PALETTE_SIZE)
], dtype=np.uint8)
"""Twelve saturated hues 30° apart (RGB uint8); floor, wall and furniture colours are muted (S ≤ 0.55).
Value 0.65, so that the brightest room light (×1.5) does not clip a channel and shift the hue."""
ROBOT_SETS = 4
"""Robots with distinct colour sets: robot k wears hues k, k+4, k+8 (120° apart, never confused with each other)."""


@dataclass(frozen=True)
class RobotBox:
    """The marked body every robot knows the size of (5.2.1) [m]."""

    length_m: float = 0.12
    """Front to rear."""
    width_m: float = 0.10
    """Side to side."""
    height_m: float = 0.06
    """Above the floor."""

    @classmethod
    def from_motion(cls, params: MotionParams) -> RobotBox:
        """The box of a robot file's ``[body]`` section."""
        return cls(length_m=params.box_length_m, width_m=params.box_width_m, height_m=params.box_height_m)

    def half_extent_m(self, face: int) -> tuple[float, float]:
        """(distance of the face from the centre, half its width) [m]."""
        if face in (FRONT, REAR):
            return 0.5 * self.length_m, 0.5 * self.width_m
        return 0.5 * self.width_m, 0.5 * self.length_m


def robot_number(rid: str) -> int:
    """0 for ``r1``, 1 for ``r2``, ...; other ids hash to a stable number."""
    match = re.search(r"(\d+)$", rid)
    if match is not None and int(match.group(1)) >= 1:
        return int(match.group(1)) - 1
    return zlib.crc32(rid.encode())


def marker_colours(rid: str) -> tuple[int, int, int]:
    """Palette indices of the robot's three colours (front, sides, rear)."""
    k = robot_number(rid) % ROBOT_SETS
    return (k, k + ROBOT_SETS, k + 2 * ROBOT_SETS)


def face_colour_index(rid: str, face: int) -> int:
    """Palette index of the colour on one face of a robot."""
    return marker_colours(rid)[FACE_COLOUR_SLOT[face]]


def faces_of_colour(rid: str, colour_index: int) -> tuple[int, ...]:
    """The faces of robot ``rid`` that wear a palette colour (empty if none)."""
    return tuple(face for face in range(4) if face_colour_index(rid, face) == colour_index)
