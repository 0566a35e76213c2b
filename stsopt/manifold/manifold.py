"""The solved manifold q(s) and its artifact file.

A `Manifold` carries everything needed to evaluate q(s) = C W phi(s)^T:
control points, basis, coordination matrix, joint names, default posture,
robot id, the problem settings and the solver's statistics. It is saved as a
JSON file with a SHA-256 checksum of its payload, written atomically; loading
refuses unreadable, binary, corrupt, truncated and foreign files, and every
payload field that does not fit the schema (`stsopt.manifold.schema`: NaN or
infinity anywhere, empty lists, wrong sizes, an unknown variant, problem
settings out of range), with an `ArtifactError` that names the field. The
methods refuse strings, booleans, complex numbers, NaN and infinity for s and
the force, s outside [0, 1] and arrays of the wrong shape (`InputError`, also
a `ValueError`; `stsopt.checks`).
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from stsopt.version import __version__
from stsopt.manifold.basis import basis_from_dict
from stsopt.manifold.schema import REQUIRED, check_against_robot, check_payload, find_nonfinite, fingerprint_parts
from stsopt.checks import expect_integer, real_values, shown
from stsopt.errors import ArtifactError, InputError, InputTypeError, RobotError
from stsopt.files import read_json_document, write_atomic

FORMAT = "stsopt-manifold"
FORMAT_VERSION = 1
__all__ = ["FORMAT", "FORMAT_VERSION", "InputError", "Manifold", "REQUIRED", "canonical_json", "load_manifold"]


class Manifold:
    """A joint-space reference manifold q(s), s in [0, 1].

    Build one from a solved NLP with `from_solution`, or read one with
    `load_manifold`. Units: joint values [rad or m], forces [N].
    """

    def __init__(self, payload: dict[str, Any]):
        check_payload(payload)
        self.payload = payload
        self.weights = np.array(payload["weights"], dtype=float)
        self.coordination = np.array(payload["coordination"], dtype=float)
        self.basis = basis_from_dict(payload["basis"])
        self.joint_names: list[str] = list(payload["joint_names"])
        self.default_posture = np.array(payload["default_posture"], dtype=float)
        self._robot = None

    # Public, stable API ---------------------------------------------------
    @property
    def robot(self) -> str:
        """example-robot-data name of the robot (e.g. `"talos"`)."""
        return self.payload["robot"]["name"]

    @property
    def f_max(self) -> float:
        """Largest expected horizontal hand force [N] (s = 1)."""
        return float(self.payload["f_max"])

    @property
    def band(self) -> tuple[float, float]:
        """Support band (delta_minus, delta_plus) of the static ZMP [m]."""
        lo, hi = self.payload["band"]
        return float(lo), float(hi)

    @property
    def delta(self) -> float:
        """Half-width of the support band [m]."""
        lo, hi = self.band
        return 0.5 * (hi - lo)

    @property
    def hand_frames(self) -> list[str]:
        """Pinocchio frames where the human force acts."""
        return list(self.payload["hand_frames"])

    @property
    def label(self) -> str:
        """The name of this manifold's variant as its maker gave it (`ManifoldNLP.label`), else the variant."""
        return str(self.payload.get("label") or self.variant)

    @property
    def user_constraints(self) -> list[dict]:
        """Constraints added with `ManifoldNLP.add_constraint_along_s`: name, bounds and the
        serialized CasADi function (q, s) -> value that `verify` evaluates densely."""
        return list(self.payload.get("user_constraints", []))

    @property
    def variant(self) -> str:
        return self.payload["variant"]

    @property
    def solver(self) -> dict[str, Any]:
        return dict(self.payload.get("solver", {}))

    @property
    def dims(self) -> int:
        """1 for a manifold q(s), 2 for q(s_h, s_v) over horizontal and vertical force."""
        return 2 if self.payload.get("vertical_range") is not None else 1

    @property
    def vertical_range(self) -> tuple[float, float] | None:
        """(fv_min, fv_max) [N] of a 2-D manifold (positive = hands pulled up); None for 1-D."""
        v = self.payload.get("vertical_range")
        return None if v is None else (float(v[0]), float(v[1]))

    def s_of_force(self, force, f_v=0.0):
        """Manifold position of a measured hand force [N], clamped to the unit interval or square.

        1-D: s = f_h / f_max (a float, or an array for an array of forces;
        `f_v` must be 0: a 1-D manifold has no vertical force). 2-D: (s_h, s_v)
        with s_v = (f_v - fv_min) / (fv_max - fv_min): a pair of floats, or an
        (N, 2) array for arrays.

        Raises:
            InputError: (a `ValueError`) a NaN or infinite force, a string, boolean or complex
                number (the exported C function returns status 1 for these); a nonzero `f_v`
                for a 1-D manifold.
        """
        s = np.clip(np.asarray(real_values(force, "force"), dtype=float) / self.f_max, 0.0, 1.0)
        vertical = np.asarray(real_values(f_v, "f_v"), dtype=float)
        if self.dims == 1:
            if np.any(vertical != 0.0):
                raise InputError(f"f_v = {shown(f_v)}: expected 0 for a 1-D manifold (it has no vertical force; "
                                 f"a 2-D manifold is solved with force.vertical = [fv_min, fv_max])")
            return float(s) if s.ndim == 0 else s
        lo, hi = self.vertical_range
        sv = np.clip((vertical - lo) / (hi - lo), 0.0, 1.0)
        if s.ndim == 0 and sv.ndim == 0:
            return float(s), float(sv)
        s, sv = np.broadcast_arrays(s, sv)
        return np.column_stack([s.ravel(), sv.ravel()])

    def _phi(self, s, derivative: int | None = None) -> tuple[np.ndarray, bool]:
        """Basis rows at `s` (or their derivative along s; along s_h or s_v, `derivative` 0 or 1, in 2-D)
        and whether `s` was one point.

        Raises:
            InputError: `s` is not finite real numbers, not a number or a 1-D array (1-D; a pair or an
                (N, 2) array in 2-D), or outside [0, 1] (up to `S_ROUNDING`).
        """
        s = real_values(s, "s")
        if self.dims == 1:
            if np.ndim(s) > 1:
                raise InputError(f"s: expected a number or a 1-D array of them for a 1-D manifold, "
                                 f"got shape {np.shape(s)}")
            _check_unit_interval(np.atleast_1d(s), single=np.ndim(s) == 0)
            phi = self.basis(s) if derivative is None else self.basis.derivative(s)
            return phi, np.ndim(s) == 0
        pts = np.asarray(s, dtype=float)
        if pts.shape == (2,):
            pts, single = pts[None, :], True
        elif pts.ndim == 2 and pts.shape[1] == 2:
            single = False
        else:
            raise InputError(f"s: expected an (s_h, s_v) pair or an (N, 2) array of them for a 2-D manifold, "
                             f"got shape {pts.shape}")
        _check_unit_interval(pts, single)
        phi = self.basis(pts) if derivative is None else self.basis.derivative(pts, derivative)
        return phi, single

    def coordinates(self, s) -> np.ndarray:
        """Coordinated values v(s) = W phi(s)^T; shape (r,) or (len(s), r).

        `s`: a number or an array (1-D); an (s_h, s_v) pair or an (N, 2) array (2-D).
        """
        phi, single = self._phi(s)
        out = phi @ self.weights.T
        return out[0] if single else out

    def active(self, s) -> np.ndarray:
        """Active joint values q_active(s) [rad]; shape (d,) or (len(s), d)."""
        phi, single = self._phi(s)
        out = phi @ self.weights.T @ self.coordination.T
        return out[0] if single else out

    def active_derivative(self, s, axis: int = 0) -> np.ndarray:
        """d q_active / ds [rad per unit s]; shape (d,) or (len(s), d).

        Args:
            axis: 2-D manifolds: 0 for d/ds_h, 1 for d/ds_v; 1-D manifolds: 0.
        """
        if self.dims == 1:
            if expect_integer(axis, "axis") != 0:
                raise InputError(f"axis = {axis}: expected 0 for a 1-D manifold (1 is s_v of a 2-D manifold)")
        else:
            axis = expect_integer(axis, "axis", 0, 1)
        phi, single = self._phi(s, derivative=axis)
        out = phi @ self.weights.T @ self.coordination.T
        return out[0] if single else out

    def configuration(self, s) -> np.ndarray:
        """Full Pinocchio configuration (model.nq) at s, root placed on the feet.

        The non-active joints stay at the default posture; the free-flyer root
        is placed so the anchor sole is flat on the ground (origin at the soles'
        midpoint). Shape (nq,) for a scalar s (a pair (s_h, s_v) in 2-D),
        (len(s), nq) for an array.

        Raises:
            InputError: (a `ValueError`) s is a string, boolean, complex, NaN or infinite, outside
                [0, 1] or of the wrong shape.
        """
        robot = self.load_robot()
        phi, single = self._phi(s)
        active = phi @ self.weights.T @ self.coordination.T
        idx = [robot.joint_id(n, "joint_names") for n in self.joint_names]
        iq = [robot.model.joints[j].idx_q for j in idx]
        out = np.empty((len(active), robot.model.nq))
        for k, values in enumerate(active):
            q = self.default_posture.copy()
            q[iq] = values
            out[k] = robot.place_root(q)
        return out[0] if single else out

    def load_robot(self):
        """The Pinocchio robot of this manifold (loaded once)."""
        if self._robot is None:
            from stsopt.problem.sections import RobotSettings
            from stsopt.model.robot import load_robot

            r = self.payload["robot"]
            try:
                robot = load_robot(RobotSettings(
                    name=r["name"], hands=list(r["hands"]), soles=list(r["soles"]),
                    anchor_sole=r["anchor_sole"], posture=dict(r.get("posture", {})),
                    sole_tolerance=float(r.get("sole_tolerance", RobotSettings.sole_tolerance))))
            except RobotError as exc:
                raise ArtifactError(f"manifold field robot: {exc}") from None
            check_against_robot(self.payload, robot)
            self._robot = robot
        return self._robot

    # Construction and files -----------------------------------------------
    @classmethod
    def from_solution(cls, nlp, solution) -> "Manifold":
        """Manifold of a solved `ManifoldNLP`.

        Raises:
            InputError: `nlp` is not a `ManifoldNLP`, `solution` has no control points, or the
                solution is not one of this NLP (`check_solution_of`).
        """
        check_solution_of(nlp, solution)
        problem = nlp.problem
        robot = nlp.robot
        # learned synergies (joints.synergies): C = P B at the solution, not the NLP's initial C
        synergy = getattr(nlp, "synergy", None) is not None
        coordination = nlp.coordination_at(solution.x) if synergy else nlp.coordination
        payload = {
            "robot": {"name": problem.robot.name, "hands": list(problem.robot.hands),
                      "soles": list(problem.robot.soles), "anchor_sole": problem.robot.anchor_sole,
                      "posture": dict(problem.robot.posture), "sole_tolerance": problem.robot.sole_tolerance},
            "joint_names": coordination.joint_names,
            "coordinates": list(coordination.coordinates),
            "coordination": np.asarray(coordination.matrix).tolist(),
            "basis": nlp.basis.to_dict(),
            "weights": np.asarray(solution.weights).tolist(),
            "default_posture": robot.q_default.tolist(),
            "nq": int(robot.model.nq),
            "robot_fingerprint": robot.fingerprint(),
            "robot_fingerprint_parts": fingerprint_parts(robot),
            "robot_version": robot.robot_version,
            "problem": problem.to_dict(),
            "variant": problem.variant,
            "f_max": problem.force.f_max,
            "band": list(problem.zmp.band),
            "hand_frames": list(problem.robot.hands),
            "hand_defaults": np.asarray(nlp.hand_defaults).tolist(),
            "solver": _finite_or_none({**solution.summary(), "stats": solution.stats}),
            "label": getattr(nlp, "label", "") or problem.variant,
            **({"vertical_range": [float(v) for v in problem.force.vertical]} if problem.dims == 2 else {}),
            "user_constraints": list(getattr(nlp, "user_constraints", [])),
            "stsopt_version": __version__,
            "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        }
        return cls(payload)

    def save(self, path: str | Path) -> Path:
        """Write the artifact atomically (temporary file, then rename)."""
        path = Path(path)
        body = canonical_json(self.payload)
        document = {"format": FORMAT, "format_version": FORMAT_VERSION,
                    "sha256": hashlib.sha256(body.encode()).hexdigest(), "payload": self.payload}
        text = json.dumps(document, indent=1, allow_nan=False)
        write_atomic(path, text, error=ArtifactError)
        return path


#: How far outside [0, 1] a value of s may be and still count as 0 or 1 (rounding of s = f / f_max);
#: the same allowance as the basis' own check (`stsopt.manifold.basis._as_samples`), which clamps it.
S_ROUNDING = 1e-12


def _check_unit_interval(points: np.ndarray, single: bool) -> None:
    """Refuse values of s (a 1-D array, or (N, 2) points (s_h, s_v)) outside [0, 1] by more than
    `S_ROUNDING`; `single`: the caller gave one value (named `s`, else `s[k]`)."""
    outside = (points < -S_ROUNDING) | (points > 1.0 + S_ROUNDING)
    bad = outside.any(axis=1) if points.ndim == 2 else outside
    if not bad.any():
        return
    k = int(np.argmax(bad))
    if points.ndim == 1:
        value, where = f"{points[k]:g}", "a value in [0, 1]"
    else:
        value, where = f"({points[k, 0]:g}, {points[k, 1]:g})", "a point (s_h, s_v) in [0, 1] x [0, 1]"
    raise InputError(f"{'s' if single else f's[{k}]'} = {value}: expected {where} (the manifold is defined only "
                     f"there; Manifold.s_of_force maps a force [N] to s, clamped)")


#: What `from_solution` and `check_solution_of` read of a `stsopt.nlp.builder.ManifoldNLP`.
NLP_ATTRIBUTES = ("problem", "robot", "basis", "coordination", "shape", "x", "cost", "hand_defaults")


def check_solution_of(nlp, solution) -> None:
    """Refuse a `solution` that is not a solution of `nlp` (before it is made a wrong manifold).

    Checks the NLP identity the solve recorded (`ManifoldNLP.identity`: functions, values and
    bounds), the types, the control points' shape (r x n) and the decision vector's length against
    the NLP, and that the solution's objective is the NLP's cost at its x (a solution of another
    robot or problem of the same sizes has another cost there). Solutions without `x` (a
    hand-made object with `weights`) are checked by the shape only.

    Raises:
        InputError: naming `nlp` or `solution` and what differs.
    """
    if not all(hasattr(nlp, name) for name in NLP_ATTRIBUTES):  # not imported here: nlp is a higher room
        raise InputTypeError(f"nlp = {shown(nlp)}: expected a ManifoldNLP (stsopt.build(problem)), "
                             f"got {type(nlp).__name__}")
    if not hasattr(solution, "weights"):
        raise InputTypeError(f"solution = {shown(solution)}: expected a Solution (stsopt.solve(nlp)), "
                             f"got {type(solution).__name__}")
    weights = np.asarray(real_values(solution.weights, "solution.weights"))
    if weights.shape != tuple(nlp.shape):
        raise InputError(f"solution.weights: shape {weights.shape}, expected {tuple(nlp.shape)} (coordinates x "
                         f"control points) of this NLP: a solution of another NLP")
    recorded = (getattr(solution, "stats", None) or {}).get("nlp_identity")
    if recorded is not None and hasattr(nlp, "identity") and recorded != nlp.identity():
        raise InputError(f"solution: solved for another NLP (identity {recorded}) than this one "
                         f"({nlp.identity()}: {nlp.problem.robot.name} {nlp.problem.name} [{nlp.problem.variant}]; "
                         f"another problem, other values, or this NLP edited since the solve); pass the NLP the "
                         f"solution was solved for")
    x = getattr(solution, "x", None)
    if x is None:
        return
    x = np.asarray(real_values(x, "solution.x"))
    if x.shape != (nlp.x.numel(),):
        raise InputError(f"solution.x: shape {x.shape}, expected ({nlp.x.numel()},) of this NLP: a solution of "
                         f"another NLP")
    objective = getattr(solution, "objective", None)
    if isinstance(objective, float) and math.isfinite(objective):
        cost = nlp.cost(x)
        if not math.isclose(cost, objective, rel_tol=1e-8, abs_tol=1e-12):
            raise InputError(f"solution: objective {objective:.9g} is not this NLP's cost at its x ({cost:.9g}): "
                             f"a solution of another NLP ({nlp.problem.robot.name} {nlp.problem.name} "
                             f"[{nlp.problem.variant}] here); pass the NLP the solution was solved for")


def _finite_or_none(value):
    """The solver's report with non-finite numbers (a NaN objective of a failed solve) as null:
    JSON has no NaN, and an artifact saved with --save-infeasible must still be written."""
    if isinstance(value, dict):
        return {k: _finite_or_none(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite_or_none(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def canonical_json(payload: dict) -> str:
    """The payload as canonical JSON (sorted keys, no spaces, no NaN): what the checksum covers."""
    return json.dumps(payload, sort_keys=True, separators=(",", ":"), allow_nan=False)


def load_manifold(path: str | Path) -> Manifold:
    """Read a manifold artifact.

    Raises:
        ArtifactError: missing, unreadable, binary or not UTF-8, truncated, corrupt (checksum) or
            foreign file, or a payload field that does not fit the schema (`stsopt.manifold.schema`;
            the message names the field). Sizes against the robot model and the model fingerprint
            are checked when the robot is loaded (`Manifold.load_robot`).
    """
    path = Path(path)
    document = read_json_document(path, "manifold artifact", FORMAT, FORMAT_VERSION, error=ArtifactError,
                                  missing=f"{path}: no such manifold file")
    payload = document.get("payload")
    if not isinstance(payload, dict):
        raise ArtifactError(f"{path}: artifact has no payload")
    bad = find_nonfinite(payload, "")
    if bad is not None:  # before the checksum: canonical JSON has no NaN or infinity
        raise ArtifactError(f"{path}: manifold field {bad}: expected a finite number")
    if hashlib.sha256(canonical_json(payload).encode()).hexdigest() != document.get("sha256"):
        raise ArtifactError(f"{path}: corrupt manifold artifact (checksum mismatch)")
    try:
        return Manifold(payload)
    except ArtifactError as exc:
        raise ArtifactError(f"{path}: {exc}") from None
    except (KeyError, TypeError, ValueError, IndexError, OverflowError) as exc:
        raise ArtifactError(f"{path}: malformed manifold payload ({type(exc).__name__}: {exc})") from None
