"""Compiled evaluation of the NLP functions, cached by the NLP's structure.

CasADi's `nlpsol` derives the functions IPOPT calls (`nlp_f`, `nlp_g`,
`nlp_grad_f`, `nlp_jac_g`, `nlp_hess_l`, `nlp_grad`) from the NLP.
They keep the builder's structure: one kinematics function called through
`map` over the samples, with its derivatives, not the expanded NLP (which
does not compile in reasonable time, facts.md). We generate C for them,
compile it with the system compiler into a shared library and hand the
compiled functions back to `nlpsol`.

**Cache key.** The library is named by a hash of the serialized NLP function
(x, p) -> (f, g) (`ManifoldNLP.function`), the CasADi version and the
compiler flags: the NLP's structure itself, user terms included. The
problem's numbers are parameters `p` and bounds (`stsopt.nlp.parameters`),
so changing a value reuses the library; any change of structure gets its own.
After every compiled solve, `check_compiled` evaluates the library at
the returned point (f, g and the gradient of f) against a function built
then from the NLP's current expressions and raises `CompiledMismatchError`
when they disagree: a stale or foreign library that differs there is caught.
It is a check at one point, not a proof; the cache key (the serialized
current NLP) is what keeps libraries and NLPs paired.

**Policy** (`solver.compile`): `true` compiles now (blocking, bounded by
`$STSOPT_COMPILE_TIMEOUT`, default 600 s) and solves compiled; `"auto"`
(default) uses the library when it is in the cache and otherwise solves
uncompiled while a detached background process builds the library for the
next solve; `false` never compiles. An unwritable cache or a missing
compiler falls back to the uncompiled solve with one line of progress.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np

from stsopt.nlp.builder import ManifoldNLP
from stsopt.errors import StsoptError

FUNCTIONS = ("nlp_f", "nlp_g", "nlp_grad_f", "nlp_jac_g", "nlp_hess_l", "nlp_grad")
DEFAULT_FLAGS = ("-O1",)
#: Bumped whenever the generated library's contents change for the same NLP.
LIBRARY_FORMAT = 2
#: Relative agreement required between compiled and uncompiled f and g.
CHECK_RTOL = 1e-8


class CompiledMismatchError(StsoptError):
    """A compiled library disagrees with the NLP it is used for (stale or foreign)."""


def cache_dir() -> Path:
    """`$STSOPT_CACHE` or `~/.cache/stsopt`."""
    root = os.environ.get("STSOPT_CACHE") or os.path.join(os.path.expanduser("~"), ".cache", "stsopt")
    return Path(root)


def compile_timeout() -> float:
    """Largest time one compilation may take [s] (`$STSOPT_COMPILE_TIMEOUT`, default 600)."""
    try:
        value = float(os.environ.get("STSOPT_COMPILE_TIMEOUT", "600"))
    except ValueError:
        value = 600.0
    return value if value > 0 else 600.0


def find_compiler(candidates: tuple[str, ...] = ("gcc", "cc")) -> str:
    """Path of the system C compiler (`$CC`, then `candidates` on PATH), or a clear error."""
    for name in (os.environ.get("CC"), *candidates):
        if name and shutil.which(name):
            return shutil.which(name)
    raise StsoptError(f"no C compiler found on PATH (looked for $CC, {', '.join(candidates)}); install one "
                      f"(e.g. apt-get install gcc) or add its folder to PATH")


def structure_hash(function: ca.Function, flags: tuple[str, ...] = DEFAULT_FLAGS) -> str:
    """Hash of the serialized NLP function, the CasADi version and the flags."""
    h = hashlib.sha256()
    h.update(f"stsopt-nlp-library/{LIBRARY_FORMAT}/casadi-{ca.__version__}/{' '.join(flags)}\n".encode())
    h.update(function.serialize().encode())
    return h.hexdigest()[:24]


def library_path(digest: str, cache: Path | None = None) -> Path:
    return (Path(cache) if cache is not None else cache_dir()) / f"stsopt_nlp_{digest}.so"


@dataclass
class CompiledNLP:
    """Compiled NLP functions, ready for `nlpsol`.

    Attributes:
        library: path of the shared library.
        compiled: True if this call compiled it, False if it came from the cache.
        compile_time: seconds spent generating and compiling (0 when cached).
        functions: the library's functions by name (`casadi.external`).
    """

    library: Path
    compiled: bool
    compile_time: float
    functions: dict

    @classmethod
    def load(cls, library: Path, compiled: bool = False, compile_time: float = 0.0) -> "CompiledNLP":
        """The library's functions, or `StsoptError` naming the library when it cannot be loaded
        (truncated, or built for another machine on a shared cache)."""
        try:
            functions = {name: ca.external(name, str(library)) for name in FUNCTIONS}
        except RuntimeError as exc:
            last = str(exc).strip().splitlines()[-1] if str(exc).strip() else repr(exc)
            raise StsoptError(f"compiled library {library} cannot be loaded ({last})") from None
        return cls(library=library, compiled=compiled, compile_time=compile_time, functions=functions)


    def nlp_function(self, nlp: ManifoldNLP) -> ca.Function:
        x = ca.MX.sym("x", nlp.x.numel())
        p = ca.MX.sym("p", nlp.p.numel())
        f = self.functions["nlp_f"](x, p)
        g = self.functions["nlp_g"](x, p)
        return ca.Function("nlp", [x, p], [f, g], ["x", "p"], ["f", "g"])

    def solver_options(self) -> dict:
        """`nlpsol` options that make it call the compiled functions."""
        return {"grad_f": self.functions["nlp_grad_f"], "jac_g": self.functions["nlp_jac_g"],
                "hess_lag": self.functions["nlp_hess_l"], "cache": {"nlp_grad": self.functions["nlp_grad"]}}

def _load_or_discard(library: Path) -> "CompiledNLP | None":
    """The cached library, or None after removing it when it cannot be loaded (it is rebuilt)."""
    try:
        return CompiledNLP.load(library)
    except StsoptError:
        library.unlink(missing_ok=True)  # stsopt's own cache entry, unusable: build it again
        return None


def build_library(function: ca.Function, library: Path, flags: tuple[str, ...] = DEFAULT_FLAGS,
                  timeout: float | None = None) -> None:
    """Generate C for the nlpsol functions of `function` and compile it into `library`.

    The library appears atomically (concurrent runs see a whole library or
    none); the compiler is stopped after `timeout` seconds.
    """
    compiler = find_compiler()
    timeout = compile_timeout() if timeout is None else timeout
    library.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=library.parent, prefix=".build-") as tmp:
        try:
            oracle = ca.nlpsol("stsopt_codegen", "ipopt", function,
                               {"print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes"})
            gen = ca.CodeGenerator("stsopt_nlp.c", {"with_header": False})
            for name in FUNCTIONS:
                gen.add(oracle.get_function(name))
            gen.generate(tmp + os.sep)
        except RuntimeError as exc:  # CasADi's code generation, not the user's solver options
            last = str(exc).strip().splitlines()[-1] if str(exc).strip() else repr(exc)
            raise StsoptError(f"generating C for the NLP functions failed ({last})") from None
        source = Path(tmp) / "stsopt_nlp.c"
        out = Path(tmp) / library.name
        cmd = [compiler, *flags, "-fPIC", "-shared", str(source), "-o", str(out), "-lm"]
        returncode, stderr = run_bounded(cmd, timeout)
        if returncode is None:
            raise StsoptError(f"compiling the NLP took longer than {timeout:g} s and was stopped "
                              f"(set $STSOPT_COMPILE_TIMEOUT to allow more)")
        if returncode != 0:
            raise StsoptError(f"compiling the NLP failed ({' '.join(cmd)}): {stderr.strip()[-400:]}")
        os.replace(out, library)


def run_bounded(cmd: list[str], timeout: float, cwd: str | Path | None = None) -> tuple[int | None, str]:
    """Run a compiler command in its own process group; kill the whole group after `timeout` seconds.

    Used for every compiler call (the NLP library here, the C export in `stsopt.export.codegen`).

    Args:
        cmd: the command and its arguments.
        timeout: largest run time [s].
        cwd: folder to run it in (default: the current one).

    Returns:
        (exit code, or None when it was stopped; its standard error).

    Raises:
        OSError: the command cannot be started.
    """
    with tempfile.TemporaryFile(mode="w+") as err:
        proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=err,
                                cwd=cwd, start_new_session=True)
        try:
            code = proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)  # the compiler's own children (cc1, as) too
            proc.wait()
            code = None
        except BaseException:  # Ctrl-C: the compiler runs in its own session and would go on
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
            raise
        err.seek(0)
        return code, err.read()


def _cache_writable(cache: Path) -> str:
    """Empty string when `cache` can hold libraries, else why not."""
    try:
        cache.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        return f"cannot create {cache} ({exc.strerror})"
    if not os.access(cache, os.W_OK | os.X_OK):
        return f"{cache} is not writable"
    return ""


def compile_nlp(nlp: ManifoldNLP, flags: tuple[str, ...] = DEFAULT_FLAGS, cache: Path | None = None,
                progress=None) -> CompiledNLP:
    """Compile (or load from the cache) the NLP functions of `nlp`, waiting for the compiler."""
    cache = Path(cache) if cache is not None else cache_dir()
    function = nlp.function()
    library = library_path(nlp_hash(nlp, tuple(flags)), cache)
    if library.exists() and (cached := _load_or_discard(library)) is not None:
        return cached
    problem = _cache_writable(cache)
    if problem:
        raise StsoptError(f"compile cache: {problem}")
    if progress:
        progress(f"compiling the NLP functions with {Path(find_compiler()).name} {' '.join(flags)} "
                 f"(once per NLP structure, cached in {cache}) ...")
    t0 = time.perf_counter()
    build_library(function, library, tuple(flags))
    return CompiledNLP.load(library, compiled=True, compile_time=time.perf_counter() - t0)


def background_compile(nlp: ManifoldNLP, flags: tuple[str, ...] = DEFAULT_FLAGS,
                       cache: Path | None = None) -> subprocess.Popen | None:
    """Start a detached process that builds the library of `nlp` for later solves.

    Returns the process, or None when the library exists, a background
    compile (of any NLP) is running in this cache (one at a time: each takes a
    core for 20-30 s), or background compiles are disabled
    (`$STSOPT_BACKGROUND_COMPILE=0`).
    """
    if os.environ.get("STSOPT_BACKGROUND_COMPILE", "1") == "0":
        return None
    cache = Path(cache) if cache is not None else cache_dir()
    function = nlp.function()
    library = library_path(nlp_hash(nlp, tuple(flags)), cache)
    if library.exists():
        return None
    lock = library.with_suffix(".building")
    try:
        for other in cache.glob("stsopt_nlp_*.building"):
            if _lock_is_live(other):  # one background compile at a time (two cores); others later
                return None
            other.unlink(missing_ok=True)  # its process is gone: a stale lock of ours
        fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)  # only one process wins
    except OSError:
        return None
    with os.fdopen(fd, "w") as fh:
        fh.write(function.serialize())
    log = open(library.with_suffix(".log"), "w")  # noqa: SIM115 - handed to the child
    try:
        code = "import sys; from stsopt.solver.compiled import _background_main; sys.exit(_background_main())"
        proc = subprocess.Popen([sys.executable, "-c", code, str(lock), str(library), "--", *flags],
                                stdin=subprocess.DEVNULL, stdout=log, stderr=log, start_new_session=True)
    finally:
        log.close()
    library.with_suffix(".pid").write_text(str(proc.pid))
    return proc


def _lock_is_live(lock: Path) -> bool:
    """A `.building` lock whose compile is still running: its process is alive and it is not
    older than the compile time bound."""
    try:
        age = time.time() - lock.stat().st_mtime
        pid = int(lock.with_suffix(".pid").read_text())
    except (OSError, ValueError):
        return age < 60 if "age" in locals() else False  # just created: its pid is being written
    if age > compile_timeout() + 60:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def check_compiled(nlp: ManifoldNLP, compiled: CompiledNLP, x: np.ndarray, rtol: float = CHECK_RTOL) -> None:
    """Raise `CompiledMismatchError` unless the library's f, g and gradient of f at `x` equal
    those of a function built here from the NLP's current fields (to `rtol`, relative to the
    values' scale).

    The reference is made from `nlp.x`, `nlp.p`, `nlp.f` and `nlp.g` now, not taken from any
    cache, so a library (or a cached solver) of older expressions cannot pass.
    """
    x = np.asarray(x, dtype=float)
    reference = ca.Function("nlp_check", [nlp.x, nlp.p], [nlp.f, nlp.g, ca.gradient(nlp.f, nlp.x)])
    f_s, g_s, grad_s = (np.array(v, dtype=float).ravel() for v in reference(x, nlp.p_value))
    f_s = float(f_s[0])
    f_c = float(compiled.functions["nlp_f"](x, nlp.p_value))
    g_c = np.array(compiled.functions["nlp_g"](x, nlp.p_value)).ravel()
    grad_out = compiled.functions["nlp_grad_f"](x, nlp.p_value)
    grad_c = np.array(grad_out[1] if isinstance(grad_out, (list, tuple)) else grad_out).ravel()

    def close(a: np.ndarray, b: np.ndarray) -> tuple[bool, float]:
        """Agreement of two vectors to rtol of their scale (equal non-finite entries agree), and the gap."""
        if a.shape != b.shape:
            return False, float("inf")
        scale = 1.0 + float(np.max(np.abs(b[np.isfinite(b)]), initial=0.0))
        finite = np.isfinite(a) & np.isfinite(b)
        gap = float(np.max(np.abs(a[finite] - b[finite]), initial=0.0))
        return bool(np.all(np.isclose(a, b, rtol=0.0, atol=rtol * scale, equal_nan=True))), gap

    agree_g, dg = close(g_c, g_s)
    agree_grad, dgrad = close(grad_c, grad_s)
    agree_f = bool(np.isclose(f_c, f_s, rtol=rtol, atol=rtol, equal_nan=True))
    if not (agree_f and agree_g and agree_grad):
        raise CompiledMismatchError(
            f"compiled library {compiled.library} disagrees with the NLP it was used for "
            f"(objective {f_c:.10g} vs {f_s:.10g}, largest constraint difference {dg:.3g}, largest gradient "
            f"difference {dgrad:.3g}); the result is discarded. Delete the library (or the cache folder "
            f"{compiled.library.parent}) and solve again")


def make_nlpsol(nlp: ManifoldNLP, plugin: str, options: dict, compiled: bool | str, name: str = "stsopt",
                progress=None) -> tuple[ca.Function, dict, CompiledNLP | None]:
    """A `casadi.nlpsol` for `nlp` under the compile policy `compiled` (True, False or "auto").

    Returns:
        the solver, a dict describing the compilation (`compile_policy`,
        `compiled`, `compile_time`, `library`, `compiled_now`) and the
        compiled functions used (None when the solve is uncompiled).
    """
    info: dict = {"compile_policy": str(compiled).lower(), "compiled": False}
    lib = None
    if compiled not in (True, False, "auto"):
        raise StsoptError(f"solver.compile = {compiled!r}: expected true, false or \"auto\"")
    if compiled is True:
        try:
            lib = compile_nlp(nlp, progress=progress)
        except StsoptError as exc:
            if not str(exc).startswith(("compile cache", "no C compiler")):
                raise
            if progress:
                progress(f"{exc}: solving without compiled functions")
            info["compile_fallback"] = str(exc)
    elif compiled == "auto":
        cache = cache_dir()
        library = library_path(nlp_hash(nlp), cache)
        lib = _load_or_discard(library) if library.exists() else None
        if lib is None:
            reason = _cache_writable(cache)
            if not reason:
                try:
                    find_compiler()
                except StsoptError as exc:
                    reason = str(exc).split(";")[0]
            if reason:
                info["compile_fallback"] = reason
            elif background_compile(nlp, cache=cache) is not None:
                info["background_compile"] = str(library)
                if progress:
                    progress(f"solving uncompiled; compiling the NLP functions in the background for the "
                             f"next solve ({library.name})")
    if lib is not None:
        info.update({"compiled": True, "compile_time": lib.compile_time, "compiled_now": lib.compiled,
                     "library": str(lib.library)})
    # one nlpsol per NLP structure, options and library: sweeps reuse it (with_values shares the store)
    # keyed by the structure hash too: a store of the current symbols (ManifoldNLP.derived) holds it
    store = nlp.derived().setdefault("nlpsol", {})
    key = (nlp_hash(nlp), name, plugin, json.dumps(options, sort_keys=True, default=str),
           str(lib.library) if lib else "")
    if key not in store:
        if lib is None:
            store[key] = ca.nlpsol(name, plugin, nlp.nlp_dict(), options)
        else:
            store[key] = ca.nlpsol(name, plugin, lib.nlp_function(nlp), {**options, **lib.solver_options()})
    return store[key], info, lib


def nlp_hash(nlp: ManifoldNLP, flags: tuple[str, ...] = DEFAULT_FLAGS) -> str:
    """`structure_hash` of `nlp`'s function, remembered with the NLP."""
    store = nlp.derived().setdefault("hash", {})
    if flags not in store:
        store[flags] = structure_hash(nlp.function(), flags)
    return store[flags]


def _background_main(argv: list[str] | None = None) -> int:
    """Entry point of the background compile (arguments: LOCK LIBRARY -- [FLAGS...])."""
    parser = argparse.ArgumentParser(prog="stsopt background compile")
    parser.add_argument("lock", type=Path, help="file holding the serialized NLP function (removed at the end)")
    parser.add_argument("library", type=Path)
    parser.add_argument("flags", nargs="*")
    args = parser.parse_args(argv)
    try:
        if hasattr(os, "nice"):
            os.nice(5)
        function = ca.Function.deserialize(args.lock.read_text())
        build_library(function, args.library, tuple(args.flags) or DEFAULT_FLAGS)
        return 0
    except (StsoptError, OSError, RuntimeError) as exc:
        print(f"stsopt background compile failed: {exc}", file=sys.stderr)
        return 1
    finally:
        args.lock.unlink(missing_ok=True)
        args.library.with_suffix(".pid").unlink(missing_ok=True)

