"""The compile cache and the compiler under hostile conditions (issue 19, items 6, 11, 12, 13).

- 6: a path that is not UTF-8 never makes CasADi write into the working folder.
- 11: a damaged cached library (truncated, changed bytes, another NLP's) is removed and rebuilt with
  one line, never loaded; the runs that used to crash (SIGBUS, SIGSEGV) run in subprocesses.
- 12: SIGTERM, SIGHUP and kill -9 leave no compiler running and no staging behind (the next compile
  removes a killed one's); a lock's owner is known by flock, not by pid; simulate workers die with it.
- 13: an empty HOME does not put the cache at /.cache; a relative $STSOPT_CACHE is refused.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

import stsopt
from stsopt.export.library import elf_damage
from stsopt.solver import compiled
from stsopt.staging import OwnedFolder, create_locked_file, generate_c, is_held, remove_stale

ROOT = Path(__file__).resolve().parent.parent
PROBLEM = ROOT / "problems" / "talos_sts.toml"
#: a small functional problem: builds in about a second, its library compiles in a few seconds
SMALL = {"variant": "functional", "basis.n": 4, "sampling.manifold_samples": 6, "sampling.constraint_samples": 11,
         "sampling.force_samples": 5}
SMALL_SETS = [arg for key, value in SMALL.items() for arg in ("--set", f"{key}={value}")]
#: how long a test waits for a process to appear or end [s] (a bound, not a measured time)
DEADLINE = 120.0


def _odd(path: Path, name: bytes) -> Path:
    """`path / name` where `name` holds bytes that are not UTF-8."""
    return Path(os.fsdecode(os.fsencode(path) + b"/" + name))


def _tiny_nlp_function() -> ca.Function:
    x, p = ca.MX.sym("x", 2), ca.MX.sym("p", 1)
    return ca.Function("nlp", [x, p], [ca.sumsqr(x - p), x[0] + x[1]], ["x", "p"], ["f", "g"])


def _env(cache: Path, **extra) -> dict:
    env = {**os.environ, "STSOPT_CACHE": str(cache), "STSOPT_BACKGROUND_COMPILE": "0", **extra}
    return env


# item 6 ----------------------------------------------------------------------------------------
def test_generated_code_never_goes_to_the_working_folder(tmp_path, monkeypatch):
    """CasADi gets a non-UTF-8 folder as an empty string; generate_c stages in a folder it can take."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "gen.c").write_text("the user's own file")
    target = _odd(tmp_path, b"out\xfe")
    target.mkdir()
    x = ca.SX.sym("x")
    gen = ca.CodeGenerator("gen.c", {"with_header": False})
    gen.add(ca.Function("square", [x], [x * x]))
    assert generate_c(gen, target) == ["gen.c"]
    assert (tmp_path / "gen.c").read_text() == "the user's own file"
    assert "square" in (target / "gen.c").read_text()


def test_a_library_builds_in_a_non_utf8_folder_without_touching_the_working_folder(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "stsopt_nlp.c").write_text("the user's own file")
    library = _odd(tmp_path, b"c\xfe") / "stsopt_nlp_tiny.so"
    compiled.build_library(_tiny_nlp_function(), library)
    assert (tmp_path / "stsopt_nlp.c").read_text() == "the user's own file"
    assert compiled.library_damage(library) == ""
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(["stsopt_nlp.c", library.parent.name])


