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
It is a check at one point, not a proof, and a last line of defence behind
the cache key (the serialized current NLP) and the seal below.

**Integrity.** Each library ends with a seal (`seal_library`): its own
file name and the SHA-256 of the bytes before the seal. It is checked before
every `dlopen` (`library_damage`); a truncated file (which would crash the
process with SIGBUS), changed bytes (SIGSEGV, SIGILL) or another NLP's
library copied under the name is removed and rebuilt with one line of
progress. A library is built in a `.build-*` folder held by its builder
(`stsopt.staging.OwnedFolder`) and renamed into place whole; the compiler runs
under a supervisor that ends it when stsopt dies (`stsopt.processes`).
Leftovers of killed runs are removed by the next compile.

**Where.** `$STSOPT_CACHE` (an absolute, UTF-8 path), else
`$XDG_CACHE_HOME/stsopt`, else `~/.cache/stsopt` (the home from `$HOME`, else
the password database), else `<tmp>/stsopt-cache-<uid>` (`cache_dir`).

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
import stat
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np

from stsopt.errors import StsoptError
from stsopt.lru import LRUCache
from stsopt.nlp.builder import ManifoldNLP
from stsopt.processes import supervised, terminate_on_signals
from stsopt.staging import (OwnedFolder, create_locked_file, generate_c, is_held, is_utf8_path, printable_path,
                            remove_stale)

FUNCTIONS = ("nlp_f", "nlp_g", "nlp_grad_f", "nlp_jac_g", "nlp_hess_l", "nlp_grad")
DEFAULT_FLAGS = ("-O1",)
#: IPOPT solvers kept per NLP structure (one per options and library; the most recently used)
NLPSOL_KEPT = 8
#: Bumped whenever the generated library's contents change for the same NLP (3: the seal).
LIBRARY_FORMAT = 3
#: Start of the seal appended to every library: b"<SEAL> <file name> sha256=<64 hex>\n".
SEAL = b"\nSTSOPT-LIBRARY-SEAL "
#: Longest seal [bytes] (the file name is about 40).
SEAL_MAX = 512
#: Relative agreement required between compiled and uncompiled f and g.
CHECK_RTOL = 1e-8


class CompiledMismatchError(StsoptError):
    """A compiled library disagrees with the NLP it is used for (stale or foreign)."""


def cache_dir() -> Path:
    """The compile cache folder.

    `$STSOPT_CACHE` when set (refused later by `cache_problem` when relative or not
    UTF-8); else `$XDG_CACHE_HOME/stsopt` (when absolute); else `~/.cache/stsopt`
    with the home from `$HOME`, or from the password database when `$HOME` is
    empty, relative or unset; else `<tmp>/stsopt-cache-<uid>` (never `/.cache`).
    """
    given = os.environ.get("STSOPT_CACHE")
    if given:
        return Path(given)
    xdg = os.environ.get("XDG_CACHE_HOME", "")
    if os.path.isabs(xdg):
        return Path(xdg) / "stsopt"
    home = os.environ.get("HOME", "")
    if not (os.path.isabs(home) and home.rstrip("/")):
        try:
            import pwd

            home = pwd.getpwuid(os.getuid()).pw_dir
        except (ImportError, KeyError, AttributeError):
            home = ""
    if os.path.isabs(home) and home.rstrip("/") and os.path.isdir(home):
        return Path(home) / ".cache" / "stsopt"
    return _temp_cache()


def _temp_cache() -> Path:
    uid = os.getuid() if hasattr(os, "getuid") else 0
    return Path(tempfile.gettempdir()) / f"stsopt-cache-{uid}"


