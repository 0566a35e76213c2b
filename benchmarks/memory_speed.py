"""Never-seen values through the public API: solves from the solution memory (the default) against cold ones.

    .venv/bin/python benchmarks/memory_speed.py [--problem talos_sts] [--variant robust] [--values 12]
        [--cache DIR] [--timing] [--passes N] [--paths] [--sqp-qpsol daqp] [--name zmp.delta --range 0.045,0.055]

The issue-24 goal measurement: the problem (default: the bundled Talos problem, robust variant, as
the bench's `talos_robust`) is built once and its NLP functions compiled once (into `--cache`, default
a new temporary folder, so the solution memory starts with the shipped store only). Then, for
`--values` values of zmp.delta drawn in [0.045, 0.055] (seeded; none is a stored value; `--name` and
`--range` draw another value from another interval, e.g. `--name force.f_max --range 180,220`), each value
is solved with `stsopt.solve(nlp.with_values(...))` and default options (memory on, compiled library
used as `solver.compile = "auto"` finds it), and, interleaved, cold (`solver.memory = false`).
Each memory manifold is verified densely (`stsopt.verify`, not counted in the solve time) and both
optima are compared.

Prints the medians (wall time of `with_values` + `stsopt.solve`, IPOPT's own wall time,
iterations), their ratio, and the split of the memory solves' wall time: NLP function evaluations
(IPOPT's timers), the rest of IPOPT (linear algebra and IPOPT's own work) and what stsopt adds
around it (memory look-up and store, the compiled-library check, assessing the solution, the rest).
`--timing` solves the memory runs with `ipopt.print_timing_statistics = yes` and `ipopt.print_level
= 3` (IPOPT prints the statistics only from level 3; the only options not left at their defaults)
and adds the median of IPOPT's linear-algebra timer (`PDSystemSolverTotal`, wall). Times are wall-clock on this machine: compare ratios within one run.

`--paths` adds two columns, each started from the entry the memory solve then starts from
(`benchmarks/warm_paths.py`; neither stores anything): `predictor` (Newton steps on the KKT
system with the stored active set, then `stsopt.solve(..., warm_start=...)` from the predicted
point, with `RESOLVE_OPTIONS` when the predicted KKT residual is below 1e-9, else
`WARM_START_OPTIONS`) and `sqp` (CasADi's `sqpmethod`, exact Hessian, `--sqp-qpsol` (default
qpOASES: daqp and the others failed or drifted on the indefinite Hessian, docs/bench.md), at most 10
iterations, on the compiled functions; its wall time is the solver call only), and the cost of one
exact Newton step (function evaluations and a sparse LU of the KKT system).
"""

from __future__ import annotations

import argparse
import os
import re
import statistics
import sys
import tempfile
import time

import numpy as np

#: IPOPT's function-evaluation timers in `Solution.stats`.
FUNCTION_TIMERS = ("t_wall_nlp_f", "t_wall_nlp_g", "t_wall_nlp_grad_f", "t_wall_nlp_jac_g", "t_wall_nlp_hess_l")
#: stsopt's steps around IPOPT, timed by wrapping them: (module attribute path, label).
STEPS = (("stsopt.solver.solve.memory.nearest", "memory look-up"),
         ("stsopt.solver.solve.memory.remember", "memory store"),
         ("stsopt.solver.solve.check_compiled", "compiled check"),
         ("stsopt.nlp.builder.ManifoldNLP.assess", "assess solution"),
         ("stsopt.solver.solve.make_nlpsol", "solver look-up"))


def _wrap_steps(clock: dict) -> None:
    """Time each of `STEPS` into `clock[label]` (summed until reset)."""
    import importlib

    for path, label in STEPS:
        owner_path, name = path.rsplit(".", 1)
        try:
            owner = importlib.import_module(owner_path)
        except ModuleNotFoundError:
            module_path, cls = owner_path.rsplit(".", 1)
            owner = getattr(importlib.import_module(module_path), cls)
        original = getattr(owner, name)

        def timed(*args, _original=original, _label=label, **kwargs):
            t0 = time.perf_counter()
            try:
                return _original(*args, **kwargs)
            finally:
                clock[_label] = clock.get(_label, 0.0) + time.perf_counter() - t0

        setattr(owner, name, timed)


