"""`agora vision`: dataset → train → test on a tiny simulated dataset, and labels files from a real camera."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from agora.deploy.cli import main
from agora.deploy.vision_data import load_model
from agora.robot_core.vision.classifier import classify

pytestmark = [pytest.mark.slow, pytest.mark.timeout(60)]


def test_dataset_train_test_round_trip(tmp_path, capsys):
    data, held = tmp_path / "train", tmp_path / "held"
    for seed in (3, 4, 5, 6, 7):                       # five scenes: one is held out to calibrate on
        assert main(["vision", "dataset", "--frames", "12", "--seed", str(seed), "--out", str(data)]) == 0
    assert main(["vision", "dataset", "--frames", "12", "--seed", "9", "--out", str(held)]) == 0
    err = capsys.readouterr().err
    assert "dataset: 12/12 frames" in err                 # progress
    frames = sorted(data.glob("*.png"))
    assert len(frames) == 60 and all(f.with_suffix(".txt").exists() for f in frames)
    lines = frames[0].with_suffix(".txt").read_text().splitlines()
    assert len(lines) == 23 and {len(line) for line in lines} == {19} and set("".join(lines)) <= set(".#-+?")
    manifest = json.loads((data / "dataset.json").read_text())
    assert len(manifest["frames"]) == 60 and {r["seed"] for r in manifest["frames"]} == {3, 4, 5, 6, 7}

    model_path = tmp_path / "m.msgpack"
    assert main(["vision", "train", str(data), "--out", str(model_path), "--image-groups", "4",
                 "--cell-groups", "8"]) == 0
    out = capsys.readouterr().out
    assert "Distance to classified group" in out and "Distance to closest other group" in out and "Ratio" in out
    assert "calibrated on 12 held-out frames" in out       # one whole scene held out
    model = load_model(model_path)
    assert model.n_groups == 4 and model.params.confidence >= 0 and model.info["calibrated_on_frames"] == 12

    sheet = tmp_path / "sheet.png"
    assert main(["vision", "test", str(model_path), str(held), "--sheet", str(sheet), "--sheet-frames", "6"]) == 0
    out = capsys.readouterr().out
    for row in ("Confident      correct", "Confident      not classified", "Confident      incorrect",
                "Not confident  correct", "Not confident  not classified", "Not confident  incorrect"):
        assert row in out
    counts = [int(line.split()[-3 if "not classified" not in line else -2]) for line in out.splitlines()
              if line.startswith(("Confident", "Not confident"))]
    assert sum(counts) == 12 * 23 * 19 - sum(  # every cell is counted once, except those of unknown truth
        open(f.with_suffix(".txt")).read().count("?") for f in held.glob("*.png"))
    picture = cv2.imread(str(sheet))
    assert picture is not None and picture.shape[0] >= 143 * 2 and picture.shape[1] == 6 * (176 * 2 + 4)


def test_frames_from_a_real_camera_need_only_an_image_and_a_labels_file(tmp_path, capsys):
    folder = tmp_path / "camera"
    folder.mkdir()
    rng = np.random.default_rng(0)
    for i in range(10):
        rgb = np.empty((143, 176, 3), np.uint8)
        horizon = 5 + 6 * int(rng.integers(4, 15))
        rgb[:horizon] = (60, 70, 160)                 # a blue wall above ...
        rgb[horizon:] = (190, 160, 110)               # ... a beige floor
        rgb = np.clip(rgb + rng.normal(0, 4, rgb.shape), 0, 255).astype(np.uint8)
        cv2.imwrite(str(folder / f"img{i}.png"), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
        wall_rows = (horizon - 5) // 6
        (folder / f"img{i}.txt").write_text(("#" * 19 + "\n") * wall_rows + ("." * 19 + "\n") * (23 - wall_rows))
    model_path = tmp_path / "cam.msgpack"
    assert main(["vision", "train", str(folder), "--out", str(model_path), "--image-groups", "2",
                 "--cell-groups", "4", "--confidence", "0.5"]) == 0
    model = load_model(model_path)
    probe = np.full((143, 176, 3), (190, 160, 110), np.uint8)
    probe[:41] = (60, 70, 160)
    classes = classify(model, probe).classes
    assert (classes[:6] == 1).all() and (classes[8:] == 0).all()   # wall rows obstacle, floor rows free

    (folder / "img0.txt").write_text(("." * 19 + "\n") * 5 + "..x" + "." * 16 + "\n" + ("." * 19 + "\n") * 17)
    assert main(["vision", "train", str(folder), "--out", str(tmp_path / "bad.msgpack")]) == 2
    err = capsys.readouterr().err
    assert "img0.txt: line 6 column 3: unknown label 'x'" in err and not (tmp_path / "bad.msgpack").exists()
    assert main(["vision", "test", str(tmp_path / "missing.msgpack"), str(folder)]) == 2
    assert "cannot read obstacle model" in capsys.readouterr().err
