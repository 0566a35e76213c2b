"""Reading problems: TOML files, the problem files shipped with stsopt, --set overrides, the settings reference."""

from __future__ import annotations

import dataclasses
import os
import tomllib
from pathlib import Path
from typing import Any


from stsopt.checks import expect_path
from stsopt.errors import ProblemError, close_matches
from stsopt.problem.sections import SECTIONS, VARIANTS
from stsopt.problem.settings import Problem, problem_from_dict


#: the package holding the problem files shipped with stsopt (the repository's ``problems/``)
BUNDLED_PACKAGE = "stsopt.problems"


def _bundled_folder():
    """The folder of the bundled problem files (an importlib.resources Traversable).

    A wheel installs `problems/*.toml` as `stsopt/problems/` (pyproject.toml
    maps the package `stsopt.problems` to `problems/`). An editable install
    does not make that folder importable (setuptools' editable finder only maps
    folders with an `__init__.py`), nor does running from an uninstalled
    checkout; both have the source tree, whose `problems/` is used then.
    """
    from importlib import resources

    try:
        return resources.files(BUNDLED_PACKAGE)
    except ModuleNotFoundError:
        return Path(__file__).resolve().parents[2] / "problems"  # stsopt/problem/settings.py -> repository


def bundled_problems() -> list[str]:
    """Names of the problem files shipped with stsopt, sorted (e.g. `["romeo_sts", "talos_sts"]`).

    Each name can be passed to `load_problem` from any folder.
    """
    return sorted(entry.name[: -len(".toml")] for entry in _bundled_folder().iterdir()
                  if entry.name.endswith(".toml") and entry.is_file())


def _bare_name(problem: str | Path) -> str | None:
    """`talos_sts` for `"talos_sts"` or `"talos_sts.toml"`; None for anything with a folder part."""
    path = Path(problem)
    if "/" in str(problem) or path.is_absolute() or len(path.parts) != 1 or path.suffix not in ("", ".toml"):
        return None  # ./talos_sts has a folder part (pathlib drops the "./"): a file
    return path.name[: -len(".toml")] if path.suffix == ".toml" else path.name


def _is_file_choice(problem: str | Path) -> bool:
    """Whether `problem` names a file: it has a folder part or a suffix and exists, or is no bundled name."""
    name = _bare_name(problem)
    if name is not None and Path(problem).suffix == "" and name in bundled_problems():
        return False  # a bare bundled name: never shadowed by a file in the working folder
    return Path(problem).is_file()


def problem_choice_notice(problem: str | Path) -> str | None:
    """One line saying which of a bundled problem and a file of the same name `problem` picked; None when
    only one of them exists."""
    name = _bare_name(problem)
    if name is None or name not in bundled_problems() or not Path(problem).exists():
        return None
    if Path(problem).suffix == "":
        return (f"PROBLEM {problem}: the bundled problem {name} (the file ./{problem} in this folder is not read; "
                f"give ./{problem} to load it)")
    return (f"PROBLEM {problem}: the file ./{problem} in this folder (not the bundled problem {name}; give "
            f"{name} for that one)")


def load_problem(problem: str | Path) -> Problem:
    """Read and validate a problem TOML file, or one of the problems shipped with stsopt.

    `problem` is a path to a TOML file, or the bare name of a bundled problem
    (with or without `.toml`; see `bundled_problems`), e.g.
    `load_problem("talos_sts")`, the paper's Talos settings, from any folder.
    A bare name without a suffix (`talos_sts`) is always the bundled problem, even
    when the working folder holds a file of that name (give `./talos_sts` for the
    file); a name with `.toml` (`talos_sts.toml`) is the file when it exists, else the
    bundled problem. `problem_choice_notice` says which one a name picked when both exist.

    Raises:
        ProblemError: unreadable or malformed file, unknown bundled name (the
            bundled names are listed), unknown key, wrong type or value.
        InputTypeError: `problem` is not a str or path (an `InputError`, also a `TypeError`).
    """
    if not isinstance(problem, (str, os.PathLike)):
        hint = "; a dict of settings is read by stsopt.problem.settings.problem_from_dict" \
            if isinstance(problem, dict) else ""
        expect_path(problem, "problem", f"the path of a problem TOML file or the name of a bundled problem "
                                        f"({', '.join(bundled_problems())})", hint=hint)
    path = Path(problem)
    name = None if _is_file_choice(problem) else _bare_name(problem)
    if name is None:
        try:
            text = path.read_text(encoding="utf-8")
        except IsADirectoryError:
            raise ProblemError(f"{path}: is a folder, not a problem file") from None
        except OSError as exc:
            raise ProblemError(f"{path}: cannot read problem file ({exc.strerror}; bundled problems, "
                               f"loadable by name from any folder: {', '.join(bundled_problems())})") from None
        except UnicodeDecodeError as exc:
            raise ProblemError(f"{path}: not a text problem file (not UTF-8 at byte {exc.start}); expected "
                               f"a TOML file") from None
        if "\x00" in text:
            raise ProblemError(f"{path}: not a text problem file (NUL bytes); expected a TOML file")
        source, stem = str(path), path.stem
    else:
        names = bundled_problems()
        if name not in names:
            raise ProblemError(f"{problem}: cannot read problem file (no such file) and no bundled problem "
                               f"is named {name!r} ({close_matches(name, names)}; bundled problems, loadable "
                               f"by name from any folder: {', '.join(names)})")
        resource = _bundled_folder() / f"{name}.toml"
        text = resource.read_text(encoding="utf-8")
        source, stem = f"{name} (bundled: {resource})", name
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ProblemError(f"{source}: malformed TOML ({exc})") from None
    data.setdefault("name", stem)
    return problem_from_dict(data, source=source)


def parse_override(text: str) -> tuple[str, Any]:
    """Parse `key=value` (value in TOML syntax; bare words are strings)."""
    if "=" not in text:
        raise ProblemError(f"--set {text!r}: expected key=value, e.g. zmp.delta=0.04")
    key, raw = text.split("=", 1)
    key, raw = key.strip(), raw.strip()
    if not key:
        raise ProblemError(f"--set {text!r}: empty key")
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw
    return key, value


def settings_reference() -> str:
    """Markdown table of every setting: key, type, default, description (from the docstrings)."""
    import inspect
    import re

    lines = ["| key | type | default | meaning |", "|---|---|---|---|"]
    lines.append("| `name` | str | file name | problem name (used in artifact names) |")
    lines.append(f"| `variant` | str | `robust` | one of {', '.join(VARIANTS)} |")
    for section, cls in SECTIONS.items():
        doc = inspect.getdoc(cls) or ""
        described: dict[str, str] = {}
        current = None
        for line in doc.split("Attributes:")[-1].splitlines():
            m = re.match(r"^ {4}(\w[\w, ]*?):\s+(.*)$", line)
            if m:
                current = m.group(1)
                described[current] = m.group(2)
            elif current and line.strip():
                described[current] += " " + line.strip()
        for f in dataclasses.fields(cls):
            default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
            text = next((v for k, v in described.items() if f.name in [n.strip() for n in k.split(",")]), "")
            tp = getattr(f.type, "__name__", str(f.type)).replace("typing.", "")
            lines.append(f"| `{section}.{f.name}` | {tp} | `{default!r}` | {text.replace('|', chr(92) + '|')} |")
    return "\n".join(lines)
