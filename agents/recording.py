"""Thin Rerun logging layer for the recorder actor, plus read-back helpers.

Pure logging over plain data (numpy arrays, floats, strings), no Zenoh. Every
call logs to one explicit ``rr.RecordingStream`` (never the global recording),
so several recordings in one process stay apart.

View frame: everything spatial is logged into one common 2D space in CELLS,
laid out like the map image. The grid (indexed ``[iy, ix]``, y up) is drawn with
rows flipped, so image row 0 is the top (largest y), and a point in metres is
drawn at ``x_view = x_m / cell_m``, ``y_view = height_cells - y_m / cell_m``
(:func:`to_view`); the view's y axis points down, so headings and covariance
ellipses are mirrored in y.

Live viewing runs the bundled ``rerun`` CLI as a child process with
``--serve-web --bind 127.0.0.1``: the in-process ``serve_grpc`` /
``serve_web_viewer`` of rerun-sdk 0.41 bind 0.0.0.0 and the web server cannot be
stopped, while the child process serves on localhost only and is stopped by
:meth:`Recording.close`.
"""

from __future__ import annotations

import colorsys
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
import zlib
from dataclasses import dataclass
from pathlib import Path
from collections.abc import Sequence
from typing import IO, Literal, Self
from urllib.parse import quote

import numpy as np
import rerun as rr
import rerun.blueprint as rrb
import rerun_cli
from rerun.chunk import RrdReader

from agora.agents.runtime.ports import free_loopback_port
from agora.robot_core.cells import FREE_BASE, MAX_LEVEL, UNDETERMINED, UNMAPPED

HEADING_ARROW_M = 0.1  # length of the heading arrow drawn at each pose [m]
POSE_RADIUS_UI = 6.0  # pose marker radius [ui points], so robots stay visible at any zoom
LIVE_STARTUP_TIMEOUT_S = 15.0  # how long open_recording waits for the live servers [s]

UNMAPPED_RGB, UNDETERMINED_RGB = (64, 64, 64), (160, 80, 200)
OCCUPIED_LOW_RGB, OCCUPIED_HIGH_RGB = (0, 0, 0), (255, 0, 0)
FREE_LOW_RGB, FREE_HIGH_RGB = (255, 255, 255), (255, 165, 0)

# Ten well-separated hues for robots named like "r1", "r2", ...; other ids hash.
_PALETTE = [(31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189),
            (140, 86, 75), (227, 119, 194), (23, 190, 207), (188, 189, 34), (127, 127, 127)]


@dataclass
class RecordingTarget:
    """Where a recording goes: an .rrd file, a live web viewer, both, or neither."""

    save_path: Path | None = None  # write the recording to this .rrd file (overwritten)
    live: bool = False  # serve a gRPC proxy and the web viewer on localhost
    web_port: int = 9090  # HTTP port of the web viewer (0: pick a free one)
    grpc_port: int = 9876  # port of the gRPC proxy the viewer reads (0: pick a free one)
    bind: str = "127.0.0.1"
    """The address both servers listen on; 0.0.0.0 serves a browser on another host (the URL then names
    this host by its name)."""


def _map_palette() -> np.ndarray:
    """Colour of each of the 256 cell values (a lookup table, so rendering is one index)."""
    t = np.arange(MAX_LEVEL + 1, dtype=np.float64)[:, None] / MAX_LEVEL
    lut = np.zeros((256, 3), dtype=np.uint8)
    for base, low, high in ((0, OCCUPIED_LOW_RGB, OCCUPIED_HIGH_RGB),
                            (FREE_BASE, FREE_LOW_RGB, FREE_HIGH_RGB)):
        lut[base : base + MAX_LEVEL + 1] = np.rint(np.multiply(low, 1.0 - t) + np.multiply(high, t))
    lut[UNMAPPED], lut[UNDETERMINED] = UNMAPPED_RGB, UNDETERMINED_RGB
    return lut


_MAP_LUT = _map_palette()


