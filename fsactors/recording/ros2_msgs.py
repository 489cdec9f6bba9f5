"""ROS 2 message definitions (``.msg`` text) of the types the ROS 2 export writes, and their
complete ``ros2msg`` schemas as rosbag2 stores them in MCAP.

The standard types are those of ROS 2 Humble and later (field order and types are what CDR
encodes; comments are left out). ``eufs_msgs`` is not part of a ROS install: its two cone
messages are embedded here as the EUFS package defines them, so a bag reader needs nothing but
the file. A type's complete schema is its own definition followed by every type it uses, each
after a line of 80 ``=`` and ``MSG: <package>/msg/<Name>`` (rosbag2's message definition
encoding).
"""

from __future__ import annotations

import re

IMU = "sensor_msgs/msg/Imu"
NAV_SAT_FIX = "sensor_msgs/msg/NavSatFix"
ODOMETRY = "nav_msgs/msg/Odometry"
TF_MESSAGE = "tf2_msgs/msg/TFMessage"
CONE_ARRAY = "eufs_msgs/msg/ConeArrayWithCovariance"
ACKERMANN = "ackermann_msgs/msg/AckermannDriveStamped"

DEFINITIONS: dict[str, str] = {
    "builtin_interfaces/msg/Time": """
int32 sec
uint32 nanosec
""",
    "std_msgs/msg/Header": """
builtin_interfaces/Time stamp
string frame_id
""",
    "geometry_msgs/msg/Point": """
float64 x
float64 y
float64 z
""",
    "geometry_msgs/msg/Vector3": """
float64 x
float64 y
float64 z
""",
    "geometry_msgs/msg/Quaternion": """
float64 x 0
float64 y 0
float64 z 0
float64 w 1
""",
    "geometry_msgs/msg/Pose": """
Point position
Quaternion orientation
""",
    "geometry_msgs/msg/PoseWithCovariance": """
Pose pose
float64[36] covariance
""",
    "geometry_msgs/msg/Twist": """
Vector3 linear
Vector3 angular
""",
    "geometry_msgs/msg/TwistWithCovariance": """
Twist twist
float64[36] covariance
""",
    "geometry_msgs/msg/Transform": """
Vector3 translation
Quaternion rotation
""",
    "geometry_msgs/msg/TransformStamped": """
std_msgs/Header header
string child_frame_id
Transform transform
""",
    IMU: """
std_msgs/Header header
geometry_msgs/Quaternion orientation
float64[9] orientation_covariance
geometry_msgs/Vector3 angular_velocity
float64[9] angular_velocity_covariance
geometry_msgs/Vector3 linear_acceleration
float64[9] linear_acceleration_covariance
""",
    "sensor_msgs/msg/NavSatStatus": """
int8 STATUS_NO_FIX = -1
int8 STATUS_FIX = 0
int8 STATUS_SBAS_FIX = 1
int8 STATUS_GBAS_FIX = 2
int8 status
uint16 SERVICE_GPS = 1
uint16 SERVICE_GLONASS = 2
uint16 SERVICE_COMPASS = 4
uint16 SERVICE_GALILEO = 8
uint16 service
""",
    NAV_SAT_FIX: """
std_msgs/Header header
NavSatStatus status
float64 latitude
float64 longitude
float64 altitude
float64[9] position_covariance
uint8 COVARIANCE_TYPE_UNKNOWN = 0
uint8 COVARIANCE_TYPE_APPROXIMATED = 1
uint8 COVARIANCE_TYPE_DIAGONAL_KNOWN = 2
uint8 COVARIANCE_TYPE_KNOWN = 3
uint8 position_covariance_type
""",
    ODOMETRY: """
std_msgs/Header header
string child_frame_id
geometry_msgs/PoseWithCovariance pose
geometry_msgs/TwistWithCovariance twist
""",
    TF_MESSAGE: """
geometry_msgs/TransformStamped[] transforms
""",
    "eufs_msgs/msg/ConeWithCovariance": """
geometry_msgs/Point point
float64[4] covariance
""",
    CONE_ARRAY: """
std_msgs/Header header
ConeWithCovariance[] blue_cones
ConeWithCovariance[] yellow_cones
ConeWithCovariance[] orange_cones
ConeWithCovariance[] big_orange_cones
ConeWithCovariance[] unknown_color_cones
""",
    "ackermann_msgs/msg/AckermannDrive": """
float32 steering_angle
float32 steering_angle_velocity
float32 speed
float32 acceleration
float32 jerk
""",
    ACKERMANN: """
std_msgs/Header header
AckermannDrive drive
""",
}

_PRIMITIVES = {"bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16",
               "int32", "uint32", "int64", "uint64", "string", "wstring"}
_SEPARATOR = "=" * 80


def _field_types(name: str) -> list[str]:
    """The full names of the message types ``name``'s fields use, in field order."""
    package = name.split("/")[0]
    out = []
    for line in DEFINITIONS[name].strip().splitlines():
        base = re.sub(r"\[\d*\]$", "", line.split()[0])
        if base in _PRIMITIVES:
            continue
        pkg, _, short = base.rpartition("/")
        out.append(f"{pkg or package}/msg/{short}")
    return out


def schema_text(name: str) -> str:
    """The complete ``ros2msg`` schema of message type ``name`` (e.g. ``sensor_msgs/msg/Imu``):
    KeyError for a type not defined here."""
    seen, order, todo = {name}, [], list(_field_types(name))
    while todo:
        dep = todo.pop(0)
        if dep not in seen:
            seen.add(dep)
            order.append(dep)
            todo += _field_types(dep)
    parts = [DEFINITIONS[name].strip()]
    parts += [f"{_SEPARATOR}\nMSG: {dep}\n{DEFINITIONS[dep].strip()}" for dep in order]
    return "\n".join(parts) + "\n"
