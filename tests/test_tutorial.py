"""docs/tutorial.md cannot rot: its Python blocks run, in order, as a reader runs them.

Every ```python block of the page is executed in one shared namespace (the
blocks build on each other) from an empty temporary folder, not the
repository root: a reader runs them wherever they are, so the problems must
come from the package (``stsopt.load_problem("talos_sts")``), not from
``problems/`` relative to the working folder. The page's output folder ``OUT``
is redirected to another temporary directory through ``STSOPT_TUTORIAL_OUT``,
and nothing may be written into the working folder. A block that raises
fails the test, naming the block. The output shown under each block (the
```text block after it) must still look like what the block prints (numbers
masked: they differ between machines); refresh it with
``.venv/bin/python docs_ext/tutorial_outputs.py``.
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


def _shape(text: str) -> list[str]:
    """Text with every number (and its sign: -0.0 or 0.0) masked and blanks collapsed, per non-empty line."""
    lines = []
    for line in text.splitlines():
        line = re.sub(r"[-+]?\d+", "#", line)
        line = re.sub(r"\s+", " ", line).strip()
        if line:
            lines.append(line)
    return lines


def test_shown_outputs_are_current(tutorial_run):
    blocks, _, _ = tutorial_run
    if any(b.error for b in blocks):
        pytest.skip("a block raised (see test_every_block_runs)")
    for b in blocks:
        if b.printed and b.shown is None:
            pytest.fail(f"python block {b.index} (line {b.line}) prints but the page shows no ```text output "
                        f"after it; run: .venv/bin/python docs_ext/tutorial_outputs.py", pytrace=False)
        if b.shown is not None and _shape(b.shown) != _shape(b.printed):
            pytest.fail(f"the output shown after python block {b.index} (line {b.line}) is stale; run: "
                        f".venv/bin/python docs_ext/tutorial_outputs.py\n--- shown\n{b.shown}--- printed now\n"
                        f"{b.printed}", pytrace=False)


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
