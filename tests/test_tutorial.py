"""docs/tutorial.md cannot rot: its Python blocks run, in order, as a reader runs them.

Every ```python block of the page is executed in one shared namespace (the
blocks build on each other) from an empty temporary folder, not the
repository root: a reader runs them wherever they are, so the problems must
come from the package (``stsopt.load_problem("talos_sts")``), not from
``problems/`` relative to the working folder. The page's output folder ``OUT``
is redirected to another temporary directory through ``STSOPT_TUTORIAL_OUT``,
and nothing may be written into the working folder. A block that raises
fails the test, naming the block. The output shown under each block (the
```text block after it) must still be what the block prints: the same text, and
every number the same to two units of its last printed digit (0.5 % for larger
numbers); only iteration counts, which vary with the BLAS of the machine, may
differ by 20 %. Refresh it with ``.venv/bin/python docs_ext/tutorial_outputs.py``.
"""

from __future__ import annotations

import contextlib
import io
import os
import re
import time
import tomllib
import traceback
from dataclasses import dataclass
from pathlib import Path

import pytest

from stsopt.problem import bundled_problems

ROOT = Path(__file__).resolve().parent.parent
PAGE = ROOT / "docs" / "tutorial.md"
#: a ```python block and, when there is one, the ```text block that shows its output
BLOCK = re.compile(r"```python\n(?P<code>.*?)```\n(?:\s*?\n)?(?:```text\n(?P<shown>.*?)```\n)?", re.S)
#: each block should take a few seconds (the page promises ~10 s); this only catches a runaway
BLOCK_TIME_LIMIT = 30.0


@dataclass
class BlockRun:
    index: int
    line: int
    code: str
    shown: str | None
    printed: str = ""
    seconds: float = 0.0
    error: str = ""


def tutorial_blocks() -> list[BlockRun]:
    text = PAGE.read_text()
    return [BlockRun(i, text.count("\n", 0, m.start()) + 1, m.group("code"), m.group("shown"))
            for i, m in enumerate(BLOCK.finditer(text))]


@pytest.fixture(scope="module")
def tutorial_run(tmp_path_factory) -> tuple[list[BlockRun], Path, Path]:
    """Run the blocks in order from an empty folder; stop at the first that raises (its error recorded)."""
    out = tmp_path_factory.mktemp("tutorial-out")
    workdir = tmp_path_factory.mktemp("tutorial-cwd")
    blocks = tutorial_blocks()
    namespace: dict = {"__name__": "__tutorial__"}
    saved = {k: os.environ.get(k) for k in ("STSOPT_TUTORIAL_OUT", "MPLBACKEND")}
    cwd = os.getcwd()
    os.environ["STSOPT_TUTORIAL_OUT"] = str(out)
    os.environ["MPLBACKEND"] = "Agg"
    os.chdir(workdir)
    try:
        for block in blocks:
            buffer = io.StringIO()
            start = time.perf_counter()
            try:
                with contextlib.redirect_stdout(buffer):
                    exec(compile(block.code, f"{PAGE.name}[python block {block.index}, line {block.line}]",
                                 "exec"), namespace)
            except BaseException as exc:  # noqa: BLE001 - reported as the test failure
                if isinstance(exc, KeyboardInterrupt):
                    raise
                block.error = "".join(traceback.format_exception(exc))
                break
            finally:
                block.seconds = time.perf_counter() - start
                block.printed = buffer.getvalue()
    finally:
        os.chdir(cwd)
        for key, value in saved.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value
    return blocks, out, workdir


def test_tutorial_has_the_three_examples():
    text = PAGE.read_text()
    for title in ("## 1. Change a setting and compare", "## 2. Your own cost and constraint terms",
                  "## 3. A second humanoid"):
        assert title in text
    assert len(tutorial_blocks()) >= 6


def test_every_block_runs(tutorial_run):
    blocks, out, workdir = tutorial_run
    failed = [b for b in blocks if b.error]
    if failed:
        b = failed[0]
        pytest.fail(f"docs/tutorial.md python block {b.index} (line {b.line}) raised:\n{b.error}", pytrace=False)
    slow = [(b.index, round(b.seconds, 1)) for b in blocks if b.seconds > BLOCK_TIME_LIMIT]
    assert not slow, f"blocks slower than {BLOCK_TIME_LIMIT} s (index, s): {slow}; keep the examples small"
    # the examples wrote where they were told to, not into the work tree
    written = {p.name for p in out.rglob("*")}
    assert {"talos_robust_d0.03.json", "report.md", "romeo_robust.json"} <= written, written
    assert not list(workdir.iterdir()), f"the examples wrote into the working folder: {list(workdir.iterdir())}"


