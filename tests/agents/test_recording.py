"""Tests for the Rerun logging layer: write a recording, read it back, serve it live."""

from __future__ import annotations

import socket
import urllib.error
import urllib.request
from pathlib import Path

import numpy as np
import pytest
from rerun.chunk import RrdReader

from agora.agents.runtime.ports import free_loopback_port
from agora.agents.recording import (
    FREE_HIGH_RGB,
    FREE_LOW_RGB,
    OCCUPIED_HIGH_RGB,
    OCCUPIED_LOW_RGB,
    UNDETERMINED_RGB,
    UNMAPPED_RGB,
    RecordingTarget,
    covariance_ellipse,
    default_blueprint,
    open_recording,
    read_entity_paths,
    read_scalar_series,
    render_map,
    robot_colour,
    to_view,
)

CELL_M = 0.02

# 4 x 6 ground-truth floor, row 0 is y = 0 (bottom); '#' occupied.
FLOOR = """
######
#....#
#..#.#
######
"""


def _floor() -> np.ndarray:
    rows = [line for line in FLOOR.strip().splitlines()]
    return np.array([[ch == "#" for ch in row] for row in rows], dtype=bool)


def _write_recording(path: Path) -> None:
    floor = _floor()
    grid = np.full(floor.shape, 127, dtype=np.uint8)
    with open_recording(RecordingTarget(save_path=path), recording_id="test-rec") as rec:
        rec.log_floor(floor, cell_m=CELL_M)
        for tick in range(3):
            grid[1, 1 + tick] = 128  # free, no error
            grid[0, 1 + tick] = 0  # occupied, no error
            rec.log_map(tick, grid)
            for i, rid in enumerate(("r1", "r2")):
                x_m, y_m = 0.03 + 0.01 * tick, 0.03 + 0.02 * i
                cov = np.array([[1e-4, 2e-5], [2e-5, 4e-5]]) * (tick + 1)
                rec.log_pose(tick, rid, kind="estimated", x_m=x_m, y_m=y_m, theta_rad=0.3,
                             cov_xy_m2=cov)
                rec.log_pose(tick, rid, kind="true", x_m=x_m, y_m=y_m, theta_rad=0.25)
                rec.log_path(tick, rid, [(0.03, y_m), (x_m, y_m)])
                rec.log_robot_status(tick, rid, behaviour="explore" if tick < 2 else "idle",
                                     revenue=1.5 * tick, battery=1.0 - 0.1 * tick,
                                     error_cells2=0.5 * tick)
            rec.log_target(tick, "r1", x_m=0.08, y_m=0.05, size_m=0.04)
            rec.log_scan(tick, "r1", np.array([[0.03, 0.03], [0.05, 0.01]]),
                         np.array([False, True]))
            rec.log_metrics(tick, {"area_mapped": 10.0 * (tick + 1), "error_mean": 0.1 * tick})
        rec.clear_target(3, "r1")


