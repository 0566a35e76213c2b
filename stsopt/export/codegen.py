"""From CasADi functions to a compiled library: flags and prefix, the staging folder, C generation, the compiler.

Everything is built in a temporary folder next to the output folder and moved
into place with renames only (`move_into_place`), so an export folder is
always either the previous export or the new one. The compiler is found and
run by the same helpers as the compiled NLP (`stsopt.solver.compiled`:
`find_compiler`, `run_bounded`, bounded by `$STSOPT_COMPILE_TIMEOUT`).
"""

from __future__ import annotations

import json
import os
import re
import shlex
import shutil
import subprocess
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

import casadi as ca

from stsopt.errors import StsoptError
from stsopt.export.c_templates import example_source, public_header, wrapper_source
from stsopt.export.format import EXPORT_FORMAT, FUNCTIONS, METADATA, ExportError
from stsopt.export.symbolic import SymbolicExport
from stsopt.solver.compiled import compile_timeout, find_compiler, run_bounded

#: Compiler flags used when none are given.
DEFAULT_CFLAGS = ("-O2",)
#: Flags always added to build the shared library (not part of `cflags`).
LIBRARY_FLAGS = ("-fPIC", "-shared", "-fvisibility=hidden")
_PREFIX_RE = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


def normalise_prefix(prefix: str | None) -> str:
    """`talos` -> `talos_`; `""` stays empty; refuse what is no C identifier."""
    prefix = (prefix or "").strip()
    if not prefix:
        return ""
    if not _PREFIX_RE.match(prefix):
        raise ExportError(f"--prefix {prefix!r}: expected a C identifier (letters, digits, underscores, "
                          f"not starting with a digit), e.g. talos")
    return prefix if prefix.endswith("_") else prefix + "_"


def parse_cflags(cflags: str | Sequence[str] | None) -> list[str]:
    """Compiler flags from a string (shell-split) or a sequence; `None` gives `DEFAULT_CFLAGS`."""
    if cflags is None:
        return list(DEFAULT_CFLAGS)
    if isinstance(cflags, str):
        try:
            return shlex.split(cflags)
        except ValueError as exc:
            raise ExportError(f"--cflags {cflags!r}: cannot split into flags ({exc})") from None
    flags = list(cflags)
    if not all(isinstance(f, str) for f in flags):
        raise ExportError(f"cflags = {cflags!r}: expected a string or a list of strings")
    return flags


def resolve_compiler(compiler: str | None = None) -> str:
    """Path of `compiler` on PATH, or of the system C compiler (`find_compiler`) when None.

    Raises:
        ExportError: the compiler is not on PATH.
    """
    if compiler:
        path = shutil.which(compiler)
        if path is None:
            raise ExportError(f"compiler {compiler!r}: not found on PATH")
        return path
    try:
        return find_compiler()
    except StsoptError as exc:
        raise ExportError(str(exc)) from None


def compiler_version(cc: str) -> str:
    """First line of `cc --version`, or `unknown`."""
    try:
        out = subprocess.run([cc, "--version"], capture_output=True, text=True, timeout=30)
        return out.stdout.splitlines()[0].strip() if out.stdout else "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


# The staging folder -----------------------------------------------------------
def check_out_dir(out: Path) -> None:
    """Refuse an output folder that is a file, has no parent, or holds something other than an export."""
    if out.exists() and not out.is_dir():
        raise ExportError(f"output folder {out}: is a file; expected a folder (new, empty or a previous export)")
    parent = out.parent
    if not parent.is_dir():
        raise ExportError(f"output folder {out}: its folder {parent} does not exist")
    if out.is_dir() and any(out.iterdir()) and not _is_export(out):
        raise ExportError(f"output folder {out}: exists, is not empty and holds no stsopt export "
                          f"(no {METADATA}); choose a new or empty folder")


def _is_export(path: Path) -> bool:
    try:
        return json.loads((path / METADATA).read_text()).get("format") == EXPORT_FORMAT
    except (OSError, ValueError, AttributeError):
        return False


def make_temp_dir(out: Path) -> Path:
    """A new folder next to `out` (same file system, so it can be renamed into place)."""
    try:
        tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".tmp", dir=out.parent))
    except OSError as exc:
        raise ExportError(f"output folder {out}: cannot write in {out.parent} "
                          f"({exc.strerror or exc})") from None
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o777 & ~umask)  # mkdtemp creates 0700
    return tmp