def cache_problem(cache: Path) -> str:
    """Empty string when `cache` can hold libraries, else why not (one clause, for a progress line).

    Refused: a relative path (it would follow the working folder), a path that is
    not UTF-8 (CasADi cannot be given it), a folder that cannot be created or
    written, and a temporary fallback folder that another user owns or can write.
    """
    shown = printable_path(cache)
    if not cache.is_absolute():
        return f"$STSOPT_CACHE={shown!r} is a relative path; expected an absolute one (e.g. ~/.cache/stsopt)"
    if not is_utf8_path(cache):
        return f"{shown} is not a UTF-8 path (CasADi cannot load libraries from it); choose a plain name"
    try:
        cache.mkdir(parents=True, exist_ok=True, mode=0o700 if cache == _temp_cache() else 0o777)
    except OSError as exc:
        return f"cannot create {shown} ({exc.strerror})"
    if not os.access(cache, os.W_OK | os.X_OK):
        return f"{shown} is not writable"
    if cache == _temp_cache():  # shared temporary folder: only a private folder of ours is trusted
        st = os.lstat(cache)
        if not stat.S_ISDIR(st.st_mode) or st.st_uid != os.getuid() or st.st_mode & 0o022:
            return f"{shown} belongs to another user or others can write it; set $STSOPT_CACHE"
    return ""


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
    return _structure_hash_of(hashlib.sha256(function.serialize().encode()).hexdigest(), flags)


def _structure_hash_of(function_digest: str, flags: tuple[str, ...]) -> str:
    """`structure_hash` from the SHA-256 of the serialized function (`ManifoldNLP.function_digest`)."""
    h = hashlib.sha256()
    h.update(f"stsopt-nlp-library/{LIBRARY_FORMAT}/casadi-{ca.__version__}/{' '.join(flags)}\n".encode())
    h.update(function_digest.encode())
    return h.hexdigest()[:24]


def library_path(digest: str, cache: Path | None = None) -> Path:
    return (Path(cache) if cache is not None else cache_dir()) / f"stsopt_nlp_{digest}.so"


def seal_library(path: Path, name: str | None = None) -> None:
    """Append the seal to the library `path`: the file name it is built for (default its own) and the
    SHA-256 of its bytes. Trailing bytes are ignored by the dynamic loader."""
    data = path.read_bytes()
    digest = hashlib.sha256(data).hexdigest()
    with open(path, "ab") as fh:
        fh.write(SEAL + (name or path.name).encode() + f" sha256={digest}\n".encode())
        fh.flush()
        os.fsync(fh.fileno())


def library_damage(path: Path) -> str:
    """Empty string when the library `path` is whole and sealed for its name, else what is wrong
    (`checksum`, `no checksum`, `built for NAME`, `unreadable: ...`)."""
    try:
        data = path.read_bytes()
    except OSError as exc:
        return f"unreadable: {exc.strerror or exc}"
    at = data.rfind(SEAL, max(0, len(data) - SEAL_MAX))
    if at < 0 or not data.endswith(b"\n"):
        return "no checksum"
    try:
        name, digest = data[at + len(SEAL):-1].decode("ascii").rsplit(" sha256=", 1)
    except (UnicodeDecodeError, ValueError):
        return "no checksum"
    if name != path.name:
        return f"built for {name}"
    if hashlib.sha256(data[:at]).hexdigest() != digest:
        return "checksum"
    return ""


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

def _load_or_discard(library: Path) -> tuple["CompiledNLP | None", str]:
    """(the cached library or None, what was wrong with it or "").

    A damaged (`library_damage`) or unloadable entry is removed, never loaded: it is rebuilt.
    """
    try:
        st = library.stat()
    except FileNotFoundError:
        return None, ""
    # checked once per process while the file stays the same (inode, size, mtime): a solve in a sweep
    # does not read and hash the whole library again (4.6 ms of a ~60 ms solve, 1.1 MB)
    same = (str(library), st.st_ino, st.st_size, st.st_mtime_ns)
    if same in _LOADED_LIBRARIES:  # loaded before from this very file (loading its 6 functions: 0.5 ms)
        return _LOADED_LIBRARIES[same], ""
    damage = "" if same in _VERIFIED else library_damage(library)
    if not damage:
        try:
            loaded = CompiledNLP.load(library)
            _VERIFIED.add(same)
            _LOADED_LIBRARIES[same] = loaded
            return loaded, ""
        except StsoptError as exc:
            damage = str(exc).split("(", 1)[-1].rstrip(")")
    _VERIFIED.discard(same)
    _LOADED_LIBRARIES.pop(same, None)
    library.unlink(missing_ok=True)  # stsopt's own cache entry, unusable: build it again
    return None, damage


