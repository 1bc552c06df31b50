"""`agora run --sensor camera`: the world renders, the robots classify and map (thesis 4.2.3).

By default the robots load the shipped model, trained once on many generated
scenes (the thesis: trained once per robot platform); the missions here run on
floors and seeds it never saw. ``vision_training_frames`` instead trains a model
for the mission's own floor and scene first.
"""

from __future__ import annotations

import json

import pytest

from agora.deploy.mission import MissionConfig, run_mission
from agora.deploy.vision import Outcomes
from agora.deploy.vision_data import SHIPPED_MODEL, load_model, simulated_frames, truth_of_frame
from agora.robot_core.vision.camera import CameraModel
from agora.robot_core.vision.classifier import classify

pytestmark = [pytest.mark.slow, pytest.mark.timeout(60)]
SEED = 3
HELD_OUT_SEED = 907
"""A seed no scene of the shipped model's training had."""


async def test_robots_map_from_camera_frames_classified_with_a_model_of_their_environment(tmp_path):
    cfg = MissionConfig(robots=2, steps=30, seed=SEED, sensor="camera", vision_training_frames=60,
                        out=tmp_path, record=False, metrics_every=15)
    report = (await run_mission(cfg)).report
    assert json.loads((tmp_path / "metrics.json").read_text())["classification"] == report["classification"]
    c = report["classification"]
    assert c["obstacle_model"] == str(tmp_path / "obstacles.msgpack") and (tmp_path / "obstacles.msgpack").exists()
    assert c["environment_training"]["frames"] == 60
    assert c["frames_scored"] == c["frames_classified"] >= 30          # every frame both robots took
    assert c["confident_correct_of_classified"] >= 0.90                # the requirement of issue 4
    assert c["confident_incorrect_of_classified"] < 0.03
    classified_share = c["classified_cells"] / (c["classified_cells"] + c["confident_not_classified"]
                                                + c["not_confident_not_classified"])
    assert classified_share > 0.3                                      # most of each frame reaches the map
    assert report["area_mapped"] > 0.005 and report["occupancy_agreement"] > 0.9


async def test_the_shipped_model_maps_a_floor_and_seed_it_never_saw_accurately(tmp_path):
    model = load_model(SHIPPED_MODEL)
    assert len(model.info["trained_on"]) >= 20 and f"office/{HELD_OUT_SEED}" not in model.info["trained_on"]
    cfg = MissionConfig(robots=2, steps=30, seed=HELD_OUT_SEED, sensor="camera", out=tmp_path, record=False,
                        metrics_every=15)                        # no model given: the shipped one
    report = (await run_mission(cfg)).report
    again = (await run_mission(cfg)).report                         # lockstep: same seed, same everything
    assert again["map_sha256"] == report["map_sha256"]
    assert again["classification"] == report["classification"]
    c = report["classification"]
    assert c["obstacle_model"] == str(SHIPPED_MODEL) and "environment_training" not in c
    assert c["frames_scored"] == c["frames_classified"] >= 30
    assert c["classified_cells"] > 0.7 * 30 * 2 * 23 * 19              # most cells of most frames classified
    assert c["confident_correct_of_classified"] >= 0.90                # the requirement of issue 4
    assert c["confident_incorrect_of_classified"] < 0.03
    assert report["area_mapped"] > 0.005 and report["occupancy_agreement"] > 0.9


@pytest.mark.parametrize("floor, seed", [("open", 905), ("office", 906)])
def test_the_shipped_model_classifies_views_of_floors_it_never_saw(floor, seed):
    model = load_model(SHIPPED_MODEL)
    assert f"{floor}/{seed}" not in model.info["trained_on"] and not any(
        key.startswith("open/") for key in model.info["trained_on"])    # no open floor at all in its training
    outcomes = Outcomes.empty()
    for _, frame in simulated_frames(floor, frames=16, seed=seed, camera=CameraModel(), radius_m=0.06):
        truth, confident = truth_of_frame(frame.labels, model.grid)
        outcomes.add(truth, confident, classify(model, frame.rgb).classes)
    scored = sum(outcomes.counts.values())
    assert outcomes.classified > 0.7 * scored
    assert outcomes.share("Confident", "correct") >= 0.90 and outcomes.share("Confident", "incorrect") < 0.03
    assert outcomes.counts[("Confident", "correct")] + outcomes.counts[("Confident", "incorrect")] > 16 * 23 * 19 / 2


def test_camera_missions_refuse_bad_settings(tmp_path):
    with pytest.raises(ValueError, match="sensor must be one of"):
        MissionConfig(sensor="lidar", out=tmp_path)
    with pytest.raises(ValueError, match="cannot read obstacle model"):
        MissionConfig(sensor="camera", obstacle_model=tmp_path / "none.msgpack", out=tmp_path)
    with pytest.raises(ValueError, match="vision_training_frames must be 0 .* or at least 10"):
        MissionConfig(sensor="camera", vision_training_frames=3, out=tmp_path)
    with pytest.raises(ValueError, match="either obstacle_model or vision_training_frames"):
        MissionConfig(sensor="camera", vision_training_frames=100, obstacle_model=SHIPPED_MODEL, out=tmp_path)