def test_a_non_utf8_cache_falls_back_with_one_line(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("STSOPT_CACHE", str(_odd(tmp_path, b"c\xfe")))
    lines = []
    nlp = stsopt.build(stsopt.load_problem(PROBLEM).with_overrides({**SMALL, "solver.compile": True}))
    sol = stsopt.solve(nlp, progress=lines.append)
    assert sol.success and not sol.stats["compiled"]
    assert [ln for ln in lines if "compile cache" in ln] == [
        f"compile cache: {tmp_path}/c\\xfe is not a UTF-8 path (CasADi cannot load libraries from it); "
        f"choose a plain name: solving without compiled functions"]
    assert sorted(p.name for p in tmp_path.iterdir()) == []  # nothing written here, not even the cache


def test_export_into_a_non_utf8_folder_keeps_the_working_folder(small_artifact, tmp_path, monkeypatch):
    from stsopt.export import export_manifold, load_exported

    monkeypatch.chdir(tmp_path)
    (tmp_path / "manifold_casadi.c").write_text("the user's own file")
    out = _odd(tmp_path, b"out\xfe")
    export_manifold(small_artifact, out, verify_samples=101)
    assert (tmp_path / "manifold_casadi.c").read_text() == "the user's own file"
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(["manifold_casadi.c", out.name])
    loaded = load_exported(out)
    assert float(loaded.casadi("s_of_f")(loaded.f_max / 2)) == pytest.approx(0.5, abs=1e-12)


# item 11 ---------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def sealed_cache(tmp_path_factory):
    """A cache holding the library of the small problem and a tiny foreign one (both sealed)."""
    cache = tmp_path_factory.mktemp("sealed-cache")
    nlp = stsopt.build(stsopt.load_problem(PROBLEM).with_overrides({**SMALL, "solver.compile": True}))
    library = compiled.library_path(compiled.nlp_hash(nlp), cache)
    compiled.build_library(nlp.function(), library)
    compiled.build_library(_tiny_nlp_function(), cache / "stsopt_nlp_foreign.so")
    return cache, library


def _solve_in_subprocess(cache: Path, policy: str) -> subprocess.CompletedProcess:
    code = ("import json, stsopt\n"
            f"p = stsopt.load_problem({str(PROBLEM)!r}).with_overrides({ {**SMALL, 'solver.compile': policy}!r})\n"
            "lines = []\n"
            "sol = stsopt.solve(stsopt.build(p), progress=lines.append)\n"
            "print(json.dumps({'success': bool(sol.success), 'compiled': sol.stats['compiled'], 'lines': lines}))\n")
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=_env(cache),
                          timeout=600)


