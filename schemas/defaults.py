"""The one definition of each default that several layers share (the thesis's numbers, DESIGN.md).

A mission's settings are read in many places: MissionConfig (``agora run``, ``agora agent --mission``),
RobotConfig (a robot actor), RobotContext (what behaviours read), the wire schemas (Economy,
ProfitRequest), MapGeometry and the command line. Each of them refers to the names here instead of
writing the value out again, so a default cannot drift between them; ``tests/deploy/test_defaults.py``
checks that every one of them still agrees with this module. A leaf: it imports nothing.
"""

from __future__ import annotations

from typing import Final

MISSION = "sim"
"""The mission's name: the key prefix ``agora/{mission}`` every actor of it uses."""

# The market (2.2.1, 3.2.2, 4.2.4, 4.2.5): schemas.compute.Economy.
KM = 1.0
"""Map revenue per cell."""
EMAX = 40.0
"""Maximum error magnitude the aggregator pays for [cells^2] (3.2.2)."""
KE = 2.0
"""Cost per cells^2 of added localisation error."""
KB = 50.0
"""Cost per full battery."""
KT = 1.0
"""Cost per iteration (tick)."""
KS = 0.1
"""Share of local-area revenue owed to the wide-area target that led there (4.2.5)."""

# Maps (2.2.4, table 2.1): robot_core.local_map.MapGeometry.
ENV_CELLS = 504
"""Side of the square environment [cells] (about 10 m)."""
LOCAL_CELLS = 84
"""Side of a local map [cells]."""
STEP_CELLS = 28
"""Spacing of the local-map grid [cells]."""
TARGET_CELLS = 14
"""Side of a local-area exploration target [cells]."""
CELL_M = 0.02
"""Side of one occupancy cell [m]."""

# How a robot explores (4.2.4, 4.2.5, 5.2.2).
PLANNER: Final = "accurate"
"""Planner that drives to exploration targets, and whose plans value them: the thesis's kinematics module
(4.2.4). Others: ``hill_climbing``, ``simple``."""
EXPLORED_THRESHOLD = 0.9
"""Fraction mapped at which a local-area target counts as explored (4.2.4)."""
VIEW_LEEWAY_M = 0.15
"""How close the view centre must come to a local-area target's centre [m] (4.2.4)."""
IDLE_LIMIT = 30
"""A robot with nothing profitable to do for this many iterations stops (0: never)."""
BEHAVIOURS = ("LOCAL_AREA_EXPLORATION", "WIDE_AREA_EXPLORATION", "FOLLOW_PATH", "AVOID_COLLISION")
"""Behaviours every robot has enabled (AVAILABLE always is; collaboration adds its own, 5.2)."""
ROUTES = ("local-maps", "terrain")
"""How WIDE_AREA_EXPLORATION routes to another local map: over the wide-area grid's local maps (4.2.5), or
over the shared map's known free terrain."""
ROUTE: Final = "local-maps"
assert ROUTE == ROUTES[0]
MODES = ("independent", "collaboration")
"""INDEPENDENT: no explicit cooperation; COLLABORATION: coalitions cleared by a Coalition Arbiter (5.2.2)."""
MODE: Final = "independent"
assert MODE == MODES[0]
EXPLORERS = 1
"""In collaboration: explorers a supervisor takes (fig. 3.2 pairs one)."""
PERIOD_S = 0.05
"""A free-running robot's time between iterations [s] (daemons run free, as the thesis's robots did)."""

# The simulated world (4.2.1, 4.2.3).
FLOOR = "office"
"""The floor a mission explores: a generator's name or an image file."""
SENSORS = ("ideal", "camera")
"""What robots sense: ideal footprint scans, or rendered camera frames they classify (4.2.3)."""
SENSOR = SENSORS[0]