def _solve(nlp, timing: bool):
    """`stsopt.solve(nlp)`; with `timing`, IPOPT's timing statistics on and its `PDSystemSolverTotal`
    (the linear algebra, wall) [s] read from them, else NaN."""
    import stsopt

    if not timing:
        return stsopt.solve(nlp), float("nan")
    with tempfile.TemporaryFile(mode="w+") as out:  # IPOPT prints from C: catch file descriptor 1
        sys.stdout.flush()
        saved = os.dup(1)
        os.dup2(out.fileno(), 1)
        try:
            solution = stsopt.solve(nlp, options={"ipopt.print_timing_statistics": "yes", "ipopt.print_level": 3})
        finally:
            os.dup2(saved, 1)
            os.close(saved)
        out.seek(0)
        found = re.search(r"PDSystemSolverTotal\.*:.*?wall:\s*([0-9.]+)", out.read())
    return solution, float(found.group(1)) if found else float("nan")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--problem", default="talos_sts")
    parser.add_argument("--variant", default="robust")
    parser.add_argument("--values", type=int, default=12)
    parser.add_argument("--seed", type=int, default=24)
    parser.add_argument("--name", default="zmp.delta", help="the value drawn (default zmp.delta)")
    parser.add_argument("--range", default="0.045,0.055", metavar="LO,HI",
                        help="the interval it is drawn from, uniformly (default 0.045,0.055: +-10 %% of zmp.delta)")
    parser.add_argument("--passes", type=int, default=1,
                        help="passes over new values (seed, seed + 1, ...), the store filling up (default 1)")
    parser.add_argument("--cache", default="", help="compile cache and memory folder (default: a new temporary one)")
    parser.add_argument("--timing", action="store_true", help="also IPOPT's linear-algebra timer (one more solve)")
    parser.add_argument("--paths", action="store_true", help="also the predictor and the SQP from the memory")
    parser.add_argument("--sqp-qpsol", default="qpoases",
                        help="the SQP's QP solver (default qpoases; daqp, proxqp, osqp, qrqp also load)")
    args = parser.parse_args()
    low, high = (float(v) for v in args.range.split(","))
    os.environ["STSOPT_CACHE"] = args.cache or tempfile.mkdtemp(prefix="stsopt-memory-speed-")
    import stsopt

    base = stsopt.load_problem(args.problem).with_overrides({"variant": args.variant})
    t0 = time.perf_counter()
    nlp = stsopt.build(base)
    cold_nlp = stsopt.build(base.with_overrides({"solver.memory": False}))
    stsopt.solve(stsopt.build(base.with_overrides({"solver.compile": True, "solver.memory": False})))  # one compile
    print(f"{args.problem} [{args.variant}]: built and compiled in {time.perf_counter() - t0:.1f} s "
          f"(cache {os.environ['STSOPT_CACHE']})")
    paths = _paths(nlp, args.sqp_qpsol) if args.paths else None
    clock: dict = {}
    _wrap_steps(clock)
    for n_pass in range(args.passes):
        draws = np.random.default_rng(args.seed + n_pass).uniform(low, high, args.values)
        rows = [_measure(nlp, cold_nlp, float(v), clock, args.timing, paths, args.name) for v in draws]
        _summary(rows, args.timing, f"pass {n_pass + 1} of {args.passes}, " if args.passes > 1 else "")


def _paths(nlp, qpsol: str) -> dict:
    """The compiled functions and the SQP solver for `--paths`; prints the cost of one Newton step."""
    import stsopt
    import warm_paths
    from stsopt.solver.compiled import compile_nlp

    compiled = compile_nlp(nlp)
    reference = stsopt.solve(nlp.with_values({"solver.memory": False}))
    floor = warm_paths.newton_step_floor(nlp, compiled.functions, reference.x, reference.multipliers["lam_g"])
    print(f"one exact Newton step: compiled evaluations (gradient, Jacobian, Hessian) {floor['evaluations'] * 1e3:.2f} ms, "
          f"sparse LU of the KKT system ({floor['kkt_size']} rows, {floor['kkt_nnz']} non-zeros) "
          f"{floor['factorization'] * 1e3:.2f} ms")
    return {"functions": compiled.functions, "sqp": warm_paths.sqp_solver(nlp, compiled, qpsol), "qpsol": qpsol}


