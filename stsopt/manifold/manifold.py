"""The solved manifold q(s) and its artifact file.

A `Manifold` carries everything needed to evaluate q(s) = C W phi(s)^T:
control points, basis, coordination matrix, joint names, default posture,
robot id, the problem settings and the solver's statistics. It is saved as a
JSON file with a SHA-256 checksum of its payload, written atomically; loading
refuses corrupt, truncated and foreign files with `ArtifactError`.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
from pathlib import Path
from typing import Any

import numpy as np

from stsopt.version import __version__
from stsopt.manifold.basis import Basis
from stsopt.errors import ArtifactError, StsoptError
from stsopt.files import write_atomic

FORMAT = "stsopt-manifold"
FORMAT_VERSION = 1
REQUIRED = ("robot", "joint_names", "coordinates", "coordination", "basis", "weights",
            "default_posture", "nq", "problem", "variant", "f_max", "band", "hand_frames",
            "stsopt_version")


class Manifold:
    """A joint-space reference manifold q(s), s in [0, 1].

    Build one from a solved NLP with `from_solution`, or read one with
    `load_manifold`. Units: joint values [rad or m], forces [N].
    """

    def __init__(self, payload: dict[str, Any]):
        missing = [k for k in REQUIRED if k not in payload]
        if missing:
            raise ArtifactError(f"manifold payload lacks {', '.join(missing)}")
        _check_types(payload)
        self.payload = payload
        self.weights = np.array(payload["weights"], dtype=float)
        self.coordination = np.array(payload["coordination"], dtype=float)
        b = payload["basis"]
        try:
            self.basis = Basis(b["kind"], int(b["n"]), float(b.get("width", 0.0)))
        except StsoptError as exc:
            raise ArtifactError(f"manifold basis: {exc}") from None
        self.joint_names: list[str] = list(payload["joint_names"])
        self.default_posture = np.array(payload["default_posture"], dtype=float)
        if self.weights.shape != (self.coordination.shape[1], self.basis.n):
            raise ArtifactError(f"weights have shape {self.weights.shape}, expected "
                                f"{(self.coordination.shape[1], self.basis.n)}")
        if self.coordination.shape[0] != len(self.joint_names):
            raise ArtifactError("coordination matrix rows do not match the joint names")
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

    def s_of_force(self, force) -> np.ndarray | float:
        """Manifold position s = f / f_max, clamped to [0, 1] (force [N])."""
        s = np.clip(np.asarray(force, dtype=float) / self.f_max, 0.0, 1.0)
        return float(s) if s.ndim == 0 else s

    def coordinates(self, s) -> np.ndarray:
        """Coordinated values v(s) = W phi(s)^T; shape (r,) or (len(s), r)."""
        phi = self.basis(s)
        out = phi @ self.weights.T
        return out[0] if np.ndim(s) == 0 else out

    def active(self, s) -> np.ndarray:
        """Active joint values q_active(s) [rad]; shape (d,) or (len(s), d)."""
        out = self.basis(s) @ self.weights.T @ self.coordination.T
        return out[0] if np.ndim(s) == 0 else out

    def active_derivative(self, s) -> np.ndarray:
        """d q_active / ds [rad per unit s]; shape (d,) or (len(s), d)."""
        out = self.basis.derivative(s) @ self.weights.T @ self.coordination.T
        return out[0] if np.ndim(s) == 0 else out

    def configuration(self, s) -> np.ndarray:
        """Full Pinocchio configuration (model.nq) at s, root placed on the feet.

        The non-active joints stay at the default posture; the free-flyer root
        is placed so the anchor sole is flat on the ground (origin at the soles'
        midpoint). Shape (nq,) for a scalar s, (len(s), nq) for an array.
        """
        robot = self.load_robot()
        active = self.active(np.atleast_1d(s))
        idx = [robot.joint_id(n, "joint_names") for n in self.joint_names]
        iq = [robot.model.joints[j].idx_q for j in idx]
        out = np.empty((len(active), robot.model.nq))
        for k, values in enumerate(active):
            q = self.default_posture.copy()
            q[iq] = values
            out[k] = robot.place_root(q)
        return out[0] if np.ndim(s) == 0 else out

    def load_robot(self):
        """The Pinocchio robot of this manifold (loaded once)."""
        if self._robot is None:
            from stsopt.problem.sections import RobotSettings
            from stsopt.model.robot import load_robot

            r = self.payload["robot"]
            self._robot = load_robot(RobotSettings(
                name=r["name"], hands=list(r["hands"]), soles=list(r["soles"]),
                anchor_sole=r["anchor_sole"], posture=dict(r.get("posture", {})),
                sole_tolerance=float(r.get("sole_tolerance", RobotSettings.sole_tolerance))))
            if self._robot.model.nq != int(self.payload["nq"]):
                raise ArtifactError(f"robot {self.robot} has nq = {self._robot.model.nq}, "
                                    f"the artifact was made for nq = {self.payload['nq']}")
            stored = self.payload.get("robot_fingerprint")
            if stored and stored != self._robot.fingerprint():
                raise ArtifactError(
                    f"robot {self.robot}: the installed model (example-robot-data "
                    f"{self._robot.robot_version}) differs from the one this manifold was solved for "
                    f"(example-robot-data {self.payload.get('robot_version', '?')}); solve it again")
        return self._robot

    # Construction and files -----------------------------------------------
    @classmethod
    def from_solution(cls, nlp, solution) -> "Manifold":
        """Manifold of a solved `ManifoldNLP`."""
        problem = nlp.problem
        robot = nlp.robot
        payload = {
            "robot": {"name": problem.robot.name, "hands": list(problem.robot.hands),
                      "soles": list(problem.robot.soles), "anchor_sole": problem.robot.anchor_sole,
                      "posture": dict(problem.robot.posture), "sole_tolerance": problem.robot.sole_tolerance},
            "joint_names": nlp.coordination.joint_names,
            "coordinates": list(nlp.coordination.coordinates),
            "coordination": nlp.coordination.matrix.tolist(),
            "basis": nlp.basis.to_dict(),
            "weights": np.asarray(solution.weights).tolist(),
            "default_posture": robot.q_default.tolist(),
            "nq": int(robot.model.nq),
            "robot_fingerprint": robot.fingerprint(),
            "robot_version": robot.robot_version,
            "problem": problem.to_dict(),
            "variant": problem.variant,
            "f_max": problem.force.f_max,
            "band": list(problem.zmp.band),
            "hand_frames": list(problem.robot.hands),
            "hand_defaults": np.asarray(nlp.hand_defaults).tolist(),
            "solver": {**solution.summary(), "stats": solution.stats},
            "label": getattr(nlp, "label", "") or problem.variant,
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


def _check_types(payload: dict) -> None:
    """Refuse payload fields of the wrong type (a checksum-valid but foreign-made file)."""
    expect = {"robot": dict, "joint_names": list, "coordinates": list, "coordination": list, "basis": dict,
              "weights": list, "default_posture": list, "problem": dict, "variant": str, "band": list,
              "hand_frames": list, "f_max": (int, float), "nq": int}
    for key, tp in expect.items():
        if not isinstance(payload[key], tp):
            raise ArtifactError(f"manifold field {key!r} has type {type(payload[key]).__name__}, "
                                f"expected {tp.__name__ if isinstance(tp, type) else 'number'}")
    robot = payload["robot"]
    for key in ("name", "anchor_sole"):
        if not isinstance(robot.get(key), str):
            raise ArtifactError(f"manifold field robot.{key} is missing or not a string")
    for key in ("hands", "soles"):
        if not isinstance(robot.get(key), list):
            raise ArtifactError(f"manifold field robot.{key} is missing or not a list")


def canonical_json(payload: dict) -> str:
    """The payload as canonical JSON (sorted keys, no spaces, no NaN): what the checksum covers."""
    return json.dumps(payload, sort_keys=True, separators=(",", ":"), allow_nan=False)


def load_manifold(path: str | Path) -> Manifold:
    """Read a manifold artifact.

    Raises:
        ArtifactError: missing, truncated, corrupt (checksum) or foreign file.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ArtifactError(f"{path}: no such manifold file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ArtifactError(f"{path}: cannot read as a manifold artifact ({exc})") from None
    try:
        document = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ArtifactError(f"{path}: truncated or corrupt manifold artifact (invalid JSON: {exc.msg} "
                            f"at line {exc.lineno})") from None
    if not isinstance(document, dict) or document.get("format") != FORMAT:
        raise ArtifactError(f"{path}: not an stsopt manifold artifact (expected format {FORMAT!r})")
    if document.get("format_version") != FORMAT_VERSION:
        raise ArtifactError(f"{path}: artifact format version {document.get('format_version')!r}, "
                            f"this stsopt reads version {FORMAT_VERSION}")
    payload = document.get("payload")
    if not isinstance(payload, dict):
        raise ArtifactError(f"{path}: artifact has no payload")
    if hashlib.sha256(canonical_json(payload).encode()).hexdigest() != document.get("sha256"):
        raise ArtifactError(f"{path}: corrupt manifold artifact (checksum mismatch)")
    try:
        return Manifold(payload)
    except ArtifactError as exc:
        raise ArtifactError(f"{path}: {exc}") from None
    except (KeyError, TypeError, ValueError, IndexError) as exc:
        raise ArtifactError(f"{path}: malformed manifold payload ({type(exc).__name__}: {exc})") from None
