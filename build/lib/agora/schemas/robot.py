"""What robots publish about themselves: state and driver readings."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from agora.schemas.codec import message, spec
from agora.schemas.common import PoseData


@message
@dataclass(frozen=True)
class RobotState:
    """A robot's own view of itself, published every iteration (2.2.3)."""

    rid: str = spec("robot id")
    tick: int = spec("iteration number", lo=0)
    pose: PoseData = spec("estimated pose (dead reckoning)")
    cov_xy_m2: np.ndarray = spec("2x2 location covariance [m^2]", dtype="<f8", shape=(2, 2))
    error_cells2: float = spec("error magnitude: 1-sigma ellipse area / pi [cells^2]", lo=0.0)
    behaviour: str = spec("current behaviour at the top of the stack")
    target: tuple[float, float] | None = spec("current target point [m], if any", default=None)
    is_at_destination: bool = spec("standing at its destination", default=False)
    coalition: str | None = spec("coalition id, if in one", default=None)
    battery: float = spec("remaining battery fraction", lo=0.0, hi=1.0, default=1.0)
    revenue: float = spec("revenue earned so far", default=0.0)
    moves: int = spec("moves made so far", lo=0, default=0)
    plan_m: list[tuple[float, float]] = spec("the path it is following [m], if any", default_factory=list)
    stopped: bool = spec("the robot has stopped for good", default=False)
    stop_reason: str = spec("why it stopped", default="")


@message
@dataclass(frozen=True)
class TruePose:
    """Ground truth for metrics and viewing only; robots never read it."""

    rid: str = spec("robot id")
    tick: int = spec("tick", lo=0)
    pose: PoseData = spec("true pose")


@message
@dataclass(frozen=True)
class FootprintScan:
    """One reading of the ideal footprint sensor, in the robot frame."""

    rid: str = spec("robot id")
    tick: int = spec("tick", lo=0)
    scan_id: int = spec("unique scan id", lo=0)
    points_robot_m: np.ndarray = spec("(N,2) sample points, x forward, y left [m]", dtype="<f4", shape=(None, 2))
    occupied: np.ndarray = spec("(N,) occupancy of each point", dtype="|b1", shape=(None,))


@message
@dataclass(frozen=True)
class CameraFrame:
    """One camera image (4.2.3): what the robot turns into a footprint scan with its classifier."""

    rid: str = spec("robot id")
    tick: int = spec("tick", lo=0)
    scan_id: int = spec("unique scan id (the scan made from this frame carries it)", lo=0)
    rgb: np.ndarray = spec("(H,W,3) image, row 0 at the top", dtype="|u1", shape=(None, None, 3))


@message
@dataclass(frozen=True)
class RobotSighting:
    """Another robot seen by the camera (5.2.1): where it stands relative to the observer."""

    rid: str = spec("the robot seen")
    x_m: float = spec("its position ahead of the observer [m]")
    y_m: float = spec("its position to the observer's left [m]")
    theta_rad: float = spec("its heading relative to the observer's [rad]", lo=-7.0, hi=7.0)
    cov_xy_m2: np.ndarray | None = spec("2x2 covariance of (x, y) in the observer's frame [m^2], when the "
                                        "observation gives one (the vision detector); None: the robot file's "
                                        "[relative_localisation]", dtype="<f8", shape=(2, 2), default=None)


@message
@dataclass(frozen=True)
class LoopCloseReport:
    """A robot closed its loop on a supervisor (5.2.3), for the recorder."""

    rid: str = spec("the explorer")
    tick: int = spec("tick of the loop close", lo=0)
    supervisor: str = spec("the landmark robot")
    error_before_cells2: float = spec("error magnitude before [cells^2]", lo=0.0)
    error_after_cells2: float = spec("error magnitude after [cells^2]", lo=0.0)
    scans: int = spec("scans adjusted", lo=0)
    maps: int = spec("local maps resubmitted as updated", lo=0)
    path_before_m: list[tuple[float, float]] = spec("the path as dead-reckoned [m]", default_factory=list)
    path_after_m: list[tuple[float, float]] = spec("the path after adjustment [m]", default_factory=list)


@message
@dataclass(frozen=True)
class CompassReading:
    """A heading from the compass."""

    rid: str = spec("robot id")
    tick: int = spec("tick", lo=0)
    theta_rad: float = spec("measured heading [rad]", lo=-7.0, hi=7.0)


@message
@dataclass(frozen=True)
class OdometryReading:
    """What the motors were told to do in the last move."""

    rid: str = spec("robot id")
    tick: int = spec("tick", lo=0)
    kind: str = spec("'rotate', 'forward' or 'none'")
    direction: int = spec("+1 left, -1 right, 0 forward", lo=-1, hi=1)
    burst_us: int = spec("forward motor burst [us]", lo=0)
    contact: bool = spec("the bumper touched something", default=False)