def move_into_place(tmp: Path, out: Path) -> None:
    """Replace `out` (absent, empty, or a previous export) by `tmp` with renames only."""
    if not out.exists():
        os.rename(tmp, out)
        return
    if not any(out.iterdir()):
        os.replace(tmp, out)  # rename(2) replaces an empty folder
        return
    old = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".old", dir=out.parent))
    os.replace(out, old)  # old was created empty: the previous export takes its place
    try:
        os.rename(tmp, out)
    except BaseException:
        os.replace(old, out)
        raise
    shutil.rmtree(old, ignore_errors=True)


# C sources ----------------------------------------------------------------------
def generate_sources(folder: Path, base: str, info: dict, checked: SymbolicExport,
                     unchecked: SymbolicExport) -> list[dict]:
    """Write the generated and the wrapper C sources into `folder`; return the function specs.

    `<base>_casadi.c/.h` come from `casadi.CodeGenerator` (the `_unchecked`
    functions); `<base>.c/.h` and `main.c` from `stsopt.export.c_templates`.

    Raises:
        ExportError: CasADi's code generation failed.
    """
    try:
        gen = ca.CodeGenerator(f"{base}_casadi.c", {"with_header": True})
        for key in FUNCTIONS:
            gen.add(unchecked.functions[key])
        gen.generate(str(folder) + os.sep)
    except RuntimeError as exc:
        last = str(exc).strip().splitlines()[-1] if str(exc).strip() else repr(exc)
        raise ExportError(f"casadi could not generate C for the manifold ({last})") from None
    specs = function_specs(checked, unchecked, (folder / f"{base}_casadi.h").read_text())
    (folder / f"{base}.h").write_text(public_header(info, specs))
    (folder / f"{base}.c").write_text(wrapper_source(info, specs))
    (folder / "main.c").write_text(example_source(info))
    return specs


def function_specs(checked: SymbolicExport, unchecked: SymbolicExport, generated_header: str) -> list[dict]:
    """Names, inputs, outputs and work sizes (as the generated code reports them) of each function."""
    specs = []
    for key in FUNCTIONS:
        fn, raw = checked.functions[key], unchecked.functions[key]
        sizes = {}
        for what in ("SZ_ARG", "SZ_RES", "SZ_IW", "SZ_W"):
            found = re.search(rf"#define {re.escape(raw.name())}_{what} (\d+)", generated_header)
            if found is None:  # pragma: no cover - CasADi changed its header format
                raise ExportError(f"casadi's generated header lacks {raw.name()}_{what}")
            sizes[what.lower()] = int(found.group(1))
        specs.append({
            "key": key, "c_name": fn.name(), "raw_name": raw.name(), **sizes,
            "inputs": [{"name": fn.name_in(i), "size": int(fn.nnz_in(i)),
                        "shape": list(fn.size_in(i))} for i in range(fn.n_in())],
            "outputs": [{"name": fn.name_out(i), "size": int(fn.nnz_out(i)),
                         "shape": list(fn.size_out(i))} for i in range(fn.n_out())],
        })
    return specs


# The compiler -------------------------------------------------------------------
def library_command(cc: str, flags: Sequence[str], base: str, library: str) -> list[str]:
    """The command that builds `library` from the sources `<base>.c` and `<base>_casadi.c`, in their folder."""
    return [cc, *flags, *LIBRARY_FLAGS, "-o", library, f"{base}.c", f"{base}_casadi.c", "-lm"]


def compile_library(cmd: list[str], folder: Path) -> float:
    """Run the compiler command `cmd` in `folder`; return its wall time [s].

    Raises:
        ExportError: the compiler cannot be run, fails, or takes longer than
            `$STSOPT_COMPILE_TIMEOUT` (default 600 s).
    """
    timeout = compile_timeout()
    t0 = time.perf_counter()
    try:
        code, stderr = run_bounded(cmd, timeout, cwd=folder)
    except OSError as exc:
        raise ExportError(f"cannot run the C compiler {cmd[0]} ({exc.strerror or exc})") from None
    if code is None:
        raise ExportError(f"the C compiler {cmd[0]} did not finish within {timeout:g} s and was stopped "
                          f"(set $STSOPT_COMPILE_TIMEOUT to allow more)")
    if code != 0:
        lines = [ln.strip() for ln in stderr.splitlines() if ln.strip()]
        errors = [ln for ln in lines if "error" in ln.lower()] or lines
        detail = " | ".join(errors[:3]) or f"exit code {code}"
        raise ExportError(f"the C compiler failed ({shlex.join(cmd)}): {detail}")
    return time.perf_counter() - t0
