"""ROS 2 messages in MCAP files: the message definitions, their constructors and one atomic writer.

stsopt writes ROS 2 logs without ROS 2 (it cannot be installed from PyPI): the MCAP container comes
from PyPI `mcap`, the CDR serialisation from `mcap-ros2-support` (`pip install 'stsopt[ros]'`).
Foxglove opens the files; `ros2 bag play FILE.mcap` plays them (rosbag2's MCAP storage plugin).

- `SCHEMAS`: the ROS 2 message definitions stsopt writes (`sensor_msgs/msg/JointState`,
  `geometry_msgs/msg/WrenchStamped`, `geometry_msgs/msg/PointStamped`, `tf2_msgs/msg/TFMessage`,
  `std_msgs/msg/String`, `std_msgs/msg/Float64`), in the `ros2msg` text that rosbag2 stores (the type, then each nested
  type after a line of `=`), the field names and types of ROS 2's `common_interfaces`.
- `Ros2Log`: collects messages in memory and writes the MCAP file with `stsopt.files.write_atomic`
  (complete or not there at all).
- `header`, `joint_state`, `transform`, `wrench`, `point`: the messages as dicts, times in seconds.
- `joint_positions`: names and positions of a Pinocchio configuration's 1-DoF joints (the
  `JointState` of `robot_state_publisher`).

Units are SI as in ROS (REP 103): m, rad, N, N m, s; quaternions (x, y, z, w).
"""

from __future__ import annotations

import io
import json
import math
from pathlib import Path

import numpy as np

from stsopt.errors import StsoptError
from stsopt.files import write_atomic

_SEPARATOR = "=" * 80
_TIME = "int32 sec\nuint32 nanosec"
_HEADER = "builtin_interfaces/Time stamp\nstring frame_id"
_VECTOR3 = "float64 x\nfloat64 y\nfloat64 z"
_QUATERNION = "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1"


def _definition(main: str, *nested: tuple[str, str]) -> str:
    """A ROS 2 message definition with its nested types, as rosbag2 stores it."""
    return "\n".join([main, *(f"{_SEPARATOR}\nMSG: {name}\n{text}" for name, text in nested)]) + "\n"


_STAMP = (("std_msgs/Header", _HEADER), ("builtin_interfaces/Time", _TIME))

#: ROS 2 type name -> message definition (ros2msg)
SCHEMAS = {
    "sensor_msgs/msg/JointState": _definition(
        "std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\nfloat64[] effort", *_STAMP),
    "geometry_msgs/msg/WrenchStamped": _definition(
        "std_msgs/Header header\nWrench wrench", *_STAMP, ("geometry_msgs/Wrench", "Vector3 force\nVector3 torque"),
        ("geometry_msgs/Vector3", _VECTOR3)),
    "geometry_msgs/msg/PointStamped": _definition(
        "std_msgs/Header header\nPoint point", *_STAMP, ("geometry_msgs/Point", _VECTOR3)),
    "tf2_msgs/msg/TFMessage": _definition(
        "geometry_msgs/TransformStamped[] transforms",
        ("geometry_msgs/TransformStamped", "std_msgs/Header header\nstring child_frame_id\nTransform transform"),
        *_STAMP, ("geometry_msgs/Transform", "Vector3 translation\nQuaternion rotation"),
        ("geometry_msgs/Vector3", _VECTOR3), ("geometry_msgs/Quaternion", _QUATERNION)),
    "std_msgs/msg/String": _definition("string data"),
    "std_msgs/msg/Float64": _definition("float64 data"),
}
#: the fixed frame of stsopt's logs (the simulation's floor, z up; REP 105's `world`)
WORLD_FRAME = "world"
#: how to install what the MCAP outputs need
INSTALL_HINT = "pip install 'stsopt[ros]' (PyPI mcap and mcap-ros2-support)"


def mcap_unavailable() -> str:
    """Why MCAP files cannot be written here ('' when they can)."""
    try:
        import mcap  # noqa: F401
        import mcap_ros2.writer  # noqa: F401
    except ImportError:
        return f"writing MCAP needs the mcap packages: {INSTALL_HINT}"
    return ""


def nanoseconds(t: float) -> int:
    """A time [s] as integer nanoseconds (MCAP's log time)."""
    return int(round(float(t) * 1e9))


