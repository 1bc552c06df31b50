"""ROS map_server maps in and out (issue 30, points 1 and 2): the YAML's fields honoured,
the trinary export read back as the same cells."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from agora.agents.recording import robot_colour
from agora.deploy.map_export import PICTURE_SIDE_PX, map_picture, trinary_image, write_map_server
from agora.robot_core.cells import UNDETERMINED, UNMAPPED, encode_cells, is_free
from agora.sim.floors import floor_from_spec, load_floor
from agora.sim.ros_map import read_map_yaml


def _plan(tmp_path: Path, yaml_text: str, image: np.ndarray, *, image_name: str = "maps/plan.pgm") -> Path:
    image_path = tmp_path / image_name
    image_path.parent.mkdir(parents=True, exist_ok=True)
    assert cv2.imwrite(str(image_path), image)
    yaml_path = tmp_path / "depot.yaml"
    yaml_path.write_text(yaml_text.replace("IMAGE", image_name))
    return yaml_path


def _stripes() -> np.ndarray:
    """56 x 28 px: a black column, a grey (unknown) column, the rest near-white free."""
    image = np.full((56, 28), 254, dtype=np.uint8)
    image[:, 4] = 0
    image[:, 10] = 205
    return image


def test_a_map_server_yaml_is_a_floor_with_its_image_resolution_and_origin(tmp_path: Path) -> None:
    path = _plan(tmp_path, "image: IMAGE\nresolution: 0.02\norigin: [-12.5, -3.0, 0.0]\nnegate: 0\n"
                           "occupied_thresh: 0.65\nfree_thresh: 0.196\nmode: trinary\n", _stripes())
    floor = load_floor(path)
    assert floor.name == "plan" and floor.origin_m == (-12.5, -3.0)
    assert floor.occupied[:56, 4].all() and floor.occupied[:56, 10].all()  # wall and unknown are blocked
    assert not floor.occupied[:56, 5:10].any() and not floor.occupied[:56, 11:28].any()
    assert floor.occupied[56:, :].all()  # the padding to the square grid
    assert floor_from_spec(str(path), np.random.default_rng(0)).origin_m == (-12.5, -3.0)


def test_negate_and_raw_mode_read_pixels_as_map_server_does(tmp_path: Path) -> None:
    inverted = 255 - _stripes()  # white wall on black free space
    negated = load_floor(_plan(tmp_path, "image: IMAGE\nresolution: 0.02\nnegate: 1\n", inverted))
    assert negated.occupied[:56, 4].all() and not negated.occupied[:56, 5:10].any()
    raw = np.zeros((28, 28), dtype=np.uint8)  # raw: the value is the occupancy in percent
    raw[:, 3], raw[:, 7], raw[:, 9] = 100, 255, 10  # occupied, unknown, 10 % (free below 19.6 %)
    floor = load_floor(_plan(tmp_path, "image: IMAGE\nresolution: 0.02\nmode: raw\n", raw, image_name="raw.png"))
    assert floor.occupied[:28, 3].all() and floor.occupied[:28, 7].all()
    assert not floor.occupied[:28, 9].any() and not floor.occupied[:28, 0:3].any()


@pytest.mark.parametrize(("text", "message"), [
    ("image: IMAGE\n", "no 'resolution:'"),
    ("resolution: 0.05\n", "no 'image:'"),
    ("image: IMAGE\nresolution: fast\n", "depot.yaml:2: resolution must be a number"),
    ("image: IMAGE\nresolution: 0.05\nmode: fancy\n", "depot.yaml:3: mode must be one of"),
    ("image: IMAGE\nresolution: 0.05\norigin: [1, 2]\n", "depot.yaml:3: origin must have 3 numbers"),
    ("image: IMAGE\nresolution: 0.05\nfree_thresh: 0.9\n", "free_thresh <= occupied_thresh"),
])
def test_a_bad_map_yaml_is_refused_naming_the_file_and_line(tmp_path: Path, text: str, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        load_floor(_plan(tmp_path, text, _stripes()))


def test_a_missing_image_is_named(tmp_path: Path) -> None:
    yaml_path = tmp_path / "lost.yaml"
    yaml_path.write_text("image: nowhere.pgm\nresolution: 0.05\n")
    assert read_map_yaml(yaml_path).image == tmp_path / "nowhere.pgm"
    with pytest.raises(ValueError, match="nowhere.pgm"):
        load_floor(yaml_path)


def _aggregated_grid() -> np.ndarray:
    """An agora map of every kind of cell: free and occupied at several error levels, unmapped, undetermined."""
    rng = np.random.default_rng(4)
    grid = encode_cells(rng.random((56, 56)) < 0.3, rng.uniform(0, 60, (56, 56)), error_scale=40.0)
    grid[:10] = UNMAPPED
    grid[20:24, 30:40] = UNDETERMINED
    return grid


def test_an_exported_map_reads_back_as_the_same_free_cells_at_the_same_origin(tmp_path: Path) -> None:
    grid = _aggregated_grid()
    yaml_path, image_path = write_map_server(tmp_path / "map.yaml", grid, cell_m=0.02, origin_m=(-1.5, 2.25))
    meta = read_map_yaml(yaml_path)
    assert (meta.image, meta.mode, meta.resolution_m, meta.origin_m) == (image_path, "trinary", 0.02, (-1.5, 2.25))
    assert set(np.unique(cv2.imread(str(image_path), cv2.IMREAD_GRAYSCALE))) == {0, 205, 254}
    floor = load_floor(yaml_path)
    assert floor.origin_m == (-1.5, 2.25)
    np.testing.assert_array_equal(~floor.occupied[:56, :56], is_free(grid))  # unknown loads as blocked
    np.testing.assert_array_equal(trinary_image(grid)[::-1] == 254, is_free(grid))


def test_the_picture_has_a_legend_beside_the_map_and_draws_each_path() -> None:
    grid = np.full((56, 56), UNMAPPED, dtype=np.uint8)
    bare = map_picture(grid, cell_m=0.02)
    drawn = map_picture(grid, cell_m=0.02, paths_m={"r1": [(0.1, 0.1), (1.0, 1.0)]}, ends_m={"r1": (1.0, 1.0)})
    assert bare.shape[1] > bare.shape[0]  # the legend panel sits to the right of the square map
    side = 56 * (PICTURE_SIDE_PX // 56)  # the map, scaled up by a whole factor
    assert not np.array_equal(bare[:side, :side], drawn[:side, :side])  # the path and the end are drawn
    colour = np.array(robot_colour("r1"))
    assert (np.abs(drawn[:side, :side].astype(int) - colour).sum(axis=2) < 30).sum() > 50
