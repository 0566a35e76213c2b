"""The simulation ensemble: the grid under several models of the robot, the sensor and the person.

A member is a name, a line of description and a few `SimSettings` fields
that differ from the base settings (servo gains, mass, friction, sensor
noise and latency, human profile). `ENSEMBLES` names the shipped lists;
`load_ensemble` reads a name or a TOML file:

    [[member]]
    name = "stiff"                       # required, unique, no commas
    description = "legs and torso 20000/400"
    gains = "leg=20000/400,torso=20000/400"

    [[member]]
    name = "heavy"
    mass_scale = 1.1

    [[member]]
    name = "jerky-release"               # rises in 0.3 s, falls in h / 2
    rise_time = 0.3
    fall_ratio = 0.5

Fields (`MEMBER_FIELDS`): the `SimSettings` ones listed there; `gains`
takes the `--gains` text; `gain_scale` the same text with factors of the robot's own kp/kv
(`stiff`: `legs=4/4`). A wrong field name, a value of the wrong type or
out of range is refused with the member and the field named.

`run_ensemble` runs every member x manifold x cell in one process pool (the
results do not depend on the number of workers: every rollout starts from
the same settled state of its member's model) and returns one `GridResult`
per member.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from stsopt.manifold.manifold import Manifold
from stsopt.sim.controllers import DEFAULT_CONTROLLER, controller_factory
from stsopt.sim.grid import GridResult, references_of, run_tasks
from stsopt.sim.human import SimulationError
from stsopt.sim.settings import SimSettings, parse_gains

#: member field -> (type, what it is); all are `SimSettings` fields
MEMBER_FIELDS = {
    "gains": (str, "servo gains CLASS=KP/KV,... (leg, torso, arm, other; legs = leg and torso)"),
    "gain_scale": (str, "the robot's servo gains times CLASS=KP_FACTOR/KV_FACTOR,... (e.g. legs=4/4)"),
    "effort_limits": (bool, "clamp servo torques to the URDF effort limits"),
    "mass_scale": (float, "every body's mass and inertia times this"),
    "com_shift": (float, "whole-body CoM moved forward by this [m]"),
    "friction": (float, "sole and floor friction"),
    "noise_std": (float, "std of the measured-force noise [N]"),
    "latency": (float, "force-sensor delay [s]"),
    "fall_ratio": (float, "fall time of the pull / the cell's h"),
    "rise_time": (float, "rise time of the pull [s] in place of the cell's h (the fall keeps h)"),
    "plateau": (float, "time at the peak force [s]"),
    "tremor": (float, "std of the human tremor at the peak [N]"),
    "vertical_ratio": (float, "vertical force fz = R fx (positive up)"),
    "seed": (int, "seed of noise and tremor"),
    "timestep": (float, "physics step [s]"),
    "integrator": (str, "MuJoCo integrator"),
    "cutoff": (float, "controller low-pass cut-off [Hz]"),
    "control_rate": (float, "controller rate [Hz]"),
}


@dataclass(frozen=True)
class Member:
    """One ensemble member: `SimSettings` fields that differ from the base settings."""

    name: str
    description: str = ""
    overrides: dict = field(default_factory=dict)

    def settings(self, base: SimSettings) -> SimSettings:
        """The base settings with this member's fields (gains relative to the base gains)."""
        values = dict(self.overrides)
        if "gains" in values:
            values["gains"] = parse_gains(values["gains"], base.gains, what=f"member {self.name!r}: gains")
        if "gain_scale" in values:
            values["gain_scale"] = parse_gains(values["gain_scale"], base.gain_scale,
                                               what=f"member {self.name!r}: gain_scale")
        try:
            return replace(base, **values)
        except SimulationError as exc:
            raise SimulationError(f"ensemble member {self.name!r}: {exc}") from None


def member(name: str, description: str = "", **overrides) -> Member:
    """A validated `Member` (see `member_from_dict`)."""
    return member_from_dict({"name": name, "description": description, **overrides})