def render_map(grid: np.ndarray) -> np.ndarray:
    """RGB image (H, W, 3) uint8 of an agora cell grid, rows flipped so +y is up.

    Thesis 2.2.4 encoding: 127 unmapped (dark grey), 255 undetermined (purple),
    occupied 0..126 black→red and free 128..254 white→orange by error level.
    """
    cells = np.asarray(grid)
    if cells.ndim != 2 or cells.dtype != np.uint8:
        raise ValueError(f"map grid must be a 2D uint8 array, got {cells.dtype} {cells.shape}")
    return _MAP_LUT[cells[::-1]]


def to_view(x_m: float | np.ndarray, y_m: float | np.ndarray, *, cell_m: float,
            height_cells: int) -> tuple[float | np.ndarray, float | np.ndarray]:
    """Metres in the map frame → the common 2D view frame (cells, y down)."""
    return np.asarray(x_m) / cell_m, height_cells - np.asarray(y_m) / cell_m


def covariance_ellipse(cov_xy_m2: np.ndarray, *, n_points: int = 48) -> np.ndarray:
    """Closed polyline (n_points + 1, 2) of the 1σ ellipse of a 2×2 covariance, centred at 0 [m]."""
    cov = np.asarray(cov_xy_m2, dtype=np.float64)
    if cov.shape != (2, 2) or not np.all(np.isfinite(cov)):
        raise ValueError(f"covariance must be a finite 2x2 array, got {cov!r}")
    eigenvalues, eigenvectors = np.linalg.eigh(0.5 * (cov + cov.T))
    semi_axes_m = np.sqrt(np.clip(eigenvalues, 0.0, None))
    angle = np.linspace(0.0, 2.0 * np.pi, n_points + 1)
    unit_circle = np.stack([np.cos(angle), np.sin(angle)], axis=1)
    return (unit_circle * semi_axes_m) @ eigenvectors.T


def robot_colour(rid: str) -> tuple[int, int, int]:
    """A stable colour for a robot id: palette by number for ``r1``-style ids, else by hash."""
    number = re.search(r"(\d+)$", rid)
    if number is not None:
        return _PALETTE[int(number.group(1)) % len(_PALETTE)]
    hue = (zlib.crc32(rid.encode()) * 0.618033988749895) % 1.0
    red, green, blue = colorsys.hsv_to_rgb(hue, 0.75, 0.9)
    return int(red * 255), int(green * 255), int(blue * 255)


METRIC_PLOTS = (  # (view title, metrics under /metrics): one unit to a plot
    ("area mapped (fraction of the floor)", ("area_mapped", "occupancy_agreement")),
    ("cells mapped", ("mapped_cells",)),
    ("map error [cells²]", ("avg_map_error",)),
    ("position error [cells]", ("avg_position_error_cells",)),
    ("scan error [m]", ("scan_error_before_adjustment_m", "scan_error_adjusted_m")),
    ("scans adjusted", ("scans_adjusted",)),
)
ROBOT_PLOTS = (  # (view title, the scalar under /robots/{rid}/)
    ("revenue", "revenue"), ("battery (fraction)", "battery"), ("pose error [cells²]", "error_cells2"),
)


def default_blueprint(camera_robots: Sequence[str] = ()) -> rrb.Blueprint:
    """The floor (map, robots, targets, paths, coalitions) on the left; on the right the market (sales,
    coalition events, behaviours on the timeline) and the figures, one unit to a plot, in tabs.

    camera_robots: robots whose camera frames are logged; each gets a view of
    its camera in tabs under the floor.
    """
    floor = rrb.Spatial2DView(name="floor", origin="/", contents=[
        "+ /world/**", "+ /robots/*/pose/**", "+ /robots/*/target", "+ /robots/*/path", "+ /robots/*/plan",
        "+ /robots/*/loop_close/**", "+ /robots/*/sensors/footprint", "+ /coalitions/**"])
    mission = [rrb.TimeSeriesView(name=title, origin="/metrics", contents=[f"+ /metrics/{m}" for m in names])
               for title, names in METRIC_PLOTS]
    robots = [rrb.TimeSeriesView(name=title, origin="/robots", contents=[f"+ /robots/*/{name}"])
              for title, name in ROBOT_PLOTS]
    market = rrb.Vertical(
        rrb.TimeSeriesView(name="revenue per sale", origin="/market", contents=["+ /market/sales/**"]),
        rrb.TextLogView(name="market: sales and coalitions", origin="/market"),
        rrb.TextLogView(name="behaviours", origin="/robots"), row_shares=[2, 2, 1], name="market")
    plots = rrb.Tabs(market, rrb.Grid(*mission, name="mission"), rrb.Vertical(*robots, name="robots"))
    left: rrb.Container | rrb.View = floor
    if camera_robots:
        cameras = rrb.Tabs(*[rrb.Spatial2DView(name=f"{rid} camera", origin=f"/robots/{rid}/sensors/camera")
                             for rid in camera_robots])
        left = rrb.Vertical(floor, cameras, row_shares=[3, 1])
    return rrb.Blueprint(rrb.Horizontal(left, plots, column_shares=[3, 2]))


