"""Frame plumbing (4.2.3): a camera world renders frames, the driver publishes them, the recorder logs them."""

from __future__ import annotations

import asyncio
from pathlib import Path

import cv2
import numpy as np
import pytest
from rerun.chunk import RrdReader

from agora.agents.recorder import Recorder
from agora.agents.recording import RecordingTarget, open_recording, read_entity_paths
from agora.agents.runtime import keys
from agora.drivers.sim_driver import SimDriver
from agora.robot_core.motion import Move, default_robot_file, load_robot_file
from agora.schemas.codec import decode, encode
from agora.schemas.robot import CameraFrame
from agora.schemas.sim import CaptureReply
from agora.sim.floors import generate_floor
from agora.sim.world import WorldActor, WorldState
from tests.conftest import scaled_s

pytestmark = pytest.mark.timeout(30)
MOTION = load_robot_file(default_robot_file())
FLOOR = generate_floor(np.random.default_rng(3))
MOVES = [Move.forward(100_000), Move.rotate(1), Move.forward(0), Move.rotate(-1), Move.forward(300_000)]


def test_a_camera_world_captures_frames_and_moves_exactly_like_an_ideal_one() -> None:
    ideal = WorldState.create(FLOOR, MOTION, ["r1", "r2"], seed=4)
    camera = WorldState.create(FLOOR, MOTION, ["r1", "r2"], seed=4, sensor="camera")
    for tick, move in enumerate(MOVES):
        a, b = ideal.capture("r1", tick), camera.capture("r1", tick)
        assert a.scan is not None and a.frame is None
        assert b.scan is None and b.frame is not None
        assert b.frame.rgb.shape == (MOTION.camera_height_px, MOTION.camera_width_px, 3)
        assert b.frame.scan_id == a.scan.scan_id and b.frame.tick == tick
        assert a.compass == b.compass
        for world in (ideal, camera):
            world.execute("r1", move)
            world.execute("r2", None)
    assert ideal.robots["r1"].pose == camera.robots["r1"].pose
    assert ideal.truth().scan_poses == camera.truth().scan_poses
    # Frames change as the robot moves, and survive the wire unchanged.
    first, last = camera.capture("r1", 10).frame, None
    camera.execute("r1", Move.rotate(1))
    last = camera.capture("r1", 11).frame
    assert first is not None and last is not None and first.rgb.tobytes() != last.rgb.tobytes()
    reply = camera.capture("r2", 12)
    back = decode(encode(reply), CaptureReply)
    assert back.scan is None and back.frame is not None
    assert back.frame.rgb.tobytes() == reply.frame.rgb.tobytes()


def test_an_unknown_sensor_is_refused() -> None:
    with pytest.raises(ValueError, match="sensor must be one of ideal, camera"):
        WorldState.create(FLOOR, MOTION, ["r1"], seed=0, sensor="lidar")


async def test_the_driver_publishes_frames_and_the_recorder_logs_them(open_bus, wait_routed, tmp_path: Path,
                                                                      asyncio_debug) -> None:
    state = WorldState.create(FLOOR, MOTION, ["r1", "r2"], seed=1, sensor="camera")
    world = WorldActor(open_bus("world"), state, lockstep=False)
    rrd = tmp_path / "frames.rrd"
    recording = open_recording(RecordingTarget(save_path=rrd), recording_id="frames")
    recorder = Recorder(open_bus("recorder"), recording, env_cells=FLOOR.size_cells, cell_m=FLOOR.cell_m,
                        map_every=0)
    robot_bus = open_bus("r1")
    heard: list[CameraFrame] = []
    heard_event = asyncio.Event()

    async def hear(_key: str, frame: CameraFrame) -> None:
        heard.append(frame)
        heard_event.set()

    listener = open_bus("listener")
    tasks = [asyncio.get_running_loop().create_task(a.run()) for a in (world,)]
    try:
        await asyncio.wait_for(world.started.wait(), scaled_s(10))
        tasks.append(asyncio.get_running_loop().create_task(recorder.run()))
        await asyncio.wait_for(recorder.started.wait(), scaled_s(10))
        listener.subscribe(keys.robot_sensor("*", "camera"), hear, expected=CameraFrame)
        for sensor in ("camera", "compass", "odometry"):  # the recorder's subscriptions reach the robot's router
            await wait_routed(robot_bus, keys.robot_sensor("r1", sensor), "subscriber")
        driver = SimDriver(robot_bus, "r1")
        await driver.start()
        readings = [await driver.sense(tick) for tick in range(3)]
        assert all(r.frame is not None and r.scan is None for r in readings)
        while recorder.frames_logged < 3 or recorder.readings_logged < 6:   # 3 compass and 3 odometry readings
            recorder.frame_logged.clear()
            await asyncio.wait_for(recorder.frame_logged.wait(), scaled_s(10))
        while len(heard) < 3:
            heard_event.clear()
            await asyncio.wait_for(heard_event.wait(), scaled_s(10))
        assert [f.tick for f in heard] == [0, 1, 2]
        assert heard[0].rgb.tobytes() == readings[0].frame.rgb.tobytes()
    finally:
        for actor in (recorder, world):
            actor.stop()
        await asyncio.gather(*tasks, return_exceptions=True)
        recording.close()
    paths = read_entity_paths(rrd)
    assert "robots/r1/sensors/camera" in paths
    assert {"robots/r1/sensors/compass", "robots/r1/sensors/odometry/burst_us"} <= set(paths)
    assert "robots/r1/sensors/footprint" not in read_entity_paths(rrd)  # a camera world sends no scans


@pytest.mark.slow
async def test_a_camera_mission_records_every_robots_frames(tmp_path: Path) -> None:
    # The whole of `agora run --sensor camera` (V2's mission wiring) over this plumbing.
    from agora.deploy.mission import MissionConfig, run_mission
    from agora.deploy.vision import SHIPPED_MODEL

    cfg = MissionConfig(robots=2, steps=3, seed=0, sensor="camera", obstacle_model=SHIPPED_MODEL, out=tmp_path,
                        metrics_every=3, map_every=0)
    await run_mission(cfg)
    paths = read_entity_paths(tmp_path / "recording.rrd")
    assert {"robots/r1/sensors/camera", "robots/r2/sensors/camera"} <= paths
    # One image per tick, each a JPEG of the camera's size.
    ticks, shapes = [], set()
    for chunk in RrdReader(tmp_path / "recording.rrd").stream():
        if chunk.entity_path == "/robots/r1/sensors/camera":
            batch = chunk.to_record_batch()
            ticks += batch.column("tick").to_pylist()
            for blob in batch.column("EncodedImage:blob").to_pylist():
                image = cv2.imdecode(np.frombuffer(bytes(blob[0]), np.uint8), cv2.IMREAD_COLOR)
                shapes.add(image.shape)
    assert sorted(ticks) == [1, 2, 3]
    assert shapes == {(MOTION.camera_height_px, MOTION.camera_width_px, 3)}
    # The viewer lays out a view of each robot's camera: the last blueprint sent has both.
    reader = RrdReader(tmp_path / "recording.rrd")
    origins = [_view_origins(reader, store) for store in reader.blueprints()]
    assert any({"/robots/r1/sensors/camera", "/robots/r2/sensors/camera"} <= found for found in origins)


def _view_origins(reader: RrdReader, store: object) -> set[str]:
    found: set[str] = set()
    for chunk in reader.stream(store=store):
        batch = chunk.to_record_batch()
        for name in batch.schema.names:
            if "origin" in name.lower():
                found.update(str(v[0]) for v in batch.column(name).to_pylist() if v)
    return found
