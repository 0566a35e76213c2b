"""Regenerate the reference pages of docs/ that come from the code.

    python -m stsopt.cli.docgen            # rewrite docs/problem.md and docs/cli.md
    python -m stsopt.cli.docgen --check    # exit 1 if they are out of date (used by the tests)
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

BEGIN = "<!-- generated: begin -->"
END = "<!-- generated: end -->"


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


def _pages() -> dict[str, str]:
    from stsopt.problem.loading import settings_reference

    return {"problem.md": settings_reference(), "cli.md": cli_reference()}


def render(text: str, generated: str) -> str:
    """Replace the text between the generated markers."""
    head, rest = text.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    return f"{head}{BEGIN}\n{generated}\n{END}{tail}"


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    docs = Path(__file__).resolve().parents[2] / "docs"
    stale = []
    for name, generated in _pages().items():
        path = docs / name
        text = path.read_text()
        new = render(text, generated)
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