def _other_paths(moved, cold, paths: dict) -> dict:
    """The predictor (+ IPOPT) and the SQP from the entry the memory solve will start from (`--paths`).

    Their objectives are compared with the cold solve and with a cold solve that keeps the bounds
    exactly (`ipopt.bound_relax_factor = 0`): IPOPT's default relaxes every bound by 1e-8, and on
    the robust problem that lowers the objective by about 8.6e-7 relative (its multipliers times
    the 1e-8), while an active-set method holds the active bounds exactly."""
    import dataclasses

    import stsopt
    import warm_paths
    from stsopt.solver import memory
    from stsopt.solver.solve import RESOLVE_OPTIONS, WARM_START_OPTIONS

    found = memory.nearest(moved)
    if found is None:
        return {}
    exact = stsopt.solve(moved.with_values({"solver.memory": False}), options={"ipopt.bound_relax_factor": 0.0})
    entry = found[0]
    t1 = time.perf_counter()
    pred = warm_paths.predict(moved, paths["functions"], entry)
    start = dataclasses.replace(cold, x=pred.x, multipliers={"lam_x": pred.lam_x, "lam_g": pred.lam_g})
    then = stsopt.solve(moved, warm_start=start,
                        options=RESOLVE_OPTIONS if pred.residual < 1e-9 else WARM_START_OPTIONS)
    pred_wall = time.perf_counter() - t1
    args = {"x0": entry.x, "lam_x0": entry.lam_x, "lam_g0": entry.lam_g, "p": moved.p_value,
            "lbx": moved.lbx, "ubx": moved.ubx, "lbg": moved.lbg, "ubg": moved.ubg}
    t1 = time.perf_counter()
    out = paths["sqp"](**args)
    sqp_wall = time.perf_counter() - t1
    stats = paths["sqp"].stats()
    x = np.array(out["x"]).ravel()
    sqp_objective = moved.evaluate(x)[0]
    sqp_ok = bool(stats.get("success")) and moved.max_violation(x) <= moved.problem.solver.tolerance
    return {"pred_wall": pred_wall, "pred_time": pred.seconds, "pred_steps": pred.steps,
            "pred_start": pred.residuals[0], "pred_residual": pred.residual, "pred_it": then.iterations,
            "pred_rel": then.nlp_objective / cold.nlp_objective - 1.0, "pred_ok": then.success,
            "exact_rel": exact.nlp_objective / cold.nlp_objective - 1.0,
            "sqp_exact_rel": sqp_objective / exact.nlp_objective - 1.0,
            "sqp_wall": sqp_wall, "sqp_it": int(stats.get("iter_count", -1)), "sqp_ok": sqp_ok,
            "sqp_status": str(stats.get("return_status")), "sqp_rel": sqp_objective / cold.nlp_objective - 1.0}


def _measure(nlp, cold_nlp, value: float, clock: dict, timing: bool, paths: dict | None = None,
             name: str = "zmp.delta") -> dict:
    """Solve `name` = `value` cold and from the memory, verify the latter; one printed line, one row."""
    import stsopt

    values = {name: value}
    t1 = time.perf_counter()
    cold = stsopt.solve(cold_nlp.with_values(values))
    cold_wall = time.perf_counter() - t1
    other = _other_paths(nlp.with_values(values), cold, paths) if paths else {}
    clock.clear()
    t1 = time.perf_counter()
    moved = nlp.with_values(values)
    warm, linear = _solve(moved, timing)
    warm_wall = time.perf_counter() - t1
    steps = dict(clock)
    t1 = time.perf_counter()
    verified = stsopt.verify(stsopt.Manifold.from_solution(moved, warm))
    verify_time = time.perf_counter() - t1
    row = {"value": value, "cold_wall": cold_wall, "cold_ipopt": cold.solve_time, "cold_it": cold.iterations,
           "wall": warm_wall, "ipopt": warm.solve_time, "it": warm.iterations,
           "functions": sum(warm.stats.get(k, 0.0) for k in FUNCTION_TIMERS),
           "hessian": warm.stats.get("t_wall_nlp_hess_l", 0.0), "linear": linear,
           "rel": warm.nlp_objective / cold.nlp_objective - 1.0, "dw": float(np.abs(warm.weights - cold.weights).max()),
           "ok": cold.success and warm.success, "verified": verified.passed, "verify": verify_time,
           "distance": warm.stats.get("memory_distance", float("nan")), **steps, **other}
    print(f"{name} {value:.5g}: cold {cold_wall * 1e3:6.1f} ms ({cold.iterations} it), memory "
          f"{warm_wall * 1e3:6.1f} ms ({warm.iterations} it, from distance {row['distance']:.3g}), "
          f"objective rel. diff {row['rel']:+.1e}, max |dW| {row['dw']:.1e} rad, "
          f"verified {verified.passed} ({verify_time * 1e3:.0f} ms)", flush=True)
    if other:
        print(f"    predictor: KKT residual {other['pred_start']:.1e} -> {other['pred_residual']:.1e} in "
              f"{other['pred_steps']} steps ({other['pred_time'] * 1e3:.1f} ms), then IPOPT {other['pred_it']} it, "
              f"{other['pred_wall'] * 1e3:.1f} ms in all, objective rel. diff {other['pred_rel']:+.1e}; "
              f"sqp: {other['sqp_it']} it, {other['sqp_wall'] * 1e3:.1f} ms, {other['sqp_status']}, "
              f"objective rel. diff {other['sqp_rel']:+.1e} (to the exact-bounds cold solve {other['sqp_exact_rel']:+.1e}, "
              f"which is {other['exact_rel']:+.1e} from the cold one)", flush=True)
    return row


