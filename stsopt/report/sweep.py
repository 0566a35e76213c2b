"""Sweeps over a problem's values: one NLP structure, one (compiled) solver, warm starts.

`sweep(problem, {"zmp.delta": [...], "force.f_max": [...]})` solves every
combination of the values. Values that keep the NLP's structure (see
`stsopt.nlp.parameters`) reuse the built NLP through
`with_values`, so one compiled library
serves the whole grid. Each point is solved by `stsopt.solve`, the path of
every other entry point (the synergy multi-start, the independent pointwise
table). The grid is walked in serpentine order, and a single-NLP solve starts
from its neighbour's solution (primal point and multipliers, IPOPT's warm
start; the multi-start and the table entries start cold). Every manifold is
verified densely (symbolic kinematics mapped over s, checked against numeric
Pinocchio in the tests) and its mean tolerated force computed.

The result is a table (`SweepResult.write_csv`) and, for one or two
swept settings, a heat map of objective, mean tolerated force and solve time
(`SweepResult.plot`).
"""

from __future__ import annotations

import csv
import io
import itertools
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from stsopt.nlp.builder import ManifoldNLP, build
from stsopt.checks import MAX_SAMPLES, expect_integer, expect_mapping, expect_type, shown
from stsopt.errors import InputTypeError, ProblemError
from stsopt.nlp.parameters import structure_key
from stsopt.problem.settings import Problem
from stsopt.solver.solve import Solution, solve

COLUMNS = ("objective", "mean_tolerated_force", "solve_time", "iterations", "success", "verified",
           "zmp_excess", "hand_excess", "max_violation", "compiled", "status")


@dataclass
class SweepPoint:
    """One combination of values and its solve.

    Attributes:
        values: `{"section.key": value}` of this point.
        solution: the solver's result.
        manifold: the solved manifold.
        verified: dense check passed (own-force ZMP and hand excess <= 1 mm, limits).
        zmp_excess: worst dense excess [m].
        hand_excess: worst dense excess [m].
        mean_tolerated_force: mean over s of the force range the posture
            tolerates inside the band [N] (see docs/metrics.md).
    """

    values: dict[str, Any]
    solution: Solution
    manifold: Any
    verified: bool
    zmp_excess: float
    hand_excess: float
    mean_tolerated_force: float

    def row(self) -> dict[str, Any]:
        sol = self.solution
        return {**self.values, "objective": sol.objective, "mean_tolerated_force": self.mean_tolerated_force,
                "solve_time": sol.solve_time, "iterations": sol.iterations, "success": sol.success,
                "verified": self.verified, "zmp_excess": self.zmp_excess, "hand_excess": self.hand_excess,
                "max_violation": sol.max_violation, "compiled": bool(sol.stats.get("compiled")),
                "status": sol.status}


@dataclass
class SweepResult:
    """The points of a sweep, in grid order (last key fastest), with timings [s]."""

    keys: list[str]
    values: dict[str, list[Any]]
    points: list[SweepPoint]
    solve_wall: float
    verify_wall: float
    builds: int
    compiled_solves: int
    extra: dict[str, Any] = field(default_factory=dict)

    def rows(self) -> list[dict[str, Any]]:
        return [p.row() for p in self.points]

    def csv_text(self) -> str:
        buf = io.StringIO()
        writer = csv.DictWriter(buf, fieldnames=[*self.keys, *COLUMNS], lineterminator="\n")
        writer.writeheader()
        for row in self.rows():
            writer.writerow({k: (f"{v:.10g}" if isinstance(v, float) else v) for k, v in row.items()})
        return buf.getvalue()

    def write_csv(self, path: str | Path) -> Path:
        from stsopt.files import write_atomic

        path = Path(path)
        write_atomic(path, self.csv_text())
        return path

    def grid(self, column: str) -> np.ndarray:
        """`column` as an array shaped by the swept values (first key = rows)."""
        shape = [len(self.values[k]) for k in self.keys]
        return np.array([float(p.row()[column]) for p in self.points]).reshape(shape)

    def plot(self, path: str | Path) -> Path:
        """Heat maps (two keys) or curves (one key) of objective, tolerated force and solve time."""
        from stsopt.report.figures import sweep_heatmaps

        return sweep_heatmaps(self, Path(path))


def _combinations(grid: dict[str, list[Any]]) -> list[tuple[int, ...]]:
    """Grid indices in serpentine order: neighbours in the walk are neighbours in the grid."""
    sizes = [len(v) for v in grid.values()]
    order: list[tuple[int, ...]] = [()]
    for size in sizes:
        nxt = []
        for k, prefix in enumerate(order):
            inner = range(size) if k % 2 == 0 else range(size - 1, -1, -1)
            nxt.extend(prefix + (i,) for i in inner)
        order = nxt
    return order


#: What a sweep takes as the values of one key (a string or a number is one value, not a list).
VALUE_LISTS = (list, tuple, range, np.ndarray)


