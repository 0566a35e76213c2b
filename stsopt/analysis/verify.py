"""Dense verification of a manifold with numeric Pinocchio.

Constraints are imposed at samples of s; between the samples they can be
violated. `verify` evaluates the manifold at many values of s (default 2001)
with numeric Pinocchio (`pin.centerOfMass`, frame placements; independent of
the CasADi expressions the solver used) and reports the worst ZMP-band excess
at the own force, hand-displacement excess and joint-limit violation.
"""

from __future__ import annotations

import os
from dataclasses import asdict, dataclass, field

import numpy as np

from stsopt.checks import MAX_SAMPLES, expect_finite_number, expect_integer, expect_mapping, expect_type, shown
from stsopt.errors import InputError, close_matches
from stsopt.manifold.manifold import Manifold, load_manifold
from stsopt.analysis.evaluate import default_positions, evaluate_dense, evaluate_dense_casadi, static_zmp

#: Default tolerances: ZMP and hand excess [m], joint-limit violation [rad]
#: (zero up to floating-point rounding).
DEFAULT_TOLERANCES = {"zmp": 1e-3, "hand": 1e-3, "limits": 1e-12, "sole": 1e-3, "user": 1e-3}


@dataclass
class VerifyReport:
    """Worst values over the dense s grid.

    Attributes:
        samples: number of s values checked.
        zmp_excess: worst distance of the own-force ZMP outside
            the band [m] and where (s).
        zmp_excess_s: worst distance of the own-force ZMP outside
            the band [m] and where (s).
        hand_excess: worst hand distance beyond the radius [m].
        hand_excess_s: worst hand distance beyond the radius [m].
        limit_violation: worst joint-limit violation [rad].
        limit_violation_joint: worst joint-limit violation [rad].
        sole_drift: largest displacement of the non-anchor sole from its
            default ground position [m] (0 for mirror-symmetric motions; the
            feet must not move, assumption 1).
        zmp_min: range of the own-force ZMP over s [m].
        zmp_max: range of the own-force ZMP over s [m].
        zmp_start: own-force ZMP at s = 0 and s = 1 [m].
        zmp_end: own-force ZMP at s = 0 and s = 1 [m].
        release_excess: with `zmp.release_margin` > 0, the worst distance of the zero-force ZMP
            (x_com) behind back edge + margin [m] (tolerance `zmp`); None without the margin.
        user_excess: worst violation of each user constraint along s
            (`ManifoldNLP.add_constraint_along_s`), by name [its own unit];
            tolerance `user`.
        tolerances: the thresholds used; `passed` is True when all hold.
    """

    samples: int
    zmp_excess: float
    zmp_excess_s: float
    hand_excess: float
    hand_excess_s: float
    limit_violation: float
    limit_violation_joint: str
    sole_drift: float
    zmp_min: float
    zmp_max: float
    zmp_start: float
    zmp_end: float
    tolerances: dict
    passed: bool
    user_excess: dict = field(default_factory=dict)
    release_excess: float | None = None

    def to_dict(self) -> dict:
        return asdict(self)

    def lines(self) -> list[str]:
        t = self.tolerances
        mark = lambda ok: "ok " if ok else "FAIL"  # noqa: E731
        return [
            f"{mark(self.zmp_excess <= t['zmp'])} ZMP band excess at own force  {self.zmp_excess * 1e3:9.4f} mm"
            f"  (at s = {self.zmp_excess_s:.4f}; tolerance {t['zmp'] * 1e3:g} mm)",
            f"{mark(self.hand_excess <= t['hand'])} hand displacement excess      {self.hand_excess * 1e3:9.4f} mm"
            f"  (at s = {self.hand_excess_s:.4f}; tolerance {t['hand'] * 1e3:g} mm)",
            f"{mark(self.limit_violation <= t['limits'])} joint-limit violation         {self.limit_violation:9.2e} rad"
            f"  ({self.limit_violation_joint or 'none'}; tolerance {t['limits']:g} rad)",
            f"{mark(self.sole_drift <= t['sole'])} sole drift (non-anchor sole)  {self.sole_drift * 1e3:9.4f} mm"
            f"  (tolerance {t['sole'] * 1e3:g} mm)",
            *([f"{mark(self.release_excess <= t['zmp'])} release margin excess        "
               f"{self.release_excess * 1e3:9.4f} mm  (zero-force ZMP behind the back edge + margin; tolerance "
               f"{t['zmp'] * 1e3:g} mm)"] if self.release_excess is not None else []),
            *[f"{mark(v <= t.get('user', 1e-3))} user constraint {name:<14s} {v:9.2e}"
              f"  (tolerance {t.get('user', 1e-3):g})" for name, v in self.user_excess.items()],
            f"     own-force ZMP range           [{self.zmp_min:+.4f}, {self.zmp_max:+.4f}] m; "
            f"s=0: {self.zmp_start:+.4f} m, s=1: {self.zmp_end:+.4f} m",
        ]


