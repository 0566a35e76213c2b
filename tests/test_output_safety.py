"""Outputs are complete or absent (issue 19, items 7-10 and 13): special files, kills in the switch window,
two writers, the user's own files, full disks, long names, closed pipes, a file shadowing a problem name.

The folder mechanism is `stsopt.folders.OutputFolder`; its fault-injection points (`STSOPT_FAULT`, and
`STSOPT_NO_EXCHANGE` for the two-rename switch) are exercised in subprocesses killed with SIGKILL.
"""

from __future__ import annotations

import dataclasses
import errno
import json
import os
import random
import signal
import stat
import subprocess
import sys
import time
from pathlib import Path

import pytest

import stsopt
from stsopt.cli.main import main as cli_main
from stsopt.errors import StsoptError
from stsopt.files import FAULT_ENV, write_atomic
from stsopt.folders import MARKER, NO_EXCHANGE_ENV, SENTINEL, output_folder, read_marker

SMALL = ["--no-compile", "--set", "basis.n=4", "--set", "sampling.manifold_samples=6",
         "--set", "sampling.constraint_samples=11", "--set", "sampling.force_samples=5"]
REPO = Path(__file__).resolve().parents[1]
needs_gcc = pytest.mark.skipif(not any((Path(d) / "gcc").exists() for d in os.environ.get("PATH", "").split(":")),
                               reason="no gcc")


def one_line(argv, capsys) -> tuple[int, str]:
    code = cli_main(argv)
    err = capsys.readouterr().err
    lines = [ln for ln in err.strip().splitlines() if not ln.startswith("[")]
    return code, lines[-1] if lines else ""


def siblings(folder: Path) -> list[str]:
    """What lies next to `folder` besides it (staging folders, locks: none may be left)."""
    return sorted(p.name for p in folder.parent.iterdir() if p.name != folder.name)


def assert_whole(folder: Path) -> dict:
    """`folder` is one complete output: its manifest lists every file, each with its checksum."""
    import hashlib

    marker = read_marker(folder)
    assert marker is not None, sorted(p.name for p in folder.iterdir())
    for section in marker["outputs"].values():
        for name, digest in section["files"].items():
            assert (folder / name).exists(), name
            if digest is not None:
                assert hashlib.sha256((folder / name).read_bytes()).hexdigest() == digest, name
    return marker


def cli_env(**extra) -> dict:
    env = dict(os.environ)
    env.update({k: v for k, v in extra.items() if v is not None})
    return env


# Item 7: outputs that are not regular files --------------------------------------------------------
def special_targets(tmp_path: Path) -> dict[str, Path]:
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    to_stdout = tmp_path / "stdout.json"
    to_stdout.symlink_to("/proc/self/fd/1")
    to_null = tmp_path / "null.json"
    to_null.symlink_to("/dev/null")
    targets = {"fifo": fifo, "symlink to /proc/self/fd/1": to_stdout, "symlink to /dev/null": to_null}
    try:
        os.mknod(tmp_path / "device", 0o600 | stat.S_IFCHR, os.makedev(1, 3))  # a copy of /dev/null (root only)
        targets["device node"] = tmp_path / "device"
    except PermissionError:
        pass
    return targets


def test_solve_refuses_an_out_that_is_not_a_regular_file_before_solving(tmp_path, capsys):
    for what, target in special_targets(tmp_path).items():
        before = os.lstat(target)
        code, line = one_line(["solve", "--variant", "functional", *SMALL, "--out", str(target)], capsys)
        assert code == 2 and "refusing to replace it" in line, (what, line)
        after = os.lstat(target)
        assert (after.st_ino, after.st_mode) == (before.st_ino, before.st_mode), what  # still the same node
    assert stat.S_ISCHR(os.stat("/dev/null").st_mode)


def test_every_file_writer_refuses_special_files(tmp_path, small_artifact):
    manifold = stsopt.load_manifold(small_artifact)
    for what, target in special_targets(tmp_path).items():
        with pytest.raises(StsoptError, match="refusing to replace it"):
            manifold.save(target)
        with pytest.raises(StsoptError, match="refusing to replace it"):
            write_atomic(target, "x")
    with pytest.raises(StsoptError, match="lies in /dev"):
        write_atomic("/dev/stdout", "x")


