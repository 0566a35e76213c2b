"""The solver benchmark (`stsopt bench`), in the manner of qpsolvers/qpbenchmark.

- `stsopt.bench.problems`: the named problems, their neighbours and the `--quick` set;
- `stsopt.bench.run`: running (and resuming) the runs into `results.csv`, the duration estimate;
- `stsopt.bench.worker`: the worker process that stops a solve at the time limit;
- `stsopt.bench.aggregate`: the independent success check, shifted geometric means, profiles;
- `stsopt.bench.report`: `report.md` and the performance-profile figures.
"""

from stsopt.bench.aggregate import (
    SHIFT, check_run, finalize, performance_profile, shifted_geometric_mean, summarize,
)
from stsopt.bench.problems import DEFAULT_PROBLEMS, FULL, NEIGHBOURS, PROBLEMS, QUICK
from stsopt.bench.report import performance_profiles, write_report
from stsopt.bench.run import (
    COLUMNS, COMPILE_TIME, PROBLEM_BUILD, RUN_OVERHEAD, TYPICAL_SOLVE, BenchContext, evaluate,
    expected_seconds, format_duration, list_text, plan_line, read_rows, run_bench, run_one, select, write_rows,
)

__all__ = ["BenchContext", "COLUMNS", "COMPILE_TIME", "DEFAULT_PROBLEMS", "FULL", "NEIGHBOURS", "PROBLEMS", "PROBLEM_BUILD",
           "QUICK", "RUN_OVERHEAD", "SHIFT", "TYPICAL_SOLVE", "check_run", "evaluate",
           "expected_seconds", "finalize", "format_duration", "list_text", "performance_profile",
           "performance_profiles", "plan_line", "read_rows", "run_bench", "run_one", "select",
           "shifted_geometric_mean", "summarize", "write_report", "write_rows"]
