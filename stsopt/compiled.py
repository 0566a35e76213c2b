"""Compiled evaluation of the NLP functions, cached by a hash of the problem.

CasADi's ``nlpsol`` derives the functions IPOPT calls (``nlp_f``, ``nlp_g``,
``nlp_grad_f``, ``nlp_jac_g``, ``nlp_hess_l``, ``nlp_grad``) from the NLP.
They keep the builder's structure: one kinematics function called through
``map`` over the samples, with its derivatives, not the expanded NLP (which
does not compile in reasonable time, facts.md). We generate C for them once,
compile it with the system compiler into a shared library stored under a cache
folder named by the problem's hash, and hand the compiled functions back to
``nlpsol`` (options ``grad_f``, ``jac_g``, ``hess_lag`` and the function cache).
An unchanged problem reuses the library; a changed one compiles anew.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import casadi as ca

from . import __version__
from .builder import ManifoldNLP
from .errors import StsoptError

FUNCTIONS = ("nlp_f", "nlp_g", "nlp_grad_f", "nlp_jac_g", "nlp_hess_l", "nlp_grad")
DEFAULT_FLAGS = ("-O1",)


def cache_dir() -> Path:
    """``$STSOPT_CACHE`` or ``~/.cache/stsopt`` (created on demand)."""
    root = os.environ.get("STSOPT_CACHE") or os.path.join(os.path.expanduser("~"), ".cache", "stsopt")
    return Path(root)


def find_compiler(candidates: tuple[str, ...] = ("gcc", "cc")) -> str:
    """Path of the system C compiler (``$CC``, then ``candidates`` on PATH), or a clear error."""
    for name in (os.environ.get("CC"), *candidates):
        if name and shutil.which(name):
            return shutil.which(name)
    raise StsoptError(f"no C compiler found on PATH (looked for $CC, {', '.join(candidates)}); install one "
                      f"(e.g. apt-get install gcc) or add its folder to PATH")


def problem_hash(nlp: ManifoldNLP, flags: tuple[str, ...]) -> str:
    """Hash of everything that changes the generated code."""
    problem = nlp.problem.to_dict()
    problem.pop("name", None)
    problem["solver"] = {k: v for k, v in problem["solver"].items() if k in ("lifted",)}
    key = json.dumps({"problem": problem, "robot": nlp.robot.fingerprint(), "stsopt": __version__,
                      "casadi": ca.__version__, "flags": list(flags), "extra": nlp.extra_terms},
                     sort_keys=True, default=str)
    return hashlib.sha256(key.encode()).hexdigest()[:20]


@dataclass
class CompiledNLP:
    """Compiled NLP functions, ready for ``nlpsol``.

    Attributes:
        library: path of the shared library.
        compiled: True if this call compiled it, False if it came from the cache.
        compile_time: seconds spent generating and compiling (0 when cached).
    """

    library: Path
    compiled: bool
    compile_time: float
    functions: dict

    def nlp_function(self, nlp: ManifoldNLP) -> ca.Function:
        x = ca.MX.sym("x", nlp.x.numel())
        p = ca.MX.sym("p", 0)
        f = self.functions["nlp_f"](x, p)
        g = self.functions["nlp_g"](x, p)
        return ca.Function("nlp", [x, p], [f, g], ["x", "p"], ["f", "g"])

    def solver_options(self) -> dict:
        """``nlpsol`` options that make it call the compiled functions."""
        return {"grad_f": self.functions["nlp_grad_f"], "jac_g": self.functions["nlp_jac_g"],
                "hess_lag": self.functions["nlp_hess_l"], "cache": {"nlp_grad": self.functions["nlp_grad"]}}


def compile_nlp(nlp: ManifoldNLP, flags: tuple[str, ...] = DEFAULT_FLAGS, cache: Path | None = None,
                progress=None) -> CompiledNLP:
    """Compile (or load from the cache) the NLP functions of ``nlp``."""
    cache = Path(cache) if cache is not None else cache_dir()
    digest = problem_hash(nlp, tuple(flags))
    library = cache / f"stsopt_nlp_{digest}.so"
    compiled = False
    t0 = time.perf_counter()
    if not library.exists():
        compiler = find_compiler()
        try:
            cache.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise StsoptError(f"compile cache {cache}: cannot create ({exc.strerror})") from None
        if progress:
            progress(f"compiling the NLP functions with {Path(compiler).name} {' '.join(flags)} (cached in {cache}) ...")
        from .solve import solver_options

        oracle = ca.nlpsol("stsopt_codegen", "ipopt", nlp.nlp_dict(), solver_options("ipopt", {}))
        with tempfile.TemporaryDirectory(dir=cache) as tmp:
            source = Path(tmp) / "stsopt_nlp.c"
            gen = ca.CodeGenerator(source.name, {"with_header": False})
            for name in FUNCTIONS:
                gen.add(oracle.get_function(name))
            cwd = os.getcwd()
            os.chdir(tmp)
            try:
                gen.generate()
            finally:
                os.chdir(cwd)
            out = Path(tmp) / library.name
            cmd = [compiler, *flags, "-fPIC", "-shared", str(source), "-o", str(out), "-lm"]
            result = subprocess.run(cmd, capture_output=True, text=True)
            if result.returncode != 0:
                raise StsoptError(f"compiling the NLP failed ({' '.join(cmd)}): {result.stderr.strip()[-400:]}")
            os.replace(out, library)  # atomic: concurrent runs see a whole library or none
        compiled = True
    functions = {name: ca.external(name, str(library)) for name in FUNCTIONS}
    return CompiledNLP(library=library, compiled=compiled,
                       compile_time=time.perf_counter() - t0 if compiled else 0.0, functions=functions)


def make_nlpsol(nlp: ManifoldNLP, plugin: str, options: dict, compiled: bool, name: str = "stsopt",
                progress=None) -> tuple[ca.Function, dict]:
    """A ``casadi.nlpsol`` for ``nlp``, on compiled (cached) functions when ``compiled``.

    Returns:
        the solver and a dict describing the compilation (empty when not compiled).
    """
    if not compiled:
        return ca.nlpsol(name, plugin, nlp.nlp_dict(), options), {}
    lib = compile_nlp(nlp, progress=progress)
    info = {"compile_time": lib.compile_time, "compiled_now": lib.compiled, "library": str(lib.library)}
    return ca.nlpsol(name, plugin, lib.nlp_function(nlp), {**options, **lib.solver_options()}), info
