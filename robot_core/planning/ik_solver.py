"""The kinematics and the Jacobian-inverse iteration of the accurate view planner (4.2.4, fig. 4.10).

planning.accurate chooses the rotation counts and screens them; this module holds what every plan of
one robot platform shares (each move's effect from the origin, composed with float arithmetic in the
start pose's frame) and the iteration that solves a choice's forward distances. The view centre of a
chain depends only on its rotation choice and integer bursts, not on the target, so it is memoised per
platform (issue 28); the arithmetic is the original's, operation for operation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import lru_cache

from agora.robot_core.geometry import Pose
from agora.robot_core.motion import MotionParams, Move, MoveCalibration
from agora.robot_core.planning.simple import view_distance_m

State = tuple[float, float, float]
"""(x_m, y_m, theta_rad) in the start pose's frame; theta is not wrapped."""
Rel = tuple[float, float, float]
"""A move's (forward_m, lateral_m, dtheta_rad) in the frame of the pose it starts from."""
Column = tuple[float, float]
"""d(view centre)/d(distance) of one forward move."""

_ORIGIN = Pose(0.0, 0.0, 0.0)
FD_STEP_M = 0.005
"""Finite-difference step of a forward distance [m] (≈ 15 000 µs of burst)."""
DAMPING = 2.5e-3
"""Damping of the pseudo-inverse [m²]: near-parallel forward moves must not trade huge opposite steps."""
CONVERGED_M = 1e-5
"""The iteration stops when no distance changes by more than this [m], or the error is below it."""
PROGRESS_M = 1e-4
"""... or when an iteration improves the view error by less than this [m]: a tenth of a
millimetre cannot matter to a camera footprint of 0.22 m, and near-parallel forward moves
or a bound can otherwise make the last fraction of a millimetre take many iterations."""
MAX_HALVINGS = 3
"""A step that does not reduce the error is halved at most this many times."""
_SCALES = tuple(0.5 ** halving for halving in range(MAX_HALVINGS + 1))
"""The step scales tried in turn: the step, then halved MAX_HALVINGS times."""
MAX_MEMO_VIEWS = 200_000
"""Most memoised view centres per platform (a few MB) before the memo starts afresh."""


def relative(motion: MotionParams, move: Move, times: int = 1) -> Rel:
    """The effect of ``times`` repetitions of ``move`` from the origin, through expected_pose."""
    pose = _ORIGIN
    for _ in range(times):
        pose = motion.expected_pose(pose, move)
    return pose.as_tuple()


def compose(state: State, rel: Rel) -> State:
    # Exactly Pose.moved, without wrapping or allocating a Pose.
    x, y, theta = state
    fwd, lat, dtheta = rel
    c, s = math.cos(theta), math.sin(theta)
    return (x + fwd * c - lat * s, y + fwd * s + lat * c, theta + dtheta)


@dataclass(frozen=True)
class Kinematics:
    """What every plan of one robot platform shares."""

    rotations: dict[int, Rel]
    """k → effect of |k| rotation steps (left for k > 0)."""
    lo_m: float
    """Shortest forward move (burst 0)."""
    hi_m: float
    """Longest forward move (max burst)."""
    median_m: float
    """Where every forward distance starts."""
    view_m: float
    """Distance from the robot centre to its view centre."""
    linear_forward: tuple[Rel, Rel] | None
    """(effect of burst 0, change per µs) if a forward move's effect is linear in its burst,
    as the calibration of fig. B.2 makes it; None to measure every burst."""
    views: dict[tuple[tuple[int, ...], tuple[int, ...]], Column] = field(default_factory=dict, compare=False)
    """(choice, bursts) → view centre from the origin: the solver's memo, shared by every target."""
    bursts: dict[float, int] = field(default_factory=dict, compare=False)
    """forward distance → burst_for_distance (distances held at a bound or the median recur)."""
    turn_views: dict[int, Column] = field(default_factory=dict, compare=False)
    """k → view centre after k rotation steps (the moves' own, from the origin)."""
    calibrations: dict[Move, MoveCalibration] = field(default_factory=dict, compare=False)
    """move → motion.calibration(move), for rebuilding plans through expected_pose."""

    def chain(self, choice: tuple[int, ...], forwards: list[Rel]) -> State:
        """Pose after the rotations ``choice`` interleaved with ``forwards``, from the origin."""
        state: State = (0.0, 0.0, 0.0)
        for slot, k in enumerate(choice):
            if slot:
                state = compose(state, forwards[slot - 1])
            if k:
                state = compose(state, self.rotations[k])
        return state

    def view(self, state: State) -> Column:
        return (state[0] + self.view_m * math.cos(state[2]), state[1] + self.view_m * math.sin(state[2]))


