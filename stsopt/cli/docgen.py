"""Regenerate the parts of docs/ that come from the code.

    python -m stsopt.cli.docgen            # rewrite docs/problem.md, docs/cli.md and the lists of
                                           # docs/index.md and docs/api/stsopt.md
    python -m stsopt.cli.docgen --check    # exit 1 if they are out of date (used by the tests)

A page's generated text sits between `<!-- generated: begin -->` and `<!-- generated: end -->`, or,
for several blocks on a page, `<!-- generated NAME: begin -->` and `<!-- generated NAME: end -->`.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

BEGIN = "<!-- generated: begin -->"
END = "<!-- generated: end -->"
#: the subpackages of stsopt ("rooms") in data-flow order: each imports only those before it
#: (tests/test_layout.py checks the order against the imports, and this list against the package)
SUBPACKAGES = ["problem", "model", "manifold", "nlp", "solver", "analysis", "report", "bench", "export", "sim", "view",
               "cli"]


def _words(n: int) -> str:
    return {2: "two", 3: "three", 4: "four", 5: "five", 6: "six"}.get(n, str(n))


def make_run_text() -> str:
    """What `make run` does (docs/index.md), with the variants and the simulated ones from the code."""
    from stsopt.cli.compare import RUN_GRID, SIMULATED
    from stsopt.problem.sections import VARIANTS

    grid = dict(item.split("=") for item in RUN_GRID.split(","))
    cells = " x ".join(spec.split(":")[-1] for spec in grid.values())
    return (f"- `make run` creates `.venv`, installs stsopt, solves the {_words(len(VARIANTS))} variants "
            f"({', '.join(VARIANTS[:-1])} and {VARIANTS[-1]}) of the default Talos problem, verifies each "
            f"densely and writes `out/report.md` (the settings of each variant, metrics, figures, rendered "
            f"postures) with `out/metrics.csv` and the artifacts; it then simulates the "
            f"{', '.join(SIMULATED[:-1])} and {SIMULATED[-1]} manifolds and the frozen default posture under a "
            f"{cells} grid of human pulls in MuJoCo into `out/sim/`, linked from the report (`stsopt run`).")


def rooms_text() -> str:
    """The rooms of docs/api/stsopt.md, linked to their API pages, in data-flow order."""
    pages = [f"[{name}]({name}.md)" for name in SUBPACKAGES if name != "cli"]
    return (f"The rooms in data-flow order, each importing only the ones before it: {', '.join(pages)}; the "
            f"command line is `stsopt.cli`.")


def cli_reference() -> str:
    """Markdown of every command's `--help` (docs/cli.md is checked against it)."""
    from stsopt.cli.main import build_parser

    saved = os.environ.get("COLUMNS")
    os.environ["COLUMNS"] = "100"  # help text wraps at the terminal width
    try:
        parser = build_parser()
        parts = ["```text", parser.format_help().rstrip(), "```"]
        sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
        for name, p in sub.choices.items():
            parts += ["", f"## stsopt {name}", "", "```text", p.format_help().rstrip(), "```"]
    finally:
        if saved is None:
            del os.environ["COLUMNS"]
        else:
            os.environ["COLUMNS"] = saved
    return "\n".join(parts)


def _pages() -> dict[str, dict[str, str]]:
    """{page under docs/: {block name ('' for the page's one block): generated text}}."""
    from stsopt.problem.loading import settings_reference

    return {"problem.md": {"": settings_reference()}, "cli.md": {"": cli_reference()},
            "index.md": {"make-run": make_run_text()}, "api/stsopt.md": {"rooms": rooms_text()}}


def render(text: str, generated: str, name: str = "") -> str:
    """Replace the text between the generated markers (of block `name`, or the page's one block)."""
    begin, end = (BEGIN, END) if not name else (f"<!-- generated {name}: begin -->", f"<!-- generated {name}: end -->")
    head, rest = text.split(begin, 1)
    _, tail = rest.split(end, 1)
    return f"{head}{begin}\n{generated}\n{end}{tail}"


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    docs = Path(__file__).resolve().parents[2] / "docs"
    stale = []
    for name, blocks in _pages().items():
        path = docs / name
        text = path.read_text()
        new = text
        for block, generated in blocks.items():
            new = render(new, generated, block)
        if new != text:
            stale.append(name)
            if "--check" not in argv:
                path.write_text(new)
    if stale and "--check" in argv:
        print("out of date: " + ", ".join(stale) + " (run python -m stsopt.cli.docgen)")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