def verify(manifold: "Manifold | str | os.PathLike", samples: int | None = None, tolerances: dict | None = None,
           method: str = "pinocchio", vertical_samples: int = 41) -> VerifyReport:
    """Check the manifold's constraints at `samples` equally spaced values of s.

    A 2-D manifold is checked on the grid of `samples` x `vertical_samples`
    points (s_h, s_v), at the own force (s_h f_max, f_v(s_v)) with the full
    ZMP model; the `_s` fields of the report then hold s_h and `zmp_start`
    / `zmp_end` the values at (0, 0.5) and (1, 0.5).

    Args:
        manifold: a `Manifold`, or the path of a manifold artifact (read with `load_manifold`).
        samples: values of s (of s_h in 2-D), an integer in [2, 200001]; default 2001 (1-D), 201 (2-D).
        tolerances: thresholds replacing `DEFAULT_TOLERANCES` by key (`zmp`, `hand`, `sole` [m],
            `limits` [rad], `user`), each a finite number >= 0.
        vertical_samples: values of s_v (2-D only), an integer in [2, 200001]; at most 200001
            points (s_h, s_v) in all.
        method: `pinocchio` (numeric Pinocchio at every s: independent of the
            CasADi expressions the solver used) or `casadi` (the symbolic
            kinematics mapped over s in one call; fast, for sweeps).

    Raises:
        InputError: an argument of the wrong type or out of range, naming it.
        ArtifactError: `manifold` is a path that does not hold a valid artifact.
    """
    manifold, samples, tol, vertical_samples = _check_verify_arguments(
        manifold, samples, tolerances, method, vertical_samples)
    problem = manifold.payload["problem"]
    two = manifold.dims == 2
    samples = samples or (201 if two else 2001)
    if two:
        sh, sv = np.meshgrid(np.linspace(0.0, 1.0, samples), np.linspace(0.0, 1.0, vertical_samples), indexing="ij")
        points = np.column_stack([sh.ravel(), sv.ravel()])
        s = points[:, 0]
        lo_v, hi_v = manifold.vertical_range
        vertical = lo_v + points[:, 1] * (hi_v - lo_v)
    else:
        points = s = np.linspace(0.0, 1.0, samples)
        vertical = None
    dense = evaluate_dense(manifold, points) if method == "pinocchio" else evaluate_dense_casadi(manifold, points)
    robot = manifold.load_robot()
    hands = dense["hands"]
    zmp = static_zmp(manifold, dense, s * manifold.f_max, vertical)
    lo, hi = manifold.band
    zmp_exc = np.maximum(np.maximum(lo - zmp, zmp - hi), 0.0)

    defaults = default_positions(manifold)
    radius = problem["hands"]["radius"]
    dist = np.linalg.norm(hands - defaults["hands"][None], axis=2).max(axis=1)
    hand_exc = np.maximum(dist - radius, 0.0)

    iq = [robot.model.joints[robot.joint_id(n)].idx_q for n in manifold.joint_names]
    lower = robot.model.lowerPositionLimit[iq]
    upper = robot.model.upperPositionLimit[iq]
    q_act = dense["active"]
    lim = np.maximum(np.maximum(lower - q_act, q_act - upper), 0.0)
    worst_joint = int(np.unravel_index(np.argmax(lim), lim.shape)[1])

    anchor = robot.sole_frames.index(robot.anchor_frame)
    others = [k for k in range(len(robot.sole_frames)) if k != anchor]
    drift = np.linalg.norm(dense["soles"][:, others] - defaults["soles"][None, others], axis=2).max()

    report = VerifyReport(
        samples=samples,
        zmp_excess=float(zmp_exc.max()), zmp_excess_s=float(s[np.argmax(zmp_exc)]),
        hand_excess=float(hand_exc.max()), hand_excess_s=float(s[np.argmax(hand_exc)]),
        limit_violation=float(lim.max()),
        limit_violation_joint=manifold.joint_names[worst_joint] if lim.max() > 0 else "",
        sole_drift=float(drift), zmp_min=float(zmp.min()), zmp_max=float(zmp.max()),
        zmp_start=float(zmp[0]), zmp_end=float(zmp[-1]), tolerances=tol, passed=False)
    if two:
        mid = vertical_samples // 2
        report.samples = samples * vertical_samples
        report.zmp_start, report.zmp_end = float(zmp[mid]), float(zmp[(samples - 1) * vertical_samples + mid])
    report.user_excess = user_constraint_excess(manifold, s, dense["active"]) if not two else {}
    margin = float(problem["zmp"].get("release_margin", 0.0))
    if margin > 0:  # imposed at the constraint samples; checked here at every dense s
        back = float(problem["zmp"]["foot_edges"][0])
        report.release_excess = float(np.maximum(back + margin - dense["com"][:, 0], 0.0).max())
    report.passed = (report.zmp_excess <= tol["zmp"] and report.hand_excess <= tol["hand"]
                     and (report.release_excess is None or report.release_excess <= tol["zmp"])
                     and report.limit_violation <= tol["limits"] and report.sole_drift <= tol["sole"]
                     and all(v <= tol["user"] for v in report.user_excess.values()))
    return report


