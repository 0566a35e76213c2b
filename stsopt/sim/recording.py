"""The recording of one rollout: what `stsopt view` replays (`stsopt simulate --record`).

A recording is a JSON document (format `stsopt-rollout`, written atomically) with:

- the manifold's payload and kind (`"manifold"` or `"frozen"`), so the replay needs no other file;
- the cell (M [N], h [s]), the verdict (success, fell, failure time and reason), the band and the
  foot edges [m];
- per time step at the monitor rate: `t` [s], the Pinocchio configuration `q` (free-flyer base pose
  x, y, z, qx, qy, qz, qw, then the joints, the simulated robot's), the applied total hand force
  `force_x` (horizontal, forward) and `force_z` (vertical, up) [N], the measured force [N], the
  controller's `s` and `s_vertical` (s_v of a 2-D manifold; 0 for a 1-D one), the `cop` (x, y from the soles' midpoint) and `cop_margin` [m], the static ZMP
  of the simulated state `zmp_static` [m] and the soles' midpoint `mid_x` [m].
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from stsopt.errors import ArtifactError, SimulationError
from stsopt.files import read_json_document, write_atomic
from stsopt.manifold.manifold import Manifold

FORMAT = "stsopt-rollout"
FORMAT_VERSION = 1
#: per-time-step series of a recording and their widths (1: a scalar per step)
SERIES = {"t": 1, "q": None, "force_x": 1, "force_z": 1, "force_measured": 1, "s": 1, "s_vertical": 1, "cop": 2,
          "cop_margin": 1, "zmp_static": 1, "mid_x": 1}
#: decimals kept in the file (0.1 um, 1e-6 rad, 1e-6 N: far below what a replay can show)
DECIMALS = 7


@dataclass
class Recording:
    """A rollout read back from its file (see the module docstring for the series and units).

    Attributes:
        manifold: the manifold (or `FrozenManifold`) that was simulated.
        label: its label in the simulation.
        peak: M [N]; rise_time: h [s].
        success, fell, failure_time, failure_reason: the verdict.
        band: (delta-, delta+) [m]; foot_edges: (back, front) [m], both from the soles' midpoint.
        series: name -> array (`SERIES`), one row per time step.
    """

    manifold: Manifold
    label: str
    peak: float
    rise_time: float
    success: bool
    fell: bool
    failure_time: float
    failure_reason: str
    band: tuple[float, float]
    foot_edges: tuple[float, float]
    series: dict

    @property
    def duration(self) -> float:
        """Time of the last step [s]."""
        return float(self.series["t"][-1])

    def index_at(self, t: float) -> int:
        """The last time step at or before `t` [s] (the first one before the start)."""
        return int(np.clip(np.searchsorted(self.series["t"], t, side="right") - 1, 0, len(self.series["t"]) - 1))


def _rounded(values: np.ndarray) -> list:
    return np.round(np.asarray(values, dtype=float), DECIMALS).tolist()


def recording_document(manifold: Manifold, result, sim, foot_edges) -> dict:
    """The recording of a rollout `result` (recorded with `record=True`) of `manifold` (`sim`, the
    engine's model, is not needed: the series hold the Pinocchio configuration `q`)."""
    from stsopt.sim.reference import kind_of

    S = result.series
    if S is None or len(S["t"]) == 0:
        raise SimulationError(f"{result.label}: the rollout has no recorded series to save")
    series = {"t": S["t"], "q": S["q"], "force_x": S["force"], "force_z": S.get("force_vertical", 0.0 * S["force"]),
              "force_measured": S["force_measured"], "s": S["s"],
              "s_vertical": S.get("s_vertical", 0.0 * S["s"]), "cop": S["cop"], "cop_margin": S["cop_margin"],
              "zmp_static": S["zmp_static"], "mid_x": S["mid_x"]}
    finite = {k: np.where(np.isfinite(v), v, 0.0) for k, v in series.items()}  # NaN only before a first tick
    return {"format": FORMAT, "format_version": FORMAT_VERSION, "label": result.label,
            "kind": kind_of(manifold), "peak": result.peak, "rise_time": result.rise_time,
            "success": bool(result.success), "fell": bool(result.fell),
            "failure_time": result.failure_time if math.isfinite(result.failure_time) else None,
            "failure_reason": result.failure_reason, "band": list(manifold.band),
            "foot_edges": [float(e) for e in foot_edges],
            "series": {k: _rounded(v) for k, v in finite.items()}, "manifold": manifold.payload}


def save_recording(path: str | Path, manifold: Manifold, result, sim, foot_edges) -> Path:
    """Write the recording of `result` to `path` atomically (see `recording_document`)."""
    text = json.dumps(recording_document(manifold, result, sim, foot_edges), separators=(",", ":"),
                      allow_nan=False)
    return write_atomic(path, text, error=SimulationError)


def is_recording(path: str | Path) -> bool:
    """`path` is a file whose first bytes name the recording format (cheap; `load_recording` checks it)."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(200)
    except OSError:
        return False
    return f'"format":"{FORMAT}"'.encode() in b"".join(head.split())


def load_recording(path: str | Path) -> Recording:
    """Read a recording written by `save_recording`.

    Raises:
        SimulationError: unreadable, truncated, another format or version, or series of the wrong
            size, with one line naming the file and the field.
    """
    from stsopt.sim.reference import reference_of

    path = Path(path)
    doc = read_json_document(path, "rollout recording", FORMAT, FORMAT_VERSION, error=SimulationError,
                             missing=f"{path}: no such recording")
    try:
        manifold = reference_of(doc.get("kind", "manifold"), doc["manifold"])
        raw = doc["series"]
        n = len(raw["t"])
        series = {}
        for key, width in SERIES.items():
            value = np.asarray(raw[key], dtype=float)
            ok = len(value) == n and (value.ndim == 1 if width == 1 else value.ndim == 2)
            if width not in (1, None):
                ok = ok and value.shape[1] == width
            if not ok or not np.isfinite(value).all():
                raise SimulationError(f"{path}: recording field series.{key}: expected {n} finite "
                                      f"{'values' if width == 1 else 'rows'}")
            series[key] = value
        if n == 0 or np.any(np.diff(series["t"]) <= 0):
            raise SimulationError(f"{path}: recording field series.t: expected increasing times")
        nq = manifold.load_robot().model.nq
        if series["q"].shape[1] != nq:
            raise SimulationError(f"{path}: recording field series.q: rows of {series['q'].shape[1]} values, "
                                  f"the robot has nq = {nq}")
        failure = doc.get("failure_time")
        return Recording(manifold=manifold, label=str(doc["label"]), peak=float(doc["peak"]),
                         rise_time=float(doc["rise_time"]), success=bool(doc["success"]), fell=bool(doc["fell"]),
                         failure_time=math.nan if failure is None else float(failure),
                         failure_reason=str(doc.get("failure_reason", "")),
                         band=(float(doc["band"][0]), float(doc["band"][1])),
                         foot_edges=(float(doc["foot_edges"][0]), float(doc["foot_edges"][1])), series=series)
    except SimulationError:
        raise
    except ArtifactError as exc:
        raise SimulationError(f"{path}: recording field manifold: {exc}") from None
    except (KeyError, TypeError, ValueError, IndexError) as exc:  # a malformed field: one line naming the file
        raise SimulationError(f"{path}: malformed rollout recording ({type(exc).__name__}: "
                              f"{' '.join(str(exc).split())[:160]})") from None
