"""Run the Python blocks of docs/tutorial.md and write what each prints into
the ```text block that follows it (its shown output).

    .venv/bin/python docs_ext/tutorial_outputs.py [--page docs/tutorial.md] [--out DIR]

Run it from the repository root after changing an example. The blocks run
in order in one namespace, as a reader runs them; ``--out`` (default: a
temporary folder) is passed to the page as ``STSOPT_TUTORIAL_OUT``. The time
of each block is printed; keep each under about 10 s.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import os
import re
import sys
import tempfile
import time
from pathlib import Path

# a ```python block, optionally followed (after blank lines) by its ```text output block
BLOCK = re.compile(r"```python\n(?P<code>.*?)```\n(?P<gap>\s*?\n)?(?P<output>```text\n.*?```\n)?", re.S)


def run(page: Path, out: Path) -> str:
    text = page.read_text()
    namespace: dict = {"__name__": "__tutorial__"}
    os.environ["STSOPT_TUTORIAL_OUT"] = str(out)
    pieces, last = [], 0
    for i, match in enumerate(BLOCK.finditer(text)):
        code = match.group("code")
        buffer = io.StringIO()
        start = time.perf_counter()
        with contextlib.redirect_stdout(buffer):
            exec(compile(code, f"{page}[python block {i}]", "exec"), namespace)
        print(f"block {i}: {time.perf_counter() - start:.1f} s", file=sys.stderr)
        printed = buffer.getvalue()
        if printed and not printed.endswith("\n"):
            printed += "\n"
        pieces += [text[last:match.start()], f"```python\n{code}```\n"]
        if match.group("output") is not None or printed:
            pieces.append(f"\n```text\n{printed}```\n")
        last = match.end()
    pieces.append(text[last:])
    return "".join(pieces)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--page", type=Path, default=Path("docs/tutorial.md"))
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        new = run(args.page, args.out or Path(tmp))
    args.page.write_text(new)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
