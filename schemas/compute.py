"""Offloadable computation (4.2.2): a profit request is one serialisable value,
its reply another, so a worker's answer is bit-identical to the local one."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal, TypeAlias

import numpy as np

from agora.schemas import checks, defaults
from agora.schemas.codec import message, spec
from agora.schemas.coalition import CoalitionRegion
from agora.schemas.common import PoseData

PlannerName: TypeAlias = Literal["simple", "accurate", "hill_climbing"]
"""The planners that drive to exploration targets (4.2.4); the codec refuses any other name."""
NavigationType: TypeAlias = Literal["simple", "accurate", "hill_climbing", "follow_path"]
"""How a navigation is carried out: one of the planners, or FOLLOW_PATH's replanning."""

@message
@dataclass(frozen=True)
class Economy:
    """Market parameters of a mission (2.2.1, 3.2.2, 4.2.4)."""

    km: float = spec("map revenue per cell", lo=0.0, default=defaults.KM)
    emax: float = spec("maximum error magnitude the aggregator pays for [cells^2]", lo=1e-6, default=defaults.EMAX)
    ke: float = spec("cost per cells^2 of added error", lo=0.0, default=defaults.KE)
    kb: float = spec("cost per unit of battery fraction", lo=0.0, default=defaults.KB)
    kt: float = spec("cost per tick of time", lo=0.0, default=defaults.KT)
    ks: float = spec("share of local-area revenue owed to the wide-area target that led there (4.2.5)",
                     lo=0.0, hi=1.0, default=defaults.KS)


@message
@dataclass(frozen=True)
class ProfitData:
    """Fig. 2.1 ProfitData: what a behaviour expects to earn and spend."""

    gross_profit: float = spec("expected revenue", default=0.0)
    profit_to_attribute: float = spec("share owed to others (expenditure s)", default=0.0)
    resource_cost: float = spec("total resources r = error + battery + time costs", default=0.0)
    time_cost: float = spec("cost of time", default=0.0)
    localisation_error_cost: float = spec("cost of added localisation error", default=0.0)
    battery_cost: float = spec("cost of battery", default=0.0)
    probability_of_success: float = spec("chance to reach the goal", lo=0.0, hi=1.0, default=1.0)


@message
@dataclass(frozen=True)
class NavigationData:
    """Fig. 2.1 NavigationData: where to go and how."""

    destination: PoseData | None = spec("pose to reach, if any", default=None)
    target_point: tuple[float, float] | None = spec("point to observe [m]", default=None)
    navigation_type: NavigationType = spec("planner to use: 'simple', 'accurate' or 'hill_climbing'; or "
                                           "'follow_path'", default="simple")
    leeway_m: float = spec("how close the view centre must get to the target [m]", lo=0.0, default=0.07)
    waypoints_m: list[tuple[float, float]] = spec("the way over known terrain [m], its end included: target_point, "
                                                  "or a place with it in view; empty: straight for it",
                                                  default_factory=list)


