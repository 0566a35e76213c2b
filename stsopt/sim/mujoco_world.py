"""The MuJoCo `World` of a rollout (`stsopt.sim.engine`): the model of `stsopt.sim.mjcf` stepped by `mj_step`.

Servos are MuJoCo position actuators (`data.ctrl`), the human force is
`mj_applyFT` at the hand frames into `data.qfrc_applied`, the CoP comes from
`mj_contactForce` (`stsopt.sim.measure`).
"""

from __future__ import annotations

import numpy as np

from stsopt.model.mujoco import import_mujoco, pin_from_qpos
from stsopt.sim.measure import Measurement, hand_point, measure

#: fastest joint or base speed [rad/s, m/s] of a sound simulation: a fall with the soles as the only
#: colliding geometry reaches about 13 in the second after it (measured on Talos); a diverging servo
#: or integrator passes 30 within a few steps and hundreds soon after
MAX_SPEED = 100.0


def diverged(data, mujoco, root_qpos: int | None = None) -> bool:
    """MuJoCo's state is numerically unstable: its instability warning (NaN, inf or huge acceleration;
    MuJoCo then resets the state) was raised, the position or velocity is not finite, a speed exceeds
    `MAX_SPEED`, or (with `root_qpos`, the pre-roll at zero force) the free-flyer has sunk below the floor."""
    if data.warning[mujoco.mjtWarning.mjWARN_BADQACC].number:
        return True
    if not (np.isfinite(data.qpos).all() and np.isfinite(data.qvel).all()):
        return True
    if float(np.abs(data.qvel).max(initial=0.0)) > MAX_SPEED:
        return True
    return root_qpos is not None and float(data.qpos[root_qpos + 2]) < 0.0


def quiet_warnings(mujoco) -> None:
    """MuJoCo prints its warnings (e.g. instability) and writes them to MUJOCO_LOG.TXT; they are
    counted in `data.warning` and reported by stsopt: keep them off the terminal and out of a
    MUJOCO_LOG.TXT in the working folder."""
    if getattr(quiet_warnings, "done", False):
        return
    mujoco.set_mju_user_warning(lambda message: None)
    quiet_warnings.done = True


class MujocoWorld:
    """One `mujoco.MjData` of a `SimModel`, driven through the `World` protocol.

    Attributes:
        sim: the `stsopt.sim.mjcf.SimModel`.
        data: its `mujoco.MjData` (also `native`).
        act: MuJoCo actuator of each active joint.
        qpos_adr: MuJoCo `qpos` address of each active joint.
    """

    def __init__(self, sim, joints: list[str]):
        self.mujoco = mujoco = import_mujoco()
        quiet_warnings(mujoco)
        self.sim = sim
        self.model = sim.model
        self.data = mujoco.MjData(sim.model)
        self.timestep = float(sim.model.opt.timestep)
        robot = sim.robot
        self.act = [sim.actuator_of_joint[n] for n in joints]
        pin_adr = dict(sim.qpos_of_pin)
        self.qpos_adr = [pin_adr[robot.model.joints[robot.joint_id(n)].idx_q] for n in joints]
        root_joint = sim.model.body_jntadr[sim.root_body]
        self.root_qpos = int(sim.model.jnt_qposadr[root_joint]) if root_joint >= 0 else None
        self.base_qvel = int(sim.model.jnt_dofadr[root_joint]) if root_joint >= 0 else 0

    @property
    def native(self):
        return self.data

    @property
    def qpos(self) -> np.ndarray:
        """MuJoCo's `qpos` (recorded as the `qpos` series)."""
        return self.data.qpos

    def reset(self, q: np.ndarray) -> None:
        data, robot = self.data, self.sim.robot
        data.qpos[:] = self.sim.qpos(q)
        data.qvel[:] = 0.0
        for name, a in self.sim.actuator_of_joint.items():  # every servo holds q
            data.ctrl[a] = q[robot.model.joints[robot.joint_id(name)].idx_q]
        self.mujoco.mj_forward(self.model, data)

    def targets(self) -> np.ndarray:
        return np.array(self.data.ctrl[self.act])

    def set_targets(self, values: np.ndarray) -> None:
        self.data.ctrl[self.act] = values

    def set_hand_force(self, force: np.ndarray | None) -> None:
        data, sim = self.data, self.sim
        data.qfrc_applied[:] = 0.0
        if force is None:
            return
        torque = np.zeros(3)
        for body, local in sim.hand_points:
            self.mujoco.mj_applyFT(sim.model, data, force, torque, hand_point(data, body, local), body,
                                   data.qfrc_applied)

    def step(self) -> None:
        self.mujoco.mj_step(self.model, self.data)

    def measure(self) -> Measurement:
        return measure(self.sim, self.data, self.mujoco)

    def base_state(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        a = self.root_qpos if self.root_qpos is not None else 0
        v = self.base_qvel
        data = self.data
        return np.array(data.qpos[a:a + 3]), np.array(data.qpos[a + 3:a + 7]), np.array(data.qvel[v:v + 6])

    def active_positions(self) -> np.ndarray:
        return self.data.qpos[self.qpos_adr]

    def configuration(self) -> np.ndarray:
        return pin_from_qpos(self.sim.robot.q_default, self.sim.qpos_of_pin, self.data.qpos)

    def warned(self) -> bool:
        return bool(self.data.warning[self.mujoco.mjtWarning.mjWARN_BADQACC].number)

    def diverged(self, at_rest: bool = False) -> bool:
        return diverged(self.data, self.mujoco, self.root_qpos if at_rest else None)

    def save(self):
        mujoco = self.mujoco
        size = mujoco.mj_stateSize(self.model, mujoco.mjtState.mjSTATE_INTEGRATION)
        state = np.empty(size)
        mujoco.mj_getState(self.model, self.data, state, mujoco.mjtState.mjSTATE_INTEGRATION)
        return state

    def restore(self, state) -> None:
        mujoco = self.mujoco
        mujoco.mj_setState(self.model, self.data, state, mujoco.mjtState.mjSTATE_INTEGRATION)
        self.data.time = 0.0
        mujoco.mj_forward(self.model, self.data)