class Recording:
    """One Rerun recording: an explicit ``rr.RecordingStream`` and, if live, its servers.

    Built by :func:`open_recording`. Spatial methods need the view frame (set by
    :meth:`log_floor` or :meth:`set_frame`). With no sink, logging is a no-op.
    """

    def __init__(self, stream: rr.RecordingStream, *, enabled: bool,
                 live_url: str | None = None, server: _LiveServer | None = None) -> None:
        self.stream = stream
        self.live_url = live_url  # the web viewer's URL for a browser (None unless live)
        self._enabled = enabled
        self._server = server
        self._closed = False
        self._cell_m: float | None = None
        self._height_cells: int | None = None
        self._last_behaviour: dict[str, str] = {}
        self._camera_robots: set[str] = set()

    def set_frame(self, *, cell_m: float, height_cells: int) -> None:
        """Fix the view frame: cell size [m] and map height [cells]."""
        if cell_m <= 0 or height_cells <= 0:
            raise ValueError(f"need cell_m > 0 and height_cells > 0, got {cell_m}, {height_cells}")
        self._cell_m, self._height_cells = float(cell_m), int(height_cells)

    def to_view(self, x_m: float | np.ndarray, y_m: float | np.ndarray
                ) -> tuple[float | np.ndarray, float | np.ndarray]:
        """Metres in the map frame → view coordinates (cells, y down); see the module docstring."""
        cell_m, height = self._frame()
        return to_view(x_m, y_m, cell_m=cell_m, height_cells=height)

    def _frame(self) -> tuple[float, int]:
        if self._cell_m is None or self._height_cells is None:  # set together
            raise RuntimeError("view frame unknown: call log_floor() or set_frame() first")
        return self._cell_m, self._height_cells

    def _points(self, points_m: np.ndarray | list[tuple[float, float]]) -> np.ndarray:
        xy = np.asarray(points_m, dtype=np.float64).reshape(-1, 2)
        return np.stack(self.to_view(xy[:, 0], xy[:, 1]), axis=1)

    def _vector(self, dx_m: np.ndarray) -> np.ndarray:
        cell_m, _ = self._frame()
        return np.asarray(dx_m, dtype=np.float64) * np.array([1.0, -1.0]) / cell_m

    def _log(self, tick: int | None, entity: str, *archetypes: rr.AsComponents) -> None:
        if self._closed:
            raise RuntimeError("recording is closed")
        if not self._enabled:
            return
        if tick is None:
            self.stream.log(entity, *archetypes, static=True)
        else:
            self.stream.set_time("tick", sequence=int(tick))
            self.stream.log(entity, *archetypes)

    def log_floor(self, grid_truth: np.ndarray, *, cell_m: float) -> None:
        """Ground-truth floor (True = occupied) as a static image under ``world/truth_floor``; sets the frame."""
        occupied = np.asarray(grid_truth, dtype=bool)
        if occupied.ndim != 2:
            raise ValueError(f"floor grid must be 2D, got shape {occupied.shape}")
        image = np.where(occupied[::-1], 0, 230).astype(np.uint8)  # walls black, floor light grey
        self.set_frame(cell_m=cell_m, height_cells=image.shape[0])
        self._log(None, "world/truth_floor", rr.Image(image, draw_order=-20.0))

    def log_map(self, tick: int, grid: np.ndarray, *, entity: str = "world/map") -> None:
        """The shared map (agora cell encoding) as an RGB image under ``world/map`` (or ``entity``)."""
        image = render_map(grid)
        if self._height_cells is not None and image.shape[0] != self._height_cells:
            raise ValueError(f"map has {image.shape[0]} rows, the view frame {self._height_cells}")
        self._log(tick, entity, rr.Image(image, draw_order=-10.0))

    def log_pose(self, tick: int, rid: str, *, kind: Literal["estimated", "true"], x_m: float,
                 y_m: float, theta_rad: float, cov_xy_m2: np.ndarray | None = None) -> None:
        """A pose as a point plus heading arrow under ``robots/{rid}/pose/{kind}``, and its 1σ ellipse."""
        if kind not in ("estimated", "true"):
            raise ValueError(f"pose kind must be 'estimated' or 'true', got {kind!r}")
        centre = self._points([(x_m, y_m)])[0]
        heading = self._vector(HEADING_ARROW_M * np.array([np.cos(theta_rad), np.sin(theta_rad)]))
        entity = f"robots/{rid}/pose/{kind}"
        # The true pose is drawn in a lighter shade so the two kinds can be told apart.
        shade = robot_colour(rid)
        shade = shade if kind == "estimated" else tuple((c + 255) // 2 for c in shade)
        self._log(tick, entity,
                  rr.Points2D([centre], radii=rr.Radius.ui_points(POSE_RADIUS_UI), colors=[shade],
                              labels=[rid if kind == "true" else f"{rid} (estimated)"], show_labels=kind == "true"),
                  rr.Arrows2D(origins=[centre], vectors=[heading], colors=[shade]))
        if cov_xy_m2 is not None:
            ring = centre + self._vector(covariance_ellipse(cov_xy_m2))
            self._log(tick, f"{entity}/covariance", rr.LineStrips2D([ring], colors=[shade]))

    def log_target(self, tick: int, rid: str, *, x_m: float, y_m: float, size_m: float) -> None:
        """An exploration target (square, centred at x_m, y_m) as a box outline under ``robots/{rid}/target``."""
        side = size_m / self._frame()[0]
        self._log(tick, f"robots/{rid}/target",
                  rr.Boxes2D(centers=self._points([(x_m, y_m)]), sizes=[[side, side]],
                             colors=[robot_colour(rid)]))

    def clear_target(self, tick: int, rid: str) -> None:
        """Remove the robot's target from the view from this tick on."""
        self._log(tick, f"robots/{rid}/target", rr.Clear(recursive=False))

    def log_path(self, tick: int, rid: str, points_m: list[tuple[float, float]]) -> None:
        """The true trajectory so far as one line strip under ``robots/{rid}/path``."""
        strip = rr.LineStrips2D([self._points(points_m)], colors=[robot_colour(rid)])
        self._log(tick, f"robots/{rid}/path", strip if points_m else rr.Clear(recursive=False))

    def log_plan(self, tick: int, rid: str, points_m: list[tuple[float, float]]) -> None:
        """The path the robot means to follow (FOLLOW_PATH) under ``robots/{rid}/plan``; empty clears it."""
        strip = rr.LineStrips2D([self._points(points_m)], colors=[robot_colour(rid)], radii=[0.5])
        self._log(tick, f"robots/{rid}/plan", strip if len(points_m) > 1 else rr.Clear(recursive=False))

    def log_coalition(self, tick: int, coalition_id: str, *, supervisor_m: tuple[float, float],
                      explorers_m: list[tuple[float, float]], centre_m: tuple[float, float], side_m: float) -> None:
        """A coalition (5.2.2): its supervision area and a link from the supervisor to each explorer."""
        base = f"coalitions/{coalition_id.replace(':', '_')}"
        side = side_m / self._frame()[0]
        self._log(tick, f"{base}/area", rr.Boxes2D(centers=self._points([centre_m]), sizes=[[side, side]],
                                                  colors=[(255, 200, 0)]))
        links = [self._points([supervisor_m, e]) for e in explorers_m]
        self._log(tick, f"{base}/links", rr.LineStrips2D(links, colors=[(255, 200, 0)], radii=[0.6])
                  if links else rr.Clear(recursive=False))

    def clear_coalition(self, tick: int, coalition_id: str) -> None:
        self._log(tick, f"coalitions/{coalition_id.replace(':', '_')}", rr.Clear(recursive=True))

    def log_loop_close(self, tick: int, rid: str, *, before_m: list[tuple[float, float]],
                       after_m: list[tuple[float, float]], message: str) -> None:
        """A loop close (5.2.3, fig. 5.8): the path as dead-reckoned and as adjusted, and what it did."""
        base = f"robots/{rid}/loop_close"
        if len(before_m) > 1:
            self._log(tick, f"{base}/before", rr.LineStrips2D([self._points(before_m)], colors=[(200, 60, 60)]))
        if len(after_m) > 1:
            self._log(tick, f"{base}/after", rr.LineStrips2D([self._points(after_m)], colors=[(60, 200, 60)]))
        self._log(tick, f"{base}/log", rr.TextLog(message))

    def log_robot_status(self, tick: int, rid: str, *, behaviour: str, revenue: float,
                         battery: float, error_cells2: float) -> None:
        """Behaviour (text, when it changes) and revenue / battery / error [cells²] as scalars."""
        if self._last_behaviour.get(rid) != behaviour:
            self._last_behaviour[rid] = behaviour
            self._log(tick, f"robots/{rid}/behaviour",
                      rr.TextLog(behaviour, level=rr.TextLogLevel.INFO, color=robot_colour(rid)))
        for name, value in (("revenue", revenue), ("battery", battery), ("error_cells2", error_cells2)):
            self._log(tick, f"robots/{rid}/{name}", rr.Scalars(float(value)))

    def log_sale(self, tick: int, rid: str, *, revenue: float, total: float) -> None:
        """Revenue a robot earned at this tick (its map sales, 3.2.2), as a scalar and a market log line."""
        self._log(tick, f"market/sales/{rid}", rr.Scalars(float(revenue)))
        self._log(tick, "market/log", rr.TextLog(f"{rid} sold map data for {revenue:.1f} (total {total:.1f})",
                                                 level=rr.TextLogLevel.INFO, color=robot_colour(rid)))

    def log_market_event(self, tick: int, text: str) -> None:
        """A coalition auction's outcome or a coalition's end, on the market's log (5.2.2)."""
        self._log(tick, "market/log", rr.TextLog(text, level=rr.TextLogLevel.INFO, color=(255, 200, 0)))

    def log_metrics(self, tick: int, metrics: dict[str, float]) -> None:
        """Each metric as a scalar under ``metrics/{name}``."""
        for name, value in metrics.items():
            self._log(tick, f"metrics/{name}", rr.Scalars(float(value)))

    def log_camera(self, tick: int, rid: str, image: np.ndarray, *, jpeg_quality: int | None = 90) -> None:
        """A camera frame (H, W) or (H, W, 3) under ``robots/{rid}/sensors/camera``.

        Frames are JPEG-compressed (``jpeg_quality``; None logs raw pixels): a
        176 × 143 frame per robot per tick would otherwise dominate the file.
        """
        if rid not in self._camera_robots:
            # A new camera: lay out a view of it (the blueprint replaces the one sent at open).
            self._camera_robots.add(rid)
            if self._enabled and not self._closed:
                self.stream.send_blueprint(default_blueprint(sorted(self._camera_robots)))
        frame = rr.Image(np.asarray(image))
        self._log(tick, f"robots/{rid}/sensors/camera",
                  frame if jpeg_quality is None else frame.compress(jpeg_quality=jpeg_quality))

    def log_compass(self, tick: int, rid: str, *, theta_rad: float) -> None:
        """The compass heading [rad] as a scalar under ``robots/{rid}/sensors/compass``."""
        self._log(tick, f"robots/{rid}/sensors/compass", rr.Scalars(float(theta_rad)))

    def log_odometry(self, tick: int, rid: str, *, kind: str, direction: int, burst_us: int, contact: bool) -> None:
        """What the motors were told (a rotation's direction, a burst's length [us]) and bumps, under
        ``robots/{rid}/sensors/odometry``."""
        base = f"robots/{rid}/sensors/odometry"
        self._log(tick, f"{base}/burst_us", rr.Scalars(float(burst_us)))
        self._log(tick, f"{base}/rotation", rr.Scalars(float(direction if kind == "rotate" else 0)))
        if contact:
            self._log(tick, f"{base}/bumps", rr.TextLog(f"{rid} bumped into something",
                                                         level=rr.TextLogLevel.WARN))

    def log_scan(self, tick: int, rid: str, points_m: np.ndarray, occupied: np.ndarray) -> None:
        """Observed cells (N, 2) [m] under ``robots/{rid}/sensors/footprint``: red occupied, green free."""
        xy = self._points(points_m)
        mask = np.asarray(occupied, dtype=bool).reshape(-1, 1)
        if mask.shape[0] != xy.shape[0]:
            raise ValueError(f"{xy.shape[0]} points but {mask.shape[0]} occupancy flags")
        colours = np.where(mask, [[230, 30, 30]], [[30, 200, 30]]).astype(np.uint8)
        self._log(tick, f"robots/{rid}/sensors/footprint", rr.Points2D(xy, colors=colours, radii=0.5))

    def close(self, *, timeout_s: float = 10.0) -> None:
        """Flush, finish the .rrd (footer written), stop the live servers. Idempotent."""
        if self._closed:
            return
        self._closed = True
        try:
            if self._enabled:
                self.stream.flush(timeout_sec=timeout_s)
                self.stream.disconnect()  # finalises the file sink (writes the footer)
        finally:
            if self._server is not None:
                self._server.stop(timeout_s=timeout_s)
                self._server = None

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()


def _is_listening(port: int, *, host: str = "127.0.0.1") -> bool:
    with socket.socket() as probe:
        probe.settimeout(0.2)
        return probe.connect_ex((host, port)) == 0


def _rerun_cli() -> str:
    """The wheel's bundled ``rerun`` binary (run directly, so its pid is the server's)."""
    bundled = Path(rerun_cli.__file__).parent / ("rerun.exe" if os.name == "nt" else "rerun")
    found = str(bundled) if bundled.is_file() else shutil.which("rerun")
    if found is None:
        raise RuntimeError("no rerun CLI found (neither bundled in rerun_cli nor on PATH)")
    return found


@dataclass
class _LiveServer:
    """The ``rerun --serve-web`` child process and the file its output goes to."""

    process: subprocess.Popen[bytes]
    log: IO[bytes]

    def stop(self, *, timeout_s: float) -> str:
        """Terminate (kill if it lingers) and reap the process; returns the tail of its output."""
        try:
            self.process.terminate()  # no-op once it has exited
            try:
                self.process.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait(timeout=timeout_s)
            self.log.seek(0)
            return self.log.read()[-2000:].decode(errors="replace")
        finally:
            self.log.close()


PR_SET_PDEATHSIG = 1


def _die_with_parent() -> None:
    """In the live server's process, before it runs: on Linux, SIGTERM it when this process dies, however it
    dies (a SIGKILLed recorder would otherwise leave its viewer serving, orphaned). The kernel sends it when
    the thread that started the server ends: open a live recording on a thread that outlives it (as the
    daemons and ``agora run`` do, on their main thread)."""
    if sys.platform.startswith("linux"):
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM)