def test_a_symlink_to_a_regular_file_writes_that_file(tmp_path):
    (tmp_path / "real.json").write_text("old")
    (tmp_path / "link.json").symlink_to("real.json")
    write_atomic(tmp_path / "link.json", "new")
    assert (tmp_path / "link.json").is_symlink() and (tmp_path / "real.json").read_text() == "new"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["link.json", "real.json"]


# Item 13: file names of 242-255 bytes, and longer ---------------------------------------------------
def test_a_255_byte_file_name_is_written(tmp_path):
    name = "m" * 250 + ".json"  # the old staging name .{name}.XXXXXXXX.tmp was 269 bytes
    write_atomic(tmp_path / name, "{}")
    assert (tmp_path / name).read_text() == "{}" and len(list(tmp_path.iterdir())) == 1


def test_a_too_long_file_name_is_refused_before_the_solve(tmp_path, capsys):
    t0 = time.perf_counter()
    code, line = one_line(["solve", "--variant", "functional", *SMALL, "--out", str(tmp_path / ("m" * 256))], capsys)
    assert code == 2 and "the file name is 256 bytes long" in line, line
    assert "iterations" not in capsys.readouterr().err  # nothing was solved
    del t0


# Item 10: a manifold that fails verification does not replace --out -------------------------------
def test_a_solve_that_fails_verification_keeps_the_existing_file(tmp_path, capsys, monkeypatch):
    import stsopt.analysis.verify as verify_module

    out = tmp_path / "m.json"
    out.write_text("my good manifold\n")
    real = verify_module.verify
    monkeypatch.setattr(verify_module, "verify",  # the dense check fails (as a real one would, e.g. a limit)
                        lambda m, samples=None, **kw: dataclasses.replace(real(m, samples), passed=False))
    code = cli_main(["solve", "--variant", "functional", *SMALL, "--samples", "101", "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 1, err
    assert out.read_text() == "my good manifold\n"
    assert "failed verification: not written" in err and "the file there was kept" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.json"]
    code = cli_main(["solve", "--variant", "functional", *SMALL, "--samples", "101", "--out", str(out),
                     "--save-infeasible"])
    assert code == 1 and stsopt.load_manifold(out).variant == "functional"  # written when asked for


# Items 8 and 9: the switch window, killed -----------------------------------------------------------
WRITER = """
import sys
from pathlib import Path
from stsopt.folders import output_folder
target, tag = Path(sys.argv[1]), sys.argv[2]
with output_folder(target, "simulate", claims=["results.csv", "summary.md"]) as stage:
    for name in ("results.csv", "grid.png", "summary.md"):
        (stage / name).write_text(tag + " " + name)
"""


def run_writer(target: Path, tag: str, fault: str | None = None, exchange: bool = True):
    env = cli_env(**{FAULT_ENV: fault, NO_EXCHANGE_ENV: None if exchange else "1"})
    return subprocess.run([sys.executable, "-c", WRITER, str(target), tag], env=env, capture_output=True,
                          text=True, timeout=60)


def contents(folder: Path) -> dict[str, str]:
    """The files of `folder` but stsopt's own (its manifest, and the staging sentinel that a kill right after
    the switch leaves in the new folder until the next run)."""
    return {p.name: p.read_text() for p in folder.iterdir() if p.is_file() and p.name not in (MARKER, SENTINEL)}


@pytest.mark.parametrize("exchange", [True, False], ids=["renameat2", "two-renames"])
@pytest.mark.parametrize("fault", ["folder-staged", "folder-between-renames", "folder-switched"])
def test_a_kill_in_the_switch_window_leaves_old_or_new_and_the_next_run_repairs(tmp_path, fault, exchange):
    target = tmp_path / "sim"
    assert run_writer(target, "old").returncode == 0
    (target / "notes.txt").write_text("mine")  # the user's file stays through everything
    old = contents(target)
    killed = run_writer(target, "new", fault=fault, exchange=exchange)
    no_window = fault == "folder-between-renames" and exchange  # renameat2 has no between: the run finishes
    assert killed.returncode == (0 if no_window else -signal.SIGKILL), killed.stderr
    # what a reader sees now: the complete old folder, or the complete new one -- or, only in the
    # two-rename window, nothing yet (the next run restores the old one)
    if target.exists():
        assert contents(target) in (old, {**old, **{n: "new " + n for n in ("results.csv", "grid.png",
                                                                             "summary.md")}})
    else:
        assert fault == "folder-between-renames" and not exchange
    assert run_writer(target, "next").returncode == 0  # recovers, then writes
    assert_whole(target)
    assert not (target / SENTINEL).exists()
    assert contents(target) == {"notes.txt": "mine", **{n: "next " + n for n in ("results.csv", "grid.png",
                                                                                "summary.md")}}
    assert siblings(target) == []  # no staging, old copy or lock left


def test_recovery_restores_the_old_folder_when_the_kill_fell_between_two_renames(tmp_path):
    target = tmp_path / "sim"
    assert run_writer(target, "old").returncode == 0
    old = contents(target)
    assert run_writer(target, "new", fault="folder-between-renames", exchange=False).returncode == -signal.SIGKILL
    assert not target.exists() and len(siblings(target)) == 3  # .old, .new, lock
    messages = []
    with output_folder(target, "other", log=messages.append):  # any next writer repairs first
        assert contents(target) == old
    assert "restored the previous output" in messages[0]
    assert contents(target) == old and siblings(target) == []


def test_a_failed_run_leaves_the_old_folder_untouched(tmp_path):
    target = tmp_path / "sim"
    assert run_writer(target, "old").returncode == 0
    before = {p.name: p.read_bytes() for p in target.iterdir()}
    with pytest.raises(RuntimeError):
        with output_folder(target, "simulate") as stage:
            (stage / "results.csv").write_text("half")
            raise RuntimeError("killed by the solver")
    assert {p.name: p.read_bytes() for p in target.iterdir()} == before and siblings(target) == []


# Item 9: two writers at once -----------------------------------------------------------------------
HOLDER = """
import sys, time
from pathlib import Path
from stsopt.folders import output_folder
target, go = Path(sys.argv[1]), Path(sys.argv[2])
with output_folder(target, "simulate") as stage:
    (stage / "results.csv").write_text("first")
    print("staged", flush=True)
    while not go.exists():
        time.sleep(0.01)
    (stage / "summary.md").write_text("first")
"""


def hold(target: Path, go: Path) -> subprocess.Popen:
    holder = subprocess.Popen([sys.executable, "-c", HOLDER, str(target), str(go)], stdout=subprocess.PIPE,
                              text=True)
    assert holder.stdout.readline().strip() == "staged"
    return holder


def test_a_second_writer_is_refused_with_the_first_ones_pid(tmp_path, capsys, small_artifact):
    (tmp_path / "out").mkdir()
    target, go = tmp_path / "out" / "sim", tmp_path / "go"
    holder = hold(target, go)
    try:
        code, line = one_line(["simulate", str(small_artifact), "--grid", "M=100,h=1", "--jobs", "1", "--no-frozen",
                               "--out", str(target)], capsys)
        assert code == 2 and f"is being written by another stsopt (pid {holder.pid})" in line, line
    finally:
        go.touch()
        assert holder.wait(timeout=60) == 0
    assert contents(target) == {"results.csv": "first", "summary.md": "first"}
    assert_whole(target)


@needs_gcc
def test_two_exports_into_one_new_folder_one_wins_whole(tmp_path, capsys, small_artifact):
    """Item 13: two exports with different --prefix: the second is refused while the first runs."""
    (tmp_path / "out").mkdir()
    target, go = tmp_path / "out" / "c", tmp_path / "go"
    script = (f"import sys, time\nfrom pathlib import Path\nimport stsopt.files as f\n"
              f"def wait(point, paths):\n    if point == 'folder-staged':\n        print('staged', flush=True)\n"
              f"        while not Path({str(go)!r}).exists(): time.sleep(0.01)\n"
              f"f.switch_hook = wait\nfrom stsopt.cli.main import main\n"
              f"sys.exit(main(['export', {str(small_artifact)!r}, '--out', {str(target)!r}, '--prefix', 'a']))\n")
    first = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    try:
        assert first.stdout.readline().strip() == "staged"
        code, line = one_line(["export", str(small_artifact), "--out", str(target), "--prefix", "b"], capsys)
        assert code == 2 and "is being written by another stsopt" in line, line
    finally:
        go.touch()
        assert first.wait(timeout=120) == 0
    meta = json.loads((target / "export.json").read_text())
    assert meta["prefix"] == "a_" and assert_whole(target)["outputs"].keys() == {"export"}
    assert cli_main(["export", str(small_artifact), "--out", str(target), "--prefix", "b"]) == 0  # afterwards: fine
    assert json.loads((target / "export.json").read_text())["prefix"] == "b_"
    assert not (target / "liba_manifold.so").exists() and siblings(target) == []


# Item 9: files stsopt did not write -----------------------------------------------------------------
@pytest.mark.parametrize("name", ["summary.md", "results.csv"])
def test_simulate_refuses_to_replace_the_users_own_file(tmp_path, capsys, small_artifact, name):
    out = tmp_path / "sim"
    out.mkdir()
    (out / name).write_text("mine\n")
    code, line = one_line(["simulate", str(small_artifact), "--grid", "M=100,h=1", "--jobs", "1", "--no-frozen",
                           "--out", str(out)], capsys)
    assert code == 2 and f"{name} there was not written by stsopt simulate" in line, line
    assert [p.name for p in out.iterdir()] == [name] and (out / name).read_text() == "mine\n"


def test_sweep_refuses_to_replace_the_users_sweep_csv(tmp_path, capsys):
    out = tmp_path / "sw"
    out.mkdir()
    (out / "sweep.csv").write_text("mine\n")
    code, line = one_line(["sweep", *SMALL, "--variant", "functional", "--set", "zmp.delta=0.04,0.05",
                           "--samples", "101", "--out", str(out)], capsys)
    assert code == 2 and "sweep.csv there was not written by stsopt sweep" in line, line
    assert (out / "sweep.csv").read_text() == "mine\n"


def test_simulate_replaces_its_own_previous_output_and_keeps_the_users_files(tmp_path, capsys, small_artifact):
    out = tmp_path / "sim"
    argv = ["simulate", str(small_artifact), "--grid", "M=100,h=1", "--jobs", "1", "--no-frozen", "--settle", "0.2",
            "--out", str(out)]
    assert cli_main(argv) == 0
    (out / "notes.md").write_text("mine\n")
    (out / "plots").mkdir()
    (out / "plots" / "a.txt").write_text("mine too\n")
    assert cli_main(argv + ["--record"]) == 0
    names = sorted(p.name for p in out.iterdir())
    assert "notes.md" in names and any(n.startswith("rollout_") for n in names)
    assert (out / "plots" / "a.txt").read_text() == "mine too\n"
    assert cli_main(argv) == 0  # the rollout of the --record run was this command's: gone with the new run
    assert not any(p.name.startswith("rollout_") for p in out.iterdir())
    assert (out / "notes.md").read_text() == "mine\n" and siblings(out) == []
    assert_whole(out)
    capsys.readouterr()


# Item 13: a full disk names the path ---------------------------------------------------------------
def test_a_full_disk_names_the_file_and_leaves_it(tmp_path, monkeypatch):
    path = tmp_path / "m.json"
    path.write_text("old")

    def full(fd):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(os, "fsync", full)
    with pytest.raises(StsoptError, match=rf"{path}: cannot write \(disk full\): No space left on device"):
        write_atomic(path, "new")
    assert path.read_text() == "old" and sorted(p.name for p in tmp_path.iterdir()) == ["m.json"]


def test_a_full_disk_inside_a_folder_names_the_folder(tmp_path):
    with pytest.raises(StsoptError, match=r"--out .*sim: cannot write the output \(disk full\)"):
        with output_folder(tmp_path / "sim", "simulate") as stage:
            (stage / "results.csv").write_text("half")
            raise OSError(errno.ENOSPC, "No space left on device")
    assert list(tmp_path.iterdir()) == []


# Item 13: stsopt solve ... | head ------------------------------------------------------------------
def test_a_closed_stdout_does_not_change_the_exit_code(tmp_path):
    out = tmp_path / "m.json"
    proc = subprocess.Popen([sys.executable, "-m", "stsopt.cli", "solve", "--variant", "functional", *SMALL,
                             "--samples", "101", "--out", str(out)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, cwd=tmp_path)
    proc.stdout.close()  # the reader left before anything was printed (`| head -0`)
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=120) == 0, err
    assert "Broken pipe" not in err and "Traceback" not in err, err
    assert stsopt.load_manifold(out).variant == "functional"


# Item 13: a file named like a bundled problem ------------------------------------------------------
def test_a_file_in_the_working_folder_does_not_shadow_a_bundled_problem(tmp_path, monkeypatch, capsys):
    from stsopt.cli.common import load
    from stsopt.errors import ProblemError

    monkeypatch.chdir(tmp_path)
    Path("talos_sts").write_text("not a problem\n")
    assert stsopt.load_problem("talos_sts").name == "talos_sts"
    assert load(None).name == "talos_sts"  # the default problem
    assert load("talos_sts").name == "talos_sts"
    assert "the bundled problem talos_sts (the file ./talos_sts in this folder is not read" in capsys.readouterr().err
    with pytest.raises(ProblemError, match="talos_sts: malformed TOML"):
        stsopt.load_problem("./talos_sts")  # a path: the file


# The bounded fault trial: kill simulate and export at random points ----------------------------------
def _kill_at_random(argv: list[str], target: Path, rng: random.Random, span: float) -> None:
    """Start `stsopt argv`, SIGKILL it after a seeded random delay in [0, span] s, check `target`."""
    proc = subprocess.Popen([sys.executable, "-m", "stsopt.cli", *argv], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, env=cli_env(OMP_NUM_THREADS="1"))
    time.sleep(rng.uniform(0.0, span))
    proc.kill()
    proc.wait(timeout=60)
    if target.exists():
        assert_whole(target)  # the old or the new one, whole


@needs_gcc
def test_random_kills_of_simulate_and_export_leave_nothing_partial(tmp_path, small_artifact):
    rng = random.Random(19)
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    sim = tmp_path / "a" / "sim"
    sim_argv = ["simulate", str(small_artifact), "--grid", "M=100,h=1", "--jobs", "1", "--no-frozen",
                "--settle", "0.2", "--out", str(sim)]
    export = tmp_path / "b" / "c"
    export_argv = ["export", str(small_artifact), "--out", str(export)]
    for argv, target in ((sim_argv, sim), (export_argv, export)):
        t0 = time.perf_counter()
        assert subprocess.run([sys.executable, "-m", "stsopt.cli", *argv], capture_output=True).returncode == 0
        span = time.perf_counter() - t0  # kills fall anywhere in a whole run, switch included
        for _ in range(3):
            _kill_at_random(argv, target, rng, span)
        done = subprocess.run([sys.executable, "-m", "stsopt.cli", *argv], capture_output=True, text=True)
        assert done.returncode == 0, done.stderr
        assert_whole(target)
        assert siblings(target) == [] and not (target / SENTINEL).exists(), siblings(target)


@needs_gcc
@pytest.mark.parametrize("fault,exchange", [("folder-between-renames", False), ("folder-switched", True)])
def test_a_re_export_killed_in_its_switch_window_is_whole_and_the_next_runs_work(tmp_path, small_artifact,
                                                                                 fault, exchange):
    """Item 8: the old export stays whole or the new one is complete; export and simulate of it work after."""
    (tmp_path / "out").mkdir()
    target = tmp_path / "out" / "c"
    assert cli_main(["export", str(small_artifact), "--out", str(target), "--prefix", "a"]) == 0
    env = cli_env(**{FAULT_ENV: fault, NO_EXCHANGE_ENV: None if exchange else "1"})
    killed = subprocess.run([sys.executable, "-m", "stsopt.cli", "export", str(small_artifact), "--out", str(target),
                             "--prefix", "b"], env=env, capture_output=True, text=True, timeout=120)
    assert killed.returncode == -signal.SIGKILL, killed.stderr
    if target.exists():
        prefix = json.loads((target / "export.json").read_text())["prefix"]
        assert prefix in ("a_", "b_") and assert_whole(target)
        assert not any(p.name.startswith("lib" + ("b" if prefix == "a_" else "a")) for p in target.iterdir())
    sim = tmp_path / "sim"
    assert cli_main(["simulate", str(target), "--grid", "M=100,h=1", "--jobs", "1", "--no-frozen", "--settle", "0.2",
                     "--out", str(sim)]) == 0  # a reader repairs a half-switched export first
    assert cli_main(["export", str(small_artifact), "--out", str(target), "--prefix", "c"]) == 0
    assert json.loads((target / "export.json").read_text())["prefix"] == "c_" and assert_whole(target)
    assert siblings(target) == [] and not (target / SENTINEL).exists()


def test_random_kills_of_solve_leave_the_old_artifact_or_a_whole_new_one(tmp_path):
    """A `solve --out` killed at seeded random points (compile included) leaves the previous artifact or a
    complete new one, never a partial file; the next solve works and no staging file is left."""
    from stsopt.manifold.manifold import load_manifold

    rng = random.Random(19)
    (tmp_path / "d").mkdir()
    out = tmp_path / "d" / "m.json"
    cache = tmp_path / "cache"
    argv = ["solve", "talos_sts", "--variant", "functional", "--set", "basis.n=4", "--set",
            "sampling.manifold_samples=6", "--set", "sampling.constraint_samples=11", "--set",
            "sampling.force_samples=5", "--samples", "101", "--out", str(out)]
    env = cli_env(STSOPT_CACHE=str(cache), OMP_NUM_THREADS="1")
    t0 = time.perf_counter()
    first = subprocess.run([sys.executable, "-m", "stsopt.cli", *argv, "--no-compile"], capture_output=True,
                           text=True, env=env)
    assert first.returncode == 0, first.stderr
    span = time.perf_counter() - t0
    before = out.read_bytes()
    for k in range(4):
        extra = ["--compile"] if k % 2 else ["--no-compile"]  # kills inside a compile too
        proc = subprocess.Popen([sys.executable, "-m", "stsopt.cli", *argv, *extra], stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL, env=env)
        time.sleep(rng.uniform(0.0, span))
        proc.kill()
        proc.wait(timeout=60)
        assert out.exists()
        load_manifold(out)  # whole: its checksum holds (the old bytes or a complete new artifact)
    # and deterministically inside the write: staged, not yet renamed
    killed = subprocess.run([sys.executable, "-m", "stsopt.cli", *argv, "--no-compile"], capture_output=True,
                            text=True, env={**env, FAULT_ENV: "file-staged"})
    assert killed.returncode == -signal.SIGKILL, killed.stderr
    load_manifold(out)
    assert [p for p in out.parent.iterdir() if p.name != "m.json"], "the kill should have left the staging file"
    old = time.time() - 3600  # leftovers count as stale after STALE_MIN_AGE (10 s): let that time pass
    for p in out.parent.iterdir():
        os.utime(p, (old, old))
    done = subprocess.run([sys.executable, "-m", "stsopt.cli", *argv, "--no-compile"], capture_output=True,
                          text=True, env=env)
    assert done.returncode == 0, done.stderr
    assert sorted(p.name for p in out.parent.iterdir()) == ["m.json"], "staging files left next to the artifact"
    assert len(before) > 1000


@pytest.mark.skipif(not Path("/proc/self/status").exists(), reason="reads the umask from /proc (Linux)")
def test_writing_a_file_never_clears_the_umask(tmp_path, monkeypatch):
    """The umask is process-wide: set to 0 for an instant (to read it), a file another thread (Jupyter,
    Dask, the viewer) created then was world-writable. It is read without changing it."""
    old = os.umask(0o027)
    try:
        calls = []
        real = os.umask
        monkeypatch.setattr(os, "umask", lambda mask: calls.append(mask) or real(mask))
        write_atomic(tmp_path / "a.txt", "x")
        assert calls == []
        assert stat.S_IMODE((tmp_path / "a.txt").stat().st_mode) == 0o640
    finally:
        os.umask(old)