def member_from_dict(entry: dict, where: str = "ensemble") -> Member:
    """A `Member` from a TOML table; every field checked, errors name the member and the field."""
    if not isinstance(entry, dict):
        raise SimulationError(f"{where}: each [[member]] must be a table, got {entry!r}")
    name = entry.get("name")
    if not isinstance(name, str) or not name.strip() or "," in name or "\n" in name:
        raise SimulationError(f"{where}: member name {name!r}: expected a non-empty string without commas")
    label = f"{where}: member {name!r}"
    description = entry.get("description", "")
    if not isinstance(description, str):
        raise SimulationError(f"{label}: description = {description!r}: expected a string")
    overrides = {}
    for key, value in entry.items():
        if key in ("name", "description"):
            continue
        if key not in MEMBER_FIELDS:
            raise SimulationError(f"{label}: unknown field {key!r}; expected one of "
                                  f"{', '.join(['name', 'description', *MEMBER_FIELDS])}")
        kind, what = MEMBER_FIELDS[key]
        ok = (isinstance(value, bool) if kind is bool else
              isinstance(value, int) and not isinstance(value, bool) if kind is int else
              isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
              if kind is float else isinstance(value, str))
        if not ok:
            raise SimulationError(f"{label}: {key} = {value!r}: expected {kind.__name__} ({what})")
        overrides[key] = float(value) if kind is float else value
    result = Member(name=name.strip(), description=description, overrides=overrides)
    result.settings(SimSettings())  # ranges (gains text, mass_scale > 0, ...) checked now
    return result


#: relative to the robot's own gains, so that another robot's ensemble is as much stiffer or better
#: damped as Talos's (Talos: 5000/100 -> 5000/400 and 20000/400)
_LEGS_DAMPED = "legs=1/4"
_LEGS_STIFF = "legs=4/4"

#: every named member (the issue's list)
MEMBERS = {m.name: m for m in [
    member("default", "the robot's servo gains (Talos: legs and torso 5000/100, arms 500/10)"),
    # members whose verdicts at 2 ms depend on the step run at the one benchmarks/timestep_convergence.py
    # picks (>= 75 of 77 cells as at 0.5 ms; docs/simulation.md): damped 7 / 76 / 77 successes at
    # 2 / 1 / 0.5 ms, noise5N 53 / 58 / 62
    member("damped", "legs and torso kv x4 (Talos 5000/400), 1 ms steps", gain_scale=_LEGS_DAMPED, timestep=0.001),
    member("stiff", "legs and torso kp and kv x4 (Talos 20000/400), 1 ms steps", gain_scale=_LEGS_STIFF,
           timestep=0.001),
    member("effort", "servo torques clamped to the URDF effort limits", effort_limits=True),
    member("mass+10", "every mass and inertia +10 %", mass_scale=1.1),
    member("mass-10", "every mass and inertia -10 %", mass_scale=0.9),
    member("com+2cm", "whole-body CoM 2 cm forward", com_shift=0.02),
    member("friction0.6", "sole and floor friction 0.6", friction=0.6),
    member("noise1N", "force-sensor noise, std 1 N, 0.5 ms steps", noise_std=1.0, timestep=0.0005),
    member("noise3N", "force-sensor noise, std 3 N, 0.5 ms steps", noise_std=3.0, timestep=0.0005),
    member("noise5N", "force-sensor noise, std 5 N, 0.5 ms steps", noise_std=5.0, timestep=0.0005),
    member("latency50", "force sensor 50 ms late", latency=0.05),
    member("latency100", "force sensor 100 ms late", latency=0.1),
    member("noise3N+latency50", "force-sensor noise, std 3 N, and 50 ms late, 1 ms steps", noise_std=3.0,
           latency=0.05, timestep=0.001),
    member("asymmetric", "pull released twice as fast as it rose (fall = h / 2)", fall_ratio=0.5),
    member("release5x", "pull released 5 times as fast as it rose (fall = h / 5), 1 ms steps", fall_ratio=0.2,
           timestep=0.001),
    member("jerky", "pull rises in 0.5 s, falls in h, 1 ms steps", rise_time=0.5, timestep=0.001),
    member("plateau", "pull holds its peak for 1 s", plateau=1.0),
    member("tremor", "human tremor, std 10 N at the peak (0.5-3 Hz), 1 ms steps", tremor=10.0, timestep=0.001),
    member("vertical", "the person also pushes down: fz = -0.3 fx", vertical_ratio=-0.3),
]}

#: the vertical-force profiles: fz = R fx for R in [-0.5, 0.5] (2-D against 1-D manifolds)
VERTICAL_RATIOS = (-0.5, -0.25, 0.0, 0.25, 0.5)
VERTICAL_MEMBERS = {m.name: m for m in [
    member(f"R{r:+g}", f"vertical force fz = {r:+g} fx ({'up' if r > 0 else 'down' if r < 0 else 'none'})",
           vertical_ratio=r) for r in VERTICAL_RATIOS]}
MEMBERS.update({k: v for k, v in VERTICAL_MEMBERS.items() if k not in MEMBERS})