def _damage(library: Path, how: str, foreign: Path) -> None:
    data = library.read_bytes()
    if how == "truncated":
        library.write_bytes(data[: len(data) // 3])
    elif how == "random bytes":  # the code section scrambled, the file keeps its size
        rng = np.random.default_rng(19)
        mid = len(data) // 2
        library.write_bytes(data[:mid] + rng.integers(0, 256, 4096, dtype=np.uint8).tobytes() + data[mid + 4096:])
    else:  # another (valid, sealed) stsopt library copied under the name
        library.write_bytes(foreign.read_bytes())


@pytest.mark.parametrize(("how", "policy", "said"), [
    ("truncated", True, "no checksum"), ("random bytes", True, "checksum"),
    ("foreign", True, "built for stsopt_nlp_foreign.so"), ("truncated", "auto", "no checksum")])
def test_a_damaged_library_is_rebuilt_with_one_line(sealed_cache, tmp_path, how, policy, said):
    source, good = sealed_cache
    cache = tmp_path / "cache"
    cache.mkdir()
    library = cache / good.name
    library.write_bytes(good.read_bytes())
    _damage(library, how, source / "stsopt_nlp_foreign.so")
    run = _solve_in_subprocess(cache, "auto" if policy == "auto" else True)
    assert run.returncode == 0, (run.returncode, run.stderr[-2000:])  # was SIGBUS (-7) / SIGSEGV / a CasADi error
    result = json.loads(run.stdout.strip().splitlines()[-1])
    assert result["success"]
    damaged = [ln for ln in result["lines"] if "is damaged" in ln]
    if policy == "auto":  # solved uncompiled now (background compiles are off here)
        assert not result["compiled"]
        assert damaged == [f"compiled library {library} is damaged ({said}); removed; solving uncompiled"]
        assert not library.exists()
    else:
        assert result["compiled"]
        assert damaged == [f"compiled library {library} is damaged ({said}); rebuilding"]
        assert len(result["lines"]) == 1, result["lines"]  # that line replaces the "compiling ..." one
        assert compiled.library_damage(library) == ""
        assert library.read_bytes() == good.read_bytes()  # the same build again


def test_the_seal_names_the_file_and_the_bytes(sealed_cache, tmp_path):
    _, good = sealed_cache
    copy = tmp_path / good.name
    copy.write_bytes(good.read_bytes())
    assert compiled.library_damage(copy) == ""
    renamed = tmp_path / "stsopt_nlp_other.so"
    renamed.write_bytes(good.read_bytes())
    assert compiled.library_damage(renamed) == f"built for {good.name}"
    copy.write_bytes(good.read_bytes()[:-1])
    assert compiled.library_damage(copy) == "no checksum"


@pytest.fixture(scope="module")
def exported(small_artifact, tmp_path_factory):
    from stsopt.export import export_manifold

    out = tmp_path_factory.mktemp("export") / "small_c"
    export_manifold(small_artifact, out, verify_samples=101)
    return out


def test_a_truncated_export_library_is_refused_not_loaded(exported, tmp_path):
    import shutil

    out = tmp_path / "small_c"
    shutil.copytree(exported, out)
    library = out / json.loads((out / "export.json").read_text())["library"]
    assert elf_damage(library.read_bytes()) == ""
    library.write_bytes(library.read_bytes()[:20000])
    code = (f"from stsopt.export import load_exported\nm = load_exported({str(out)!r})\n"
            "print(m.q_of_s(0.5))\n")
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert run.returncode == 1, (run.returncode, run.stderr[-1000:])  # was SIGBUS
    assert "the library is damaged (truncated" in run.stderr


# item 12 ---------------------------------------------------------------------------------------
def _children(pid: int) -> dict[int, str]:
    """Every live descendant of `pid`: pid -> command name."""
    parents: dict[int, int] = {}
    names: dict[int, str] = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            stat = Path(f"/proc/{entry}/stat").read_text()
        except OSError:
            continue
        name = stat[stat.index("(") + 1: stat.rindex(")")]
        fields = stat[stat.rindex(")") + 2:].split()
        if fields[0] == "Z":
            continue
        parents[int(entry)], names[int(entry)] = int(fields[1]), name
    found, frontier = {}, {pid}
    while frontier:
        frontier = {p for p, pp in parents.items() if pp in frontier and p not in found}
        found.update({p: names[p] for p in frontier})
    return found


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def _wait_for(predicate, what: str):
    deadline = time.monotonic() + DEADLINE
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(0.05)
    raise AssertionError(f"gave up waiting for {what}")


def _slow_compiler(folder: Path) -> Path:
    """A `$CC` that waits 600 s before it runs gcc: the small problem compiles in about a second, so with
    gcc itself a loaded machine could finish the compile (and the solve, exit 0) before the test's signal
    arrived (seen once on 2026-12-24). The wrapper and its `sleep` are the compiler's processes then; they
    outlive `DEADLINE`, so a compiler left running fails the tests' waits for its death."""
    folder.mkdir(exist_ok=True)
    wrapper = folder / "cc"
    wrapper.write_text('#!/bin/sh\nsleep 600\nexec gcc "$@"\n')
    wrapper.chmod(0o755)
    return wrapper


def _start_compile(cache: Path, tmp_path: Path) -> tuple[subprocess.Popen, dict[int, str]]:
    """`stsopt solve --compile` of the small problem with `_slow_compiler`, returned once it runs."""
    env = _env(cache, STSOPT_COMPILE_TIMEOUT="300", CC=str(_slow_compiler(tmp_path / "bin")))
    proc = subprocess.Popen([sys.executable, "-m", "stsopt.cli", "solve", str(PROBLEM), "--compile", *SMALL_SETS,
                             "--out", str(tmp_path / "small.json")],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    compilers = _wait_for(lambda: {p: n for p, n in _children(proc.pid).items()
                                   if n == "sleep"} or proc.poll() is not None,
                          "the compiler to start")  # `sleep`: the wrapper has started its wait
    assert isinstance(compilers, dict), ("the solve ended before compiling", proc.communicate())
    return proc, _children(proc.pid)


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP])
def test_sigterm_and_sighup_stop_the_compiler_and_remove_the_staging(tmp_path, sig):
    cache = tmp_path / "cache"
    proc, descendants = _start_compile(cache, tmp_path)
    assert list(cache.glob(".build-*"))
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=DEADLINE)
    assert proc.returncode == 130, err[-2000:]
    assert "stsopt: interrupted" in err and "Traceback" not in err
    assert [p for p in descendants if _alive(p)] == []  # was: gcc and cc1 went on (own session)
    assert list(cache.iterdir()) == []  # no .build-*, no library


