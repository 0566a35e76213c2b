"""What the commands of `stsopt` share: the default problem, problem arguments, progress and tables."""

from __future__ import annotations

import argparse
import math
import sys

from stsopt.checks import MAX_SAMPLES  # the largest --samples of a dense check, as for verify(samples=...)
from stsopt.errors import StsoptError

#: The bundled problem used when PROBLEM is omitted: the paper's Talos settings (problems/talos_sts.toml).
DEFAULT_PROBLEM = "talos_sts"
#: Exit code of a manifold that fails verification (2 and 3 come from `StsoptError.exit_code`).
EXIT_VERIFY_FAILED = 1


def default_problem_path() -> str:
    """The bundled `talos_sts` problem (shipped with the package; works from any folder)."""
    return DEFAULT_PROBLEM


def problem_help() -> str:
    """Help text of the PROBLEM argument, naming the bundled problems."""
    from stsopt.problem.loading import bundled_problems

    return (f"problem TOML file, or the name of a problem shipped with stsopt ({', '.join(bundled_problems())}); "
            f"default: {DEFAULT_PROBLEM}, the paper's settings (bundled, so it works from any folder). A bare "
            f"name is the bundled problem even if the working folder holds a file of that name: give ./NAME "
            f"for the file")


def complete_problem(prefix: str, **kwargs) -> list[str]:
    """Shell completions of PROBLEM (argcomplete): the bundled problems, then TOML files and folders."""
    from argcomplete.completers import FilesCompleter

    from stsopt.problem.loading import bundled_problems

    return [n for n in bundled_problems() if n.startswith(prefix)] + list(FilesCompleter(["toml"])(prefix, **kwargs))


def add_problem_args(p: argparse.ArgumentParser) -> None:
    """Add PROBLEM and `--set KEY=VALUE` to a command's parser."""
    action = p.add_argument("problem", nargs="?", metavar="PROBLEM", help=problem_help())
    action.completer = complete_problem  # shell completion (argcomplete)
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a problem field, e.g. --set zmp.delta=0.04 (repeatable; "
                        "values in TOML syntax)")


def load(problem_arg: str | None, sets: list[str] = (), variant: str | None = None):
    """The problem of PROBLEM (default: the bundled one) with the `--set` overrides and the variant."""
    from stsopt.problem.loading import load_problem, parse_override, problem_choice_notice

    from stsopt.solver.solve import check_solver_name

    notice = problem_choice_notice(problem_arg) if problem_arg else None
    if notice:  # a bundled name and a file of that name both exist: say which one is used
        log(f"stsopt: {notice}")
    problem = load_problem(problem_arg or default_problem_path())
    overrides = dict(parse_override(s) for s in sets)
    if variant:
        overrides["variant"] = variant
    problem = problem.with_overrides(overrides) if overrides else problem
    check_solver_name(problem.solver.name)  # before any NLP is built
    return problem


def check_samples(samples: int, option: str = "--samples", default: int = 2001) -> None:
    """Refuse a `--samples` value outside [2, MAX_SAMPLES] (the dense check needs both ends of s)."""
    if not 2 <= samples <= MAX_SAMPLES:
        raise StsoptError(f"{option} {samples}: expected an integer in [2, {MAX_SAMPLES}] (default {default})")


def check_number(option: str, value: float, lo: float, hi: float, what: str, lo_open: bool = False) -> None:
    """Refuse a numeric option outside [lo, hi] (or (lo, hi] with `lo_open`); NaN and inf included."""
    ok = math.isfinite(value) and (value > lo if lo_open else value >= lo) and value <= hi
    if not ok:
        raise StsoptError(f"{option} {value:g}: expected {what} in {'(' if lo_open else '['}{lo:g}, {hi:g}]")


def counted(n: int, singular: str, plural: str | None = None) -> str:
    """`1 rollout`, `2 rollouts` (`plural` when adding an s is wrong: process, processes)."""
    return f"{n} {singular if n == 1 else plural or singular + 's'}"


def log(msg: str) -> None:
    """Progress goes to stderr, results to stdout."""
    print(msg, file=sys.stderr, flush=True)


def table(rows: list[dict], columns: list[tuple[str, str]]) -> str:
    """A plain-text table of string-valued rows.

    Args:
        rows: one dict per row, every value a string.
        columns: (key in the rows, column title), in print order.
    """
    widths = [max(len(title), *(len(r[key]) for r in rows)) for key, title in columns]
    line = "  ".join(title.ljust(w) for (_, title), w in zip(columns, widths))
    sep = "  ".join("-" * w for w in widths)
    body = ["  ".join(r[key].ljust(w) for (key, _), w in zip(columns, widths)) for r in rows]
    return "\n".join([line, sep, *body])