#: name -> member names ("standard": the robustness members, not the vertical profiles)
ENSEMBLES = {
    "standard": [n for n in MEMBERS if n not in VERTICAL_MEMBERS],
    "quick": ["default", "stiff", "mass+10", "friction0.6", "latency100", "asymmetric"],
    "servo": ["default", "damped", "stiff", "effort"],
    "vertical": list(VERTICAL_MEMBERS),
}


def load_ensemble(spec: str | Path) -> list[Member]:
    """Members of a named ensemble (`ENSEMBLES`), of one named member, or of a TOML file."""
    text = str(spec)
    if text in ENSEMBLES:
        return [MEMBERS[n] for n in ENSEMBLES[text]]
    if text in MEMBERS:
        return [MEMBERS[text]]
    path = Path(text)
    if not path.is_file():
        raise SimulationError(f"--ensemble {text!r}: not an ensemble name ({', '.join(ENSEMBLES)}), a member "
                              f"name ({', '.join(MEMBERS)}) or a TOML file")
    try:
        data = tomllib.loads(path.read_text())
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise SimulationError(f"{path}: cannot read the ensemble ({exc})") from None
    unknown = sorted(set(data) - {"member"})
    if unknown:
        raise SimulationError(f"{path}: unknown key(s) {', '.join(unknown)}; expected [[member]] tables")
    entries = data.get("member")
    if not isinstance(entries, list) or not entries:
        raise SimulationError(f"{path}: no [[member]] table; expected at least one")
    members = [member_from_dict(e, where=str(path)) for e in entries]
    names = [m.name for m in members]
    duplicate = sorted({n for n in names if names.count(n) > 1})
    if duplicate:
        raise SimulationError(f"{path}: member name(s) {', '.join(duplicate)} given twice")
    return members


@dataclass
class EnsembleResult:
    """One `GridResult` per member (same manifolds and cells), and the total wall time."""

    members: list[Member]
    grids: dict[str, GridResult]
    wall_time: float
    jobs: int

    def table(self) -> list[dict]:
        """Rows (member, manifold, success, did_not_fall, cells)."""
        rows = []
        for m in self.members:
            grid = self.grids[m.name]
            cells = len(grid.peaks) * len(grid.rise_times)
            counts, upright = grid.counts(), grid.upright_counts()
            rows += [{"member": m.name, "manifold": label, "success": counts[label],
                      "did_not_fall": upright[label], "cells": cells} for label in grid.labels]
        return rows


def run_ensemble(manifolds: Sequence[Manifold], peaks: Sequence[float], rise_times: Sequence[float],
                 members: Sequence[Member], settings: SimSettings | None = None, jobs: int = 1,
                 labels: Sequence[str] | None = None, progress: bool = True, stream=None,
                 exports: Sequence[str | None] | None = None, controller=DEFAULT_CONTROLLER, hook=None,
                 scheduler=None) -> EnsembleResult:
    """Every member x manifold x (M, h) cell, in one pool of `jobs` processes (arguments as `run_grid`)."""
    base = settings or SimSettings()
    controller_factory(controller)
    if not isinstance(jobs, int) or jobs < 1:
        raise SimulationError(f"jobs = {jobs!r}: expected an integer >= 1")
    members = list(members)
    if not members or len({m.name for m in members}) != len(members):
        raise SimulationError(f"ensemble members {[m.name for m in members]}: expected unique names, at least one")
    labels = list(labels) if labels is not None else [m.variant for m in manifolds]
    if len(set(labels)) != len(labels):
        raise SimulationError(f"manifold labels {labels} are not unique")
    settings_list = [m.settings(base) for m in members]
    peaks = np.asarray(peaks, dtype=float)
    rise_times = np.asarray(rise_times, dtype=float)
    tasks = []
    for k in range(len(members)):
        for r in range(len(manifolds)):
            for peak in peaks:
                for rise in rise_times:
                    tasks.append((len(tasks), r, float(peak), float(rise), k))
    references = references_of(manifolds, labels, exports)
    out, wall = run_tasks(tasks, references, settings_list, jobs, controller, hook, progress, stream, scheduler)
    grids = {}
    for k, m in enumerate(members):
        results = {label: [] for label in labels}
        for task, result in zip(tasks, out):
            if task[4] == k:
                results[labels[task[1]]].append(result)
        grids[m.name] = GridResult(labels=labels, peaks=peaks, rise_times=rise_times, results=results,
                                   wall_time=wall, jobs=jobs)
    return EnsembleResult(members=members, grids=grids, wall_time=wall, jobs=jobs)
