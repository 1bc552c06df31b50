"""A robot's part in COLLABORATION mode (5.2.2, 5.2.3): its coalition, its trail, its loop closes.

The robot actor owns one of these. Each iteration it reads the committed
coalitions from the arbiter (``coalitions/view``, which also tells the arbiter
this robot has seen the open proposals), keeps the trail a loop close adjusts
(every scan since the last known pose, and the local maps sold meanwhile), and
closes loops when CLOSE_LOOP sees the supervisor: the pose is corrected from
the sighting, the correction spread along the trail, the maps redrawn and
offered again as ``updated``, so the aggregator replaces the preliminary data.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from agora.agents.runtime import keys
from agora.agents.robot.services import ServiceClient, Unanswered
from agora.robot_core.geometry import Pose, error_magnitude_cells2
from agora.robot_core.local_map import LocalMap
from agora.robot_core.loop_closing import (
    LandmarkView,
    adjust_path,
    corrected_pose_from_views,
    redraw_local_maps,
    updated_submission,
)
from agora.robot_core.loop_params import parse_loop_params
from agora.robot_core.map_keeping import submission_of
from agora.schemas.coalition import Coalition, OpenProposals, ViewRequest
from agora.schemas.mapping import LocalMapSubmission
from agora.schemas.robot import LoopCloseReport, RobotSighting, RobotState

MAX_PATH_POINTS = 200
"""Points of a loop close's path kept for the recorder."""
LEFT_AREA_TICKS = 100
"""An explorer does not bid on a supervision area it left with nothing to do for this many iterations."""


@dataclass
class TrailPoint:
    scan_id: int
    pose: Pose
    cov_xy_m2: np.ndarray
    cells: int


@dataclass(frozen=True)
class ClosedTrail:
    """The trail one loop close adjusted, for the mission's metrics (table 5.2, fig. 5.18)."""

    scan_ids: list[int]
    """Scan of each pose, the first the known pose the trail started from (-1: no scan)."""
    dead_reckoned_m: list[tuple[float, float]]
    adjusted_m: list[tuple[float, float]]
    from_exact_start: bool
    """The trail started at a pose known exactly (the mission's start), as the thesis's
    table 5.2 sequences did; a trail after a loop close starts at the corrected pose."""


