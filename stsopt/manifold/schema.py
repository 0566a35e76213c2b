"""The schema of a manifold artifact's payload, checked in full before a `Manifold` is made.

Every check names the field (`weights[2][3]`, `robot.hands`, `problem: zmp.delta = ...`) and
raises `ArtifactError`. What needs the robot model (sizes against `model.nq`, joint and frame
names, the model fingerprint) is checked by `check_against_robot` when the robot is loaded.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from stsopt.errors import ArtifactError, StsoptError

#: Fields every payload has.
REQUIRED = ("robot", "joint_names", "coordinates", "coordination", "basis", "weights",
            "default_posture", "nq", "problem", "variant", "f_max", "band", "hand_frames",
            "stsopt_version")

#: Problem settings read from an artifact's `problem` table (verify, metrics, export): they must be stored.
READ_SETTINGS = (("zmp", "model"), ("force", "vertical_ratio"), ("hands", "radius"), ("sampling", "manifold_samples"))


def _fail(field: str, message: str) -> None:
    raise ArtifactError(f"manifold field {field}: {message}")


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def find_nonfinite(value: Any, path: str = "") -> str | None:
    """Path of the first NaN, infinite or float-overflowing number in a JSON-like value, else None."""
    stack = [(path, value)]
    while stack:
        where, v = stack.pop()
        if isinstance(v, float):
            if not math.isfinite(v):
                return f"{where or 'payload'} = {v}"
        elif isinstance(v, int) and not isinstance(v, bool):
            if abs(v) > 1e308:
                return f"{where or 'payload'} = an integer of {len(str(abs(v)))} digits"
        elif isinstance(v, dict):
            stack.extend((f"{where}.{k}" if where else str(k), x) for k, x in reversed(list(v.items())))
        elif isinstance(v, (list, tuple)):
            stack.extend((f"{where}[{i}]", x) for i, x in reversed(list(enumerate(v))))
    return None


def _strings(payload: dict, key: str, value: Any, *, min_len: int = 1, unique: bool = True) -> list[str]:
    if not isinstance(value, list):
        _fail(key, f"expected a list of names, got {type(value).__name__}")
    if len(value) < min_len:
        _fail(key, "is empty; expected at least one name" if min_len == 1 else
              f"has {len(value)} entries, expected at least {min_len}")
    for i, v in enumerate(value):
        if not isinstance(v, str) or not v:
            _fail(f"{key}[{i}]", f"expected a non-empty string, got {v!r}")
    if unique and len(set(value)) != len(value):
        dup = next(v for v in value if value.count(v) > 1)
        _fail(key, f"lists {dup!r} twice")
    return value


def _vector(key: str, value: Any, size: int | None = None) -> np.ndarray:
    if not isinstance(value, list):
        _fail(key, f"expected a list of numbers, got {type(value).__name__}")
    for i, v in enumerate(value):
        if not _is_number(v):
            _fail(f"{key}[{i}]", f"expected a number, got {v!r}")
    if size is not None and len(value) != size:
        _fail(key, f"has {len(value)} values, expected {size}")
    return np.array(value, dtype=float)


def _matrix(key: str, value: Any, shape: tuple[int | None, int | None]) -> np.ndarray:
    if not isinstance(value, list) or not value:
        _fail(key, "expected a non-empty list of rows (a matrix)")
    for i, row in enumerate(value):
        _vector(f"{key}[{i}]", row)
    widths = {len(row) for row in value}
    if len(widths) != 1:
        _fail(key, f"rows have different lengths ({sorted(widths)})")
    out = np.array(value, dtype=float)
    rows, cols = shape
    if (rows is not None and out.shape[0] != rows) or (cols is not None and out.shape[1] != cols):
        want = f"({'?' if rows is None else rows}, {'?' if cols is None else cols})"
        _fail(key, f"has shape {out.shape}, expected {want}")
    if out.shape[1] == 0:
        _fail(key, "has empty rows")
    return out


def check_payload(payload: Any) -> None:
    """Check every field of a manifold payload; raise `ArtifactError` naming the first bad one."""
    from stsopt.manifold.basis import basis_from_dict
    from stsopt.problem.sections import VARIANTS
    from stsopt.problem.settings import problem_from_dict

    if not isinstance(payload, dict):
        raise ArtifactError("manifold payload: expected a JSON object")
    missing = [k for k in REQUIRED if k not in payload]
    if missing:
        raise ArtifactError(f"manifold payload lacks {', '.join(missing)}")
    bad = find_nonfinite(payload)
    if bad is not None:
        raise ArtifactError(f"manifold field {bad}: expected a finite number")

    robot = payload["robot"]
    if not isinstance(robot, dict):
        _fail("robot", f"expected a table, got {type(robot).__name__}")
    for key in ("name", "anchor_sole"):
        if not isinstance(robot.get(key), str) or not robot.get(key):
            _fail(f"robot.{key}", "is missing or not a non-empty string")
    hands = _strings(payload, "robot.hands", robot.get("hands"))
    soles = _strings(payload, "robot.soles", robot.get("soles"), min_len=2)
    if len(soles) != 2:
        _fail("robot.soles", f"has {len(soles)} entries, expected exactly two sole frames")
    if robot["anchor_sole"] not in soles:
        _fail("robot.anchor_sole", f"{robot['anchor_sole']!r} is not one of robot.soles {soles}")
    posture = robot.get("posture", {})
    if not isinstance(posture, dict) or not all(_is_number(v) for v in posture.values()):
        _fail("robot.posture", "expected a table of joint name = number")
    if "sole_tolerance" in robot and not (_is_number(robot["sole_tolerance"]) and robot["sole_tolerance"] > 0):
        _fail("robot.sole_tolerance", f"{robot['sole_tolerance']!r}: expected a number > 0")

    joints = _strings(payload, "joint_names", payload["joint_names"])
    coordinates = _strings(payload, "coordinates", payload["coordinates"])
    _matrix("coordination", payload["coordination"], (len(joints), len(coordinates)))

    basis = payload["basis"]
    if not isinstance(basis, dict) or not isinstance(basis.get("kind"), str) or not _is_number(basis.get("n")) \
            or basis["n"] != int(basis["n"]) or not _is_number(basis.get("width", 0.0)) \
            or not _is_number(basis.get("n_vertical", 0)) or basis.get("n_vertical", 0) != int(basis.get("n_vertical", 0)):
        _fail("basis", f"expected {{kind, n, width[, n_vertical]}}, got {basis!r}"[:200])
    vertical = payload.get("vertical_range")
    if vertical is not None:
        if not (isinstance(vertical, list) and len(vertical) == 2 and all(_is_number(v) for v in vertical)
                and vertical[0] < vertical[1]):
            _fail("vertical_range", f"{vertical!r}: expected [fv_min, fv_max] with fv_min < fv_max [N]"[:200])
        if not basis.get("n_vertical"):
            _fail("basis.n_vertical", "is missing: a 2-D manifold (vertical_range) has a tensor-product basis")
    elif basis.get("n_vertical"):
        _fail("vertical_range", "is missing: a tensor-product basis (basis.n_vertical) needs it")
    try:
        n = basis_from_dict(basis).n
    except StsoptError as exc:
        raise ArtifactError(f"manifold field basis: {exc}") from None
    _matrix("weights", payload["weights"], (len(coordinates), n))

    nq = payload["nq"]
    if not isinstance(nq, int) or isinstance(nq, bool) or nq < 8:
        _fail("nq", f"{nq!r}: expected an integer >= 8 (free-flyer root and joints)")
    _vector("default_posture", payload["default_posture"], nq)

    if not isinstance(payload["variant"], str) or payload["variant"] not in VARIANTS:
        _fail("variant", f"{payload['variant']!r}: expected one of {', '.join(VARIANTS)}")
    f_max = payload["f_max"]
    if not _is_number(f_max) or f_max <= 0:
        _fail("f_max", f"{f_max!r}: expected a force > 0 [N]")
    band = _vector("band", payload["band"], 2)
    if not band[0] < band[1]:
        _fail("band", f"{payload['band']}: expected [lower, upper] with lower < upper [m]")
    frames = _strings(payload, "hand_frames", payload["hand_frames"])
    if frames != hands:
        _fail("hand_frames", f"{frames} differs from robot.hands {hands}")
    if "hand_defaults" in payload:
        _matrix("hand_defaults", payload["hand_defaults"], (3, len(frames)))
    for key, tp in (("solver", dict), ("label", str), ("user_constraints", list), ("stsopt_version", str),
                    ("robot_fingerprint", str), ("robot_fingerprint_parts", dict)):
        if key in payload and not isinstance(payload[key], tp):
            _fail(key, f"expected {'a table' if tp is dict else 'a list' if tp is list else 'a string'}, "
                       f"got {type(payload[key]).__name__}")

    if not isinstance(payload["problem"], dict):
        _fail("problem", f"expected a table, got {type(payload['problem']).__name__}")
    for section, key in READ_SETTINGS:  # read from the artifact by verify, metrics and export
        if not isinstance(payload["problem"].get(section), dict) or key not in payload["problem"][section]:
            _fail(f"problem.{section}.{key}", "is missing")
    try:
        problem_from_dict(payload["problem"], source="artifact problem")
    except StsoptError as exc:
        raise ArtifactError(f"manifold field problem: {exc}") from None

# What needs the robot model ------------------------------------------------------
def fingerprint_parts(robot) -> dict[str, str]:
    """Short digests of each part of the robot model that `Robot.fingerprint` covers, by name."""
    import hashlib

    model = robot.model
    parts = {
        "link masses": [i.mass for i in model.inertias],
        "link centres of mass": [i.lever for i in model.inertias],
        "link rotational inertias": [i.inertia for i in model.inertias],
        "joint placements": [p.translation for p in model.jointPlacements],
        "joint rotations": [p.rotation for p in model.jointPlacements],
        "frame placements": [f.placement.translation for f in model.frames] +
                            [f.placement.rotation.ravel() for f in model.frames],
        "joint limits": [model.lowerPositionLimit[7:], model.upperPositionLimit[7:]],
        "default posture": [robot.q_default],
    }
    out = {}
    for name, values in parts.items():
        arrays = [np.round(np.asarray(v, dtype=float).ravel(), 9) for v in values]
        data = np.concatenate(arrays) if arrays else np.zeros(0)
        out[name] = hashlib.sha256(np.ascontiguousarray(data).tobytes()).hexdigest()[:12]
    out["joint and frame names"] = hashlib.sha256(
        (" ".join(model.names) + "|" + " ".join(f.name for f in model.frames)).encode()).hexdigest()[:12]
    return out


def check_against_robot(payload: dict, robot) -> None:
    """Check the sizes and names of `payload` against its loaded robot, and the model fingerprint.

    Raises:
        ArtifactError: nq, default posture, joint or frame names do not fit, or the installed
            model differs from the one the manifold was solved for (the differing parts named).
    """
    name, model = payload["robot"]["name"], robot.model
    if model.nq != payload["nq"]:
        _fail("nq", f"{payload['nq']}, but robot {name} has nq = {model.nq}")
    if len(payload["default_posture"]) != model.nq:
        _fail("default_posture", f"has {len(payload['default_posture'])} values, robot {name} has nq = {model.nq}")
    for i, joint in enumerate(payload["joint_names"]):
        if not model.existJointName(joint):
            _fail(f"joint_names[{i}]", f"{joint!r}: no such joint in robot {name}")
        if model.joints[model.getJointId(joint)].nq != 1:
            _fail(f"joint_names[{i}]", f"{joint!r} is not a one-dof joint of robot {name}")
    stored = payload.get("robot_fingerprint")
    if not stored or stored == robot.fingerprint():
        return
    then = payload.get("robot_version", "?")
    now = robot.robot_version
    versions = (f"example-robot-data {then} then, {now} now" if then != now else
                f"the same example-robot-data {now}: the model files or the posture were changed")
    parts = payload.get("robot_fingerprint_parts")
    if isinstance(parts, dict) and parts:
        current = fingerprint_parts(robot)
        changed = [k for k in current if parts.get(k) != current[k]] or ["parts not covered by the digests"]
        what = "differs in " + ", ".join(changed)
    else:
        what = "differs (this artifact predates per-part digests, so the part cannot be named)"
    raise ArtifactError(f"robot {name}: the installed model {what} from the one this manifold was solved for "
                        f"({versions}); solve it again")
