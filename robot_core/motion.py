"""Calibrated motion model of a low-cost robot (thesis section 4.2.4, Appendix B).

The thesis's robots move in two separate ways: fixed rotation steps (about
0.836 rad) and forward motor bursts (the shortest moves 58 mm). Each kind of
move was calibrated (fig. B.2) into a mean change of pose and a covariance;
for forward moves every mean and variance is linear in the burst length.

This module is pure and shared: the robot uses the *means* for dead reckoning
and the covariances for its location covariance update (eq. 2.5); the
simulator uses the same numbers to draw noisy true motion (Appendix C).

Frames: ``fwd`` is along the robot's heading at the start of a move, ``lat``
perpendicular to it, positive to the robot's left.
"""

from __future__ import annotations

import math
import tomllib
from functools import lru_cache
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from agora.robot_core.geometry import Pose

MM_PER_M = 1000.0


@dataclass(frozen=True, slots=True)
class MoveCalibration:
    """Mean change of pose and its covariance for one move, in metres / radians.

    Also used for the per-microsecond slope of forward moves, whose fields are
    then per microsecond of motor burst.
    """

    delta_orient_rad: float
    """Mean change of heading."""
    delta_fwd_m: float
    """Mean displacement along the start heading."""
    delta_lat_m: float
    """Mean displacement to the left of the start heading."""
    var_orient_rad2: float
    """Variance of the heading change."""
    var_fwd_m2: float
    """Variance of the forward displacement."""
    var_lat_m2: float
    """Variance of the lateral displacement."""
    covar_fwd_lat_m2: float
    """Covariance of forward and lateral displacement."""

    @property
    def cov_fwd_lat_m2(self) -> np.ndarray:
        """2x2 covariance of [fwd, lat] displacement [m²]."""
        return np.array(
            [[self.var_fwd_m2, self.covar_fwd_lat_m2], [self.covar_fwd_lat_m2, self.var_lat_m2]],
            dtype=np.float64,
        )

    def plus_scaled(self, slope: MoveCalibration, factor: float) -> MoveCalibration:
        """This calibration plus ``factor`` times ``slope``, field by field."""
        return MoveCalibration(
            delta_orient_rad=self.delta_orient_rad + factor * slope.delta_orient_rad,
            delta_fwd_m=self.delta_fwd_m + factor * slope.delta_fwd_m,
            delta_lat_m=self.delta_lat_m + factor * slope.delta_lat_m,
            var_orient_rad2=self.var_orient_rad2 + factor * slope.var_orient_rad2,
            var_fwd_m2=self.var_fwd_m2 + factor * slope.var_fwd_m2,
            var_lat_m2=self.var_lat_m2 + factor * slope.var_lat_m2,
            covar_fwd_lat_m2=self.covar_fwd_lat_m2 + factor * slope.covar_fwd_lat_m2,
        )


@dataclass(frozen=True, slots=True)
class Move:
    """One motion command: a rotation step or a forward burst (section 4.2.4)."""

    kind: Literal["rotate", "forward"]
    """Which kind of move."""
    direction: int
    """+1 rotate left (counter-clockwise), -1 rotate right; 0 for forward moves."""
    burst_us: int
    """Motor burst length for forward moves [µs]; 0 for rotations."""

    def __post_init__(self) -> None:
        if self.kind == "rotate":
            if self.direction not in (1, -1) or self.burst_us != 0:
                raise ValueError(f"a rotation needs direction ±1 and burst 0, got {self!r}")
        elif self.kind == "forward":
            if self.direction != 0 or self.burst_us < 0:
                raise ValueError(f"a forward move needs direction 0 and burst >= 0, got {self!r}")
        else:
            raise ValueError(f"unknown move kind {self.kind!r}")

    @classmethod
    def rotate(cls, direction: int) -> Move:
        """A rotation step: +1 left, -1 right."""
        return cls(kind="rotate", direction=int(direction), burst_us=0)

    @classmethod
    def forward(cls, burst_us: int) -> Move:
        """A forward move with a motor burst of ``burst_us`` microseconds."""
        return cls(kind="forward", direction=0, burst_us=int(burst_us))


