"""The named problems of `stsopt bench`: each one modifies the base problem (the bundled Talos one).

A run on a problem with a neighbour also solves warm, from the neighbour's solution.
"""

from __future__ import annotations

#: Benchmark problems: name -> (description, overrides of the default Talos problem).
PROBLEMS: dict[str, tuple[str, dict]] = {
    "talos_robust": ("robust variant, paper settings", {"variant": "robust"}),
    "talos_functional": ("functional variant, paper settings", {"variant": "functional"}),
    "talos_robust_unregularized": ("robust, cost.regularization = 0 (the paper's cost alone)",
                                   {"variant": "robust", "cost.regularization": 0.0}),
    "talos_robust_n7": ("robust, 7 control points", {"variant": "robust", "basis.n": 7}),
    "talos_robust_n15": ("robust, 15 control points", {"variant": "robust", "basis.n": 15}),
    "talos_robust_m41": ("robust, 41 manifold samples", {"variant": "robust", "sampling.manifold_samples": 41}),
    "talos_robust_p101": ("robust, 101 force samples", {"variant": "robust", "sampling.force_samples": 101}),
    "talos_robust_tiny": ("robust, 4 control points, 6/11/5 samples (for quick checks and tests)",
                          {"variant": "robust", "basis.n": 4, "sampling.manifold_samples": 6,
                           "sampling.constraint_samples": 11, "sampling.force_samples": 5}),
}
#: Problems run when `--problems` is not given (the tiny one is for tests).
DEFAULT_PROBLEMS = [p for p in PROBLEMS if not p.endswith("_tiny")]
#: A neighbouring problem of the same size whose solution warm-starts the warm runs.
NEIGHBOURS = {"talos_robust": "talos_functional", "talos_functional": "talos_robust"}

#: `stsopt bench --quick`: a small set that finishes in about a minute on a 2-core machine (docs/bench.md),
#: plus `ipopt_compiled`'s compile (12-30 s per problem) when the compile cache is cold. The SLSQP runs on
#: talos_robust stop at the time limit. Explicit `--problems`/`--solvers`/... override these entries.
QUICK: dict = {"problems": ["talos_robust", "talos_functional"],
               "solvers": ["ipopt", "ipopt_compiled", "slsqp_exact", "slsqp_fd"],
               "settings": ["default"], "repeats": 2, "time_limit": 4.0}

#: `stsopt bench` without `--quick`: every default problem and solver at the `default` accuracy setting,
#: 20 s per solve, which finishes in about 20 minutes on a 2-core machine (docs/bench.md); all three
#: settings (`--settings low default high`) take about 50 minutes at that limit.
FULL: dict = {"problems": DEFAULT_PROBLEMS, "solvers": None, "settings": ["default"], "repeats": 1,
              "time_limit": 20.0}