@lru_cache(maxsize=8)
def kinematics(motion: MotionParams, max_rotation_steps: int) -> Kinematics:
    rotations = {0: (0.0, 0.0, 0.0)}
    for k in range(1, max_rotation_steps + 1):
        rotations[k] = relative(motion, Move.rotate(1), k)
        rotations[-k] = relative(motion, Move.rotate(-1), k)
    lo = motion.forward_calibration(0).delta_fwd_m
    hi = motion.forward_calibration(motion.max_burst_us).delta_fwd_m
    return Kinematics(rotations=rotations, lo_m=lo, hi_m=hi, median_m=0.5 * (lo + hi),
                       view_m=view_distance_m(motion), linear_forward=linear_forward_of(motion))


def linear_forward_of(motion: MotionParams) -> tuple[Rel, Rel] | None:
    """The forward moves' effect as base + burst·slope, if expected_pose confirms it is linear."""
    top = motion.max_burst_us
    base = relative(motion, Move.forward(0))
    end = relative(motion, Move.forward(top))
    slope = tuple((e - b) / top for b, e in zip(base, end, strict=True))
    for burst in (top // 4, top // 2, (3 * top) // 4, top - 1):
        measured = relative(motion, Move.forward(burst))
        if any(abs(m - (b + burst * k)) > 1e-12 for m, b, k in zip(measured, base, slope, strict=True)):
            return None
    return base, (slope[0], slope[1], slope[2])


class Solver:
    """The Jacobian-inverse iteration for one target, in the start pose's frame."""

    def __init__(self, motion: MotionParams, kin: Kinematics, target: Column, *,
                 max_iterations: int) -> None:
        self.motion = motion
        self.kin = kin
        self.tx, self.ty = target
        self.max_iterations = max_iterations
        self.forwards: dict[int, Rel] = {}
        self._burst_args = (motion.base_move.delta_fwd_m, motion.per_us.delta_fwd_m, motion.max_burst_us)

    def _burst(self, distance_m: float) -> int:
        """motion.burst_for_distance, inlined (the same operations; it runs ~40 times per target)."""
        base_m, slope_m, max_burst = self._burst_args
        shortfall_m = distance_m - base_m
        if shortfall_m <= 0.0:
            return 0
        if slope_m <= 0.0:
            return max_burst
        burst_us = math.ceil(shortfall_m / slope_m)
        if burst_us > 0 and base_m + slope_m * (burst_us - 1) >= distance_m:
            burst_us -= 1
        return int(min(max(burst_us, 0), max_burst))

    def _remember_burst(self, distance_m: float) -> int:
        memo = self.kin.bursts
        if len(memo) >= MAX_MEMO_VIEWS:
            memo.clear()
        burst = memo[distance_m] = self._burst(distance_m)
        return burst

    def _forward(self, burst: int) -> Rel:
        linear = self.kin.linear_forward
        if linear is not None:
            (f0, l0, t0), (fk, lk, tk) = linear
            return (f0 + burst * fk, l0 + burst * lk, t0 + burst * tk)
        rel = self.forwards.get(burst)
        if rel is None:
            rel = self.forwards[burst] = relative(self.motion, Move.forward(burst))
        return rel

    def _error(self, choice: tuple[int, ...], distances: list[float]) -> Column:
        """target − view(chain(choice, forwards of distances)).

        The view centre depends on the choice and the integer bursts alone, not on the
        target, so it is memoised per platform (over half the look-ups of a request repeat
        one: distances held at a bound, the same first steps); chain and compose are
        unrolled, with the same floating-point operations in the same order."""
        memo = self.kin.bursts
        key = (choice, tuple([memo[d] if d in memo else self._remember_burst(d) for d in distances]))
        views = self.kin.views
        view = views.get(key)
        if view is None:
            rotations = self.kin.rotations
            bursts = key[1]
            x = y = theta = 0.0
            for slot, k in enumerate(choice):
                if slot:
                    fwd, lat, dtheta = self._forward(bursts[slot - 1])
                    c, s = math.cos(theta), math.sin(theta)
                    x, y, theta = x + fwd * c - lat * s, y + fwd * s + lat * c, theta + dtheta
                if k:
                    fwd, lat, dtheta = rotations[k]
                    c, s = math.cos(theta), math.sin(theta)
                    x, y, theta = x + fwd * c - lat * s, y + fwd * s + lat * c, theta + dtheta
            view_m = self.kin.view_m
            if len(views) >= MAX_MEMO_VIEWS:
                views.clear()
            view = views[key] = (x + view_m * math.cos(theta), y + view_m * math.sin(theta))
        return (self.tx - view[0], self.ty - view[1])

    def solve(self, choice: tuple[int, ...], view: Column,
              columns: tuple[Column, ...]) -> tuple[list[float], float]:
        """Forward distances for ``choice`` from its first iteration; and their view error [m]."""
        lo, hi = self.kin.lo_m, self.kin.hi_m
        n = len(choice) - 1
        distances = [self.kin.median_m] * n
        ex, ey = self.tx - view[0], self.ty - view[1]
        error = math.hypot(ex, ey)
        for _ in range(self.max_iterations):
            step = bounded_step(columns, distances, ex, ey, lo, hi)
            # Clipping to the feasible range can turn a step uphill: halve it until it helps.
            for scale in _SCALES:
                trial = [min(max(d + scale * dd, lo), hi) for d, dd in zip(distances, step, strict=True)]
                trial_ex, trial_ey = self._error(choice, trial)
                trial_error = math.hypot(trial_ex, trial_ey)
                if trial_error < error:
                    break
            else:
                break
            moved = max([abs(a - b) for a, b in zip(trial, distances, strict=True)])
            progress = error - trial_error
            distances, ex, ey, error = trial, trial_ex, trial_ey, trial_error
            if moved < CONVERGED_M or error < CONVERGED_M or progress < PROGRESS_M:
                break
            fresh: list[Column] = []
            for j in range(n):
                h = FD_STEP_M if distances[j] + FD_STEP_M <= hi else -FD_STEP_M
                bumped = distances.copy()
                bumped[j] += h
                px, py = self._error(choice, bumped)
                fresh.append(((ex - px) / h, (ey - py) / h))
            columns = tuple(fresh)
        return distances, error


def bounded_step(columns: tuple[Column, ...], distances: list[float], ex: float, ey: float,
                  lo: float, hi: float) -> list[float]:
    """Damped pseudo-inverse step Jᵀ(JJᵀ + λI)⁻¹e over the distances not held at a bound.

    A distance at a bound is held there if the error pulls it outwards (the
    gradient test of bound-constrained least squares), or, one at a time, if
    the step of the others would still push it out.
    """
    n = len(columns)
    free = [j for j in range(n)
            if not ((distances[j] <= lo and columns[j][0] * ex + columns[j][1] * ey < 0.0)
                    or (distances[j] >= hi and columns[j][0] * ex + columns[j][1] * ey > 0.0))]
    while free:
        a = c = DAMPING
        b = 0.0
        for j in free:
            gx, gy = columns[j]
            a += gx * gx
            b += gx * gy
            c += gy * gy
        det = a * c - b * b
        zx, zy = (c * ex - b * ey) / det, (a * ey - b * ex) / det
        step = [0.0] * n
        for j in free:
            step[j] = columns[j][0] * zx + columns[j][1] * zy
        outward = [(abs(step[j]), j) for j in free
                   if (distances[j] <= lo and step[j] < 0.0) or (distances[j] >= hi and step[j] > 0.0)]
        if not outward:
            return step
        free.remove(max(outward)[1])
    return [0.0] * n
