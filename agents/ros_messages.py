"""The ROS 2 message definitions a mission bag uses, in the ``.msg`` text MCAP files carry.

A ROS 2 MCAP schema is the message's own definition followed by each type it
uses, every one introduced by a line of ``=`` and ``MSG: package/Type``. The
definitions here are the standard ROS 2 interfaces (``builtin_interfaces``,
``std_msgs``, ``geometry_msgs``, ``nav_msgs``, ``tf2_msgs``), field for field,
without their comments.
"""

from __future__ import annotations

_DEFINITIONS = {
    "builtin_interfaces/Time": "int32 sec\nuint32 nanosec",
    "std_msgs/Header": "builtin_interfaces/Time stamp\nstring frame_id",
    "std_msgs/Float64": "float64 data",
    "geometry_msgs/Point": "float64 x\nfloat64 y\nfloat64 z",
    "geometry_msgs/Quaternion": "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1",
    "geometry_msgs/Vector3": "float64 x\nfloat64 y\nfloat64 z",
    "geometry_msgs/Pose": "Point position\nQuaternion orientation",
    "geometry_msgs/PoseStamped": "std_msgs/Header header\nPose pose",
    "geometry_msgs/PoseWithCovariance": "Pose pose\nfloat64[36] covariance",
    "geometry_msgs/PoseWithCovarianceStamped": "std_msgs/Header header\nPoseWithCovariance pose",
    "geometry_msgs/Transform": "Vector3 translation\nQuaternion rotation",
    "geometry_msgs/TransformStamped": "std_msgs/Header header\nstring child_frame_id\nTransform transform",
    "tf2_msgs/TFMessage": "geometry_msgs/TransformStamped[] transforms",
    "nav_msgs/MapMetaData": "builtin_interfaces/Time map_load_time\nfloat32 resolution\nuint32 width\n"
                            "uint32 height\ngeometry_msgs/Pose origin",
    "nav_msgs/OccupancyGrid": "std_msgs/Header header\nMapMetaData info\nint8[] data",
    "nav_msgs/Path": "std_msgs/Header header\ngeometry_msgs/PoseStamped[] poses",
}
_PRIMITIVES = {"bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16", "int32", "uint32",
               "int64", "uint64", "string", "wstring"}


def _uses(name: str) -> list[str]:
    """The full names of the message types ``name``'s fields have (a bare name is of the same package)."""
    package = name.split("/")[0]
    used = []
    for line in _DEFINITIONS[name].splitlines():
        kind = line.split()[0].split("[")[0]
        if kind not in _PRIMITIVES:
            used.append(kind if "/" in kind else f"{package}/{kind}")
    return used


def schema_text(name: str) -> str:
    """The MCAP schema of ``name`` (e.g. ``"nav_msgs/OccupancyGrid"``): its definition, then every type it uses."""
    order: list[str] = []
    pending = _uses(name)
    while pending:
        kind = pending.pop(0)
        if kind not in order:
            order.append(kind)
            pending += _uses(kind)
    parts = [_DEFINITIONS[name]] + [f"{'=' * 80}\nMSG: {kind}\n{_DEFINITIONS[kind]}" for kind in order]
    return "\n".join(parts) + "\n"


def datatype(name: str) -> str:
    """The ROS 2 type name as bags spell it: ``nav_msgs/msg/OccupancyGrid``."""
    package, message = name.split("/")
    return f"{package}/msg/{message}"
