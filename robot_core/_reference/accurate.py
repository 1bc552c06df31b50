"""Accurate view planning by inverse kinematics (thesis 4.2.4, figs. 4.9–4.10).

A low-cost robot can only rotate in fixed steps (≈ 0.836 rad) and drive
forward in bursts of 58–220 mm, so bringing the centre of its view within a
leeway of a target is a small inverse-kinematics problem: the rotations are
the discrete "joints", the forward distances the continuous "link lengths".
Following fig. 4.10, a plan is a rotation and then n (forward, rotation)
pairs, n = 0, 1, 2, 3::

    R(k0)  F(d1) R(k1)  F(d2) R(k2)  ...  F(dn) R(kn)

For every choice of rotation counts k (whole steps, left positive) the
forward distances d are solved by the Jacobian-inverse iteration: the 2×n
Jacobian of the final view centre (x, y) with respect to d is built by finite
differences, its damped pseudo-inverse (for n = 1, of the 2×1 Jacobian: a
least-squares step) applied to the view error, and d kept within the robot's
feasible range [shortest, longest forward move], until d converges. The plan with the fewest moves wins (ties:
the smaller view error): choices are tried in order of their move count
n + Σ|ki|, and the search ends at the first count that has a feasible plan
whose forward moves are all clear.

Speed. A move is rigid in the robot's frame (its calibration is a forward,
lateral and heading change), so each move's effect is measured from the
origin through ``motion.expected_pose`` and composed with float arithmetic,
and the problem is solved in the start pose's frame. There, the first
iteration (every distance at the median, fig. 4.10's MEDIAN_POSSIBLE_DIST)
depends on neither the pose nor the target, so it is computed once per robot
platform; a call screens all choices of a move count with one matrix product,
skipping those whose linearised reach (a polygon of view centres) misses the
target by more than the leeway plus a margin for the heading drift's
non-linearity: the choices whose rotations point away from the target.

The returned plan is rebuilt move by move through ``motion.expected_pose``
with the actual integer bursts, so it is exactly what the robot's dead
reckoning will predict, and each of its forward moves passes ``is_clear``
(rotations turn on the spot and are not checked, as in the simple planner).

Deviation from fig. 4.10: the thesis's loop stops as soon as the error is
below the leeway; here it runs until the distances converge, so that plans
with the same number of moves can be compared by how well they centre the view.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from agora.robot_core.geometry import Pose
from agora.robot_core.motion import MotionParams, Move
from agora.robot_core.planning.simple import ClearFn, ViewPlan, view_distance_m

State = tuple[float, float, float]
"""(x_m, y_m, theta_rad) in the start pose's frame; theta is not wrapped."""
Rel = tuple[float, float, float]
"""A move's (forward_m, lateral_m, dtheta_rad) in the frame of the pose it starts from."""
Column = tuple[float, float]
"""d(view centre)/d(distance) of one forward move."""

_ORIGIN = Pose(0.0, 0.0, 0.0)
FD_STEP_M = 0.005
"""Finite-difference step of a forward distance [m] (≈ 15 000 µs of burst)."""
LINEAR_MARGIN_M = 0.02
"""Allowance for the non-linearity of the heading drift when screening with the median Jacobian [m].
The drift is ≈ 0.25 rad per metre driven, so across the distance range the linear model is
off by a few millimetres at most."""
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


def _relative(motion: MotionParams, move: Move, times: int = 1) -> Rel:
    """The effect of ``times`` repetitions of ``move`` from the origin, through expected_pose."""
    pose = _ORIGIN
    for _ in range(times):
        pose = motion.expected_pose(pose, move)
    return pose.as_tuple()


def _compose(state: State, rel: Rel) -> State:
    # Exactly Pose.moved, without wrapping or allocating a Pose.
    x, y, theta = state
    fwd, lat, dtheta = rel
    c, s = math.cos(theta), math.sin(theta)
    return (x + fwd * c - lat * s, y + fwd * s + lat * c, theta + dtheta)


@dataclass(frozen=True)
class _Kinematics:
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

    def chain(self, choice: tuple[int, ...], forwards: list[Rel]) -> State:
        """Pose after the rotations ``choice`` interleaved with ``forwards``, from the origin."""
        state: State = (0.0, 0.0, 0.0)
        for slot, k in enumerate(choice):
            if slot:
                state = _compose(state, forwards[slot - 1])
            if k:
                state = _compose(state, self.rotations[k])
        return state

    def view(self, state: State) -> Column:
        return (state[0] + self.view_m * math.cos(state[2]), state[1] + self.view_m * math.sin(state[2]))


