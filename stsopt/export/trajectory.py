"""A manifold as a ROS 2 joint trajectory over s: one MCAP file (`stsopt export ... --mcap`), for `ros2 bag play`.

The manifold is sampled at `samples` evenly spaced s in [0, 1]; sample s is stamped (and logged) at
t = s * `duration` [s] (default 1 s: the time in seconds reads as s; `ros2 bag play --rate 0.25`
plays it in 4 s). A 2-D manifold is sampled along s_h at the s_v of zero vertical force. Topics:

| topic | type | what |
|---|---|---|
| `/manifold/joint_states` | `sensor_msgs/msg/JointState` | q(s) of every 1-DoF joint [rad]; velocity dq/ds / duration [rad/s] (0 for the joints the manifold does not move) |
| `/manifold/s` | `std_msgs/msg/Float64` | s (on a 2-D manifold s_h) |
| `/tf` | `tf2_msgs/msg/TFMessage` | `world` -> the root link: the base placed with the anchor sole on the floor (`Manifold.configuration`) |
| `/robot_description` | `std_msgs/msg/String` | the URDF, once at t = 0 |

To see the postures: `ros2 bag play manifold.mcap --remap /manifold/joint_states:=/joint_states` with
`robot_state_publisher`, or open the file in Foxglove. The MCAP metadata record `stsopt` names the
robot, variant, f_max [N], band [m], the time scale and the artifact's SHA-256.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np

from stsopt.export.ros2 import WORLD_FRAME, Ros2Log, joint_positions, joint_state, root_link, transform
from stsopt.export.format import MCAP_FILE, ExportError
from stsopt.manifold.manifold import Manifold, canonical_json
from stsopt.version import __version__

#: ROS 2 topics of a manifold trajectory
TOPICS = {"joint_states": "/manifold/joint_states", "s": "/manifold/s", "tf": "/tf"}
#: default samples along s (ds = 0.01) and seconds per unit s
SAMPLES = 101
DURATION = 1.0


def artifact_digest(manifold: Manifold) -> str:
    """SHA-256 (hex) of the manifold's canonical artifact JSON (what export.json and the logs name)."""
    return hashlib.sha256(canonical_json(manifold.payload).encode()).hexdigest()


def trajectory_points(manifold: Manifold, samples: int = SAMPLES) -> np.ndarray:
    """The points of the trajectory: s (N,) in 1-D; (s_h, s_v) pairs (N, 2) in 2-D, s_v at zero vertical force."""
    s = np.linspace(0.0, 1.0, samples)
    if manifold.dims == 1:
        return s
    s_v = manifold.s_of_force(0.0, 0.0)[1]
    return np.column_stack([s, np.full(samples, s_v)])


def manifold_log(manifold: Manifold, samples: int = SAMPLES, duration: float = DURATION) -> Ros2Log:
    """The ROS 2 log of `manifold` as a joint trajectory over s (see the module docstring).

    Raises:
        ExportError: fewer than 2 samples, a duration that is not positive, or no mcap packages.
    """
    if int(samples) != samples or samples < 2:
        raise ExportError(f"samples = {samples!r}: expected an integer >= 2")
    if not (np.isfinite(duration) and duration > 0):
        raise ExportError(f"duration = {duration!r}: expected a positive number of seconds per unit s")
    log = Ros2Log(error=ExportError)
    robot = manifold.load_robot()
    points = trajectory_points(manifold, int(samples))
    q_all = manifold.configuration(points)
    dq_ds = manifold.active_derivative(points)
    names, _ = joint_positions(robot.model, q_all[0])
    column = {name: k for k, name in enumerate(names)}
    active = [column[n] for n in manifold.joint_names]
    base = root_link(robot.model)
    log.robot_description(robot, 0.0)
    s_h = points if manifold.dims == 1 else points[:, 0]
    for k, q in enumerate(q_all):
        t = float(s_h[k]) * duration
        _, positions = joint_positions(robot.model, q)
        velocity = np.zeros(len(names))
        velocity[active] = dq_ds[k] / duration
        log.write(TOPICS["joint_states"], "sensor_msgs/msg/JointState",
                  joint_state(t, names, positions, velocity), t)
        log.write(TOPICS["s"], "std_msgs/msg/Float64", {"data": float(s_h[k])}, t)
        log.write(TOPICS["tf"], "tf2_msgs/msg/TFMessage",
                  {"transforms": [transform(t, WORLD_FRAME, base, q[0:3], q[3:7])]}, t)
    log.metadata("stsopt", {
        "format": "stsopt-manifold-trajectory", "format_version": 1, "robot": manifold.robot,
        "variant": manifold.variant, "dims": manifold.dims, "f_max_N": manifold.f_max, "band_m": list(manifold.band),
        "samples": int(samples), "seconds_per_unit_s": float(duration),
        "s_vertical": float(points[0, 1]) if manifold.dims == 2 else "",
        "active_joints": list(manifold.joint_names),
        "artifact_sha256": artifact_digest(manifold),
        "stsopt_version": __version__})
    return log


def save_manifold_log(manifold: Manifold, path: str | Path, samples: int = SAMPLES,
                      duration: float = DURATION) -> Path:
    """Write the trajectory of `manifold` (see `manifold_log`) to `path` (MCAP) atomically."""
    return manifold_log(manifold, samples, duration).save(path)