@message
@dataclass(frozen=True)
class ProfitRequest:
    """Everything a behaviour's calculate_profit needs, and nothing else."""

    behaviour: str = spec("behaviour name, e.g. LOCAL_AREA_EXPLORATION")
    rid: str = spec("asking robot")
    pose: PoseData = spec("estimated pose")
    cov_xy_m2: np.ndarray = spec("2x2 location covariance [m^2]", dtype="<f8", shape=(2, 2),
                                 check=checks.covariance)
    battery: float = spec("remaining battery fraction", lo=0.0, hi=1.0)
    local_index: tuple[int, int] = spec("index of the robot's local map")
    local_cells: np.ndarray = spec("the robot's local map", dtype="|u1", shape=(None, None))
    robot_toml: str = spec("the robot file (motion calibration, camera, battery) as TOML text")
    others_m: list[tuple[float, float]] = spec("other robots' estimated positions [m]", default_factory=list)
    economy: Economy = spec("market parameters", default_factory=Economy)
    geometry: tuple[int, int, int, int, float] = spec(
        "(env_cells, local_cells, step_cells, target_cells, cell_m)",
        default=(defaults.ENV_CELLS, defaults.LOCAL_CELLS, defaults.STEP_CELLS, defaults.TARGET_CELLS, defaults.CELL_M))
    wide_mapped: np.ndarray | None = spec("(n,n) [j, i] mapped fraction per local map (4.2.5)", dtype="<f4",
                                          shape=(None, None), default=None)
    wide_occupied: np.ndarray | None = spec("(n,n) [j, i] occupied fraction of the mapped cells", dtype="<f4",
                                            shape=(None, None), default=None)
    wide_blocked: np.ndarray | None = spec("(n,n) [j, i] areas reported unreachable", dtype="|b1",
                                           shape=(None, None), default=None)
    wide_terrain: np.ndarray | None = spec("[ty, tx] passable terrain cells: routes follow known free ground; "
                                           "None: routes over local maps", dtype="|b1", shape=(None, None),
                                           default=None)
    wide_unseen: np.ndarray | None = spec("[ty, tx] terrain cells nobody has seen yet: a wide-area target over "
                                          "terrain is reached ground next to them", dtype="|b1",
                                          shape=(None, None), default=None)
    revenue_share: float = spec("share of a local-area target's revenue owed to a wide-area target "
                                "(expenditure s)", lo=0.0, hi=1.0, default=0.0)
    share_area: tuple[float, float, float] | None = spec(
        "the wide-area target's area (centre x, y and side [m]): only local-area targets whose centre lies in "
        "it owe revenue_share; None: every target does", default=None)
    planner: PlannerName = spec("planner that drives to the chosen target (NavigationData.navigation_type): "
                                "'simple', 'accurate' or 'hill_climbing' (4.2.4)", default=defaults.PLANNER)
    estimate_planner: PlannerName = spec("planner whose plan values each target in calculate_profit (the "
                                         "thesis's kinematics module: 'accurate')", default=defaults.PLANNER)
    excluded_targets: list[tuple[int, int, int, int]] = spec(
        "targets (i, j, ti, tj) the robot recently failed to explore; not offered again", default_factory=list)
    explored_threshold: float = spec("fraction mapped at which a target counts as explored", lo=0.0, hi=1.0,
                                     default=defaults.EXPLORED_THRESHOLD)
    supervisor: str = spec("collaboration: the supervisor of this robot's coalition, if it explores in one",
                           default="")
    supervisor_pose: PoseData | None = spec("the supervisor's estimated pose", default=None)
    supervisor_cov_xy_m2: np.ndarray | None = spec("its 2x2 location covariance [m^2]", dtype="<f8", shape=(2, 2),
                                                   default=None, check=checks.covariance)
    supervisor_ready: bool = spec("the supervisor stands at its landmark spot (is_at_destination)", default=False)
    loop_share: float = spec("share of loop-closing revenue owed to the supervisor (the winning bid)", lo=0.0,
                             hi=1.0, default=0.0)
    region: tuple[float, float, float] | None = spec("the coalition's supervision area: centre x, y and side [m]",
                                                     default=None)
    taken_areas: list[CoalitionRegion] = spec("collaboration: the supervision areas of the coalitions there are; "
                                              "SUPERVISION proposes none that crowds one", default_factory=list)
    trail_poses: np.ndarray | None = spec("(N,3) estimated poses of the scans since the last known pose",
                                          dtype="<f8", shape=(None, 3), default=None)
    trail_covs: np.ndarray | None = spec("(N,2,2) their location covariances [m^2]", dtype="<f8",
                                         shape=(None, 2, 2), default=None, check=checks.covariance)
    trail_cells: np.ndarray | None = spec("(N,) cells each of those scans mapped", dtype="<i4", shape=(None,),
                                          default=None)
    view_leeway_m: float = spec("how close the view centre must come to a local-area target's centre [m]",
                                lo=1e-3, hi=1.0, default=defaults.VIEW_LEEWAY_M)


@message
@dataclass(frozen=True)
class ProfitReply:
    """The best option a behaviour found, with its utility (profit / resources)."""

    behaviour: str = spec("behaviour name")
    utility: float = spec("net profit / resources; 0 if nothing is worth doing")
    profit: ProfitData = spec("profit data of the best option", default_factory=ProfitData)
    navigation: NavigationData = spec("navigation data of the best option", default_factory=NavigationData)
    target: tuple[int, int] | None = spec("chosen target (ti, tj) in the local map", default=None)
    evaluated: int = spec("options evaluated", lo=0, default=0)
    worker: str = spec("who computed it ('' = the robot itself)", default="")
    extra: dict[str, float] = field(default_factory=dict, metadata={"doc": "behaviour-specific figures"})
