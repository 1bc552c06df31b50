"""Loop closing with map adjustment (thesis 5.2.3, with the relative localisation of 5.2.1).

An explorer that sees a supervisor whose pose is known corrects its own
location (``corrected_pose``). The thesis then assumes that the offset between
estimate and truth found at the end of the path "has been accumulated
uniformly over the moves made by the robot from an initial known position":
the offset after n moves, o_n, is spread so that pose i of the path moves by
(i / n)·o_n — linearly in **path index**, not in arc length (a rotation step
counts as a move: it adds odometry error too). A path holds one pose per scan
and a robot scans every iteration, so iterations spent standing (a supervisor
at its post) count as steps too; spreading over the moves alone made no
difference to the missions' adjusted error (README, Chapter 5 campaign).

Each adjusted location carries a covariance: the correction's covariance at
the end, growing by one calibrated "adjustment step" covariance (the robot
file's ``[loop_closing]``, learnt by ``agora calibrate-loop`` as 5.2.3 learnt
it from logs) per move back along the path, each step expressed in the frame
of the heading the robot held on that move. The adjusted and the dead-reckoned
estimate of every pose are then combined by their information ("according to
the magnitude of error in each"), which keeps poses near the known start close
to dead reckoning and poses near the end close to the correction. The end
point takes the correction as given.

Only locations are adjusted: headings come from the compass and are kept, as
in the thesis's state (2.2.3). Everything here is pure; randomness comes from
an injected numpy Generator.

A CLOSE_LOOP behaviour uses it like this (``deploy/loop_experiment.py`` does it
end to end against the aggregator's store)::

    loop = parse_loop_params(robot_toml)              # robot_core.loop_params
    seen = ...  # the camera's estimate, or noisy_relative_observation(truth, loop.relative_cov_m2, rng)
    pose, cov = corrected_pose(supervisor_pose, supervisor_cov, seen, loop.relative_cov_m2,
                               heading_rad=compass)
    path = adjust_path(poses_since_known, covs_since_known, pose, cov, step_cov_m2=loop.step_cov_m2)
    redrawn = redraw_local_maps(kept_local_maps, path.by_scan(scan_ids), error_scale=emax)
    offers = [updated_submission(m, rid=rid, seq=next_seq(), emax=emax) for m in redrawn.for_sale]
    # the robot's pose and covariance become path.poses[-1], path.covs_m2[-1]; its working
    # map is redrawn.maps[k] (and is best rebased on the aggregator's map once it has committed)
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from agora.robot_core.geometry import CELL_M, Pose, error_magnitude_cells2, wrap_angle
from agora.robot_core.local_map import LocalMap, SensorReading
from agora.robot_core.loop_params import parse_loop_params
from agora.robot_core.map_keeping import submission_of
from agora.schemas.mapping import LocalMapSubmission


def _cov(value: np.ndarray, what: str) -> np.ndarray:
    cov = np.asarray(value, dtype=np.float64)
    if cov.shape != (2, 2) or not np.all(np.isfinite(cov)):
        raise ValueError(f"{what} must be a finite 2x2 covariance, got shape {cov.shape}")
    if abs(cov[0, 1] - cov[1, 0]) > 1e-9 * max(1.0, float(np.abs(cov).max())):
        raise ValueError(f"{what} must be symmetric")
    if np.linalg.eigvalsh(0.5 * (cov + cov.T)).min() < -1e-15:
        raise ValueError(f"{what} must be positive semi-definite")
    return 0.5 * (cov + cov.T)


def rotation(theta_rad: float) -> np.ndarray:
    """2x2 rotation from a frame at heading theta_rad to the world frame."""
    c, s = math.cos(theta_rad), math.sin(theta_rad)
    return np.array([[c, -s], [s, c]], dtype=np.float64)


# ------------------------------------------------------------ relative localisation (5.2.1)

def relative_pose(observer: Pose, observed: Pose) -> Pose:
    """Where ``observed`` is seen from ``observer``: x forward, y left of the observer [m],
    theta the observed robot's heading relative to the observer's [rad]."""
    dx, dy = observed.x_m - observer.x_m, observed.y_m - observer.y_m
    c, s = math.cos(observer.theta_rad), math.sin(observer.theta_rad)
    return Pose(c * dx + s * dy, -s * dx + c * dy, wrap_angle(observed.theta_rad - observer.theta_rad))


def noisy_relative_observation(true_relative: Pose, cov_m2: np.ndarray, rng: np.random.Generator) -> Pose:
    """A relative observation as the ideal sensor reports it: the true relative location
    plus zero-mean Gaussian noise with ``cov_m2`` (2x2, the observer's frame [m²]).

    The thesis's robots measured the partner's relative location with a covariance
    (5.2.1; the robot file's ``[relative_localisation]``); the relative heading is kept
    exact, the explorer's heading coming from its compass anyway.
    """
    cov = _cov(cov_m2, "cov_m2")
    # Cholesky of a PSD matrix, tolerating a zero covariance (an exact sensor).
    eigvals, eigvecs = np.linalg.eigh(cov)
    noise = eigvecs @ (np.sqrt(np.clip(eigvals, 0.0, None)) * rng.standard_normal(2))
    return Pose(true_relative.x_m + float(noise[0]), true_relative.y_m + float(noise[1]), true_relative.theta_rad)


def corrected_pose(supervisor_pose: Pose, supervisor_cov_m2: np.ndarray, relative_obs: Pose,
                   relative_cov_m2: np.ndarray, *, heading_rad: float | None = None) -> tuple[Pose, np.ndarray]:
    """The explorer's pose from a relative observation of a supervisor (5.2.1, 5.2.3).

    supervisor_pose, supervisor_cov_m2: the supervisor's estimate and its 2x2 location
        covariance [m²] (world frame).
    relative_obs: the supervisor as the explorer saw it (``relative_pose`` convention:
        x forward, y left of the explorer [m], theta its relative heading [rad]).
    relative_cov_m2: 2x2 covariance of the observation in the explorer's frame [m²].
    heading_rad: the explorer's own heading (its compass); default the supervisor's
        heading minus the observed relative heading.
    Returns the explorer's pose and location covariance ``C_s + R C_rel Rᵀ`` (world frame).
    """
    cov_s = _cov(supervisor_cov_m2, "supervisor_cov_m2")
    cov_r = _cov(relative_cov_m2, "relative_cov_m2")
    theta = wrap_angle(supervisor_pose.theta_rad - relative_obs.theta_rad) if heading_rad is None \
        else wrap_angle(heading_rad)
    rot = rotation(theta)
    offset = rot @ np.array([relative_obs.x_m, relative_obs.y_m])
    pose = Pose(supervisor_pose.x_m - float(offset[0]), supervisor_pose.y_m - float(offset[1]), theta)
    cov = cov_s + rot @ cov_r @ rot.T
    return pose, 0.5 * (cov + cov.T)


VIEWS_PER_CLOSE = 5
"""Views of the supervisor an explorer takes, standing still, before it corrects its pose: their
noise is independent, so five views cut the relative-localisation error by about √5 (5.2.1)."""


def correction_cov(supervisor_cov_m2: np.ndarray, relative_cov_m2: np.ndarray, heading_rad: float) -> np.ndarray:
    """Covariance of the pose ``VIEWS_PER_CLOSE`` views of the supervisor give, the explorer facing
    ``heading_rad``: C_s + R C_rel Rᵀ / VIEWS_PER_CLOSE (what ``corrected_pose_from_views`` returns)."""
    rot = rotation(heading_rad)
    rel = np.asarray(relative_cov_m2, dtype=np.float64) / VIEWS_PER_CLOSE
    combined: np.ndarray = np.asarray(supervisor_cov_m2, dtype=np.float64) + rot @ rel @ rot.T
    return combined


WORTH_CLOSING = 0.5
"""A loop close must bring the explorer's error to at most this fraction of what it is."""


def worth_closing(own_cov_m2: np.ndarray, supervisor_cov_m2: np.ndarray, robot_toml: str, *,
                  heading_rad: float, cell_m: float) -> bool:
    """Whether closing the loop on this supervisor now would at least halve the explorer's error.

    The correction's error is the supervisor's plus the views' (``VIEWS_PER_CLOSE`` of them).
    A supervisor nearly as uncertain as the explorer would only move its error onto the
    explorer's path, so a landmark that merely shows up is used only when it is much better.
    """
    relative = parse_loop_params(robot_toml).relative_cov_m2
    after = error_magnitude_cells2(correction_cov(supervisor_cov_m2, relative, heading_rad), cell_m=cell_m)
    return after <= WORTH_CLOSING * error_magnitude_cells2(own_cov_m2, cell_m=cell_m)


def closable_at_emax(supervisor_cov_m2: np.ndarray, robot_toml: str, *, emax_cells2: float, cell_m: float) -> bool:
    """Whether an explorer whose error has reached emax would find this supervisor worth closing on
    (``worth_closing``) from some heading. A supervisor for which this fails is a landmark no partner
    will ever use before its data is refused: standing still for it only wastes the supervisor's time."""
    relative = parse_loop_params(robot_toml).relative_cov_m2
    best = min(error_magnitude_cells2(correction_cov(supervisor_cov_m2, relative, heading), cell_m=cell_m)
               for heading in np.linspace(0.0, math.pi, 8, endpoint=False))
    return best <= WORTH_CLOSING * emax_cells2


@dataclass(frozen=True)
class LandmarkView:
    """One relative observation of the landmark robot, and where the explorer believed it
    stood when it took it (its heading the compass reading of that moment)."""

    relative: Pose
    """The landmark as seen (``relative_pose`` convention)."""
    relative_cov_m2: np.ndarray
    """2x2 covariance of ``relative`` in the explorer's frame [m²]."""
    pose: Pose
    """The explorer's dead-reckoned pose at the view."""


def corrected_pose_from_views(supervisor_pose: Pose, supervisor_cov_m2: np.ndarray, views: list[LandmarkView],
                              now: Pose) -> tuple[Pose, np.ndarray]:
    """The explorer's pose now from several views of one standing supervisor (5.2.1, 5.2.3).

    Each view places the explorer relative to the supervisor (``corrected_pose`` without the
    supervisor's own error); a view taken before the explorer last moved is carried to ``now``
    by the dead-reckoned displacement since (a move or two: millimetres of error, neglected).
    The views' noise is independent, so they are combined by information; the supervisor's
    error is common to all of them and is added once: ``C_s + (Σ (R C_i Rᵀ)⁻¹)⁻¹``.
    One view gives exactly ``corrected_pose``. The heading is ``now``'s (the compass).
    """
    if not views:
        raise ValueError("at least one view of the supervisor is needed")
    cov_s = _cov(supervisor_cov_m2, "supervisor_cov_m2")
    zero = np.zeros((2, 2))
    placed_views: list[tuple[np.ndarray, np.ndarray]] = []
    for view in views:
        placed, placed_cov = corrected_pose(supervisor_pose, zero, view.relative, view.relative_cov_m2,
                                            heading_rad=view.pose.theta_rad)
        here = np.array([placed.x_m + now.x_m - view.pose.x_m, placed.y_m + now.y_m - view.pose.y_m])
        placed_views.append((here, placed_cov))
    mean, cov = placed_views[0]
    for here, placed_cov in placed_views[1:]:
        mean, cov = fuse(mean, cov, here, placed_cov)
    total = cov_s + cov
    return Pose(float(mean[0]), float(mean[1]), wrap_angle(now.theta_rad)), 0.5 * (total + total.T)


# ------------------------------------------------------------ adjusting a path (5.2.3)

def fuse(mean_a: np.ndarray, cov_a: np.ndarray, mean_b: np.ndarray, cov_b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Information-weighted combination of two estimates of one location.

    Returns ``(mean, cov)`` with cov = (A⁻¹ + B⁻¹)⁻¹ and mean = cov (A⁻¹ a + B⁻¹ b),
    computed as a Kalman update so a zero covariance (an exact estimate) is allowed.
    """
    a, b = np.asarray(mean_a, dtype=np.float64), np.asarray(mean_b, dtype=np.float64)
    cov_a, cov_b = np.asarray(cov_a, dtype=np.float64), np.asarray(cov_b, dtype=np.float64)
    total = cov_a + cov_b
    if abs(np.linalg.det(total)) < 1e-30:
        return a.copy(), cov_a.copy()  # both exact: keep the first
    gain = cov_a @ np.linalg.inv(total)
    mean = a + gain @ (b - a)
    cov = cov_a - gain @ cov_a
    return mean, 0.5 * (cov + cov.T)


@dataclass(frozen=True)
class AdjustedPath:
    """A path after closing the loop: one adjusted pose and covariance per input pose."""

    poses: list[Pose]
    """Adjusted poses, the first the last known pose, the last the correction."""
    covs_m2: list[np.ndarray]
    """2x2 location covariance of each adjusted pose [m²]."""
    shift_m: list[tuple[float, float]]
    """How far each pose moved (x, y) [m]."""

    def error_cells2(self, *, cell_m: float = CELL_M) -> list[float]:
        """Error magnitude of every adjusted pose [cells²] (3.2.2)."""
        return [error_magnitude_cells2(c, cell_m=cell_m) for c in self.covs_m2]

    def by_scan(self, scan_ids: list[int], *, cell_m: float = CELL_M) -> dict[int, tuple[Pose, float]]:
        """scan id → (adjusted pose, error [cells²]), scan_ids[i] the scan taken at pose i;
        what ``redraw_local_maps`` takes."""
        if len(scan_ids) != len(self.poses):
            raise ValueError(f"{len(scan_ids)} scan ids for {len(self.poses)} poses")
        return {int(s): (p, e) for s, p, e in zip(scan_ids, self.poses, self.error_cells2(cell_m=cell_m), strict=True)}


def adjust_path(poses: list[Pose], covs_m2: list[np.ndarray], corrected: Pose, corrected_cov_m2: np.ndarray,
                *, step_cov_m2: np.ndarray) -> AdjustedPath:
    """Spread the end-point correction uniformly along a path and fuse (5.2.3).

    poses: dead-reckoned poses since the last known pose; poses[0] is that pose,
        poses[-1] the one being corrected (n = len(poses) - 1 moves).
    covs_m2: their 2x2 dead-reckoning location covariances [m²]; covs_m2[0] is the
        covariance at the last known pose.
    corrected, corrected_cov_m2: the end pose from ``corrected_pose`` and its covariance.
    step_cov_m2: 2x2 covariance of the adjustment error added per move back along the
        path, in the frame of the heading during that move (x along it) [m²]; the
        robot file's ``[loop_closing]`` (``parse_loop_params``).
    Pose i moves by (i/n)·(corrected − poses[-1]) (linear in path index); its
    adjusted covariance is corrected_cov + Σ over the moves after it of R S Rᵀ, and
    it is fused with its dead-reckoned estimate by information. The end takes the
    correction as given; headings are kept.
    """
    if not poses:
        raise ValueError("poses must hold at least the last known pose")
    if len(covs_m2) != len(poses):
        raise ValueError(f"covs_m2 has {len(covs_m2)} entries for {len(poses)} poses")
    covs = [_cov(c, f"covs_m2[{i}]") for i, c in enumerate(covs_m2)]
    end_cov = _cov(corrected_cov_m2, "corrected_cov_m2")
    step = _cov(step_cov_m2, "step_cov_m2")
    n = len(poses) - 1
    if n == 0:
        return AdjustedPath(poses=[Pose(corrected.x_m, corrected.y_m, poses[0].theta_rad)], covs_m2=[end_cov],
                            shift_m=[(corrected.x_m - poses[0].x_m, corrected.y_m - poses[0].y_m)])
    offset = np.array([corrected.x_m - poses[-1].x_m, corrected.y_m - poses[-1].y_m])
    # Adjusted covariance of pose i: the correction's, plus one step per move after i.
    adjusted_covs = [end_cov] * (n + 1)
    running = end_cov
    for i in range(n - 1, -1, -1):
        rot = rotation(poses[i].theta_rad)  # the heading held during move i -> i+1
        running = running + rot @ step @ rot.T
        adjusted_covs[i] = running
    out_poses: list[Pose] = []
    out_covs: list[np.ndarray] = []
    shifts: list[tuple[float, float]] = []
    for i, pose in enumerate(poses):
        estimate = np.array([pose.x_m, pose.y_m])
        if i == n:
            mean, cov = np.array([corrected.x_m, corrected.y_m]), end_cov
        else:
            mean, cov = fuse(estimate + (i / n) * offset, adjusted_covs[i], estimate, covs[i])
        out_poses.append(Pose(float(mean[0]), float(mean[1]), pose.theta_rad))
        out_covs.append(cov)
        shifts.append((float(mean[0] - pose.x_m), float(mean[1] - pose.y_m)))
    return AdjustedPath(poses=out_poses, covs_m2=out_covs, shift_m=shifts)


def spread_exact(poses: list[Pose], true_end: Pose) -> list[Pose]:
    """The thesis's naive training assumption (5.2.3): the end offset is known exactly and
    pose i moves by (i/n) of it, without any fusion. Used to learn ``step_cov_m2``."""
    n = len(poses) - 1
    if n <= 0:
        return [Pose(true_end.x_m, true_end.y_m, poses[0].theta_rad)] if poses else []
    dx, dy = true_end.x_m - poses[-1].x_m, true_end.y_m - poses[-1].y_m
    return [Pose(p.x_m + dx * i / n, p.y_m + dy * i / n, p.theta_rad) for i, p in enumerate(poses)]


def step_errors(adjusted: list[Pose], true: list[Pose]) -> np.ndarray:
    """The per-move change of the adjustment error, back along the path (fig. 5.7).

    For every pair of poses (i−1, i): (r_{i−1} − r_i), r the adjusted-minus-true
    offset, rotated into the frame of the heading held during move i−1 → i
    (x along it). Returns an (n, 2) array [m]; its covariance is ``step_cov_m2``.
    The thesis aligns the frame with the vector from l_{i−1} to l_i; a rotation step
    moves the robot a millimetre or two, which gives that vector no useful direction,
    so the heading (which a forward move follows) stands in for it.
    """
    if len(adjusted) != len(true):
        raise ValueError(f"{len(adjusted)} adjusted poses for {len(true)} true ones")
    out = np.zeros((max(len(adjusted) - 1, 0), 2))
    for i in range(1, len(adjusted)):
        r_prev = np.array([adjusted[i - 1].x_m - true[i - 1].x_m, adjusted[i - 1].y_m - true[i - 1].y_m])
        r_here = np.array([adjusted[i].x_m - true[i].x_m, adjusted[i].y_m - true[i].y_m])
        out[i - 1] = rotation(adjusted[i - 1].theta_rad).T @ (r_prev - r_here)
    return out


# ------------------------------------------------------------ redrawing local maps (2.2.4, 5.2.3)

@dataclass(frozen=True)
class Redrawn:
    """Local maps redrawn with adjusted scan poses."""

    maps: list[LocalMap]
    """One per input local map, in order (new objects; the inputs are left as they were)."""
    changed: list[tuple[int, int]]
    """Indices of the local maps holding at least one adjusted reading."""
    for_sale: list[LocalMap]
    """The changed maps drawn from their readings alone, on an unmapped base: what to
    submit again (``updated_submission``). A working map's base holds what the robot
    copied from the aggregator and carried over from the map before, including its own
    unadjusted data, which must not go back with the update."""


def redraw_local_maps(local_maps: list[LocalMap], adjusted: dict[int, tuple[Pose, float]], *,
                      error_scale: float) -> Redrawn:
    """Redraw every local map whose readings were taken from adjusted poses.

    adjusted: scan id → (adjusted pose, its error magnitude [cells²]); readings whose
        scan id is not in it keep their pose and error.
    error_scale: the error [cells²] mapped to the top cell level (emax).
    A local map's base (what it synced from the aggregator, and what it carried over
    from the map before it) is kept as it is: only the robot's readings move.
    """
    maps: list[LocalMap] = []
    changed: list[tuple[int, int]] = []
    for_sale: list[LocalMap] = []
    for local in local_maps:
        readings: list[SensorReading] = []
        touched = False
        for reading in local.readings:
            if reading.scan_id in adjusted:
                pose, error = adjusted[reading.scan_id]
                if not (math.isfinite(error) and error >= 0.0):
                    raise ValueError(f"scan {reading.scan_id}: error must be a finite number >= 0, got {error}")
                reading = replace(reading, pose=pose, error_cells2=float(error))
                touched = True
            readings.append(reading)
        copy = LocalMap(geometry=local.geometry, index=local.index, base=local.base.copy(),
                        grid=local.grid.copy(), readings=list(local.readings))
        copy._error_scale = local._error_scale  # so a later rebase redraws as the original would
        if touched:
            copy.redraw(error_scale=error_scale, readings=readings)
            changed.append(local.index)
            own = LocalMap.empty(local.geometry, local.index)
            own.redraw(error_scale=error_scale, readings=readings)
            for_sale.append(own)
        maps.append(copy)
    return Redrawn(maps=maps, changed=changed, for_sale=for_sale)


def updated_submission(local_map: LocalMap, *, rid: str, seq: int, emax: float) -> LocalMapSubmission | None:
    """A redrawn local map offered as ``updated`` (5.2.3): the aggregator wipes the robot's
    earlier submissions carrying these scans, takes their revenue back and buys this."""
    submission = submission_of(local_map, rid=rid, seq=seq, emax=emax)
    return None if submission is None else replace(submission, updated=True)
