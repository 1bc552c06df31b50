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

import bisect
import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from agora.robot_core.geometry import Pose, wrap_angle
from agora.robot_core.motion import MotionParams, Move, MoveCalibration
from agora.robot_core.planning.ik_solver import FD_STEP_M, Column, Kinematics, Solver, kinematics, relative
from agora.robot_core.planning.simple import ClearFn, ViewPlan, view_distance_m

LINEAR_MARGIN_M = 0.02
"""Allowance for the non-linearity of the heading drift when screening with the median Jacobian [m].
The drift is ≈ 0.25 rad per metre driven, so across the distance range the linear model is
off by a few millimetres at most."""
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
    kin = kinematics(motion, max_rotation_steps)
    median = relative(motion, Move.forward(motion.burst_for_distance(kin.median_m)))
    bumped = relative(motion, Move.forward(motion.burst_for_distance(kin.median_m + FD_STEP_M)))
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


@dataclass(frozen=True)
class _AllScreens:
    """The screens of every move count, stacked: one array pass screens every choice for many targets."""

    normals: np.ndarray
    supports: np.ndarray
    starts: np.ndarray
    """(choices,) first row of each choice, over all move counts in order."""
    first_choice: tuple[int, ...]
    """Move count → index of its first choice in the stacked order."""


def _stack(screens: tuple[_Screen, ...]) -> _AllScreens:
    rows = 0
    starts: list[np.ndarray] = []
    first_choice: list[int] = []
    choices = 0
    for screen in screens:
        first_choice.append(choices)
        starts.append(screen.starts + rows)
        rows += len(screen.supports)
        choices += len(screen.choices)
    arrays = (np.concatenate([s.normals for s in screens]).reshape(-1, 2),
              np.concatenate([s.supports for s in screens]), np.concatenate(starts).astype(np.intp))
    for array in arrays:
        array.setflags(write=False)
    return _AllScreens(normals=arrays[0], supports=arrays[1], starts=arrays[2], first_choice=tuple(first_choice))


_TABLES: dict[tuple[int, int, int, int], tuple[MotionParams, Kinematics, tuple[_Screen, ...], _AllScreens]] = {}
"""id(motion), ... → (motion, kinematics, screen per move count, all stacked): hashing a MotionParams (a frozen
dataclass of calibrations) for the lru caches cost more than a plan's screening; the motion is kept, so its id
stays its."""


def _tables(motion: MotionParams, max_rotation_steps: int, max_pairs: int,
            max_moves: int) -> tuple[Kinematics, tuple[_Screen, ...], _AllScreens]:
    key = (id(motion), max_rotation_steps, max_pairs, max_moves)
    entry = _TABLES.get(key)
    if entry is None or entry[0] is not motion:
        if len(_TABLES) >= 64:
            _TABLES.clear()
        screens = tuple(_screen(motion, moves, max_pairs, max_rotation_steps) for moves in range(max_moves + 1))
        entry = _TABLES[key] = (motion, kinematics(motion, max_rotation_steps), screens, _stack(screens))
    return entry[1], entry[2], entry[3]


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


PoseTuple = tuple[float, float, float]
"""(x_m, y_m, theta_rad) of a Pose, world frame, theta wrapped."""


def _expected_states(pose: Pose, moves: list[Move], motion: MotionParams,
                     calibrations: dict[Move, MoveCalibration]) -> list[PoseTuple]:
    """(x, y, theta) after each move: motion.expected_pose move by move (Pose.moved's operations, in order),
    with each move's calibration memoised per platform."""
    x, y, theta = pose.x_m, pose.y_m, pose.theta_rad
    states: list[PoseTuple] = []
    for move in moves:
        cal = calibrations.get(move)
        if cal is None:
            cal = calibrations[move] = motion.calibration(move)
        cos_t, sin_t = math.cos(theta), math.sin(theta)
        fwd, lat = cal.delta_fwd_m, cal.delta_lat_m
        x, y = x + fwd * cos_t - lat * sin_t, y + fwd * sin_t + lat * cos_t
        theta = wrap_angle(theta + cal.delta_orient_rad)
        states.append((x, y, theta))
    return states


def _view_error(state: PoseTuple, motion: MotionParams, target_m: tuple[float, float]) -> float:
    x, y, theta = state
    view = view_distance_m(motion)
    return math.hypot(target_m[0] - x - view * math.cos(theta), target_m[1] - y - view * math.sin(theta))


def _forwards_clear(start: PoseTuple, moves: list[Move], states: list[PoseTuple], is_clear: ClearFn) -> bool:
    previous = start
    for move, after in zip(moves, states, strict=True):
        if move.kind == "forward" and not is_clear((previous[0], previous[1]), (after[0], after[1])):
            return False
        previous = after
    return True


Solution = tuple[float, tuple[int, ...], list[float]]
"""(view error [m], rotation choice, forward distances)."""


