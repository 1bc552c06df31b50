"""Values the behaviour tests share: the default robot, a small environment, two cell values."""

from agora.robot_core.cells import encode_cells
from agora.robot_core.local_map import MapGeometry
from agora.robot_core.motion import default_robot_file, parse_robot_file

ROBOT_TOML = default_robot_file().read_text()
MOTION = parse_robot_file(ROBOT_TOML)
GEOMETRY = MapGeometry(env_cells=168)
FREE = int(encode_cells(False, 0.0, error_scale=40.0))
OCC = int(encode_cells(True, 0.0, error_scale=40.0))
