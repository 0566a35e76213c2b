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


def test_scripting_examples_run(capsys, tmp_path):
    # the page writes to /tmp/...; each run gets its own folder, so two suites at once do not collide
    blocks = [code.replace("/tmp/", f"{tmp_path}/") for code in python_blocks("scripting.md")]
    assert len(blocks) >= 3
    cwd = os.getcwd()
    os.chdir(ROOT)
    try:
        for i, code in enumerate(blocks):
            exec(compile(code, f"docs/scripting.md[block {i}]", "exec"), {"__name__": "__docs__"})
    finally:
        os.chdir(cwd)
    lines = capsys.readouterr().out.splitlines()
    # block 0: solved, then the dense verification passed with the ZMP inside the 1 mm tolerance
    assert re.fullmatch(r"Solve_Succeeded \d+ \d+\.\d\d s", lines[0]), lines[0]
    verified = re.fullmatch(r"(True|False) (\d+\.\d{3}) mm", lines[1])
    assert verified and verified[1] == "True" and float(verified[2]) <= 1.0, lines[1]
    # block 1: the swept band half-widths, the foot edges given as a NumPy array
    assert lines[2:5] == [f"(-{d}, {d}) [-0.1, 0.12]" for d in ("0.03", "0.04", "0.05")], lines[2:5]
    # block 2: four grid points, every one verified, all from one NLP
    points = [ln for ln in lines if ln.startswith("{'zmp.delta'")]
    assert len(points) == 4 and all(ln.endswith(" N True") for ln in points), points
    assert any(ln.startswith("1 NLP built;") for ln in lines), lines
    # block 3: the saved manifold reloads
    assert any(ln.startswith("talos 200.0 0.04 ") and ln.endswith("(39,)") for ln in lines), lines
    # block 4: the added constraint holds: both knees bent by at least 0.5 rad at s = 1
    knees = next(ln for ln in lines if ln.startswith("Solve_Succeeded ["))
    assert all(float(v) >= 0.5 - 1e-6 for v in knees.split("[")[1].rstrip("]").split()), knees
    # block 5: the options reached IPOPT and it converged
    assert "'status': 'Solve_Succeeded', 'success': True" in lines[-1], lines[-1]


def test_generated_reference_pages_are_current():
    assert docgen(["--check"]) == 0, "run: python -m stsopt.cli.docgen"


def _readme_doc_links() -> list[str]:
    """The docs/ pages README.md links to, in order (each once)."""
    readme = (ROOT / "README.md").read_text()
    return list(dict.fromkeys(re.findall(r"\]\(docs/([^)#\s]+)", readme)))


def test_readme_links_the_reference_pages():
    # the pages a reader of the README needs; the rest is whatever README.md links
    assert {"index.md", "problem.md", "cli.md", "scripting.md"} <= set(_readme_doc_links())


@pytest.mark.parametrize("page", _readme_doc_links())
def test_readme_links_resolve(page):
    assert (ROOT / "docs" / page).exists()


def test_counts_of_the_tutorial_examples_are_current():
    """README.md and docs/index.md say how many worked examples docs/tutorial.md has (its `## N.` sections)."""
    count = len(re.findall(r"^## \d+\. ", (ROOT / "docs" / "tutorial.md").read_text(), flags=re.M))
    words = {2: "two", 3: "three", 4: "four", 5: "five", 6: "six"}
    for page in ("README.md", "docs/index.md"):
        said = re.findall(r"(\w+) worked examples", (ROOT / page).read_text())
        assert said and all(w == words.get(count, str(count)) for w in said), (page, said, count)


def test_generated_lists_name_every_variant_and_room():
    """The generated text of docs/index.md and docs/api/stsopt.md against the code it comes from."""
    from stsopt.problem.sections import VARIANTS

    index = (ROOT / "docs" / "index.md").read_text()
    block = index.split("<!-- generated make-run: begin -->")[1].split("<!-- generated make-run: end -->")[0]
    assert all(v in block for v in VARIANTS) and "four variants" in block, block
    api = (ROOT / "docs" / "api" / "stsopt.md").read_text()
    rooms = [p.name for p in sorted((ROOT / "stsopt").iterdir()) if (p / "__init__.py").exists() and p.name != "cli"]
    assert all(f"[{room}]({room}.md)" in api for room in rooms), rooms