class AccuratePlanner:
    """plan_view_accurate for many targets from one pose (a ProfitRequest's, issue 28).

    What depends on the pose alone is done once: the start frame, and the screening of every choice of
    rotations of every move count, for all the targets given to :meth:`screen` in one array pass. The
    plans are those of plan_view_accurate, target for target (it is this class with one target).
    """

    def __init__(self, pose: Pose, motion: MotionParams, *, leeway_m: float, is_clear: ClearFn,
                 max_pairs: int = 3, max_iterations: int = 20, max_moves: int = 8,
                 max_rotation_steps: int = 4, max_detour_moves: int = 2) -> None:
        if leeway_m <= 0.0:
            raise ValueError(f"leeway_m must be > 0, got {leeway_m}")
        self.pose, self.motion, self.leeway_m, self.is_clear = pose, motion, leeway_m, is_clear
        self.max_iterations, self.max_moves, self.max_detour_moves = max_iterations, max_moves, max_detour_moves
        self.kin, self.screens, self.all = _tables(motion, max_rotation_steps, max_pairs, max_moves)
        self._cos, self._sin = math.cos(pose.theta_rad), math.sin(pose.theta_rad)
        self._hopeful: dict[tuple[float, float], list[list[int]]] = {}
        self._moves: dict[tuple[int, ...], tuple[Move, ...]] = {}
        self._forwards: dict[int, Move] = {}

    def _frame(self, target_m: tuple[float, float]) -> Column:
        """The target in the start pose's frame, where every chain starts at the origin."""
        dx, dy = target_m[0] - self.pose.x_m, target_m[1] - self.pose.y_m
        return (self._cos * dx + self._sin * dy, -self._sin * dx + self._cos * dy)

    def screen(self, targets_m: Sequence[tuple[float, float]]) -> None:
        """Screen every choice for all these targets at once (one array pass instead of one per move count)."""
        if not targets_m or not len(self.all.starts):
            return
        frames = np.array([self._frame(t) for t in targets_m], dtype=np.float64)
        normals = self.all.normals
        excess = (normals[:, 0] * frames[:, :1] + normals[:, 1] * frames[:, 1:]) - self.all.supports
        hopeful = np.maximum.reduceat(excess, self.all.starts, axis=1) <= self.leeway_m + LINEAR_MARGIN_M
        rows, choices = np.nonzero(hopeful)
        splits = np.searchsorted(rows, np.arange(len(targets_m) + 1)).tolist()
        bounds = self.all.first_choice
        for k, target in enumerate(targets_m):
            # This target's hopeful choices, by move count, as indices into that count's choices.
            chosen = choices[splits[k]:splits[k + 1]].tolist()
            cuts = [bisect.bisect_left(chosen, first) for first in bounds] + [len(chosen)]
            self._hopeful[target] = [[i - bounds[m] for i in chosen[cuts[m]:cuts[m + 1]]] for m in range(len(bounds))]

    def _hopeful_of(self, target_m: tuple[float, float]) -> list[list[int]]:
        hopeful = self._hopeful.get(target_m)
        if hopeful is None:
            self.screen([target_m])
            hopeful = self._hopeful.get(target_m, [[] for _ in self.all.first_choice])
        return hopeful

    def plan(self, target_m: tuple[float, float]) -> ViewPlan | None:
        """plan_view_accurate(pose, target_m, motion, ...) with this planner's pose and settings."""
        target = self._frame(target_m)
        hopeful = self._hopeful_of(target_m)
        solver = Solver(self.motion, self.kin, target, max_iterations=self.max_iterations)
        last_moves = self.max_moves
        for moves in range(self.max_moves + 1):
            if moves > last_moves:
                break
            solutions = self._solutions(moves, target, hopeful, solver)
            if solutions:
                last_moves = min(last_moves, moves + self.max_detour_moves)
            plan = self._first_clear(solutions, target_m)
            if plan is not None:
                return plan
        return None

    def _solutions(self, moves: int, target: Column, hopeful: list[list[int]], solver: Solver) -> list[Solution]:
        """Every choice of ``moves`` moves whose view error is within the leeway, turns first."""
        kin, leeway_m, screen = self.kin, self.leeway_m, self.screens[moves]
        solutions: list[Solution] = []
        for k in screen.turns:
            view = kin.turn_views.get(k)
            if view is None:
                view = kin.turn_views[k] = kin.view(kin.rotations[k])
            error = math.hypot(target[0] - view[0], target[1] - view[1])
            if error <= leeway_m:
                solutions.append((error, (k,), []))
        for i in hopeful[moves]:
            choice = screen.choices[i]
            distances, error = solver.solve(choice, screen.views[i], screen.columns[i])
            if error <= leeway_m:
                solutions.append((error, choice, distances))
        return solutions

    def _plan_moves(self, choice: tuple[int, ...], distances: list[float]) -> list[Move]:
        """The moves of a solution: for each slot its forward burst (burst_for_distance), then its rotations."""
        moves: list[Move] = []
        for slot, k in enumerate(choice):
            if slot:
                moves.append(self._forward(distances[slot - 1]))
            rotations = self._moves.get((k,))
            if rotations is None:
                rotations = self._moves[(k,)] = (Move.rotate(1 if k > 0 else -1),) * abs(k)
            moves += rotations
        return moves

    def _forward(self, distance_m: float) -> Move:
        burst = self.motion.burst_for_distance(distance_m)
        move = self._forwards.get(burst)
        if move is None:
            move = self._forwards[burst] = Move.forward(burst)
        return move

    def _first_clear(self, solutions: list[Solution], target_m: tuple[float, float]) -> ViewPlan | None:
        """is_clear (a map look-up per move) is asked in order of view error, until one passes."""
        start = self.pose.as_tuple()
        for _, choice, distances in sorted(solutions, key=lambda solution: solution[0]):
            moves = self._plan_moves(choice, distances)
            states = _expected_states(self.pose, moves, self.motion, self.kin.calibrations)
            error = _view_error(states[-1] if states else start, self.motion, target_m)
            if error <= self.leeway_m and _forwards_clear(start, moves, states, self.is_clear):
                poses = tuple(Pose(x, y, theta) for x, y, theta in states)
                return ViewPlan(moves=tuple(moves), poses=poses, view_error_m=error)
        return None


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
    return AccuratePlanner(pose, motion, leeway_m=leeway_m, is_clear=is_clear, max_pairs=max_pairs,
                           max_iterations=max_iterations, max_moves=max_moves, max_rotation_steps=max_rotation_steps,
                           max_detour_moves=max_detour_moves).plan(target_m)