def _check_verify_arguments(manifold, samples, tolerances, method, vertical_samples):
    """`verify`'s arguments checked: (the manifold, loaded if a path; samples; all tolerances; vertical samples).

    Raises:
        InputError: naming the argument, the value and what was expected.
    """
    if isinstance(manifold, (str, os.PathLike)):
        manifold = load_manifold(manifold)
    expect_type(manifold, Manifold, "manifold", "a Manifold or the path of a manifold artifact")
    if samples is not None:
        samples = expect_integer(samples, "samples", 2, MAX_SAMPLES, default="2001, 2-D: 201")
    vertical_samples = expect_integer(vertical_samples, "vertical_samples", 2, MAX_SAMPLES, default=41)
    if manifold.dims == 2 and (samples or 201) * vertical_samples > MAX_SAMPLES:
        raise InputError(f"samples x vertical_samples = {samples or 201} x {vertical_samples} = "
                         f"{(samples or 201) * vertical_samples} points (s_h, s_v): expected at most {MAX_SAMPLES} "
                         f"(about a minute of dense evaluation)")
    if method not in ("pinocchio", "casadi"):
        raise InputError(f"method = {shown(method)}: expected 'pinocchio' or 'casadi'")
    tol = dict(DEFAULT_TOLERANCES)
    if tolerances is not None:
        for key, value in expect_mapping(tolerances, "tolerances", '{"zmp": 1e-3}').items():
            if key not in DEFAULT_TOLERANCES:
                raise InputError(f"tolerances key {key!r}: expected one of {', '.join(DEFAULT_TOLERANCES)} "
                                 f"({close_matches(key, DEFAULT_TOLERANCES)})")
            tol[key] = expect_finite_number(value, f"tolerances[{key!r}]", lower=0.0)
    return manifold, samples, tol, vertical_samples


def user_constraint_excess(manifold: Manifold, s: np.ndarray, active: np.ndarray) -> dict[str, float]:
    """Worst violation along `s` of each constraint stored with the manifold (0 when it holds)."""
    import casadi as ca

    out = {}
    for item in manifold.user_constraints:
        fn = ca.Function.deserialize(item["function"])
        values = np.array(fn.map(len(s))(active.T, s.reshape(1, -1))).T  # N x rows
        lo = np.array([-np.inf if v is None else v for v in item["lower"]], dtype=float)  # null: no bound
        hi = np.array([np.inf if v is None else v for v in item["upper"]], dtype=float)
        out[item["name"]] = float(np.maximum(np.maximum(lo - values, values - hi), 0.0).max(initial=0.0))
    return out