def _summary(rows: list[dict], timing: bool, label: str) -> None:
    """Print the medians of one pass over the values."""
    flags = ("ok", "verified", "pred_ok", "sqp_ok", "sqp_status")
    med = {k: statistics.median(r.get(k, 0.0) for r in rows) for k in rows[0] if k not in flags}
    for _, step in STEPS:
        med[step] = statistics.median(r.get(step, 0.0) for r in rows)
    ms = {k: v * 1e3 for k, v in med.items()}
    print(f"\n{label}median over {len(rows)} values (load average {open('/proc/loadavg').read().split()[0]}):")
    print(f"  cold:   with_values + stsopt.solve {ms['cold_wall']:6.1f} ms, IPOPT {ms['cold_ipopt']:6.1f} ms, "
          f"{med['cold_it']:.0f} iterations")
    print(f"  memory: with_values + stsopt.solve {ms['wall']:6.1f} ms, IPOPT {ms['ipopt']:6.1f} ms, "
          f"{med['it']:.1f} iterations, nearest entry at distance {med['distance']:.3g}")
    print(f"  ratio memory / cold: wall {med['wall'] / med['cold_wall']:.2f}, IPOPT {med['ipopt'] / med['cold_ipopt']:.2f}")
    la = f", of which linear algebra (PDSystemSolverTotal) {ms['linear']:.1f} ms" if timing else ""
    print(f"  memory solves' split (medians): NLP functions {ms['functions']:.1f} ms (Lagrangian Hessian "
          f"{ms['hessian']:.1f} ms), rest of IPOPT {ms['ipopt'] - ms['functions']:.1f} ms{la}; stsopt around "
          f"IPOPT {ms['wall'] - ms['ipopt']:.1f} ms: " + ", ".join(f"{step} {ms[step]:.2f}" for _, step in STEPS)
          + f"; dense verification (not in the solve) {ms['verify']:.0f} ms")
    print(f"  largest |objective difference| memory vs cold: {max(abs(r['rel']) for r in rows):.1e} (relative); "
          f"largest |dW| {max(r['dw'] for r in rows):.1e} rad; all succeeded: {all(r['ok'] for r in rows)}; "
          f"all verified: {all(r['verified'] for r in rows)}")
    if "pred_wall" in med:
        print(f"  predictor + IPOPT: {ms['pred_wall']:6.1f} ms (ratio to memory {med['pred_wall'] / med['wall']:.2f}), "
              f"{med['pred_it']:.1f} IPOPT iterations after {med['pred_steps']:.0f} Newton steps "
              f"({ms['pred_time']:.1f} ms; KKT residual {med['pred_start']:.1e} -> {med['pred_residual']:.1e}); "
              f"succeeded {sum(r['pred_ok'] for r in rows)} / {len(rows)}, largest |objective difference| "
              f"{max(abs(r['pred_rel']) for r in rows):.1e}")
        print(f"  sqpmethod: {ms['sqp_wall']:6.1f} ms (ratio to memory {med['sqp_wall'] / med['wall']:.2f}), "
              f"{med['sqp_it']:.1f} iterations ({med['sqp_wall'] / max(med['sqp_it'], 1) * 1e3:.1f} ms each); "
              f"succeeded {sum(r['sqp_ok'] for r in rows)} / {len(rows)}, objective differences "
              f"{min(r['sqp_rel'] for r in rows):+.1e} to {max(r['sqp_rel'] for r in rows):+.1e} (to the exact-bounds "
              f"cold solves {min(r['sqp_exact_rel'] for r in rows):+.1e} to "
              f"{max(r['sqp_exact_rel'] for r in rows):+.1e}; those are {min(r['exact_rel'] for r in rows):+.1e} to "
              f"{max(r['exact_rel'] for r in rows):+.1e} from the cold ones)")


if __name__ == "__main__":
    main()
