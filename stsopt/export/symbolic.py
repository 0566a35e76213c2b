"""The exported functions as CasADi SX expressions: basis, root placement, quaternion, kinematics, ZMP.

`build_functions(manifold)` gives one `casadi.Function` per entry of
`FUNCTIONS`; code generation (`stsopt.export.codegen`) turns them into C.

The free-flyer root of `q_of_s` is built symbolically: the anchor sole's
placement in the base frame along its kinematic chain (`ChainWalk`, the
active joints of that leg are CasADi symbols), inverted and composed with the
sole's ground placement, and the rotation converted to a quaternion with
Eigen's algorithm (the one Pinocchio's `SE3ToXYZQUAT` uses, all four branches
selected with `if_else`).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from stsopt.errors import ArtifactError
from stsopt.manifold.basis import clamp01
from stsopt.manifold.manifold import Manifold
from stsopt.model.kinematics import ChainWalk, SymbolicKinematics
from stsopt.model.zmp import GRAVITY, zmp_full, zmp_simplified

__all__ = ["SymbolicExport", "build_functions", "clamp01", "configuration_names", "quaternion_from_rotation",
           "root_placement"]


def quaternion_from_rotation(rot) -> ca.SX:
    """Unit quaternion (x, y, z, w) of a 3x3 rotation: Eigen's (Shoemake's) algorithm.

    The same branches and operations as `Eigen::Quaternion(Matrix3)` (used
    by Pinocchio's `SE3ToXYZQUAT`): trace > 0, else the largest diagonal
    element i. The branch is selected first, so the generated code takes one
    square root and one division (the argument of the root is >= 1 in the
    selected branch).
    """
    r = ca.SX(rot)
    t = r[0, 0] + r[1, 1] + r[2, 2]
    positive = t > 0
    above_0 = r[1, 1] > r[0, 0]  # i = 1 beats i = 0
    pick_2 = r[2, 2] > ca.if_else(above_0, r[1, 1], r[0, 0])
    picks = [ca.logic_and(ca.logic_not(above_0), ca.logic_not(pick_2)),
             ca.logic_and(above_0, ca.logic_not(pick_2)), pick_2]

    def other(i: int) -> tuple[int, int]:
        return (i + 1) % 3, (i + 2) % 3

    def select(values: list, default):
        """values[0] if t > 0, else values[1 + i] for the picked diagonal i."""
        neg = default
        for i in (2, 1, 0):
            neg = ca.if_else(picks[i], values[1 + i], neg)
        return ca.if_else(positive, values[0], neg)

    args = [t + 1.0]
    for i in range(3):
        j, k = other(i)
        args.append(r[i, i] - r[j, j] - r[k, k] + 1.0)
    root = ca.sqrt(select(args, 1.0))
    half_inv = 0.5 / root
    half_root = 0.5 * root
    # Component c of the quaternion in each branch: either 0.5 * root or
    # (a combination of off-diagonal entries) * half_inv, as Eigen computes it.
    positive_q = [(r[2, 1] - r[1, 2]) * half_inv, (r[0, 2] - r[2, 0]) * half_inv,
                  (r[1, 0] - r[0, 1]) * half_inv, half_root]
    branch_q = []
    for i in range(3):
        j, k = other(i)
        q = [None, None, None, None]
        q[i] = half_root
        q[3] = (r[k, j] - r[j, k]) * half_inv
        q[j] = (r[j, i] + r[i, j]) * half_inv
        q[k] = (r[k, i] + r[i, k]) * half_inv
        branch_q.append(q)
    return ca.vertcat(*[select([positive_q[c]] + [b[c] for b in branch_q], 0.0) for c in range(4)])


def root_placement(robot, active: list, default_posture: np.ndarray, q: ca.SX) -> ca.SX:
    """Free-flyer root (x, y, z, qx, qy, qz, qw) that puts the anchor sole on the ground.

    Symbolic version of `stsopt.model.robot.Robot.place_root`: the anchor
    sole's placement A(q) in the base frame (root at the identity) is built
    along its kinematic chain, and the root is `ground_anchor * A(q)^-1`.

    Args:
        robot: the loaded `stsopt.model.robot.Robot`.
        active: active joints (`stsopt.model.robot.ActiveJoint`), the order of `q`.
        default_posture: configuration the other joints are locked at.
        q: CasADi symbol of the active joint values.
    """
    rot, pos = ChainWalk(robot, active, q, posture=default_posture).frame(robot.anchor_frame)
    g = robot.ground_anchor
    rot_base = ca.mtimes(g.rotation, ca.SX(rot).T)
    pos_base = g.translation.reshape(3, 1) - ca.mtimes(rot_base, ca.SX(pos))
    return ca.vertcat(pos_base, quaternion_from_rotation(rot_base))


@dataclass
class SymbolicExport:
    """The CasADi functions that are exported, and what describes them.

    Attributes:
        functions: name -> `casadi.Function` (SX), named as in C (prefix included).
        q_names: label of every entry of q (root first).
        mass: total mass used by `zmp_static` [kg].
        zmp_model: `simplified` or `full`.
        joint_names: the active joints, the order of `q_active`.
        hand_frames: the frames of `hands`, one column each.
    """

    functions: dict[str, ca.Function]
    q_names: list[str]
    mass: float
    zmp_model: str
    joint_names: list[str]
    hand_frames: list[str]


def build_functions(manifold: Manifold, prefix: str = "", suffix: str = "") -> SymbolicExport:
    """Build the exported functions of `manifold` as CasADi SX functions.

    Args:
        manifold: the solved manifold.
        prefix: prepended to every function name (a C identifier prefix, e.g. `talos_`).
        suffix: appended to every function name (`_unchecked` for the generated C).

    Raises:
        ArtifactError: the artifact's default posture does not fit its robot.
    """
    robot = manifold.load_robot()
    model = robot.model
    active = [robot.active_joint(name, "joint_names") for name in manifold.joint_names]
    default = manifold.default_posture
    if default.shape != (model.nq,):
        raise ArtifactError(f"default_posture has {default.size} values, the robot has nq = {model.nq}")
    if np.max(np.abs(default[7:] - robot.q_default[7:])) > 1e-12:
        raise ArtifactError("default_posture differs from the robot's default posture; solve it again")
    d = len(active)
    zmp_model = manifold.payload["problem"]["zmp"]["model"]

    def name(base: str) -> str:
        return f"{prefix}{base}{suffix}"

    two = manifold.dims == 2
    weights = ca.DM(manifold.weights)
    coordination = ca.sparsify(ca.DM(manifold.coordination))

    def joints_of(basis_values):
        """q_active = C (W phi): the coordinates first, then C (one +-1 per row, sparse), the
        association of Manifold.active (phi @ W.T @ C.T); mirrored joints share the sums."""
        return ca.mtimes(coordination, ca.mtimes(weights, ca.vertcat(*basis_values))) if d else ca.SX.zeros(0, 1)

    if two:  # q(s_h, s_v): two inputs; dq_ds has a column per direction
        s_in = [ca.SX.sym("s_h"), ca.SX.sym("s_v")]
        phi, d_h, d_v = manifold.basis.symbolic(clamp01(s_in[0]), clamp01(s_in[1]))
        q_act = joints_of(phi)
        dq = ca.horzcat(joints_of(d_h), joints_of(d_v)) if d else ca.SX.zeros(0, 2)
    else:
        s_in = [ca.SX.sym("s")]
        phi, dphi = manifold.basis.symbolic(clamp01(s_in[0]))
        q_act, dq = joints_of(phi), joints_of(dphi)
    s_names = [str(v) for v in s_in]

    q_sym = ca.SX.sym("q_active", d)
    root_fn = ca.Function("root", [q_sym], [root_placement(robot, active, default, q_sym)])
    entries: list = [ca.SX(float(v)) for v in default]
    for k, joint in enumerate(active):
        entries[joint.idx_q] = q_act[k]
    root_at_s = root_fn(q_act)
    for k in range(7):
        entries[k] = root_at_s[k]
    q_full = ca.vertcat(*entries)

    kin = SymbolicKinematics(robot, active, manifold.hand_frames)
    com, hands = kin.function(q_sym)
    nh = len(manifold.hand_frames)
    hand_x = sum((hands[0, i] for i in range(1, nh)), hands[0, 0]) / nh
    hand_z = sum((hands[2, i] for i in range(1, nh)), hands[2, 0]) / nh
    fx, fz = ca.SX.sym("fx"), ca.SX.sym("fz")
    mass = kin.mass
    if zmp_model == "full":
        weight = mass * GRAVITY
        # fz >= m g: the hands carry the whole robot, no static ZMP (status 2)
        zmp = ca.if_else(fz < weight, zmp_full(com[0], hand_x, hand_z, fx, fz, mass), float("nan"))
    else:
        zmp = zmp_simplified(com[0], hand_z, fx, mass)
    if two:
        f_in = [ca.SX.sym("f_h"), ca.SX.sym("f_v")]
        lo, hi = manifold.vertical_range
        s_f = [clamp01(f_in[0] / manifold.f_max), clamp01((f_in[1] - lo) / (hi - lo))]
    else:
        f_in = [ca.SX.sym("f")]
        s_f = [clamp01(f_in[0] / manifold.f_max)]

    functions = {
        "q_of_s": ca.Function(name("q_of_s"), s_in, [q_full], s_names, ["q"]),
        "active_of_s": ca.Function(name("active_of_s"), s_in, [q_act], s_names, ["q_active"]),
        "dq_ds": ca.Function(name("dq_ds"), s_in, [dq], s_names, ["dq_ds"]),
        "s_of_f": ca.Function(name("s_of_f"), f_in, s_f, [str(v) for v in f_in], s_names),
        "zmp_static": ca.Function(name("zmp_static"), [q_sym, fx, fz], [zmp], ["q_active", "fx", "fz"], ["zmp"]),
        "com": ca.Function(name("com"), [q_sym], [com], ["q_active"], ["com"]),
        "hands": ca.Function(name("hands"), [q_sym], [hands], ["q_active"], ["hands"]),
    }
    return SymbolicExport(functions=functions, q_names=configuration_names(model), mass=mass,
                          zmp_model=zmp_model, joint_names=list(manifold.joint_names),
                          hand_frames=list(manifold.hand_frames))


def configuration_names(model) -> list[str]:
    """A label for every entry of the Pinocchio configuration (free-flyer root first)."""
    names = []
    for jid in range(1, model.njoints):
        joint = model.joints[jid]
        if joint.shortname() == "JointModelFreeFlyer":
            names += ["root_x", "root_y", "root_z", "root_qx", "root_qy", "root_qz", "root_qw"]
        elif joint.nq == 1:
            names.append(model.names[jid])
        else:
            names += [f"{model.names[jid]}[{k}]" for k in range(joint.nq)]
    return names