@dataclass(frozen=True, slots=True)
class MotionParams:
    """Everything a robot file says about one robot platform (Appendix B)."""

    rotation_left: MoveCalibration
    """One rotation step to the left (ROT_LEFT_*)."""
    rotation_right: MoveCalibration
    """One rotation step to the right (ROT_RIGHT_*)."""
    base_move: MoveCalibration
    """Forward move with zero burst (BASE_MOVE_*)."""
    per_us: MoveCalibration
    """Increase of every forward quantity per µs of burst (MOVE_US_*)."""
    body_radius_m: float
    """Radius of the robot's body disc."""
    wheelbase_m: float
    """Distance between the wheels."""
    max_burst_us: int
    """Longest forward burst; keeps one move within the camera's near range."""
    camera_near_m: float
    """Nearest ground the camera sees, ahead of the robot centre."""
    camera_far_m: float
    """Farthest ground the camera sees."""
    camera_fov_rad: float
    """Horizontal field of view."""
    camera_tilt_rad: float
    """Downward tilt of the camera."""
    camera_width_px: int
    """Image width."""
    camera_height_px: int
    """Image height."""
    compass_sigma_rad: float
    """Standard deviation of a compass reading."""
    battery_capacity_j: float
    """Energy of a full battery (not from the thesis)."""
    battery_rotation_j: float
    """Energy of one rotation step (not from the thesis)."""
    battery_forward_j: float
    """Energy of one forward move (not from the thesis)."""
    battery_idle_j: float
    """Energy of one idle control-loop step (not from the thesis)."""
    box_length_m: float = 0.12
    """Length of the robot's marked box body, front to rear, as other robots' cameras see it (5.2.1)."""
    box_width_m: float = 0.10
    """Width of the marked box body, side to side (5.2.1)."""
    box_height_m: float = 0.06
    """Height of the marked box body above the floor (5.2.1)."""

    def forward_calibration(self, burst_us: int) -> MoveCalibration:
        """Calibration of a forward move of ``burst_us`` µs: base + per_us·burst (fig. B.2)."""
        if not 0 <= burst_us <= self.max_burst_us:
            raise ValueError(f"burst_us must be in [0, {self.max_burst_us}], got {burst_us}")
        return self.base_move.plus_scaled(self.per_us, float(burst_us))

    def burst_for_distance(self, distance_m: float) -> int:
        """Smallest burst [µs] whose mean distance is ≥ ``distance_m``, clipped to [0, max_burst_us]."""
        slope_m = self.per_us.delta_fwd_m
        shortfall_m = distance_m - self.base_move.delta_fwd_m
        if shortfall_m <= 0.0:
            return 0
        if slope_m <= 0.0:
            return self.max_burst_us
        burst_us = math.ceil(shortfall_m / slope_m)
        # ceil of a rounded quotient can be one too high; keep the smallest that reaches.
        if burst_us > 0 and self.base_move.delta_fwd_m + slope_m * (burst_us - 1) >= distance_m:
            burst_us -= 1
        return int(min(max(burst_us, 0), self.max_burst_us))

    def nominal_rotation(self, direction: int) -> MoveCalibration:
        """Calibration of one rotation step: +1 left, -1 right."""
        if direction == 1:
            return self.rotation_left
        if direction == -1:
            return self.rotation_right
        raise ValueError(f"rotation direction must be +1 or -1, got {direction}")

    def calibration(self, move: Move) -> MoveCalibration:
        """Calibration of any move."""
        if move.kind == "rotate":
            return self.nominal_rotation(move.direction)
        return self.forward_calibration(move.burst_us)

    def expected_pose(self, pose: Pose, move: Move) -> Pose:
        """Dead reckoning: the pose the robot believes it reaches (mean of the calibration)."""
        cal = self.calibration(move)
        return pose.moved(
            forward_m=cal.delta_fwd_m, lateral_m=cal.delta_lat_m, dtheta_rad=cal.delta_orient_rad
        )

    def move_covariance_d_theta(
        self, cal: MoveCalibration, *, min_distance_m: float = 1e-3
    ) -> np.ndarray:
        """2x2 covariance of [d, θ] of one move, for the covariance update of eq. 2.5.

        Eq. 2.5 propagates a move as a distance d along a direction θ with
        J = [[cos θ, −d sin θ], [sin θ, d cos θ]]. The calibration instead gives
        a forward/lateral covariance, so this is a small-angle approximation: a
        lateral offset l at distance d is a direction error l/d, so

            Cdd = var_fwd,   Cdθ = covar_fwd_lat / d,   Cθθ = var_lat / d²,

        with d = max(|mean fwd|, min_distance_m). Then J C Jᵀ reproduces the
        calibrated forward and lateral variances. The calibration measured where
        each move ended, so a heading drift during the move is in var_lat already;
        the heading it leaves (var_orient) moves nothing, as the compass reads the
        next heading afresh. For rotations, whose d is a millimetre or so, the
        clamp keeps Cθθ finite; the compass's noise is the caller's to add.
        """
        d_m = max(abs(cal.delta_fwd_m), min_distance_m)
        c_dd = cal.var_fwd_m2
        c_dt = cal.covar_fwd_lat_m2 / d_m
        c_tt = cal.var_lat_m2 / (d_m * d_m)
        return np.array([[c_dd, c_dt], [c_dt, c_tt]], dtype=np.float64)


def default_robot_file() -> Path:
    """Path of ``deploy/robots/default.toml`` (robot platform 2 of the thesis)."""
    # Found through the package's location rather than imported: robot_core
    # must not import deploy (docs/architecture.md, layering), it only reads its data file.
    return Path(__file__).resolve().parent.parent / "deploy" / "robots" / "default.toml"


def _section(table: dict[str, Any], dotted: str) -> dict[str, Any]:
    node: Any = table
    for part in dotted.split("."):
        if not isinstance(node, dict) or part not in node:
            raise ValueError(f"robot file: missing section [{dotted}]")
        node = node[part]
    if not isinstance(node, dict):
        raise ValueError(f"robot file: [{dotted}] must be a table")
    return node