@dataclass
class CoalitionMember:
    rid: str
    robot_toml: str
    emax: float
    cell_m: float
    coalition: Coalition | None = None
    view: OpenProposals | None = None
    trail: list[TrailPoint] = field(default_factory=list)
    trail_maps: list[LocalMap] = field(default_factory=list)
    """Local maps handed in since the last known pose (each visit its own map)."""
    seq: int = 0
    """Counter of this robot's arbiter requests."""
    bid_on: set[str] = field(default_factory=set)
    left_areas: dict[tuple[float, float], int] = field(default_factory=dict)
    """Supervision-area centres this robot left as an explorer with nothing to do there, and when."""
    loops: list[LoopCloseReport] = field(default_factory=list)
    """What each loop close did, for the metrics and the recorder."""
    closed_trails: list[ClosedTrail] = field(default_factory=list)
    """The trail of each loop close in ``loops``, whole."""

    def __post_init__(self) -> None:
        params = parse_loop_params(self.robot_toml)
        self.relative_cov_m2 = params.relative_cov_m2
        self.step_cov_m2 = params.step_cov_m2

    # ------------------------------------------------------------ the arbiter

    async def refresh(self, client: ServiceClient, *, considering: bool) -> None:
        """Read the committed coalitions; when ``considering``, the view counts as having seen the proposals."""
        view = await client.ask("coalition_view", keys.coalition_request(self.rid, "view"),
                                ViewRequest(rid=self.rid, considering=considering), expected=OpenProposals,
                                then="keeping the last view")
        if isinstance(view, Unanswered):
            return
        self.view = view
        mine = [c for c in view.coalitions if c.supervisor == self.rid or self.rid in c.members]
        self.coalition = mine[0] if mine else None

    def next_seq(self) -> int:
        self.seq += 1
        return self.seq

    def left_area(self, centre_m: tuple[float, float], tick: int) -> None:
        """This robot found nothing to do in the supervision area around ``centre_m`` and left it."""
        self.left_areas[(float(centre_m[0]), float(centre_m[1]))] = tick

    def areas_to_avoid(self, tick: int) -> list[tuple[float, float]]:
        """Centres of the areas left recently: a new coalition there would find nothing to do either."""
        for centre in [c for c, left in self.left_areas.items() if tick - left > LEFT_AREA_TICKS]:
            del self.left_areas[centre]
        return sorted(self.left_areas)

    def supervisor_state(self, team: dict[str, RobotState]) -> RobotState | None:
        if self.coalition is None or self.coalition.supervisor == self.rid:
            return None
        return team.get(self.coalition.supervisor)

    # ------------------------------------------------------------ the trail

    def start_trail(self, scan_id: int, pose: Pose, cov: np.ndarray) -> None:
        """A known pose: the start, or a loop close. What was before it is settled."""
        self.trail = [TrailPoint(scan_id, pose, np.array(cov, dtype=np.float64), 0)]
        self.trail_maps = []

    def add_scan(self, scan_id: int, pose: Pose, cov: np.ndarray, cells: int) -> None:
        self.trail.append(TrailPoint(scan_id, pose, np.array(cov, dtype=np.float64), int(cells)))

    def handed_in(self, local_map: LocalMap) -> None:
        self.trail_maps.append(local_map)

    def trail_arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        if len(self.trail) < 2:
            return None
        poses = np.array([p.pose.as_tuple() for p in self.trail], dtype=np.float64)
        covs = np.stack([p.cov_xy_m2 for p in self.trail]).astype(np.float64)
        cells = np.array([p.cells for p in self.trail], dtype=np.int32)
        return poses, covs, cells

    # ------------------------------------------------------------ closing the loop (5.2.3)

    def close_loop(self, *, tick: int, views: list[tuple[RobotSighting, Pose]], supervisor: RobotState, pose: Pose,
                   cov: np.ndarray, current: LocalMap, seq: int
                   ) -> tuple[Pose, np.ndarray, LocalMap, list[LocalMapSubmission]]:
        """Correct the pose from the views of the supervisor, adjust the trail and redraw its maps.

        views: each sighting of the supervisor with the robot's estimated pose when it was taken.
        Returns the corrected pose and covariance, the redrawn current local map and
        the submissions for the trail's maps (sequence numbers from ``seq``): ``updated`` for the maps
        already sold, plain for those whose scans were all above emax and so never sold.
        """
        # The vision detector gives each sighting its own covariance (5.2.1); the ideal sensor's use the robot file's.
        landmark_views = [LandmarkView(relative=Pose(s.x_m, s.y_m, s.theta_rad), pose=at,
                                       relative_cov_m2=self.relative_cov_m2 if s.cov_xy_m2 is None
                                       else np.asarray(s.cov_xy_m2)) for s, at in views]
        sup_pose = Pose(supervisor.pose.x_m, supervisor.pose.y_m, supervisor.pose.theta_rad)
        new_pose, new_cov = corrected_pose_from_views(sup_pose, np.asarray(supervisor.cov_xy_m2), landmark_views,
                                                      now=pose)
        poses = [p.pose for p in self.trail]
        covs = [p.cov_xy_m2 for p in self.trail]
        adjusted = adjust_path(poses, covs, new_pose, new_cov, step_cov_m2=self.step_cov_m2)
        by_scan = adjusted.by_scan([p.scan_id for p in self.trail], cell_m=self.cell_m)
        redrawn = redraw_local_maps([*self.trail_maps, current], by_scan, error_scale=self.emax)
        # The sold maps that changed go back as updated; the current one is not sold yet.
        inputs = [*self.trail_maps, current]
        touched = [any(r.scan_id in by_scan for r in m.readings) for m in inputs]
        for_sale = iter(redrawn.for_sale)
        updates: list[LocalMapSubmission] = []
        for i, (local, was_touched) in enumerate(zip(inputs, touched, strict=True)):
            if not was_touched:
                continue
            own = next(for_sale)
            if i == len(inputs) - 1:
                continue
            # Scans taken above emax were never sold: a map with none sold is new data, not an update.
            sold = any(r.error_cells2 <= self.emax for r in local.readings)
            offer = updated_submission if sold else submission_of
            submission = offer(own, rid=self.rid, seq=seq + len(updates), emax=self.emax)
            if submission is not None:
                updates.append(submission)
        before = error_magnitude_cells2(cov, cell_m=self.cell_m)
        after = error_magnitude_cells2(new_cov, cell_m=self.cell_m)
        every = max(1, len(poses) // MAX_PATH_POINTS)
        self.closed_trails.append(ClosedTrail(
            scan_ids=[p.scan_id for p in self.trail], dead_reckoned_m=[(p.x_m, p.y_m) for p in poses],
            adjusted_m=[(p.x_m, p.y_m) for p in adjusted.poses], from_exact_start=not np.any(covs[0])))
        self.loops.append(LoopCloseReport(
            rid=self.rid, tick=tick, supervisor=supervisor.rid, error_before_cells2=before, error_after_cells2=after,
            scans=len(self.trail), maps=len(updates),
            path_before_m=[(p.x_m, p.y_m) for p in poses[::every]],
            path_after_m=[(p.x_m, p.y_m) for p in adjusted.poses[::every]]))
        return new_pose, new_cov, redrawn.maps[-1], updates
