"""The mission bag (issue 30, point 3) read back by two readers that share no code with agora's
writer: rosbags (with its own ROS 2 Humble type definitions) and mcap-ros2-support's decoder."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from agora.agents.bag import TICK_NS, MissionBag
from agora.robot_core.cells import UNDETERMINED, UNMAPPED, encode_cells

COV = np.array([[1e-4, 2e-5], [2e-5, 3e-4]])


@pytest.fixture
def bag_file(tmp_path: Path) -> Path:
    path = tmp_path / "mission.mcap"
    bag = MissionBag(path, cell_m=0.02, origin_m=(-1.0, 2.0))
    grid = np.full((56, 84), UNMAPPED, dtype=np.uint8)  # 84 wide, 56 tall: rows and columns must not swap
    grid[10:20, 30:40] = encode_cells(False, 3.0, error_scale=40.0)
    grid[5, :] = encode_cells(True, 0.0, error_scale=40.0)
    grid[30, 30] = UNDETERMINED
    for tick in range(1, 11):
        bag.estimated_pose(tick, "r1", x_m=0.5, y_m=0.25 * tick, theta_rad=math.pi / 2, cov_xy_m2=COV)
        bag.true_pose(tick, "r1", x_m=0.5 + 0.01 * tick, y_m=0.25 * tick, theta_rad=math.pi / 2)
        if tick % 5 == 0:
            bag.metrics(tick, {"tick": tick, "area_mapped": 0.01 * tick})
            bag.occupancy_map(tick, grid)
    bag.close()
    bag.close()  # idempotent
    return path


def test_rosbags_reads_every_topic_as_the_ros_2_type_it_names(bag_file: Path) -> None:
    with AnyReader([bag_file], default_typestore=get_typestore(Stores.ROS2_HUMBLE)) as reader:
        counts = {c.topic: (c.msgtype, c.msgcount) for c in reader.connections}
        messages = [(c.topic, t, reader.deserialize(raw, c.msgtype)) for c, t, raw in reader.messages()]
    assert counts == {"/r1/pose": ("geometry_msgs/msg/PoseWithCovarianceStamped", 10),
                      "/tf": ("tf2_msgs/msg/TFMessage", 10),
                      "/r1/true_pose": ("geometry_msgs/msg/PoseStamped", 10),
                      "/metrics/area_mapped": ("std_msgs/msg/Float64", 2),
                      "/map": ("nav_msgs/msg/OccupancyGrid", 2), "/r1/path": ("nav_msgs/msg/Path", 2)}
    pose = next(m for topic, t, m in messages if topic == "/r1/pose" and t == 4 * TICK_NS)
    assert (pose.header.stamp.sec, pose.header.frame_id) == (4, "map")
    assert (pose.pose.pose.position.x, pose.pose.pose.position.y) == pytest.approx((-0.5, 3.0))  # origin added
    assert pose.pose.pose.orientation.z == pytest.approx(math.sin(math.pi / 4))
    np.testing.assert_allclose(pose.pose.covariance.reshape(6, 6)[:2, :2], COV)
    tf = next(m for topic, t, m in messages if topic == "/tf" and t == 4 * TICK_NS).transforms[0]
    assert tf.child_frame_id == "r1/base_link" and tf.transform.translation.y == pytest.approx(3.0)
    grid = next(m for topic, t, m in messages if topic == "/map" and t == 10 * TICK_NS)
    assert (grid.info.width, grid.info.height, grid.info.origin.position.x) == (84, 56, -1.0)
    cells = grid.data.reshape(56, 84)  # row 0 is the lowest y, as ROS stores a map
    assert (cells[10:20, 30:40] == 0).all() and (cells[5] == 100).all()
    assert cells[30, 30] == -1 and (cells == -1).sum() == 56 * 84 - 100 - 84
    path = next(m for topic, t, m in messages if topic == "/r1/path" and t == 10 * TICK_NS)
    assert len(path.poses) == 10 and path.poses[-1].pose.position.x == pytest.approx(-1.0 + 0.6)


def test_mcap_ros2_support_decodes_the_same_bag(bag_file: Path) -> None:
    with bag_file.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        area = [(message.log_time, decoded.data) for _, channel, message, decoded in reader.iter_decoded_messages()
                if channel.topic == "/metrics/area_mapped"]
    assert area == [(5 * TICK_NS, pytest.approx(0.05)), (10 * TICK_NS, pytest.approx(0.10))]