def test_kill_9_of_the_solve_kills_its_compiler_and_the_next_compile_cleans_up(tmp_path):
    cache = tmp_path / "cache"
    proc, descendants = _start_compile(cache, tmp_path)
    proc.kill()
    proc.communicate()
    _wait_for(lambda: not any(_alive(p) for p in descendants), "the compiler to die with its parent")
    [leftover] = cache.glob(".build-*")  # kill -9 cannot clean up ...
    old = time.time() - 3600
    os.utime(leftover, (old, old))
    compiled.build_library(_tiny_nlp_function(), cache / "stsopt_nlp_tiny.so")
    assert not leftover.exists()  # ... the next compile does: nobody holds it
    assert sorted(p.name for p in cache.iterdir()) == ["stsopt_nlp_tiny.so"]


def test_kill_9_of_a_background_compile_kills_its_compiler(tmp_path, monkeypatch):
    monkeypatch.setenv("STSOPT_BACKGROUND_COMPILE", "1")
    monkeypatch.setenv("STSOPT_CACHE", str(tmp_path))
    monkeypatch.setenv("CC", str(_slow_compiler(tmp_path / "bin")))  # it cannot finish before the kill
    nlp = stsopt.build(stsopt.load_problem(PROBLEM).with_overrides({**SMALL, "basis.n": 3}))
    proc = compiled.background_compile(nlp)
    assert proc is not None
    try:
        _wait_for(lambda: "sleep" in _children(proc.pid).values()
                  or proc.poll() is not None, "the background compiler to start")
        descendants = _children(proc.pid)
        assert descendants, "the background compile ended before its compiler was seen"
    finally:
        proc.kill()
        proc.wait()
    _wait_for(lambda: not any(_alive(p) for p in descendants), "the compiler to die with the background compile")
    [lock] = tmp_path.glob("*.building")
    assert not is_held(lock, min_age=0.0)  # its owner is gone: the next solve may compile


def test_a_building_lock_is_owned_by_flock_not_by_a_pid(small_nlp_3, tmp_path, monkeypatch):
    """A `.building` left with the pid of a live unrelated process does not block (it did for 660 s);
    one whose lock is held does."""
    monkeypatch.setenv("STSOPT_BACKGROUND_COMPILE", "1")
    monkeypatch.setenv("STSOPT_CACHE", str(tmp_path))
    old = time.time() - 3600
    held = tmp_path / "stsopt_nlp_000000000000000000000001.building"
    fd = create_locked_file(held)
    try:
        os.utime(held, (old, old))
        assert compiled.background_compile(small_nlp_3) is None  # a live compile: wait for it
    finally:
        os.close(fd)
    stale = tmp_path / "stsopt_nlp_000000000000000000000002.building"
    stale.write_text("left by a compile that died")
    stale.with_suffix(".pid").write_text(str(os.getppid()))  # an unrelated process that is alive
    os.utime(held, (old, old))
    os.utime(stale, (old, old))
    proc = compiled.background_compile(small_nlp_3)
    try:
        assert proc is not None and not stale.exists() and not held.exists()
    finally:
        if proc is not None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()


@pytest.fixture(scope="module")
def small_nlp_3():
    return stsopt.build(stsopt.load_problem(PROBLEM).with_overrides({**SMALL, "basis.n": 3}))


