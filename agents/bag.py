"""A mission as a ROS 2 bag in MCAP storage (``mission.mcap``): what ROS 2 tools and Foxglove open.

Topics (frame ``map``, the floor's origin at the map frame's ``origin_m``):

- ``/map`` (``nav_msgs/msg/OccupancyGrid``): the aggregated map, 100 occupied,
  0 free, -1 unknown, rows from the lowest y as ROS stores them;
- ``/ROBOT/pose`` (``geometry_msgs/msg/PoseWithCovarianceStamped``): the
  robot's own estimate with its x-y covariance (heading variance unknown: 0);
- ``/ROBOT/true_pose`` (``geometry_msgs/msg/PoseStamped``): the simulator's truth;
- ``/ROBOT/path`` (``nav_msgs/msg/Path``): the true path so far, with each map;
- ``/tf`` (``tf2_msgs/msg/TFMessage``): ``map`` → ``ROBOT/base_link`` from the estimate;
- ``/metrics/NAME`` (``std_msgs/msg/Float64``): the conductor's figures.

Time is the mission's tick clock: tick ``t`` is ``t`` seconds of bag time
(``TICK_NS``), so a lockstep mission gives the same bag on every run.
"""

from __future__ import annotations

import math
from pathlib import Path
import numpy as np

from agora.agents.cdr import CdrWriter
from agora.agents.ros_messages import datatype, schema_text
from agora.robot_core.cells import is_free, is_occupied

TICK_NS = 1_000_000_000
"""Bag time of one tick [ns]."""
FRAME = "map"


def occupancy_data(cells: np.ndarray) -> np.ndarray:
    """An agora grid ``[iy, ix]`` as OccupancyGrid data: int8, 100 occupied, 0 free, -1 unknown, row-major."""
    grid = np.asarray(cells)
    data = np.full(grid.shape, -1, dtype=np.int8)
    data[is_free(grid)] = 0
    data[is_occupied(grid)] = 100
    return data.reshape(-1)


def _header(w: CdrWriter, tick: int) -> CdrWriter:
    return w.int32(tick).uint32(0).string(FRAME)


def _pose(w: CdrWriter, x_m: float, y_m: float, theta_rad: float) -> CdrWriter:
    """geometry_msgs/Pose: the position, then the heading as a quaternion about z."""
    return w.float64s([x_m, y_m, 0.0, 0.0, 0.0, math.sin(theta_rad / 2), math.cos(theta_rad / 2)])


class MissionBag:
    """Writes one mission's bag; ``close`` finishes the file (its summary and index)."""

    def __init__(self, path: str | Path, *, cell_m: float, origin_m: tuple[float, float] = (0.0, 0.0)) -> None:
        from mcap.writer import Writer

        self.path = Path(path)
        self.cell_m = cell_m
        self.origin_m = origin_m
        self._file = self.path.open("wb")
        self._writer = Writer(self._file)
        self._writer.start(profile="ros2", library="agora")
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self.counts: dict[str, int] = {}
        """Messages written per topic."""
        self.paths: dict[str, list[tuple[int, float, float]]] = {}
        self._closed = False

    def _write(self, topic: str, kind: str, message: CdrWriter, tick: int) -> None:
        if self._closed:
            return
        channel = self._channels.get(topic)
        if channel is None:
            schema = self._schemas.get(kind)
            if schema is None:
                schema = self._schemas[kind] = self._writer.register_schema(
                    datatype(kind), "ros2msg", schema_text(kind).encode())
            channel = self._channels[topic] = self._writer.register_channel(topic, "cdr", schema)
        sequence = self.counts.get(topic, 0)
        self._writer.add_message(channel, log_time=tick * TICK_NS, data=bytes(message), publish_time=tick * TICK_NS,
                                 sequence=sequence)
        self.counts[topic] = sequence + 1

    def _in_map(self, x_m: float, y_m: float) -> tuple[float, float]:
        return x_m + self.origin_m[0], y_m + self.origin_m[1]

    def estimated_pose(self, tick: int, rid: str, *, x_m: float, y_m: float, theta_rad: float,
                       cov_xy_m2: np.ndarray) -> None:
        """``/ROBOT/pose`` and the ``/tf`` of its base link."""
        x, y = self._in_map(x_m, y_m)
        covariance = np.zeros((6, 6))
        covariance[:2, :2] = np.asarray(cov_xy_m2, dtype=np.float64).reshape(2, 2)
        self._write(f"/{rid}/pose", "geometry_msgs/PoseWithCovarianceStamped",
                    _pose(_header(CdrWriter(), tick), x, y, theta_rad).float64s(covariance.reshape(-1)), tick)
        tf = _header(CdrWriter().uint32(1), tick).string(f"{rid}/base_link")
        self._write("/tf", "tf2_msgs/TFMessage", _pose(tf, x, y, theta_rad), tick)  # Transform has Pose's layout

    def true_pose(self, tick: int, rid: str, *, x_m: float, y_m: float, theta_rad: float) -> None:
        x, y = self._in_map(x_m, y_m)
        self._write(f"/{rid}/true_pose", "geometry_msgs/PoseStamped", _pose(_header(CdrWriter(), tick), x, y,
                                                                               theta_rad), tick)
        path = self.paths.setdefault(rid, [])
        if not path or path[-1][1:] != (x, y):
            path.append((tick, x, y))

    def occupancy_map(self, tick: int, cells: np.ndarray) -> None:
        """``/map``, and each robot's true path up to now."""
        grid = np.asarray(cells)
        height, width = grid.shape
        w = _header(CdrWriter(), tick).int32(tick).uint32(0).float32(self.cell_m).uint32(width).uint32(height)
        self._write("/map", "nav_msgs/OccupancyGrid",
                    _pose(w, self.origin_m[0], self.origin_m[1], 0.0).int8_sequence(occupancy_data(grid)), tick)
        for rid, path in sorted(self.paths.items()):
            w = _header(CdrWriter(), tick).uint32(len(path))
            for t, x, y in path:
                _pose(_header(w, t), x, y, 0.0)
            self._write(f"/{rid}/path", "nav_msgs/Path", w, tick)

    def metrics(self, tick: int, values: dict[str, float]) -> None:
        for name, value in sorted(values.items()):
            if name != "tick":
                self._write(f"/metrics/{name}", "std_msgs/Float64", CdrWriter().float64(float(value)), tick)

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self._writer.finish()
            self._file.close()