NUMBER = re.compile(r"[-+]?\d+(?:\.\d+)?(?:e[-+]?\d+)?")
#: an iteration count: the integer after a solver status or under an `iter` heading
ITERATIONS = re.compile(r"(?:Solve_Succeeded|Solved_To_Acceptable_Level)[,\s]*$")


def _shape(text: str) -> list[str]:
    """Text with every number (and its sign: -0.0 or 0.0) masked and blanks collapsed, per non-empty line."""
    lines = []
    for line in text.splitlines():
        line = NUMBER.sub("#", line)
        line = re.sub(r"\s+", " ", line).strip()
        if line:
            lines.append(line)
    return lines


def _numbers(text: str) -> list[tuple[str, bool]]:
    """Every number of `text` as printed, with whether it is an iteration count."""
    return [(m.group(), bool(ITERATIONS.search(text[max(0, m.start() - 40):m.start()])))
            for m in NUMBER.finditer(text)]


def _number_differences(shown: str, printed: str) -> list[str]:
    """`shown vs printed` for each number that differs by more than the tolerance of the module docstring."""
    out = []
    for (a, iterations), (b, _) in zip(_numbers(shown), _numbers(printed)):
        x, y = float(a), float(b)
        if iterations:
            tol = max(2.0, 0.2 * abs(y))
        else:
            decimals = len(a.split("e")[0].partition(".")[2])
            unit = 10.0 ** (-decimals) * (10.0 ** int(a.split("e")[1]) if "e" in a else 1.0)
            tol = max(2 * unit, 0.005 * abs(y))
        if abs(x - y) > tol * (1 + 1e-9):
            out.append(f"{a} vs {b}")
    return out


def test_number_comparison_catches_a_stale_number():
    shown = "delta 0.05  Solve_Succeeded    24      0.0213  tolerated 134.4  (62,)"
    assert _number_differences(shown, shown) == []
    assert _number_differences(shown, shown.replace("0.0213", "0.0216")) == ["0.0213 vs 0.0216"]
    assert _number_differences(shown, shown.replace("134.4", "137.0")) == ["134.4 vs 137.0"]
    assert _number_differences(shown, shown.replace("(62,)", "(63,)")) == []  # one unit of an integer
    assert _number_differences(shown, shown.replace("(62,)", "(65,)")) == ["62 vs 65"]
    assert _number_differences(shown, shown.replace("24 ", "27 ")) == []  # an iteration count: 20 %


def test_shown_outputs_are_current(tutorial_run):
    blocks, _, _ = tutorial_run
    if any(b.error for b in blocks):
        pytest.skip("a block raised (see test_every_block_runs)")
    for b in blocks:
        if b.printed and b.shown is None:
            pytest.fail(f"python block {b.index} (line {b.line}) prints but the page shows no ```text output "
                        f"after it; run: .venv/bin/python docs_ext/tutorial_outputs.py", pytrace=False)
        stale = b.shown is not None and (_shape(b.shown) != _shape(b.printed)
                                          or _number_differences(b.shown, b.printed))
        if stale:
            pytest.fail(f"the output shown after python block {b.index} (line {b.line}) is stale; run: "
                        f".venv/bin/python docs_ext/tutorial_outputs.py\n--- shown\n{b.shown}--- printed now\n"
                        f"{b.printed}--- numbers that differ: {_number_differences(b.shown, b.printed)}", pytrace=False)


def test_problem_files_shown_are_the_shipped_ones():
    """A ```toml block with ``name = "X"`` shows problems/X.toml (same settings), a bundled problem."""
    shown = re.findall(r"```toml\n(.*?)```", PAGE.read_text(), flags=re.S)
    assert shown, "the tutorial shows the problem file of its second robot"
    for text in shown:
        data = tomllib.loads(text)
        path = ROOT / "problems" / f"{data['name']}.toml"
        assert path.exists(), f"the tutorial shows {path.name}, which does not exist"
        assert data == tomllib.loads(path.read_text()), f"docs/tutorial.md shows an outdated {path.name}"
        assert data["name"] in bundled_problems(), f"{path.name} is not shipped with the package"