def header(t: float, frame_id: str = "") -> dict:
    """A `std_msgs/Header` at time `t` [s] (0 is the start of the log)."""
    ns = nanoseconds(t)
    return {"stamp": {"sec": ns // 1_000_000_000, "nanosec": ns % 1_000_000_000}, "frame_id": frame_id}


def _floats(values) -> list[float]:
    return [float(v) for v in np.asarray(values, dtype=float).ravel()]


def joint_state(t: float, names, position, velocity=()) -> dict:
    """A `sensor_msgs/JointState` [rad, rad/s] (no efforts; velocities may be empty)."""
    return {"header": header(t), "name": [str(n) for n in names], "position": _floats(position),
            "velocity": _floats(velocity), "effort": []}


def transform(t: float, parent: str, child: str, translation, quaternion_xyzw) -> dict:
    """A `geometry_msgs/TransformStamped`: the pose of `child` in `parent` [m; quaternion x, y, z, w]."""
    x, y, z = _floats(translation)
    qx, qy, qz, qw = _floats(quaternion_xyzw)
    return {"header": header(t, parent), "child_frame_id": child,
            "transform": {"translation": {"x": x, "y": y, "z": z},
                          "rotation": {"x": qx, "y": qy, "z": qz, "w": qw}}}


def _vector(values) -> dict:
    x, y, z = _floats(values)
    return {"x": x, "y": y, "z": z}


def wrench(t: float, frame_id: str, force, torque) -> dict:
    """A `geometry_msgs/WrenchStamped` in `frame_id`'s axes, about its origin [N, N m]."""
    return {"header": header(t, frame_id), "wrench": {"force": _vector(force), "torque": _vector(torque)}}


def point(t: float, frame_id: str, xyz) -> dict:
    """A `geometry_msgs/PointStamped` [m]."""
    return {"header": header(t, frame_id), "point": _vector(xyz)}


def joint_positions(model, q: np.ndarray) -> tuple[list[str], np.ndarray]:
    """Names and positions [rad or m] of the 1-DoF joints (revolute, prismatic; a continuous joint's
    angle from its cos, sin) of the Pinocchio configuration `q`, in model order; the free-flyer root
    is left out (it is the base's transform)."""
    names, values = [], []
    for jid in range(1, model.njoints):
        joint = model.joints[jid]
        if joint.nv != 1:  # the free flyer (or a spherical or planar joint): not a JointState entry
            continue
        names.append(model.names[jid])
        values.append(q[joint.idx_q] if joint.nq == 1 else math.atan2(q[joint.idx_q + 1], q[joint.idx_q]))
    return names, np.array(values, dtype=float)


def root_link(model) -> str:
    """The URDF link on the free-flyer root joint of the Pinocchio `model` (the base transform's child frame)."""
    import pinocchio as pin

    for frame in model.frames:
        if frame.type == pin.FrameType.BODY and frame.parentJoint == 1:
            return frame.name
    raise StsoptError(f"robot model {model.name!r}: no link on the root joint")


class Ros2Log:
    """ROS 2 messages collected into one MCAP file in memory, written atomically by `save`.

    Args:
        error: the `StsoptError` subclass of the messages (e.g. `SimulationError`).
    """

    def __init__(self, error: type[StsoptError] = StsoptError):
        reason = mcap_unavailable()
        if reason:
            raise error(reason)
        from mcap_ros2.writer import Writer

        self.error = error
        self._buffer = io.BytesIO()
        self._writer = Writer(self._buffer)
        self._schemas: dict = {}
        self.counts: dict[str, int] = {}

    def write(self, topic: str, type_name: str, message: dict, t: float) -> None:
        """Log `message` (of the ROS 2 type `type_name`, a key of `SCHEMAS`) on `topic` at time `t` [s]."""
        schema = self._schemas.get(type_name)
        if schema is None:
            schema = self._schemas[type_name] = self._writer.register_msgdef(type_name, SCHEMAS[type_name])
        ns = nanoseconds(t)
        sequence = self.counts.get(topic, 0)
        self._writer.write_message(topic, schema, message, log_time=ns, publish_time=ns, sequence=sequence)
        self.counts[topic] = sequence + 1

    def robot_description(self, robot, t: float = 0.0) -> None:
        """Log the robot's URDF, as its package ships it, on `/robot_description` (`std_msgs/String`) at
        `t` [s], as `robot_state_publisher` publishes it; nothing when the URDF file is not there."""
        path = Path(robot.urdf_path) if robot.urdf_path else None
        if path is not None and path.is_file():
            self.write("/robot_description", "std_msgs/msg/String", {"data": path.read_text()}, t)

    def metadata(self, name: str, values: dict) -> None:
        """An MCAP metadata record `name` (strings as they are, other values as JSON)."""
        self._writer.add_metadata(name, {str(k): v if isinstance(v, str) else json.dumps(v)
                                         for k, v in values.items()})

    def save(self, path: str | Path) -> Path:
        """Finish the file and write it to `path` with `write_atomic`."""
        self._writer.finish()
        return write_atomic(path, self._buffer.getvalue(), error=self.error)