def _start_live_server(*, web_port: int, grpc_port: int, bind: str = "127.0.0.1") -> tuple[_LiveServer, str, str]:
    """Run ``rerun --serve-web`` on ``bind``; wait until both ports listen. Returns (server, gRPC, web URL)."""
    web_port, grpc_port = web_port or free_loopback_port(), grpc_port or free_loopback_port()
    command = [_rerun_cli(), "--serve-web", "--bind", bind, "--port", str(grpc_port),
               "--web-viewer-port", str(web_port)]
    log = tempfile.TemporaryFile()
    try:
        process = subprocess.Popen(command, stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT,
                                   preexec_fn=_die_with_parent)
    except BaseException:
        log.close()
        raise
    local = "127.0.0.1" if bind in ("0.0.0.0", "::") else bind  # where this process reaches the servers
    server, deadline = _LiveServer(process, log), time.monotonic() + LIVE_STARTUP_TIMEOUT_S
    waiting = {web_port, grpc_port}
    while waiting:
        if server.process.poll() is not None or time.monotonic() > deadline:
            output = server.stop(timeout_s=5.0)
            raise RuntimeError(f"rerun live server did not start on ports {web_port}/{grpc_port}:\n{output}")
        waiting = {port for port in waiting if not _is_listening(port, host=local)}
        if waiting:
            time.sleep(0.02)  # polling a child process's ports; there is nothing to wait on
    host = socket.gethostname() if local != bind else bind  # what a browser on another host reaches
    viewer_grpc = f"rerun+http://{host}:{grpc_port}/proxy"
    return server, f"rerun+http://{local}:{grpc_port}/proxy", \
        f"http://{host}:{web_port}/?url={quote(viewer_grpc, safe=':/')}"


