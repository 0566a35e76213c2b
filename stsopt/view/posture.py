"""What the viewer shows of a manifold at a hand force: numbers only (no viser), tested on their own.

`PostureView.at(f_h, f_v)` gives a `Posture`: s, the configuration q(s), the CoM, the hands, the
static ZMP and its margin to the support band, the hand displacement from the default posture and
the active joints against their limits. Everything goes through the manifold's own methods
(`s_of_force`, `configuration`), so a 2-D manifold (`dims == 2`, issue 14) gets the pair
(s_h, s_v) and its vertical force; positions come from numeric Pinocchio, the ZMP from
`stsopt.model.zmp`. World frame: the manifold's (x forward, z up, origin at the soles' midpoint
on the floor).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from stsopt.analysis.evaluate import default_positions
from stsopt.manifold.manifold import Manifold
from stsopt.model.zmp import zmp_full, zmp_simplified

#: a ZMP this far outside the band still counts as on its edge [m] (the solver's constraint tolerance)
EDGE_TOLERANCE = 1e-5


@dataclass
class Posture:
    """The manifold at one hand force (units in brackets).

    Attributes:
        force: (horizontal, vertical) total hand force [N] (vertical positive up).
        s: the manifold position (a float, or (s_h, s_v) for a 2-D manifold).
        q: Pinocchio configuration (model.nq).
        com: centre of mass [m].
        hands: hand frame positions (n_hands x 3) [m].
        zmp: static ZMP x [m].
        margin: distance of the ZMP inside the support band, to its nearer edge [m] (negative: outside).
        hand_displacement: largest distance of a hand from its default position [m].
        joints: (name, value, lower, upper) of each active joint [rad].
    """

    force: tuple[float, float]
    s: float | tuple[float, float]
    q: np.ndarray
    com: np.ndarray
    hands: np.ndarray
    zmp: float
    margin: float
    hand_displacement: float
    joints: list[tuple[str, float, float, float]]

    @property
    def inside(self) -> bool:
        """The ZMP is inside the band (up to `EDGE_TOLERANCE`: a manifold's ZMP often sits on an edge)."""
        return self.margin >= -EDGE_TOLERANCE

    def readout(self, band: tuple[float, float], radius: float | None = None) -> str:
        """The readout panel as Markdown, one paragraph per quantity (single newlines would run them
        together): s and the force, the ZMP against the band, its margin to the band edge, the hand
        displacement, then a table of the joints against their limits."""
        s = self.s if isinstance(self.s, tuple) else (self.s,)
        s_text = ", ".join(f"{v:.3f}" for v in s)
        lo, hi = band
        state = "inside" if self.inside else "**outside**"
        lines = [f"s = {s_text}, f = {self.force[0]:.0f} N" + (f", fv = {self.force[1]:.0f} N" if len(s) == 2 else ""),
                 f"static ZMP x {self.zmp * 100:+.1f} cm; band [{lo * 100:+.1f}, {hi * 100:+.1f}] cm",
                 f"ZMP to band edge: {round(self.margin * 100, 1) + 0.0:+.1f} cm ({state})",
                 f"hand displacement {self.hand_displacement * 100:.1f} cm"
                 + (f" of {radius * 100:.0f} cm" if radius else ""),
                 "| joint | q [rad] | limits | used |\n|---|---|---|---|"]
        for name, value, low, up in self.joints:
            used = (value - low) / (up - low) if up > low else 0.0
            lines[-1] += f"\n| {name} | {value:+.3f} | [{low:+.2f}, {up:+.2f}] | {used * 100:.0f} % |"
        return "\n\n".join(lines)


class PostureView:
    """A manifold prepared for the viewer: its robot, active joints, limits and hand defaults.

    Args:
        manifold: a `Manifold` (1-D, or 2-D with `dims == 2`).
    """

    def __init__(self, manifold: Manifold):
        import pinocchio as pin

        self.pin = pin
        self.manifold = manifold
        self.robot = manifold.load_robot()
        self.data = self.robot.model.createData()
        self.dims = int(getattr(manifold, "dims", 1))
        self.hand_ids = [self.robot.frame_id(n) for n in manifold.hand_frames]
        self.hand_defaults = default_positions(manifold)["hands"]
        problem = manifold.payload.get("problem", {})
        self.zmp_model = problem.get("zmp", {}).get("model", "simplified")
        self.vertical_ratio = float(problem.get("force", {}).get("vertical_ratio", 0.0))
        self.radius = problem.get("hands", {}).get("radius")
        edges = problem.get("zmp", {}).get("foot_edges")
        self.foot_edges = (float(edges[0]), float(edges[1])) if edges else (-0.10, 0.10)
        model = self.robot.model
        self.joint_rows = []
        for name in manifold.joint_names:
            iq = model.joints[self.robot.joint_id(name)].idx_q
            self.joint_rows.append((name, iq, float(model.lowerPositionLimit[iq]),
                                    float(model.upperPositionLimit[iq])))

    @property
    def vertical_range(self) -> tuple[float, float]:
        """(fv_min, fv_max) [N] of a 2-D manifold; (0, 0) for a 1-D one."""
        if self.dims == 2:
            lo, hi = self.manifold.vertical_range
            return float(lo), float(hi)
        return 0.0, 0.0

    def s_of(self, f_h: float, f_v: float = 0.0):
        """The manifold position of the force: s (1-D) or (s_h, s_v) (2-D)."""
        if self.dims == 2:
            s_h, s_v = self.manifold.s_of_force(f_h, f_v)
            return float(s_h), float(s_v)
        return float(self.manifold.s_of_force(f_h))

    def vertical_force(self, f_h: float, f_v: float = 0.0) -> float:
        """The vertical hand force of the model [N]: `f_v` on a 2-D manifold, the problem's ratio otherwise."""
        return float(f_v) if self.dims == 2 else self.vertical_ratio * float(f_h)

    def kinematics(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(CoM, hand positions) of configuration `q` [m] (numeric Pinocchio)."""
        pin, model, data = self.pin, self.robot.model, self.data
        com = np.array(pin.centerOfMass(model, data, q))
        pin.framesForwardKinematics(model, data, q)
        hands = np.array([data.oMf[h].translation for h in self.hand_ids])
        return com, hands

    def zmp(self, com: np.ndarray, hands: np.ndarray, f_h: float, f_v: float) -> float:
        """Static ZMP x [m] of a posture under the total hand force (f_h, f_v) [N]."""
        hx, hz = float(hands[:, 0].mean()), float(hands[:, 2].mean())
        if self.zmp_model == "full" or self.dims == 2:
            return float(zmp_full(com[0], hx, hz, f_h, f_v, self.robot.mass))
        return float(zmp_simplified(com[0], hz, f_h, self.robot.mass))

    def at(self, f_h: float, f_v: float = 0.0) -> Posture:
        """The manifold at the total hand force: horizontal `f_h` [N], vertical `f_v` [N] (2-D only)."""
        s = self.s_of(f_h, f_v)
        q = np.asarray(self.manifold.configuration(s), dtype=float)
        com, hands = self.kinematics(q)
        fz = self.vertical_force(f_h, f_v)
        zmp = self.zmp(com, hands, f_h, fz)
        lo, hi = self.manifold.band
        displacement = float(np.linalg.norm(hands - self.hand_defaults, axis=1).max())
        joints = [(name, float(q[iq]), low, up) for name, iq, low, up in self.joint_rows]
        return Posture(force=(float(f_h), fz), s=s, q=q, com=com, hands=hands, zmp=zmp,
                       margin=float(min(zmp - lo, hi - zmp)), hand_displacement=displacement, joints=joints)

    def hand_path(self, f_v: float = 0.0, samples: int = 41) -> np.ndarray:
        """Mean hand position along s in [0, 1] (samples x 3) [m], at vertical force `f_v` on a 2-D manifold."""
        points = []
        for f in np.linspace(0.0, self.manifold.f_max, samples):
            q = np.asarray(self.manifold.configuration(self.s_of(f, f_v)), dtype=float)
            points.append(self.kinematics(q)[1].mean(axis=0))
        return np.array(points)