#: libraries whose seal this process checked: (path, inode, size, mtime [ns])
_VERIFIED: set[tuple] = set()
#: the loaded functions of those libraries, by the same key
_LOADED_LIBRARIES: dict[tuple, "CompiledNLP"] = {}


def _damaged_line(library: Path, damage: str, then: str) -> str:
    return f"compiled library {printable_path(library)} is damaged ({damage}); {then}"


def build_library(function: ca.Function, library: Path, flags: tuple[str, ...] = DEFAULT_FLAGS,
                  timeout: float | None = None) -> None:
    """Generate C for the nlpsol functions of `function` and compile it into `library`.

    The library appears atomically (concurrent runs see a whole library or
    none); the compiler is stopped after `timeout` seconds.
    """
    compiler = find_compiler()
    timeout = compile_timeout() if timeout is None else timeout
    library.parent.mkdir(parents=True, exist_ok=True)
    remove_stale(library.parent, ".build-*")  # folders of builds that were killed
    with OwnedFolder(library.parent, prefix=".build-") as staging:
        tmp = str(staging.path)
        try:
            oracle = ca.nlpsol("stsopt_codegen", "ipopt", function,
                               {"print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes"})
            gen = ca.CodeGenerator("stsopt_nlp.c", {"with_header": False})
            for name in FUNCTIONS:
                gen.add(oracle.get_function(name))
            generate_c(gen, staging.path)
        except RuntimeError as exc:  # CasADi's code generation, not the user's solver options
            last = str(exc).strip().splitlines()[-1] if str(exc).strip() else repr(exc)
            raise StsoptError(f"generating C for the NLP functions failed ({last})") from None
        _test_pause("STSOPT_TEST_PAUSE_BEFORE_COMPILE")
        source = Path(tmp) / "stsopt_nlp.c"
        out = Path(tmp) / library.name
        cmd = [compiler, *flags, "-fPIC", "-shared", str(source), "-o", str(out), "-lm"]
        returncode, stderr = run_bounded(cmd, timeout, temp=tmp)
        if returncode is None:
            raise StsoptError(f"compiling the NLP took longer than {timeout:g} s and was stopped "
                              f"(set $STSOPT_COMPILE_TIMEOUT to allow more)")
        if returncode != 0:
            raise StsoptError(f"compiling the NLP failed ({' '.join(cmd)}): {stderr.strip()[-400:]}")
        seal_library(out, library.name)
        os.replace(out, library)


def _test_pause(variable: str) -> None:
    """Sleep `$variable` seconds (tests put a kill inside a window with it); nothing when unset."""
    seconds = os.environ.get(variable)
    if seconds:
        time.sleep(float(seconds))