def _number(table: dict[str, Any], section: str, key: str, *, positive: bool = False) -> float:
    node = _section(table, section)
    if key not in node:
        raise ValueError(f"robot file: missing key {section}.{key}")
    value = node[key]
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ValueError(f"robot file: {section}.{key} must be a finite number, got {value!r}")
    if positive and value <= 0:
        raise ValueError(f"robot file: {section}.{key} must be > 0, got {value!r}")
    return float(value)


def _integer(table: dict[str, Any], section: str, key: str) -> int:
    value = _number(table, section, key, positive=True)
    if value != int(value):
        raise ValueError(f"robot file: {section}.{key} must be an integer, got {value!r}")
    return int(value)


def _calibration(table: dict[str, Any], section: str) -> MoveCalibration:
    def mm(key: str) -> float:
        return _number(table, section, key) / MM_PER_M

    def mm2(key: str) -> float:
        return _number(table, section, key) / (MM_PER_M * MM_PER_M)

    return MoveCalibration(
        delta_orient_rad=_number(table, section, "delta_orient_rad"),
        delta_fwd_m=mm("delta_fwd_mm"),
        delta_lat_m=mm("delta_lat_mm"),
        var_orient_rad2=_number(table, section, "var_orient_rad2"),
        var_fwd_m2=mm2("var_fwd_mm2"),
        var_lat_m2=mm2("var_lat_mm2"),
        covar_fwd_lat_m2=mm2("covar_fwd_lat_mm2"),
    )


def _box(table: dict[str, Any]) -> dict[str, float]:
    """The optional [body] box_*_m keys (robot files older than the camera have none)."""
    body = _section(table, "body")
    sizes: dict[str, float] = {}
    for key in ("box_length_m", "box_width_m", "box_height_m"):
        if key in body:
            sizes[key] = _number(table, "body", key, positive=True)
    return sizes


def _check_covariance(cal: MoveCalibration, what: str) -> None:
    eigenvalues = np.linalg.eigvalsh(cal.cov_fwd_lat_m2)
    if eigenvalues.min() <= 0.0 or cal.var_orient_rad2 < 0.0:
        raise ValueError(f"robot file: covariance of {what} is not positive definite")


def load_robot_file(path: str | Path) -> MotionParams:
    """Read a robot file (TOML, see ``deploy/robots/default.toml``) into MotionParams.

    Raises ValueError naming the first missing or invalid key.
    """
    return parse_robot_file(Path(path).read_text(encoding="utf-8"), source=str(path))


@lru_cache(maxsize=8)
def params_from_text(robot_toml: str) -> MotionParams:
    """parse_robot_file, once per distinct text (it is pure, so caching is safe)."""
    return parse_robot_file(robot_toml)


def parse_robot_file(text: str, *, source: str = "<text>") -> MotionParams:
    """Parse robot-file TOML text (what a ProfitRequest carries to a worker)."""
    try:
        table = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"robot file {source}: {exc}") from exc
    params = MotionParams(
        rotation_left=_calibration(table, "rotation.left"),
        rotation_right=_calibration(table, "rotation.right"),
        base_move=_calibration(table, "forward.base_move"),
        per_us=_calibration(table, "forward.per_us"),
        body_radius_m=_number(table, "body", "radius_m", positive=True),
        wheelbase_m=_number(table, "body", "wheelbase_mm", positive=True) / MM_PER_M,
        max_burst_us=_integer(table, "forward", "max_burst_us"),
        camera_near_m=_number(table, "camera", "near_m", positive=True),
        camera_far_m=_number(table, "camera", "far_m", positive=True),
        camera_fov_rad=_number(table, "camera", "fov_rad", positive=True),
        camera_tilt_rad=_number(table, "camera", "tilt_rad"),
        camera_width_px=_integer(table, "camera", "width_px"),
        camera_height_px=_integer(table, "camera", "height_px"),
        compass_sigma_rad=_number(table, "compass", "sigma_rad"),
        battery_capacity_j=_number(table, "battery", "capacity_j", positive=True),
        battery_rotation_j=_number(table, "battery", "rotation_j"),
        battery_forward_j=_number(table, "battery", "forward_j"),
        battery_idle_j=_number(table, "battery", "idle_j"),
        **_box(table),
    )
    if params.camera_far_m <= params.camera_near_m:
        raise ValueError("robot file: camera.far_m must be greater than camera.near_m")
    if params.compass_sigma_rad < 0.0:
        raise ValueError("robot file: compass.sigma_rad must be >= 0")
    _check_covariance(params.rotation_left, "rotation.left")
    _check_covariance(params.rotation_right, "rotation.right")
    _check_covariance(params.base_move, "forward.base_move")
    # Forward covariances are linear in the burst, so PD at both ends means PD throughout.
    _check_covariance(params.forward_calibration(params.max_burst_us), "the longest forward burst")
    return params
