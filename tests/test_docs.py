"""Docs cannot rot: code blocks of docs/scripting.md run, generated pages are current."""

from __future__ import annotations

import os
import re
from pathlib import Path

import pytest

from stsopt.cli.docgen import main as docgen

ROOT = Path(__file__).resolve().parent.parent


def python_blocks(name: str) -> list[str]:
    text = (ROOT / "docs" / name).read_text()
    return re.findall(r"```python\n(.*?)```", text, flags=re.S)


def test_scripting_examples_run(capsys):
    blocks = python_blocks("scripting.md")
    assert len(blocks) >= 3
    cwd = os.getcwd()
    os.chdir(ROOT)
    try:
        for i, code in enumerate(blocks):
            exec(compile(code, f"docs/scripting.md[block {i}]", "exec"), {"__name__": "__docs__"})
    finally:
        os.chdir(cwd)
    out = capsys.readouterr().out
    assert "True" in out  # the verification report passed
    assert "Solve_Succeeded" in out or "Solved_To_Acceptable_Level" in out


def test_generated_reference_pages_are_current():
    assert docgen(["--check"]) == 0, "run: python -m stsopt.cli.docgen"


@pytest.mark.parametrize("page", ["index.md", "method.md", "problem.md", "scripting.md", "cli.md", "metrics.md", "bench.md", "export.md"])
def test_readme_links_resolve(page):
    readme = (ROOT / "README.md").read_text()
    assert f"docs/{page}" in readme
    assert (ROOT / "docs" / page).exists()