@pytest.fixture(scope="module")
def rrd(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("rec") / "run.rrd"
    _write_recording(path)
    return path


def test_recording_holds_map_poses_covariance_and_metrics(rrd: Path) -> None:
    paths = read_entity_paths(rrd)
    expected = {
        "world/truth_floor", "world/map",
        "robots/r1/pose/estimated", "robots/r1/pose/estimated/covariance",
        "robots/r2/pose/estimated", "robots/r2/pose/estimated/covariance",
        "robots/r1/pose/true", "robots/r2/pose/true",
        "robots/r1/target", "robots/r1/path", "robots/r2/path",
        "robots/r1/behaviour", "robots/r1/revenue", "robots/r1/battery",
        "robots/r1/error_cells2", "robots/r1/sensors/footprint",
        "metrics/area_mapped", "metrics/error_mean",
    }
    assert expected <= paths, expected - paths
    # The true pose was logged without covariance, so no ellipse for it.
    assert "robots/r1/pose/true/covariance" not in paths


def test_scalar_series_reads_back_values_at_their_ticks(rrd: Path) -> None:
    assert read_scalar_series(rrd, "metrics/area_mapped") == [(0, 10.0), (1, 20.0), (2, 30.0)]
    assert read_scalar_series(rrd, "robots/r2/revenue") == [(0, 0.0), (1, 1.5), (2, 3.0)]
    assert read_scalar_series(rrd, "metrics/no_such_metric") == []


def test_saved_file_is_complete_after_close(rrd: Path) -> None:
    reader = RrdReader(rrd)
    [recording] = reader.recordings()
    assert recording.recording_id == "test-rec"
    # LazyStore needs the footer/manifest, i.e. a finished file.
    assert len(reader.store()) > 0


def test_render_map_colours_each_cell_kind() -> None:
    # Row 0 is y = 0 (bottom), so after rendering it is the LAST image row.
    grid = np.array([[127, 255, 0, 126],
                     [128, 254, 127, 127]], dtype=np.uint8)
    image = render_map(grid)
    assert image.shape == (2, 4, 3) and image.dtype == np.uint8
    bottom, top = image[1], image[0]
    assert tuple(bottom[0]) == UNMAPPED_RGB
    assert tuple(bottom[1]) == UNDETERMINED_RGB
    assert tuple(bottom[2]) == OCCUPIED_LOW_RGB
    assert tuple(bottom[3]) == OCCUPIED_HIGH_RGB
    assert tuple(top[0]) == FREE_LOW_RGB
    assert tuple(top[1]) == FREE_HIGH_RGB
    # Error shading is monotonic: a worse occupied cell is redder.
    levels = render_map(np.arange(0, 127, dtype=np.uint8)[None, :])[0, :, 0]
    assert np.all(np.diff(levels.astype(int)) >= 0) and levels[0] < levels[-1]
    with pytest.raises(ValueError):
        render_map(np.zeros((2, 2), dtype=np.int32))


def test_to_view_puts_map_origin_bottom_left() -> None:
    x, y = to_view(0.0, 0.0, cell_m=CELL_M, height_cells=504)
    assert (float(x), float(y)) == (0.0, 504.0)
    x, y = to_view(1.0, 10.08, cell_m=CELL_M, height_cells=504)
    assert (float(x), float(y)) == pytest.approx((50.0, 0.0))


def test_covariance_ellipse_has_one_sigma_axes() -> None:
    # Rotated 30 degrees, sigmas 0.3 and 0.1 m.
    angle = np.pi / 6
    rot = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
    cov = rot @ np.diag([0.3**2, 0.1**2]) @ rot.T
    ring = covariance_ellipse(cov, n_points=720)
    radii = np.linalg.norm(ring, axis=1)
    assert radii.max() == pytest.approx(0.3, rel=1e-4)
    assert radii.min() == pytest.approx(0.1, rel=1e-4)
    far = ring[np.argmax(radii)]
    assert abs(far[1] / far[0]) == pytest.approx(np.tan(angle), rel=1e-3)
    assert np.allclose(ring[0], ring[-1])  # closed


def test_robot_colours_are_stable_and_distinct() -> None:
    assert robot_colour("r1") == robot_colour("r1")
    colours = {robot_colour(f"r{i}") for i in range(1, 9)}
    assert len(colours) == 8
    assert robot_colour("scout-a") != robot_colour("scout-b")


def test_close_is_idempotent_and_logging_after_close_fails(tmp_path: Path) -> None:
    rec = open_recording(RecordingTarget(save_path=tmp_path / "x.rrd"), recording_id="idem")
    rec.log_metrics(0, {"area_mapped": 1.0})
    rec.close()
    rec.close()
    assert read_scalar_series(tmp_path / "x.rrd", "metrics/area_mapped") == [(0, 1.0)]
    with pytest.raises(RuntimeError):
        rec.log_metrics(1, {"area_mapped": 2.0})


def test_recordings_in_one_process_do_not_mix(tmp_path: Path) -> None:
    with (open_recording(RecordingTarget(save_path=tmp_path / "a.rrd"), recording_id="a") as a,
          open_recording(RecordingTarget(save_path=tmp_path / "b.rrd"), recording_id="b") as b):
        a.log_metrics(5, {"only_a": 1.0})
        b.log_metrics(7, {"only_b": 2.0})
    assert "metrics/only_b" not in read_entity_paths(tmp_path / "a.rrd")
    assert read_scalar_series(tmp_path / "b.rrd", "metrics/only_b") == [(7, 2.0)]


def test_spatial_logging_needs_a_frame(tmp_path: Path) -> None:
    with open_recording(RecordingTarget(save_path=tmp_path / "f.rrd"), recording_id="f") as rec:
        with pytest.raises(RuntimeError, match="frame"):
            rec.log_pose(0, "r1", kind="true", x_m=0.0, y_m=0.0, theta_rad=0.0)


@pytest.mark.timeout(30)
def test_live_viewer_serves_on_localhost_and_stops_on_close() -> None:
    web_port, grpc_port = free_loopback_port(), free_loopback_port()
    rec = open_recording(RecordingTarget(live=True, web_port=web_port, grpc_port=grpc_port),
                         recording_id="live")
    try:
        assert rec.live_url is not None
        assert rec.live_url.startswith(("http://127.0.0.1", "http://localhost"))
        with urllib.request.urlopen(rec.live_url, timeout=5) as reply:
            assert reply.status == 200
            assert b"<html" in reply.read(4096).lower()
        rec.set_frame(cell_m=CELL_M, height_cells=4)
        rec.log_pose(0, "r1", kind="true", x_m=0.03, y_m=0.03, theta_rad=0.0)
    finally:
        rec.close()
    for port in (web_port, grpc_port):
        with pytest.raises(ConnectionRefusedError):
            socket.create_connection(("127.0.0.1", port), timeout=2).close()


def test_a_followed_path_is_drawn_and_cleared(tmp_path: Path) -> None:
    path = tmp_path / "plan.rrd"
    with open_recording(RecordingTarget(save_path=path), recording_id="plan") as rec:
        rec.log_floor(_floor(), cell_m=0.02)
        rec.log_plan(1, "r1", [(0.5, 0.5), (0.8, 0.6), (1.0, 1.0)])
        rec.log_plan(2, "r1", [])
    assert "robots/r1/plan" in read_entity_paths(path)


def _views(container: object) -> list[object]:
    """Every view in a blueprint container, depth first."""
    found: list[object] = []
    for item in getattr(container, "contents", ()):
        found += _views(item) if isinstance(getattr(item, "contents", None), tuple) else [item]
    return found


def test_the_blueprint_plots_each_unit_alone_and_every_mission_figure_somewhere() -> None:
    from agora.schemas.mapping import MapSummary
    from agora.schemas.sim import WorldTruth
    from agora.sim.metrics import loop_closing_metrics, map_metrics

    views = _views(default_blueprint().root_container)
    plots = {v.name: v.contents for v in views if type(v).__name__ == "TimeSeriesView"}
    truth = WorldTruth(occupied=np.zeros((8, 8), bool), cell_m=0.02, poses={}, scan_poses={}, moves={})
    figures = {*map_metrics(np.full((8, 8), 130, np.uint8), np.zeros((8, 8), bool), error_scale=40.0),
               *loop_closing_metrics(MapSummary(submissions=0, accepted=0, refused=0, duplicates=0,
                                                bad_requests=0), truth), "avg_position_error_cells"}
    shown = {name: [title for title, contents in plots.items() if f"+ /metrics/{name}" in contents]
             for name in figures}
    assert all(len(titles) == 1 for titles in shown.values()), shown  # every figure in one plot
    assert shown["area_mapped"] != shown["mapped_cells"]  # a fraction and a count never share an axis
    robot_plots = [contents for contents in plots.values() if any("/robots/" in c for c in contents)]
    assert all(len(contents) == 1 for contents in robot_plots) and len(robot_plots) == 3
    assert {"market", "mission", "robots"} <= {getattr(c, "name", None) for c in
                                                default_blueprint().root_container.contents[1].contents}
