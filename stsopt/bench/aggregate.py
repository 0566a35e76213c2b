"""Aggregates of the runs of `stsopt bench`: the success check, shifted geometric means, profiles.

A run *succeeds* when the solver reports success AND the independently computed constraint
violation is within the setting's tolerance AND the objective is within the setting's relative
tolerance of the best verified objective on that problem. Times are aggregated with the shifted
geometric mean (shift 10 s, failures charged the time limit), normalised so that the best solver
is 1.0.
"""

from __future__ import annotations

import math

import numpy as np

from stsopt.solver.adapters import BASELINE, SETTINGS

SHIFT = 10.0  # [s], shifted geometric mean
#: The solver other solvers' times are also given relative to (stsopt's fastest default set-up).
REFERENCE = "ipopt_compiled"


def shifted_geometric_mean(times, shift: float = SHIFT) -> float:
    """The shifted geometric mean `exp(mean(log(t + shift))) - shift`.

    Args:
        times: times [s].
        shift: the shift [s]; it keeps very short times from dominating.
    """
    t = np.asarray(times, dtype=float)
    return float(np.exp(np.mean(np.log(t + shift))) - shift)


def performance_profile(times: dict[str, list[float]], taus: np.ndarray) -> dict[str, np.ndarray]:
    """Fraction of problems each solver solves within tau times the best solver's time.

    Args:
        times: solver -> time per problem (same problem order), `inf` for a failure.
        taus: the ratios to the best time at which the fraction is computed.

    Returns:
        solver -> fraction of problems solved, one value per tau.
    """
    matrix = np.array([times[s] for s in times], dtype=float)  # solvers x problems
    best = np.min(matrix, axis=0)
    ratios = np.where(np.isfinite(best)[None, :], matrix / np.where(np.isfinite(best), best, 1.0), np.inf)
    return {s: np.array([(ratios[i] <= tau).mean() for tau in taus]) for i, s in enumerate(times)}


def check_run(violation: float, objective: float, solver_success: bool, best: float, settings: str) -> bool:
    """The independent success check of one run.

    Args:
        violation: largest constraint violation, computed on the reference NLP.
        objective: objective on the reference NLP.
        solver_success: what the solver reported.
        best: the best verified objective on the problem.
        settings: name of the accuracy setting (its tolerances apply).
    """
    st = SETTINGS[settings]
    if not (solver_success and math.isfinite(violation) and math.isfinite(objective)):
        return False
    gap = max(st["objective_rel"] * abs(best), st["objective_abs"])
    return violation <= st["violation"] and objective <= best + gap


def _checked(row: dict) -> bool:
    """Whether a row is a result to check (not a solver that does not apply or crashed)."""
    return row.get("status") not in ("not applicable", "error")


def finalize(rows: list[dict]) -> list[dict]:
    """Fill `best_objective`, `success` and `status_agrees` of every row from the independent check.

    Args:
        rows: the runs, as written by `run_one` or read back from the CSV (values as strings).

    Returns:
        The same rows, updated in place.
    """
    best: dict[str, float] = {}
    for r in rows:
        if not _checked(r):
            continue
        v, f = num(r.get("violation")), num(r.get("objective"))
        if math.isfinite(f) and v <= SETTINGS[r["settings"]]["violation"]:
            best[r["problem"]] = min(best.get(r["problem"], math.inf), f)
    for r in rows:
        b = best.get(r["problem"], math.inf)
        r["best_objective"] = b
        ok = _checked(r) and check_run(num(r.get("violation")), num(r.get("objective")),
                                       flag(r.get("solver_success")), b, r["settings"])
        r["success"] = ok
        r["status_agrees"] = (flag(r.get("solver_success")) == ok) if r.get("status") != "not applicable" else ""
    return rows


def num(v) -> float:
    """A CSV value as a float; `inf` when it is empty or not a number."""
    try:
        return float(v)
    except (TypeError, ValueError):
        return math.inf


def flag(v) -> bool:
    """A CSV value as a bool (`True` or the string `"True"`)."""
    return v is True or str(v) == "True"


def summarize(rows: list[dict], settings: str, time_limit: float) -> list[dict]:
    """Per solver: success rate, shifted geometric mean (normalised), median, p90, ratios to the baseline
    (`vs_baseline`: how many times faster) and to `REFERENCE` (`vs_reference`: time / its time).

    Args:
        rows: finalized runs.
        settings: the accuracy setting to summarise.
        time_limit: what a failure is charged in the shifted geometric mean [s].

    Returns:
        One dict per solver; `applicable` is False (with a `reason`) for a solver that does not apply.
    """
    rows = [r for r in rows if r["settings"] == settings]
    problems = sorted({r["problem"] for r in rows})
    solvers = list(dict.fromkeys(r["solver"] for r in rows))
    table = []
    for s in solvers:
        mine = [r for r in rows if r["solver"] == s]
        if all(r.get("status") == "not applicable" for r in mine):
            table.append({"solver": s, "applicable": False, "reason": mine[0].get("reason", "")})
            continue
        times, raw, ok_count, agree, solved = [], [], 0, 0, []
        for p in problems:
            runs = [r for r in mine if r["problem"] == p]
            if not runs:
                continue
            success = [r for r in runs if flag(r.get("success"))]
            ok_count += len(success)
            solved += [num(r["solve_time"]) for r in success]  # every successful run
            agree += sum(1 for r in runs if flag(r.get("status_agrees")))
            times.append(np.median([num(r["solve_time"]) for r in success]) if success else math.inf)
            raw.append(float(np.median([num(r.get("solve_time")) for r in runs])))
        charged = [t if math.isfinite(t) else time_limit for t in times]
        table.append({
            "solver": s, "applicable": True, "success_rate": ok_count / max(len(mine), 1),
            "status_agreement": agree / max(len(mine), 1), "sgm": shifted_geometric_mean(charged),
            "median": float(np.median(solved)) if solved else math.inf,
            "p90": float(np.percentile(solved, 90)) if solved else math.inf, "times": times, "raw": raw})
    applicable = [t for t in table if t["applicable"]]
    if applicable:
        best = min(t["sgm"] for t in applicable)
        base = next((t for t in applicable if t["solver"] == BASELINE), None)
        reference = next((t for t in applicable if t["solver"] == REFERENCE), None)
        for t in applicable:
            t["sgm_norm"] = t["sgm"] / best if best > 0 else math.nan
            if base is not None:
                # the baseline's own solve time (whether or not it succeeded) over the solver's
                # successful time, per problem; median over problems
                pairs = [(b, m) for b, m in zip(base["raw"], t["times"]) if math.isfinite(b) and math.isfinite(m)]
                t["vs_baseline"] = float(np.median([b / m for b, m in pairs])) if pairs else math.nan
                t["baseline_failed"] = not any(math.isfinite(b) for b in base["times"])
            if reference is not None:
                # the solver's successful time over ipopt_compiled's, per problem both solved; median
                pairs = [(m, r) for m, r in zip(t["times"], reference["times"]) if math.isfinite(m) and math.isfinite(r)]
                t["vs_reference"] = float(np.median([m / r for m, r in pairs])) if pairs else math.nan
    return table
