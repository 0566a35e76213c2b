"""A rollout as a Rerun recording: one .rrd file (`stsopt simulate --log rrd`), the robot from its URDF.

Written with PyPI `rerun-sdk` (`pip install 'stsopt[rerun]'`): built in memory, then
`stsopt.files.write_atomic`. `rerun FILE.rrd` opens it. Timeline `t` [s]: the rollout's time, 0 at
the force onset, at the monitor rate. Entities:

| entity | archetype | what |
|---|---|---|
| the robot (`rerun.urdf.UrdfTree`, static) | meshes and fixed transforms | the URDF, `package://` paths resolved |
| `transforms/<joint>` | `Transform3D` | each 1-DoF joint at its actual angle (parent link -> child link) |
| `transforms/base` | `Transform3D` | `world` -> the root link: the floating base's pose |
| `world/cop`, `world/zmp_static` | `Points3D` | the CoP from the contact forces and stsopt's static ZMP, on the floor [m] |
| `world/hand_force/<hand frame>` | `Arrows3D` | the person's force on the hand, from the hand point, `ARROW_M_PER_N` m per N |
| `plots/force`, `plots/force_measured`, `plots/s`, `plots/cop_x`, `plots/zmp_static_x`, `plots/cop_margin` | `Scalars` | [N], [N], s, [m] relative to the soles' midpoint |
| `joints/<joint>/command`, `joints/<joint>/actual` | `Scalars` | the manifold's active joints [rad] |
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np

from stsopt.errors import SimulationError
from stsopt.files import write_atomic
from stsopt.manifold.manifold import Manifold
from stsopt.model.mujoco import urdf_text

#: length of the hand force arrows [m per N] (100 N: 0.2 m)
ARROW_M_PER_N = 0.002
#: how to install what `--log rrd` needs
INSTALL_HINT = "pip install 'stsopt[rerun]' (PyPI rerun-sdk)"
#: the fixed frame of the recording
WORLD_FRAME = "world"


def rerun_unavailable() -> str:
    """Why .rrd files cannot be written here ('' when they can)."""
    try:
        import rerun  # noqa: F401
        import rerun.urdf  # noqa: F401
    except ImportError:
        return f"writing .rrd needs the Rerun SDK: {INSTALL_HINT}"
    return ""


def _scalars(rec, rr, entity: str, times: np.ndarray, values) -> None:
    values = np.asarray(values, dtype=float)
    keep = np.isfinite(values)
    if keep.any():
        rec.send_columns(entity, indexes=[rr.TimeColumn("t", duration=times[keep])],
                         columns=rr.Scalars.columns(scalars=values[keep]))


def rollout_rrd(manifold: Manifold, result, sim) -> bytes:
    """The Rerun recording (.rrd bytes) of a rollout `result` (recorded with `record=True`) of `manifold`
    on `sim` (see the module docstring)."""
    reason = rerun_unavailable()
    if reason:
        raise SimulationError(reason)
    import pinocchio as pin
    import rerun as rr
    from rerun.urdf import UrdfTree

    S = result.series
    if S is None or len(S["t"]) == 0:
        raise SimulationError(f"{result.label}: the rollout has no recorded series to log")
    robot = manifold.load_robot()
    model, data = robot.model, robot.model.createData()
    times = np.asarray(S["t"], dtype=float)
    q_all = np.asarray(S["q"], dtype=float)  # the Pinocchio configurations (recorded in every engine)
    rec = rr.RecordingStream("stsopt", recording_id=f"stsopt-{result.label}-{result.peak:g}N-{result.rise_time:g}s",
                             send_properties=False)
    rec.set_log_time_enabled(False)  # no wall-clock column: the file depends only on the rollout
    memory = rec.memory_recording()
    with tempfile.TemporaryDirectory(prefix="stsopt-urdf-") as folder:  # the URDF with absolute mesh paths
        path = Path(folder) / Path(robot.urdf_path).name
        path.write_text(urdf_text(robot))
        tree = UrdfTree.from_file_path(path)
        tree.log_to_recording(rec)
    index = [rr.TimeColumn("t", duration=times)]
    for joint in tree.joints():
        if joint.num_values != 1 or not model.existJointName(joint.name):
            continue
        values = q_all[:, model.joints[model.getJointId(joint.name)].idx_q]
        rec.send_columns(f"transforms/{joint.name}", indexes=index,
                         columns=joint.compute_transform_columns(values, clamp=False))
    base = tree.root_link().name
    rec.send_columns("transforms/base", indexes=index, columns=rr.Transform3D.columns(
        translation=q_all[:, 0:3], quaternion=q_all[:, 3:7], parent_frame=[WORLD_FRAME] * len(times),
        child_frame=[base] * len(times)))
    mid = np.column_stack([S["mid_x"], S["mid_y"], np.zeros(len(times))])
    cop = np.column_stack([S["cop"], np.zeros(len(times))]) + mid
    zmp = mid + np.column_stack([S["zmp_static"], np.zeros((len(times), 2))])
    for name, points in (("cop", cop), ("zmp_static", zmp)):
        keep = np.isfinite(points).all(axis=1)
        rec.send_columns(f"world/{name}", indexes=[rr.TimeColumn("t", duration=times[keep])],
                         columns=rr.Points3D.columns(positions=points[keep]))
    force = np.column_stack([S["force"], np.zeros(len(times)), S["force_vertical"]]) / len(sim.hand_frames)
    hands = np.empty((len(sim.hand_frames), len(times), 3))
    for k, q in enumerate(q_all):
        pin.framesForwardKinematics(model, data, q)
        for h, frame in enumerate(sim.hand_frames):
            hands[h, k] = data.oMf[model.getFrameId(frame)].translation
    keep = np.isfinite(force).all(axis=1)
    for h, frame in enumerate(sim.hand_frames):
        rec.send_columns(f"world/hand_force/{frame}", indexes=[rr.TimeColumn("t", duration=times[keep])],
                         columns=rr.Arrows3D.columns(origins=hands[h][keep], vectors=ARROW_M_PER_N * force[keep]))
    for name, values in (("force", S["force"]), ("force_measured", S["force_measured"]), ("s", S["s"]),
                         ("cop_x", S["cop"][:, 0]), ("zmp_static_x", S["zmp_static"]), ("cop_margin", S["cop_margin"])):
        _scalars(rec, rr, f"plots/{name}", times, values)
    for j, name in enumerate(manifold.joint_names):
        _scalars(rec, rr, f"joints/{name}/command", times, S["q_cmd"][:, j])
        _scalars(rec, rr, f"joints/{name}/actual", times, S["q_act"][:, j])
    return memory.drain_as_bytes()


def save_rollout_rrd(path: str | Path, manifold: Manifold, result, sim) -> Path:
    """Write the Rerun recording of `result` to `path` atomically (see `rollout_rrd`)."""
    return write_atomic(path, rollout_rrd(manifold, result, sim), error=SimulationError)
