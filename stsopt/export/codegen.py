"""From CasADi functions to a compiled library: flags and prefix, the staging folder, C generation, the compiler.

Everything is built in a staging folder next to the output folder and switched
into place whole (`stsopt.folders.OutputFolder`, used by `export_manifold`),
which also repairs and removes what killed exports left. CasADi generates into a private
folder with a UTF-8 path (`stsopt.staging.generate_c`), never the working
folder, whatever the output folder is called. A previous export is
replaced file by file: only the files listed in its `export.json` (with their
SHA-256) are replaced, the user's own files in the folder stay, and a listed
file the user changed stops the export before any work (`check_out_dir`). The compiler is found and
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
import time
from collections.abc import Sequence
from pathlib import Path

import casadi as ca

from stsopt.errors import StsoptError
from stsopt.export.c_templates import example_source, public_header, wrapper_source
from stsopt.export.format import EXPORT_FORMAT, FUNCTIONS, METADATA, ExportError, export_files
from stsopt.export.symbolic import SymbolicExport
from stsopt.files import check_not_an_input, file_sha256, output_mode
from stsopt.solver.compiled import compile_timeout, find_compiler, run_bounded
from stsopt.staging import generate_c

#: Compiler flags used when none are given.
DEFAULT_CFLAGS = ("-O2",)
#: Flags always added to build the shared library (not part of `cflags`).
LIBRARY_FLAGS = ("-fPIC", "-shared", "-fvisibility=hidden")
_PREFIX_RE = re.compile(r"^[A-Za-z][A-Za-z0-9_]*$")
#: Longest `--prefix`: the longest symbol (`<prefix>_active_of_s_unchecked_sparsity_out`) stays
#: readable and every file name far below the 255-byte limit.
MAX_PREFIX = 32
#: C keywords (C89 to C23); as a prefix they would still compile (`int_q_of_s`), but read as code.
C_KEYWORDS = frozenset("""
    auto break case char const continue default do double else enum extern float for goto if inline int
    long register restrict return short signed sizeof static struct switch typedef union unsigned void
    volatile while alignas alignof bool constexpr false nullptr static_assert thread_local true typeof
    typeof_unqual""".split())


def normalise_prefix(prefix: str | None) -> str:
    """`talos` -> `talos_`; `""` stays empty; refuse what would not give valid, unreserved C names.

    Refused: not an identifier; a leading underscore or `__` anywhere (reserved in C and C++,
    and CasADi refuses such function names); `casadi...` (CasADi's own symbols: `casadi_f0`,
    `casadi_real`, `CASADI_PREFIX`, ...); a C keyword; longer than `MAX_PREFIX`.

    Raises:
        ExportError: the message says which rule and gives an example.
    """
    if prefix is not None and not isinstance(prefix, str):
        raise ExportError(f"--prefix {prefix!r}: expected a string, e.g. talos")
    prefix = (prefix or "").strip()
    if not prefix:
        return ""
    hint = "; e.g. --prefix talos"
    if prefix.startswith("_"):
        raise ExportError(f"--prefix {prefix!r}: names starting with an underscore are reserved in C{hint}")
    if not _PREFIX_RE.match(prefix):
        raise ExportError(f"--prefix {prefix!r}: expected a C identifier (letters, digits, underscores, "
                          f"starting with a letter){hint}")
    if "__" in prefix:
        raise ExportError(f"--prefix {prefix!r}: two underscores in a row are reserved in C and C++ (and refused "
                          f"by CasADi's code generator){hint}")
    if prefix.lower().startswith("casadi"):
        raise ExportError(f"--prefix {prefix!r}: 'casadi...' names belong to the CasADi-generated code "
                          f"(casadi_f0, casadi_real, ...){hint}")
    if prefix.rstrip("_") in C_KEYWORDS:
        raise ExportError(f"--prefix {prefix!r}: is a C keyword{hint}")
    if len(prefix) > MAX_PREFIX:
        raise ExportError(f"--prefix {prefix[:20]!r}...: {len(prefix)} characters, at most {MAX_PREFIX}{hint}")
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
def check_out_dir(out: Path, base: str, inputs=()) -> dict[str, str | None]:
    """Check the output folder before any work; return what a previous export there wrote.

    `out` may be new, empty, or a previous export. In a previous export only the files it
    wrote (listed in its `export.json`) are replaced; the user's files stay. Refused: `out`
    is a file or an input, a part of its path is a file, it is a non-empty folder without an
    export, a user file has the name of a file the export writes, or a file stsopt wrote was
    changed since (it would be overwritten).

    Returns:
        file name -> SHA-256 recorded by the previous export (None when it recorded none);
        empty for a new or empty folder.
    """

    try:
        check_not_an_input(out, inputs, "output folder")
    except StsoptError as exc:
        raise ExportError(str(exc)) from None
    if out.exists() and not out.is_dir():
        raise ExportError(f"output folder {out}: is a file; expected a folder (new, empty or a previous export)")
    parent = out.parent
    if not parent.is_dir():
        blocker = next((p for p in reversed(out.parents) if p.exists() and not p.is_dir()), None)
        raise ExportError(f"output folder {out}: " + (f"{blocker} is a file, not a folder" if blocker
                                                      else f"its folder {parent} does not exist"))
    if not out.is_dir() or not any(out.iterdir()):
        return {}
    previous = previous_export_files(out)
    if previous is None:
        raise ExportError(f"output folder {out}: exists, is not empty and holds no stsopt export "
                          f"(no {METADATA}); choose a new or empty folder")
    for given in inputs:
        given = Path(given)
        if given.resolve().parent == out.resolve() and given.name in set(previous) | set(export_files(base)):
            raise ExportError(f"{given}: the artifact is a file of the export in {out} and would be replaced; "
                              f"copy it out of the folder first")
    for name in export_files(base):
        if (out / name).exists() and name not in previous:
            raise ExportError(f"output folder {out}: {name} is not a file of the previous export; "
                              f"exporting would overwrite it (move it away or choose another folder)")
    for name, digest in previous.items():
        path = out / name
        # the library is left out: the README's build line rebuilds it in place from the sources
        if digest is not None and not name.startswith("lib") and path.is_file() and file_sha256(path) != digest:
            raise ExportError(f"output folder {out}: {name} was changed since stsopt wrote it; exporting would "
                              f"replace it (move it away, or delete it to re-export)")
    return previous


def previous_export_files(out: Path) -> dict[str, str | None] | None:
    """Files (name -> SHA-256 or None) a previous export in `out` wrote; None if `out` holds no export."""
    try:
        meta = json.loads((out / METADATA).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(meta, dict) or meta.get("format") != EXPORT_FORMAT:
        return None
    files = meta.get("files")
    if isinstance(files, dict) and all(isinstance(k, str) and "/" not in k and k not in ("", ".", "..")
                                       for k in files):
        listed = {k: (v if isinstance(v, str) else None) for k, v in files.items()}
    elif isinstance(meta.get("base"), str):  # exports before the listing: the fixed names of their base
        listed = {name: None for name in export_files(meta["base"])}
    else:
        return None
    listed[METADATA] = None
    return listed


def file_digests(folder: Path, names) -> dict[str, str]:
    """SHA-256 of each file `names` in `folder` (what `export.json` records)."""
    return {name: file_sha256(folder / name) for name in names}


def set_modes(folder: Path, names, library: str) -> None:
    """Give every written file the permissions of `stsopt.files.write_atomic` (the library also x)."""

    for name in names:
        os.chmod(folder / name, output_mode(executable=name == library))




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
        generate_c(gen, folder)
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
        code, stderr = run_bounded(cmd, timeout, cwd=folder, temp=folder)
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