def open_recording(target: RecordingTarget, *, application_id: str = "agora",
                   recording_id: str) -> Recording:
    """Open a recording streaming to the target's file and/or localhost live viewer."""
    stream = rr.RecordingStream(application_id, recording_id=recording_id)
    sinks: list[rr.FileSink | rr.GrpcSink] = []
    server, live_url = None, None
    if target.save_path is not None:
        Path(target.save_path).parent.mkdir(parents=True, exist_ok=True)
        sinks.append(rr.FileSink(target.save_path))
    if target.live:
        server, grpc_url, live_url = _start_live_server(web_port=target.web_port,
                                                        grpc_port=target.grpc_port, bind=target.bind)
        sinks.append(rr.GrpcSink(grpc_url))
    if sinks:
        try:
            stream.set_sinks(*sinks, default_blueprint=default_blueprint())
        except BaseException:
            if server is not None:
                server.stop(timeout_s=5.0)
            raise
    return Recording(stream, enabled=bool(sinks), live_url=live_url, server=server)


def read_entity_paths(path: Path) -> set[str]:
    """Entity paths (no leading '/', e.g. ``world/map``) in an .rrd's first recording, minus Rerun's ``__*``."""
    paths = {chunk.entity_path.lstrip("/") for chunk in RrdReader(path).stream()}
    return {p for p in paths if p and not p.startswith("__")}


def read_scalar_series(path: Path, entity: str) -> list[tuple[int, float]]:
    """(tick, value) pairs of a Scalars entity, sorted by tick (first scalar of each row)."""
    wanted = "/" + entity.lstrip("/")
    series: list[tuple[int, float]] = []
    for chunk in RrdReader(path).stream():
        if chunk.entity_path != wanted or "tick" not in chunk.timeline_names:
            continue
        batch = chunk.to_record_batch()
        if "Scalars:scalars" not in batch.schema.names:
            continue
        ticks = batch.column("tick").to_pylist()
        values = batch.column("Scalars:scalars").to_pylist()
        series.extend((int(t), float(v[0])) for t, v in zip(ticks, values, strict=True)
                      if t is not None and v)
    return sorted(series)


def read_entity_ticks(path: Path, entity: str) -> list[int]:
    """The ticks at which anything was logged to ``entity``, sorted."""
    wanted = "/" + entity.lstrip("/")
    ticks: list[int] = []
    for chunk in RrdReader(path).stream():
        if chunk.entity_path == wanted and "tick" in chunk.timeline_names:
            ticks.extend(int(t) for t in chunk.to_record_batch().column("tick").to_pylist() if t is not None)
    return sorted(ticks)
