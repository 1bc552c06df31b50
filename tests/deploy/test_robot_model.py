"""The robot-recognition model file (5.2.1): it round-trips, bad files are refused clearly, and the shipped
one finds robots on scenes it never saw, with `agora vision robots-train` writing such a file."""

from __future__ import annotations

import math

import msgpack
import numpy as np
import pytest

from agora.deploy.cli import main
from agora.deploy.robot_model import SHIPPED_ROBOT_MODEL, load_robot_model, training_views
from agora.robot_core.geometry import wrap_angle
from agora.robot_core.motion import default_robot_file, load_robot_file
from agora.robot_core.vision import robot_model_file
from agora.robot_core.vision.camera import CameraModel
from agora.robot_core.vision.model_file import ModelFileError
from agora.robot_core.vision.robot_detection import detect_robot

pytestmark = pytest.mark.timeout(60)
CAMERA = CameraModel.from_motion(load_robot_file(default_robot_file()))


def test_the_shipped_file_is_small_and_round_trips_exactly():
    assert SHIPPED_ROBOT_MODEL.stat().st_size < 20_000
    data = SHIPPED_ROBOT_MODEL.read_bytes()
    models, info = robot_model_file.loads_with_info(data)
    assert info["robots"] == ["r1", "r2", "r3", "r4"] and info["views_per_robot"] > 0
    assert models.colours.colours == list(range(12))              # every marker colour of robots r1..r4
    assert robot_model_file.dumps(models, info=info) == data
    again = robot_model_file.loads(robot_model_file.dumps(models))
    assert again.edges == models.edges and again.box == models.box and again.cov_scale == models.cov_scale
    for c in models.colours.colours:
        np.testing.assert_array_equal(again.colours.pixels[c].cov, models.colours.pixels[c].cov)
        np.testing.assert_array_equal(again.colours.cells[c].mean, models.colours.cells[c].mean)


def _doc() -> dict:
    return msgpack.unpackb(SHIPPED_ROBOT_MODEL.read_bytes(), raw=False, strict_map_key=False)


@pytest.mark.parametrize("change, message", [
    (lambda d: d.update(format="agora-obstacle-model"), "not a robot model file"),
    (lambda d: d.update(version=7), "version 7 is not supported.*robots-train"),
    (lambda d: d["colours"]["cells"].pop(3), "cell models of colours"),
    (lambda d: d["colours"]["pixels"][0].__setitem__(1, [[1, 2, 3]] * 3), "not positive definite"),
    (lambda d: d["box"].update(width_m=-0.1), "box width_m must be a positive number"),
    (lambda d: d.pop("edges"), "malformed robot model"),
])
def test_a_bad_file_is_refused_with_a_clear_error(tmp_path, change, message):
    doc = _doc()
    change(doc)
    path = tmp_path / "robots.msgpack"
    path.write_bytes(msgpack.packb(doc, use_bin_type=True))
    with pytest.raises(ModelFileError, match=message):
        load_robot_model(path)


def test_a_corrupt_or_missing_file_is_refused_with_a_clear_error(tmp_path):
    path = tmp_path / "robots.msgpack"
    path.write_bytes(SHIPPED_ROBOT_MODEL.read_bytes()[:-40])
    with pytest.raises(ModelFileError, match=f"{path}: not a robot model file"):
        load_robot_model(path)
    with pytest.raises(ModelFileError, match="cannot read robot model .*none.msgpack"):
        load_robot_model(tmp_path / "none.msgpack")


def test_the_shipped_model_finds_robots_on_a_scene_it_never_saw():
    models = load_robot_model(SHIPPED_ROBOT_MODEL)
    views = training_views(views=8, scenes=1, seed=77, robot_file=default_robot_file())  # not a training seed
    rng = np.random.default_rng(0)
    found, position_errors_m, heading_errors_rad = 0, [], []
    for view in views:
        hint = view.relative.theta_rad + rng.normal(0.0, 0.1)
        seen = detect_robot(view.rgb, camera=CAMERA, models=models, rid=view.rid, observed_heading_hint_rad=hint)
        if seen is None:
            continue
        found += 1
        position_errors_m.append(math.hypot(seen.pose_robot.x_m - view.relative.x_m,
                                            seen.pose_robot.y_m - view.relative.y_m))
        heading_errors_rad.append(abs(wrap_angle(seen.pose_robot.theta_rad - view.relative.theta_rad)))
    assert found >= 0.7 * len(views)
    assert np.median(position_errors_m) < 0.03 and np.median(heading_errors_rad) < 0.15


@pytest.mark.slow
def test_robots_train_writes_a_model_the_robots_can_load(tmp_path, capsys):
    out = tmp_path / "models" / "robots.msgpack"
    assert main(["vision", "robots-train", str(out), "--views", "12", "--scenes", "2", "--seed", "5"]) == 0
    models = load_robot_model(out)
    assert models.colours.colours == list(range(12)) and models.cov_scale > 0
    assert f"wrote {out}" in capsys.readouterr().out
