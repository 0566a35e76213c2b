"""A rollout as a ROS 2 log: one MCAP file (`stsopt simulate --log mcap`), for Foxglove and `ros2 bag play`.

At every recorded step (the monitor rate, 100 Hz by default), with the time t [s] of the rollout
(0 at the force onset) as stamp and log time:

| topic | type | what |
|---|---|---|
| `/joint_states` | `sensor_msgs/msg/JointState` | the simulated robot's 1-DoF joints, actual positions [rad] |
| `/joint_commands` | `sensor_msgs/msg/JointState` | the controller's command of the manifold's active joints [rad] |
| `/tf` | `tf2_msgs/msg/TFMessage` | `world` -> the root link (the free-flyer base pose) |
| `/hand_wrench/<hand frame>` | `geometry_msgs/msg/WrenchStamped` | the person's force on that hand [N], in the axes of the link that carries it, about that link's origin [N m] |
| `/cop` | `geometry_msgs/msg/PointStamped` | the centre of pressure from the MuJoCo contact forces, in `world`, on the floor (z = 0) [m]; none while no sole touches the floor |
| `/zmp_static` | `geometry_msgs/msg/PointStamped` | stsopt's static ZMP of the simulated state, in `world` [m]: x from the model, y the soles' midpoint (the model is sagittal), z = 0 |

and once, at t = 0, `/robot_description` (`std_msgs/msg/String`, the URDF as the robot's package
ships it, for `robot_state_publisher` and Foxglove's URDF layer). The MCAP metadata record
`stsopt` holds the cell, the verdict, the band and foot edges (from the soles' midpoint) and the
versions. The link frames other than the root are `robot_state_publisher`'s to publish from
`/joint_states` and the URDF.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np

from stsopt.errors import SimulationError
from stsopt.export.ros2 import (WORLD_FRAME, Ros2Log, joint_positions, joint_state, point, root_link, transform,
                                wrench)
from stsopt.manifold.manifold import Manifold
from stsopt.model.mujoco import import_mujoco, qpos_from_pin
from stsopt.version import __version__

#: ROS 2 topics of a rollout log
TOPICS = {"joint_states": "/joint_states", "joint_commands": "/joint_commands", "tf": "/tf", "cop": "/cop",
          "zmp_static": "/zmp_static"}
#: the prefix of the hand wrench topics (`/hand_wrench/<hand frame>`)
WRENCH_TOPIC = "/hand_wrench"


def topic_name(text: str) -> str:
    """`text` as a ROS 2 topic name token: letters, digits and '_' (anything else becomes '_')."""
    token = re.sub(r"[^A-Za-z0-9_]", "_", text)
    return token if token[:1].isalpha() else f"_{token}"


def hand_wrenches(sim, data, force_total: np.ndarray) -> list[tuple[str, np.ndarray, np.ndarray]]:
    """(link name, force, torque) of each hand, as `stsopt.sim.rollout.apply_hand_forces` applies them:
    the total force [N] split equally, at the hand point, in the axes of the MuJoCo body (a URDF link)
    that carries it and about that body's origin [N m]. `data` holds the kinematics of the state."""
    mujoco = import_mujoco()
    share = np.asarray(force_total, dtype=float) / len(sim.hand_points)
    out = []
    for body, local in sim.hand_points:
        R = data.xmat[body].reshape(3, 3)
        f_local = R.T @ share
        out.append((mujoco.mj_id2name(sim.model, mujoco.mjtObj.mjOBJ_BODY, body), f_local, np.cross(local, f_local)))
    return out


def rollout_log(manifold: Manifold, result, sim, foot_edges) -> Ros2Log:
    """The ROS 2 log of a rollout `result` (recorded with `record=True`) of `manifold` on `sim`."""
    from stsopt.sim.reference import kind_of

    S = result.series
    if S is None or len(S["t"]) == 0:
        raise SimulationError(f"{result.label}: the rollout has no recorded series to log")
    log = Ros2Log(error=SimulationError)
    mujoco = import_mujoco()
    robot = manifold.load_robot()
    base = root_link(robot.model)
    data = mujoco.MjData(sim.model)
    force = np.column_stack([S["force"], 0.0 * S["force"], S.get("force_vertical", 0.0 * S["force"])])
    topics = [topic_name(h) for h in sim.hand_frames]
    log.robot_description(robot, float(S["t"][0]))
    for k, t in enumerate(np.asarray(S["t"], dtype=float)):
        q = np.asarray(S["q"][k], dtype=float)  # recorded in every engine; MuJoCo's kinematics place the hands
        data.qpos[:] = qpos_from_pin(sim.model.qpos0, sim.qpos_of_pin, q)
        mujoco.mj_kinematics(sim.model, data)
        names, positions = joint_positions(robot.model, q)
        log.write(TOPICS["joint_states"], "sensor_msgs/msg/JointState", joint_state(t, names, positions), t)
        log.write(TOPICS["joint_commands"], "sensor_msgs/msg/JointState",
                  joint_state(t, manifold.joint_names, S["q_cmd"][k]), t)
        log.write(TOPICS["tf"], "tf2_msgs/msg/TFMessage",
                  {"transforms": [transform(t, WORLD_FRAME, base, q[0:3], q[3:7])]}, t)
        if np.isfinite(force[k]).all():
            for topic, (link, f, tau) in zip(topics, hand_wrenches(sim, data, force[k])):
                log.write(f"{WRENCH_TOPIC}/{topic}", "geometry_msgs/msg/WrenchStamped", wrench(t, link, f, tau), t)
        mid = (S["mid_x"][k], S["mid_y"][k])
        cop = np.asarray(S["cop"][k], dtype=float)
        if np.isfinite(cop).all():
            log.write(TOPICS["cop"], "geometry_msgs/msg/PointStamped",
                      point(t, WORLD_FRAME, [cop[0] + mid[0], cop[1] + mid[1], 0.0]), t)
        if math.isfinite(S["zmp_static"][k]):
            log.write(TOPICS["zmp_static"], "geometry_msgs/msg/PointStamped",
                      point(t, WORLD_FRAME, [S["zmp_static"][k] + mid[0], mid[1], 0.0]), t)
    failure = result.failure_time
    log.metadata("stsopt", {
        "format": "stsopt-rollout-log", "format_version": 1, "label": result.label, "kind": kind_of(manifold),
        "variant": manifold.variant, "robot": manifold.robot, "peak_N": result.peak, "rise_time_s": result.rise_time,
        "success": bool(result.success), "fell": bool(result.fell),
        "failure_time_s": failure if math.isfinite(failure) else "", "failure_reason": result.failure_reason,
        "band_m": list(manifold.band), "foot_edges_m": [float(e) for e in foot_edges],
        "hand_frames": list(sim.hand_frames), "stsopt_version": __version__})
    return log


def save_rollout_log(path: str | Path, manifold: Manifold, result, sim, foot_edges) -> Path:
    """Write the ROS 2 log of `result` to `path` (MCAP) atomically (see the module docstring)."""
    return rollout_log(manifold, result, sim, foot_edges).save(path)
