"""`agora run --sensor camera --mode collaboration` (5.2.1, 5.2.3): the world hands out no sightings; an
explorer finds its supervisor in its own frames with the shipped robot model and closes its loop on it."""

from __future__ import annotations

import pytest

from agora.deploy.mission import MissionConfig, run_mission
from agora.deploy.robot_model import SHIPPED_ROBOT_MODEL

pytestmark = pytest.mark.timeout(90)


@pytest.mark.slow
async def test_explorers_find_their_supervisor_in_camera_frames_and_close_their_loop(tmp_path):
    # A seed on which an explorer is back in view of its supervisor within 250 iterations. Changes to how robots
    # drive move that: seed 0 had 9 views of the supervisor before FOLLOW_PATH held on to its way, none after.
    cfg = MissionConfig(robots=3, steps=250, emax=20.0, seed=4, start="together", mode="collaboration",
                        sensor="camera", workers=0, record=False, metrics_every=50, out=tmp_path)
    report = (await run_mission(cfg)).report
    d = report["robot_detection"]
    assert d["robot_model"] == str(SHIPPED_ROBOT_MODEL)
    assert d["world_sightings"] == 0                       # nothing but the detector reports robots
    assert d["truly_in_view"] >= 1                          # a supervisor did come into an explorer's view
    assert 1 <= d["detections"] <= d["truly_in_view"]        # and the detector saw it,
    assert d["detections_not_truly_in_view"] == 0             # inventing none,
    assert d["searched_truly_in_view"] >= d["detections"]
    assert d["position_error_m_max"] < 0.05 and d["heading_error_rad_max"] < 0.2   # where it truly stood
    assert d["frames_skipped"] > 5 * d["frames_searched"]   # frames the supervisor cannot be in are not searched
    assert report["coalitions"]["formed"] >= 1
    assert 1 <= report["loop_closes"] <= d["detections"]     # every loop close came from a detection
    assert report["avg_error_reduction"] > 0.0
    assert report["scans_adjusted"] > 0 and report["local_maps_refused"] == 0


def test_a_bad_robot_model_is_refused_before_the_mission_starts(tmp_path):
    bad = tmp_path / "robots.msgpack"
    bad.write_bytes(b"\x93not a model")
    with pytest.raises(ValueError, match="not a robot model file"):
        MissionConfig(sensor="camera", mode="collaboration", robot_model=bad, out=tmp_path)
    # Without the camera, or without detection, no robot model is read.
    MissionConfig(sensor="ideal", mode="collaboration", robot_model=bad, out=tmp_path)
    MissionConfig(sensor="camera", mode="collaboration", robot_model=bad, robot_detection=False, out=tmp_path)