def run_bounded(cmd: list[str], timeout: float, cwd: str | Path | None = None,
                temp: str | Path | None = None) -> tuple[int | None, str]:
    """Run a compiler command in its own process group; kill the whole group after `timeout` seconds.

    Used for every compiler call (the NLP library here, the C export in `stsopt.export.codegen`).
    The command runs under `stsopt.processes.supervised`: when this process dies (kill -9
    included) the compiler and its children die too; on any exception here (Ctrl-C,
    SIGTERM/SIGHUP with `terminate_on_signals`) the group is killed before it propagates.

    Args:
        cmd: the command and its arguments.
        timeout: largest run time [s].
        cwd: folder to run it in (default: the current one).
        temp: the compiler's `$TMPDIR` (gcc's cc*.s and cc*.o), a staging folder that goes with the
            build: a killed compiler leaves them behind (default: the inherited one).

    Returns:
        (exit code, or None when it was stopped; its standard error).

    Raises:
        OSError: the command cannot be started.
    """
    if shutil.which(cmd[0]) is None:
        raise FileNotFoundError(2, "No such file or directory", cmd[0])
    # the compiler's messages quote paths, which may hold bytes that are not UTF-8
    with tempfile.TemporaryFile(mode="w+", encoding="utf-8", errors="backslashreplace") as err:
        env = None if temp is None else {**os.environ, "TMPDIR": str(temp)}
        proc = subprocess.Popen(supervised(cmd), stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=err,
                                cwd=cwd, env=env, start_new_session=True)
        try:
            code = proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)  # the compiler's own children (cc1, as) too
            proc.wait()
            code = None
        except BaseException:  # Ctrl-C, SIGTERM: the compiler runs in its own session and would go on
            try:
                os.killpg(proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            proc.wait()
            raise
        err.seek(0)
        return code, err.read()


def compile_nlp(nlp: ManifoldNLP, flags: tuple[str, ...] = DEFAULT_FLAGS, cache: Path | None = None,
                progress=None) -> CompiledNLP:
    """Compile (or load from the cache) the NLP functions of `nlp`, waiting for the compiler."""
    cache = Path(cache) if cache is not None else cache_dir()
    problem = cache_problem(cache)
    if problem:
        raise StsoptError(f"compile cache: {problem}")
    function = nlp.function()
    library = library_path(nlp_hash(nlp, tuple(flags)), cache)
    cached, damage = _load_or_discard(library)
    if cached is not None:
        return cached
    if damage and progress:
        progress(_damaged_line(library, damage, "rebuilding"))
    if progress and not damage:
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

    The compile holds the flock of its `.building` file (created and locked here,
    handed to the child) until it ends: a `.building` whose lock can be taken is
    a leftover of a compile that died and is removed; whatever pid a live
    unrelated process has never matters.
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
        remove_stale(cache, "stsopt_nlp_*.building")  # their compiles died
        remove_stale(cache, ".build-*")
        if any(is_held(other) for other in cache.glob("stsopt_nlp_*.building")):
            return None  # one background compile at a time (two cores); others later
        fd = create_locked_file(lock)  # only one process wins
    except OSError:
        return None
    try:
        os.write(fd, function.serialize().encode())
        log = open(library.with_suffix(".log"), "w")  # noqa: SIM115 - handed to the child
        try:
            code = "import sys; from stsopt.solver.compiled import _background_main; sys.exit(_background_main())"
            proc = subprocess.Popen([sys.executable, "-c", code, str(lock), str(library), str(fd), "--", *flags],
                                    stdin=subprocess.DEVNULL, stdout=log, stderr=log, start_new_session=True,
                                    pass_fds=(fd,))
        finally:
            log.close()
    except BaseException:
        lock.unlink(missing_ok=True)
        raise
    finally:
        os.close(fd)  # the child holds the lock now
    return proc


def check_compiled(nlp: ManifoldNLP, compiled: CompiledNLP, x: np.ndarray, rtol: float = CHECK_RTOL) -> None:
    """Raise `CompiledMismatchError` unless the library's f, g and gradient of f at `x` equal
    those of a function built here from the NLP's current fields (to `rtol`, relative to the
    values' scale).

    The reference is made from `nlp.x`, `nlp.p`, `nlp.f` and `nlp.g`, kept in `nlp.derived()`:
    that store is keyed by those symbol objects themselves, so after any edit of the NLP the
    reference is made again from the current expressions, and a library (or a cached solver) of
    older expressions cannot pass. (Made anew on every solve it cost 4-5 ms of a 30 ms solve.)
    """
    x = np.asarray(x, dtype=float)
    store = nlp.derived()
    if "check_reference" not in store:
        store["check_reference"] = ca.Function("nlp_check", [nlp.x, nlp.p],
                                               [nlp.f, nlp.g, ca.gradient(nlp.f, nlp.x)])
    reference = store["check_reference"]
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
        reason = cache_problem(cache)
        library = library_path(nlp_hash(nlp), cache)
        lib, damage = (None, "") if reason else _load_or_discard(library)
        if lib is None:
            if not reason:
                try:
                    find_compiler()
                except StsoptError as exc:
                    reason = str(exc).split(";")[0]
            started = not reason and background_compile(nlp, cache=cache) is not None
            if reason:
                info["compile_fallback"] = reason
            if started:
                info["background_compile"] = str(library)
            if damage:
                info["damaged_library"] = damage
            if progress and damage:
                progress(_damaged_line(library, damage, "solving uncompiled and rebuilding it in the background"
                                       if started else "removed; solving uncompiled"))
            elif progress and started:
                progress(f"solving uncompiled; compiling the NLP functions in the background for the "
                         f"next solve ({library.name})")
    if lib is not None:
        info.update({"compiled": True, "compile_time": lib.compile_time, "compiled_now": lib.compiled,
                     "library": str(lib.library)})
    # one nlpsol per NLP structure, options and library: sweeps reuse it (with_values shares the store)
    # keyed by the structure hash too: a store of the current symbols (ManifoldNLP.derived) holds it
    # (the most recent NLPSOL_KEPT: a study of solver options builds one per options)
    store = nlp.derived().setdefault("nlpsol", LRUCache(NLPSOL_KEPT))
    key = (nlp_hash(nlp), name, plugin, json.dumps(options, sort_keys=True, default=str),
           str(lib.library) if lib else "")

    def build():
        if lib is None:
            return ca.nlpsol(name, plugin, nlp.nlp_dict(), options)
        return ca.nlpsol(name, plugin, lib.nlp_function(nlp), {**options, **lib.solver_options()})

    return store.get(key, build), info, lib


def nlp_hash(nlp: ManifoldNLP, flags: tuple[str, ...] = DEFAULT_FLAGS) -> str:
    """`structure_hash` of `nlp`'s function, remembered with the NLP."""
    store = nlp.derived().setdefault("hash", {})
    if flags not in store:  # the NLP's one serialization (its identity uses it too)
        store[flags] = _structure_hash_of(nlp.function_digest(), flags)
    return store[flags]


def _background_main(argv: list[str] | None = None) -> int:
    """Entry point of the background compile (arguments: LOCK LIBRARY LOCK_FD -- [FLAGS...]).

    LOCK_FD is the inherited descriptor of LOCK, whose flock this process holds while it runs.
    """
    parser = argparse.ArgumentParser(prog="stsopt background compile")
    parser.add_argument("lock", type=Path, help="file holding the serialized NLP function (removed at the end)")
    parser.add_argument("library", type=Path)
    parser.add_argument("lock_fd", type=int, help="open descriptor of LOCK (its flock is held)")
    parser.add_argument("flags", nargs="*")
    args = parser.parse_args(argv)
    terminate_on_signals()  # SIGTERM/SIGHUP: the compiler group is killed and the staging removed
    try:
        if hasattr(os, "nice"):
            os.nice(5)
        function = ca.Function.deserialize(args.lock.read_text())
        build_library(function, args.library, tuple(args.flags) or DEFAULT_FLAGS)
        return 0
    except (StsoptError, OSError, RuntimeError) as exc:
        print(f"stsopt background compile failed: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt as exc:
        print(f"stsopt background compile stopped ({exc})", file=sys.stderr)
        return 130
    finally:
        args.lock.unlink(missing_ok=True)
        os.close(args.lock_fd)