def _check_grid(problem: Problem, grid: dict[str, list[Any]]) -> dict[str, list[Any]]:
    """The grid with each key's values as a list; refuse a grid that is not `{"key": [values]}`."""
    example = '{"zmp.delta": [0.03, 0.04, 0.05]}'
    expect_mapping(grid, "sweep grid", example)
    if not grid:
        raise ProblemError(f"sweep grid: expected {example} with at least one key")
    out = {}
    for key, values in grid.items():
        if not isinstance(values, VALUE_LISTS) or (isinstance(values, np.ndarray) and values.ndim == 0):
            raise InputTypeError(f"sweep grid[{key!r}] = {shown(values)}: expected a list of values, e.g. "
                                 f"{{{key!r}: [{shown(values)}]}} for one value, got {type(values).__name__}")
        values = list(np.asarray(values).tolist()) if isinstance(values, np.ndarray) else list(values)
        if not values:
            raise ProblemError(f"sweep {key}: empty list of values")
        if len({repr(v) for v in values}) != len(values):
            raise ProblemError(f"sweep {key} = {values}: repeated values")
        out[key] = values
    return out


def sweep(problem: Problem, grid: dict[str, list[Any]], verify_samples: int = 2001,
          progress: Callable[[str], None] | None = None, warm_start: bool = True) -> SweepResult:
    """Solve `problem` for every combination of the values in `grid`.

    Args:
        problem: the base problem; its `solver.compile` policy applies
            (`"auto"`: the first solves run uncompiled while the library is
            compiled in the background, later ones use it).
        grid: `{"section.key": [v1, v2, ...]}`; NumPy arrays are fine.
        verify_samples: values of s of each dense check.
        warm_start: start each solve from its grid neighbour's solution.

    Returns:
        the `SweepResult` (table, heat map).

    Raises:
        ProblemError: a bad key or value (every combination is validated
            before the first solve), an empty or repeated value list.
        InputError: an argument of the wrong type (a grid value that is not a
            list, a `problem` that is not a `Problem`) or `verify_samples`
            outside [2, 200001].
    """
    from stsopt.analysis.metrics import evaluate, manifold_metrics
    from stsopt.manifold.manifold import Manifold
    from stsopt.analysis.verify import verify

    expect_type(problem, Problem, "problem", "a Problem (stsopt.load_problem(...))")
    verify_samples = expect_integer(verify_samples, "verify_samples", 2, MAX_SAMPLES, default=2001)
    if progress is not None and not callable(progress):
        raise InputTypeError(f"progress = {shown(progress)}: expected a function of one line of text, or None")
    grid = _check_grid(problem, grid)
    keys = list(grid)
    order = _combinations(grid)
    problems = {idx: problem.with_overrides({k: grid[k][i] for k, i in zip(keys, idx)}) for idx in order}
    nlps: dict[str, ManifoldNLP] = {}
    results: dict[tuple[int, ...], SweepPoint] = {}
    previous: Solution | None = None
    previous_key = None
    solve_wall = verify_wall = 0.0
    compiled_solves = 0
    t_start = time.perf_counter()
    for n, idx in enumerate(order):
        p = problems[idx]
        key = repr(structure_key(p))
        if key not in nlps:
            nlps[key] = build(p)
        if key != previous_key:  # a warm start only from a solution of the same structure
            previous = None
        previous_key = key
        nlp = nlps[key].with_values(p)
        t0 = time.perf_counter()
        sol = solve(nlp, progress=progress, warm_start=previous if warm_start else None)
        solve_wall += time.perf_counter() - t0
        compiled_solves += bool(sol.stats.get("compiled"))
        previous = sol if sol.success else None
        t1 = time.perf_counter()
        manifold = Manifold.from_solution(nlp, sol)
        report = verify(manifold, samples=verify_samples, method="casadi")
        tolerated = manifold_metrics(manifold, evaluate(manifold)).mean_tolerated_force
        verify_wall += time.perf_counter() - t1
        values = {k: grid[k][i] for k, i in zip(keys, idx)}
        results[idx] = SweepPoint(values=values, solution=sol, manifold=manifold, verified=report.passed,
                                  zmp_excess=report.zmp_excess, hand_excess=report.hand_excess,
                                  mean_tolerated_force=tolerated)
        if progress:
            progress(f"sweep {n + 1}/{len(order)}: " + ", ".join(f"{k}={v}" for k, v in values.items())
                     + f": {sol.status}, objective {sol.objective:.5g}, {sol.solve_time * 1e3:.0f} ms"
                     + (" (compiled)" if sol.stats.get("compiled") else "")
                     + f"; {time.perf_counter() - t_start:.0f} s elapsed")
    points = [results[idx] for idx in itertools.product(*[range(len(grid[k])) for k in keys])]
    return SweepResult(keys=keys, values=grid, points=points, solve_wall=solve_wall, verify_wall=verify_wall,
                       builds=len(nlps), compiled_solves=compiled_solves)