def test_staging_of_a_live_owner_stays_and_of_a_dead_one_goes(tmp_path):
    code = ("import sys, time\nfrom stsopt.staging import OwnedFolder\n"
            f"f = OwnedFolder({str(tmp_path)!r}, prefix='.build-')\nprint(f.path, flush=True)\ntime.sleep(600)\n")
    owner = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        folder = Path(owner.stdout.readline().strip())
        old = time.time() - 3600
        os.utime(folder, (old, old))
        assert remove_stale(tmp_path, ".build-*") == [] and folder.is_dir()  # its owner lives
    finally:
        owner.kill()
        owner.wait()
    assert remove_stale(tmp_path, ".build-*") == [folder] and not folder.exists()
    mine = OwnedFolder(tmp_path, prefix=".build-")
    os.utime(mine.path, (old, old))
    assert remove_stale(tmp_path, ".build-*") == []  # held by this process
    mine.close()
    assert not mine.path.exists()


def _simulate(tmp_path: Path, artifact: Path) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "stsopt.cli", "simulate", str(artifact), "--out",
                             str(tmp_path / "sim"), "--jobs", "2", "--grid", "M=100:200:20,h=1:4:20"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM])
def test_simulate_workers_end_with_their_parent(small_artifact, tmp_path, sig):
    proc = _simulate(tmp_path, small_artifact)
    workers = _wait_for(lambda: {p: n for p, n in _children(proc.pid).items() if _alive(p)}
                        if len(_children(proc.pid)) >= 2 else None, "two workers")
    time.sleep(1.0)  # let them start rolling out
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=DEADLINE)
    _wait_for(lambda: not any(_alive(p) for p in workers), "the workers to end")  # were orphans
    assert "Traceback" not in err and "BrokenPipeError" not in err, err[-2000:]
    if sig == signal.SIGTERM:
        assert proc.returncode == 130 and "stsopt: interrupted" in err


# item 13 ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("home", ["", None, "relative/home", "/"])
def test_an_empty_or_unusable_home_does_not_put_the_cache_at_the_root(monkeypatch, home):
    import pwd

    monkeypatch.delenv("STSOPT_CACHE", raising=False)
    monkeypatch.delenv("XDG_CACHE_HOME", raising=False)
    if home is None:
        monkeypatch.delenv("HOME", raising=False)
    else:
        monkeypatch.setenv("HOME", home)
    cache = compiled.cache_dir()
    account = pwd.getpwuid(os.getuid()).pw_dir
    assert cache == Path(account) / ".cache" / "stsopt"
    assert cache.is_absolute() and str(cache) != "/.cache/stsopt"


def test_the_cache_follows_xdg_and_falls_back_to_a_private_temporary_folder(monkeypatch, tmp_path):
    import pwd
    import tempfile

    monkeypatch.delenv("STSOPT_CACHE", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert compiled.cache_dir() == tmp_path / "stsopt"
    monkeypatch.setenv("XDG_CACHE_HOME", "relative")  # not absolute: ignored, as the XDG spec says
    monkeypatch.setenv("HOME", str(tmp_path))
    assert compiled.cache_dir() == tmp_path / ".cache" / "stsopt"
    monkeypatch.setenv("HOME", "")
    monkeypatch.setattr(pwd, "getpwuid", lambda uid: (_ for _ in ()).throw(KeyError(uid)))
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    fallback = compiled.cache_dir()
    assert fallback == tmp_path / f"stsopt-cache-{os.getuid()}"
    assert compiled.cache_problem(fallback) == "" and (fallback.stat().st_mode & 0o777) == 0o700
    fallback.chmod(0o777)  # others could plant libraries in it
    assert "others can write it" in compiled.cache_problem(fallback)


def test_a_relative_cache_is_refused_with_one_line(monkeypatch, tmp_path):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("STSOPT_CACHE", "cache")
    lines = []
    nlp = stsopt.build(stsopt.load_problem(PROBLEM).with_overrides({**SMALL, "solver.compile": True}))
    sol = stsopt.solve(nlp, progress=lines.append)
    assert sol.success and not sol.stats["compiled"]
    assert [ln for ln in lines if "compile cache" in ln] == [
        "compile cache: $STSOPT_CACHE='cache' is a relative path; expected an absolute one (e.g. ~/.cache/stsopt): "
        "solving without compiled functions"]
    assert list(tmp_path.iterdir()) == []
