"""The solver benchmark (stsopt bench)."""

from stsopt.bench.bench import (  # noqa: F401 - the package's public names
    BenchContext, COLUMNS, COMPILE_TIME, DEFAULT_PROBLEMS, NEIGHBOURS, PROBLEMS, PROBLEM_BUILD, QUICK,
    RUN_OVERHEAD, SHIFT, TYPICAL_SOLVE, UNCAPPED, check_run, expected_seconds, finalize, format_duration,
    list_text, performance_profile, plan_line, read_rows, run_bench, run_one, select, shifted_geometric_mean,
    summarize, write_report, write_rows,
)

__all__ = ["BenchContext", "COLUMNS", "COMPILE_TIME", "DEFAULT_PROBLEMS", "NEIGHBOURS", "PROBLEMS", "PROBLEM_BUILD", "QUICK", "RUN_OVERHEAD", "SHIFT", "TYPICAL_SOLVE", "UNCAPPED", "check_run", "expected_seconds", "finalize", "format_duration", "list_text", "performance_profile", "plan_line", "read_rows", "run_bench", "run_one", "select", "shifted_geometric_mean", "summarize", "write_report", "write_rows"]