@lru_cache(maxsize=8)
def _kinematics(motion: MotionParams, max_rotation_steps: int) -> _Kinematics:
    rotations = {0: (0.0, 0.0, 0.0)}
    for k in range(1, max_rotation_steps + 1):
        rotations[k] = _relative(motion, Move.rotate(1), k)
        rotations[-k] = _relative(motion, Move.rotate(-1), k)
    lo = motion.forward_calibration(0).delta_fwd_m
    hi = motion.forward_calibration(motion.max_burst_us).delta_fwd_m
    return _Kinematics(rotations=rotations, lo_m=lo, hi_m=hi, median_m=0.5 * (lo + hi),
                       view_m=view_distance_m(motion), linear_forward=_linear_forward(motion))


def _linear_forward(motion: MotionParams) -> tuple[Rel, Rel] | None:
    """The forward moves' effect as base + burst·slope, if expected_pose confirms it is linear."""
    top = motion.max_burst_us
    base = _relative(motion, Move.forward(0))
    end = _relative(motion, Move.forward(top))
    slope = tuple((e - b) / top for b, e in zip(base, end))
    for burst in (top // 4, top // 2, (3 * top) // 4, top - 1):
        measured = _relative(motion, Move.forward(burst))
        if any(abs(m - (b + burst * k)) > 1e-12 for m, b, k in zip(measured, base, slope)):
            return None
    return base, (slope[0], slope[1], slope[2])


def _rotation_choices(moves: int, max_pairs: int, max_rotation_steps: int) -> Iterator[tuple[int, ...]]:
    """Every rotation-count vector (k0, ..., kn), n ≤ max_pairs, |ki| ≤ max, with n + Σ|ki| = moves."""

    def fill(prefix: tuple[int, ...], slots: int, left: int) -> Iterator[tuple[int, ...]]:
        if slots == 0:
            if left == 0:
                yield prefix
            return
        for size in range(min(left, max_rotation_steps) + 1):
            for k in ((size, -size) if size else (0,)):
                yield from fill(prefix + (k,), slots - 1, left - size)

    for pairs in range(min(max_pairs, moves) + 1):
        yield from fill((), pairs + 1, moves - pairs)


@dataclass(frozen=True)
class _Screen:
    """The first iteration of every choice with one move count, in the start pose's frame."""

    turns: tuple[int, ...]
    """The rotation-only choices (n = 0): k0."""
    choices: tuple[tuple[int, ...], ...]
    """The choices with forward moves (n ≥ 1)."""
    views: tuple[Column, ...]
    """View centre of each choice with every distance at the median."""
    columns: tuple[tuple[Column, ...], ...]
    """Finite-difference Jacobian of each choice there."""
    normals: np.ndarray
    """(R, 2) unit directions bounding each choice's linearised reach."""
    supports: np.ndarray
    """(R,) how far along its direction each reach extends."""
    starts: np.ndarray
    """(len(choices),) first row of each choice in normals / supports."""


@lru_cache(maxsize=128)
def _screen(motion: MotionParams, moves: int, max_pairs: int, max_rotation_steps: int) -> _Screen:
    kin = _kinematics(motion, max_rotation_steps)
    median = _relative(motion, Move.forward(motion.burst_for_distance(kin.median_m)))
    bumped = _relative(motion, Move.forward(motion.burst_for_distance(kin.median_m + FD_STEP_M)))
    turns: list[int] = []
    choices: list[tuple[int, ...]] = []
    views: list[Column] = []
    all_columns: list[tuple[Column, ...]] = []
    normals: list[Column] = []
    supports: list[float] = []
    starts: list[int] = []
    for choice in _rotation_choices(moves, max_pairs, max_rotation_steps):
        n = len(choice) - 1
        if n == 0:
            turns.append(choice[0])
            continue
        vx, vy = kin.view(kin.chain(choice, [median] * n))
        columns: list[Column] = []
        for j in range(n):
            px, py = kin.view(kin.chain(choice, [bumped if i == j else median for i in range(n)]))
            columns.append(((px - vx) / FD_STEP_M, (py - vy) / FD_STEP_M))
        starts.append(len(normals))
        for wx, wy in _reach_directions(columns):
            # Support of the linear model's reach: the view centre at the median plus the most
            # each distance can add along (wx, wy) within [lo, hi].
            reach = sum(max((wx * gx + wy * gy) * (kin.lo_m - kin.median_m),
                            (wx * gx + wy * gy) * (kin.hi_m - kin.median_m)) for gx, gy in columns)
            normals.append((wx, wy))
            supports.append(wx * vx + wy * vy + reach)
        choices.append(choice)
        views.append((vx, vy))
        all_columns.append(tuple(columns))
    arrays = (np.array(normals, dtype=np.float64).reshape(-1, 2), np.array(supports, dtype=np.float64),
              np.array(starts, dtype=np.intp))
    for array in arrays:
        array.setflags(write=False)  # shared by every call through the cache
    return _Screen(turns=tuple(turns), choices=tuple(choices), views=tuple(views),
                   columns=tuple(all_columns), normals=arrays[0], supports=arrays[1], starts=arrays[2])


def _reach_directions(columns: list[Column]) -> list[Column]:
    """Normals of the sides of the polygon the columns span, and ± their sum's direction.

    A 2-D zonotope's sides are parallel to its generators, so a point beyond
    none of the side normals' supports is inside it; the sum's direction caps
    a flat polygon (parallel columns) at its ends. A point that exceeds a
    support by more than the slack is farther than the slack from the reach:
    a necessary test, so nothing feasible is screened out.
    """
    directions: list[Column] = []
    sx = sy = 0.0
    for gx, gy in columns:
        norm = math.hypot(gx, gy)
        directions += [(-gy / norm, gx / norm), (gy / norm, -gx / norm)]
        sx += gx
        sy += gy
    norm = math.hypot(sx, sy)
    if norm > 1e-9:
        directions += [(sx / norm, sy / norm), (-sx / norm, -sy / norm)]
    return directions


class _Solver:
    """The Jacobian-inverse iteration for one target, in the start pose's frame."""

    def __init__(self, motion: MotionParams, kin: _Kinematics, target: Column, *,
                 max_iterations: int) -> None:
        self.motion = motion
        self.kin = kin
        self.tx, self.ty = target
        self.max_iterations = max_iterations
        self.forwards: dict[int, Rel] = {}

    def _forward(self, distance_m: float) -> Rel:
        burst = self.motion.burst_for_distance(distance_m)
        linear = self.kin.linear_forward
        if linear is not None:
            (f0, l0, t0), (fk, lk, tk) = linear
            return (f0 + burst * fk, l0 + burst * lk, t0 + burst * tk)
        rel = self.forwards.get(burst)
        if rel is None:
            rel = self.forwards[burst] = _relative(self.motion, Move.forward(burst))
        return rel

    def _error(self, choice: tuple[int, ...], distances: list[float]) -> Column:
        vx, vy = self.kin.view(self.kin.chain(choice, [self._forward(d) for d in distances]))
        return (self.tx - vx, self.ty - vy)

    def solve(self, choice: tuple[int, ...], view: Column,
              columns: tuple[Column, ...]) -> tuple[list[float], float]:
        """Forward distances for ``choice`` from its first iteration; and their view error [m]."""
        lo, hi = self.kin.lo_m, self.kin.hi_m
        n = len(choice) - 1
        distances = [self.kin.median_m] * n
        ex, ey = self.tx - view[0], self.ty - view[1]
        error = math.hypot(ex, ey)
        for _ in range(self.max_iterations):
            step = _bounded_step(columns, distances, ex, ey, lo, hi)
            # Clipping to the feasible range can turn a step uphill: halve it until it helps.
            for halving in range(MAX_HALVINGS + 1):
                scale = 0.5 ** halving
                trial = [min(max(d + scale * dd, lo), hi) for d, dd in zip(distances, step)]
                trial_ex, trial_ey = self._error(choice, trial)
                trial_error = math.hypot(trial_ex, trial_ey)
                if trial_error < error:
                    break
            else:
                break
            moved = max(abs(a - b) for a, b in zip(trial, distances))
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


def _bounded_step(columns: tuple[Column, ...], distances: list[float], ex: float, ey: float,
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


def _build_plan(pose: Pose, choice: tuple[int, ...], distances: list[float], motion: MotionParams,
                target_m: tuple[float, float]) -> tuple[list[Move], list[Pose], float]:
    """The actual moves of a solution, their poses through expected_pose, and the view error [m]."""
    moves: list[Move] = []
    poses: list[Pose] = []
    current = pose
    for slot, k in enumerate(choice):
        slot_moves = [Move.rotate(1 if k > 0 else -1)] * abs(k)
        if slot:
            slot_moves.insert(0, Move.forward(motion.burst_for_distance(distances[slot - 1])))
        for move in slot_moves:
            current = motion.expected_pose(current, move)
            moves.append(move)
            poses.append(current)
    view = view_distance_m(motion)
    error = math.hypot(target_m[0] - current.x_m - view * math.cos(current.theta_rad),
                       target_m[1] - current.y_m - view * math.sin(current.theta_rad))
    return moves, poses, error


def _forwards_clear(pose: Pose, moves: list[Move], poses: list[Pose], is_clear: ClearFn) -> bool:
    previous = pose
    for move, after in zip(moves, poses):
        if move.kind == "forward" and not is_clear((previous.x_m, previous.y_m), (after.x_m, after.y_m)):
            return False
        previous = after
    return True


def plan_view_accurate(pose: Pose, target_m: tuple[float, float], motion: MotionParams, *,
                       leeway_m: float, is_clear: ClearFn, max_pairs: int = 3,
                       max_iterations: int = 20, max_moves: int = 8,
                       max_rotation_steps: int = 4, max_detour_moves: int = 2) -> ViewPlan | None:
    """The fewest moves that bring the view centre within ``leeway_m`` of ``target_m`` (fig. 4.10).

    pose: the robot's (estimated) pose.
    target_m: the point to view, world frame [m].
    leeway_m: how far the final view centre may be from the target [m].
    is_clear(start_m, end_m): whether a straight forward move is safe on known terrain.
    max_pairs: most (forward, rotation) pairs after the first rotation (fig. 4.10 shows 2).
    max_iterations: most Jacobian-inverse iterations per choice of rotations.
    max_moves: most moves in a plan (rotation steps and forward moves).
    max_rotation_steps: most rotation steps in a row (4 steps ≈ 190°, a half turn either way).
    max_detour_moves: when every plan with the fewest moves is blocked, how many more moves
        to try before giving up. Going round obstacles is FOLLOW_PATH's job (4.2.4); a view
        plan that needs a long detour is rarely worth it, and searching for one costs
        milliseconds.

    Returns the plan with the fewest moves, ties broken by the smaller view
    error; an empty plan if the view centre is already within the leeway;
    None if no clear plan of at most ``max_moves`` moves exists.
    """
    if leeway_m <= 0.0:
        raise ValueError(f"leeway_m must be > 0, got {leeway_m}")
    kin = _kinematics(motion, max_rotation_steps)
    # The target in the start pose's frame, where every chain starts at the origin.
    dx, dy = target_m[0] - pose.x_m, target_m[1] - pose.y_m
    c, s = math.cos(pose.theta_rad), math.sin(pose.theta_rad)
    target = (c * dx + s * dy, -s * dx + c * dy)
    solver = _Solver(motion, kin, target, max_iterations=max_iterations)
    last_moves = max_moves
    for moves in range(max_moves + 1):
        if moves > last_moves:
            break
        screen = _screen(motion, moves, max_pairs, max_rotation_steps)
        solutions: list[tuple[float, tuple[int, ...], list[float]]] = []
        for k in screen.turns:
            vx, vy = kin.view(kin.rotations[k])
            error = math.hypot(target[0] - vx, target[1] - vy)
            if error <= leeway_m:
                solutions.append((error, (k,), []))
        if screen.choices:
            excess = screen.normals @ np.array(target) - screen.supports
            hopeful = np.maximum.reduceat(excess, screen.starts) <= leeway_m + LINEAR_MARGIN_M
            for i in np.flatnonzero(hopeful):
                choice = screen.choices[i]
                distances, error = solver.solve(choice, screen.views[i], screen.columns[i])
                if error <= leeway_m:
                    solutions.append((error, choice, distances))
        if solutions:
            last_moves = min(last_moves, moves + max_detour_moves)
        # is_clear (a map look-up per move) is asked in order of view error, until one passes.
        for _, choice, distances in sorted(solutions, key=lambda solution: solution[0]):
            plan_moves, poses, error = _build_plan(pose, choice, distances, motion, target_m)
            if error <= leeway_m and _forwards_clear(pose, plan_moves, poses, is_clear):
                return ViewPlan(moves=tuple(plan_moves), poses=tuple(poses), view_error_m=error)
    return None
