"""Whole-folder outputs: staged, locked, switched in whole, repaired after a kill.

`output_folder` / `OutputFolder` give `simulate`, `compare`, `run`, `sweep`
and `export` folders that are complete or absent, under kill -9, a full disk
or two writers at once (SQLite's and git's discipline):

- the new folder is staged as a hidden sibling, then switched in with one
  `renameat2(RENAME_EXCHANGE)` (two renames where the kernel lacks it);
- it holds a manifest (`MARKER`) of the files each command wrote, with their
  SHA-256: files stsopt did not write are never replaced (one line names
  them) and stay in the new folder, as do other commands' outputs;
- a `flock` next to the folder refuses a second writer;
- the next run repairs what a kill in the switch left (`repair_output_folder`).

Single files go through `stsopt.files.write_atomic`.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import errno
import fcntl
import json
import os
import shutil
import signal
import stat
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path

from stsopt.errors import StsoptError
from stsopt.files import (FULL_DISK_ERRNOS, check_name_length, check_not_an_input, fault_point, file_in_the_way,
                          file_sha256, fsync_folder, output_mode, sibling_key, write_atomic)

#: Test-only: `STSOPT_NO_EXCHANGE=1` switches folders with two renames instead of renameat2(RENAME_EXCHANGE).
NO_EXCHANGE_ENV = "STSOPT_NO_EXCHANGE"

#: The manifest stsopt writes into every output folder: which command wrote which files (with SHA-256).
MARKER = ".stsopt-output.json"
MARKER_FORMAT = "stsopt-output"
MARKER_VERSION = 1
#: Present in a staging folder until it has been switched in; a leftover with it is an unfinished run.
SENTINEL = ".stsopt-staging"
_held_locks: dict[int, Path] = {}


def _close_locks_in_child() -> None:
    """A forked worker must not keep the parent's folder locks alive after the parent died."""
    for fd in list(_held_locks):
        with contextlib.suppress(OSError):
            os.close(fd)
    _held_locks.clear()


os.register_at_fork(after_in_child=_close_locks_in_child)


def read_marker(folder: Path) -> dict | None:
    """The manifest `MARKER` of `folder`, or None (absent, unreadable or not stsopt's)."""
    try:
        document = json.loads((Path(folder) / MARKER).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(document, dict) or document.get("format") != MARKER_FORMAT:
        return None
    if not isinstance(document.get("outputs"), dict):
        return None
    return document


def _section_files(marker: dict | None, command: str) -> dict[str, str | None]:
    """Files (name -> SHA-256 or None) that `command` wrote, according to `marker`."""
    section = (marker or {}).get("outputs", {}).get(command)
    files = section.get("files") if isinstance(section, dict) else None
    if not isinstance(files, dict):
        return {}
    return {k: (v if isinstance(v, str) else None) for k, v in files.items()
            if isinstance(k, str) and k not in ("", ".", "..") and "/" not in k}


def _rename_exchange(a: Path, b: Path) -> bool:
    """Swap `a` and `b` atomically with renameat2(RENAME_EXCHANGE); False where that is not available."""
    if os.environ.get(NO_EXCHANGE_ENV) or not sys.platform.startswith("linux"):
        return False
    import ctypes

    try:
        libc = ctypes.CDLL(None, use_errno=True)
        renameat2 = libc.renameat2
    except (OSError, AttributeError):
        return False
    at_fdcwd, rename_exchange = -100, 2
    renameat2.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    if renameat2(at_fdcwd, os.fsencode(a), at_fdcwd, os.fsencode(b), rename_exchange) == 0:
        return True
    code = ctypes.get_errno()
    if code in (errno.EINVAL, errno.ENOSYS, errno.ENOTSUP, errno.EPERM):  # a file system without exchange
        return False
    raise OSError(code, os.strerror(code), str(b))


def _link_copy(src: Path, dst: Path) -> None:
    """Copy `src` (file, symlink or folder tree) to `dst` with hard links where possible (no data copied)."""
    st = os.lstat(src)
    if stat.S_ISDIR(st.st_mode):
        os.mkdir(dst)
        for entry in os.scandir(src):
            _link_copy(Path(entry.path), dst / entry.name)
        shutil.copystat(src, dst, follow_symlinks=False)
    elif stat.S_ISLNK(st.st_mode):
        os.symlink(os.readlink(src), dst)
    elif stat.S_ISREG(st.st_mode):
        try:
            os.link(src, dst, follow_symlinks=False)
        except OSError:
            shutil.copy2(src, dst, follow_symlinks=False)
    # FIFOs, sockets and devices of the user's are moved over after the switch (`_salvage`)


def _merge_into(src: Path, dst: Path) -> None:
    """Move `src` to `dst` unless `dst` is that same file already (a hard link made before the switch)."""
    s = os.lstat(src)
    try:
        d = os.lstat(dst)
    except FileNotFoundError:
        os.rename(src, dst)
        return
    if stat.S_ISDIR(s.st_mode) and stat.S_ISDIR(d.st_mode):
        for entry in os.scandir(src):
            _merge_into(Path(entry.path), dst / entry.name)
        return
    if (s.st_dev, s.st_ino) == (d.st_dev, d.st_ino):
        return
    if not stat.S_ISDIR(s.st_mode) and not stat.S_ISDIR(d.st_mode):
        os.replace(src, dst)  # changed while the command ran (or copied, not linked): the user's one stays


def _salvage(old: Path, new: Path, replaced) -> None:
    """Move what the user has in the replaced folder `old` into `new` (the files in `replaced`, stsopt's
    previous output, go with `old`)."""
    skip = set(replaced) | {MARKER, SENTINEL}
    for entry in os.scandir(old):
        if entry.name not in skip:
            _merge_into(Path(entry.path), new / entry.name)


def _remove_tree(path: Path) -> None:
    """Rename `path` to a `.del` name first (so a kill half-way is recognised as garbage), then delete it."""
    doomed = path.with_name(path.name.rsplit(".", 1)[0] + ".del")
    try:
        os.rename(path, doomed)
    except OSError:
        doomed = path
    shutil.rmtree(doomed, ignore_errors=True)


class OutputFolder:
    """An output folder written as a whole: complete old or complete new, never a mix.

    `with OutputFolder(out, "simulate") as stage:` (or `output_folder(...)`) checks `out`, locks it
    against a second writer, recovers what a killed run left, and yields a staging folder next to it
    (`.stsopt-<key>.<pid>.*.new`, hidden, same file system). The command writes everything into the
    staging folder. On success the manifest `MARKER` is written, the user's entries of the old folder
    (everything this command did not write there before) are hard-linked in, and the staging folder is
    swapped with `out` in one `renameat2(RENAME_EXCHANGE)` (two renames where that is missing); the old
    folder is then deleted, after moving anything the user added meanwhile. On an error or Ctrl-C the
    staging folder is deleted and `out` is untouched.

    Refused with one line, before any work: `out` is a file or an input, is being written by another
    stsopt (`fcntl.flock` on `.stsopt-<key>.lock` next to it; the message names its pid), a file in
    `claims` (names the command writes) exists there and was not written by this command, or a file
    this command wrote there was changed since. Folders are followed through symlinks.

    Args:
        command: the writer's name in the manifest (`simulate`, `compare`, `sweep`, `export`).
        legacy: for a folder without a manifest, the files (name -> SHA-256 or None) an older stsopt
            wrote there (export reads its `export.json`); None: none.
        volatile: names whose content may change after writing (recorded without a checksum).
        log: one-line notices (recovery of a killed run).
    """

    def __init__(self, out: str | Path, command: str, option: str = "--out", inputs=(), claims=(),
                 legacy: Callable[[Path], dict | None] | None = None, volatile=(),
                 log: Callable[[str], None] | None = None, error: type[StsoptError] = StsoptError):
        self.display = Path(out)
        self.command = command
        self.option = option
        self.inputs = list(inputs or ())
        self.claims = list(claims)
        self.legacy = legacy
        self.volatile = set(volatile)
        self.log = log or (lambda msg: print(msg, file=sys.stderr, flush=True))
        self.error = error
        self.stage: Path | None = None
        self._lock_fd: int | None = None
        self._created: list[Path] = []

    # -- the pieces ----------------------------------------------------------------
    @property
    def label(self) -> str:
        return f"{self.option} {self.display}"

    def _check(self) -> None:
        out = self.display
        check_not_an_input(out, self.inputs, self.option)
        if out.exists() and not out.is_dir():
            raise self.error(f"{self.label}: is a file; expected a folder")
        if os.path.islink(out) and not out.exists():
            raise self.error(f"{self.label}: is a symbolic link to {os.readlink(out)}, which does not exist")
        blocker = file_in_the_way(out)
        if blocker is not None:
            raise self.error(f"{self.label}: cannot create the folder: {blocker} is a file, not a folder")

    def _make_parents(self) -> None:
        parent = self.display.absolute().parent
        self._created = [p for p in (parent, *parent.parents) if not p.exists()]
        try:
            parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise self.error(f"{self.label}: cannot create the folder {parent} ({exc.strerror or exc})") from None

    def _lock(self) -> None:
        path = self.parent / f".stsopt-{self.key}.lock"
        while True:
            try:
                fd = os.open(path, os.O_RDWR | os.O_CREAT, output_mode())
            except OSError as exc:
                raise self.error(f"{self.label}: cannot write in {self.parent} ({exc.strerror or exc})") from None
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = os.read(fd, 64).decode("ascii", "replace").split()
                os.close(fd)
                pid = holder[0] if holder and holder[0].isdigit() else "unknown"
                raise self.error(f"{self.label}: is being written by another stsopt (pid {pid}); wait for it to "
                                 f"finish or choose another folder") from None
            try:
                same = os.fstat(fd).st_ino == os.stat(path).st_ino
            except FileNotFoundError:
                same = False
            if same:
                break
            os.close(fd)  # the holder removed the lock file as we opened it: take the new one
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        self._lock_fd, self._lock_path = fd, path
        _held_locks[fd] = path

    def _unlock(self) -> None:
        if self._lock_fd is None:
            return
        with contextlib.suppress(OSError):
            os.unlink(self._lock_path)
        _held_locks.pop(self._lock_fd, None)
        os.close(self._lock_fd)
        self._lock_fd = None

    def _leftovers(self) -> list[Path]:
        prefix = f".stsopt-{self.key}."
        return sorted((Path(e.path) for e in os.scandir(self.parent)
                       if e.name.startswith(prefix) and e.name.endswith((".new", ".old", ".del"))
                       and e.is_dir(follow_symlinks=False)), key=lambda p: p.stat().st_mtime)

    def recover(self) -> None:
        """Make `out` whole again after a run killed in its switch window; delete dead runs' leftovers.

        Called with the lock held, so every leftover belongs to a dead run. An unfinished staging
        folder (with `SENTINEL`) is deleted; a replaced old folder is put back when `out` is missing
        (the kill fell between two renames), else the user's entries in it are moved into `out`.
        """
        leftovers = self._leftovers()
        unfinished = [p for p in leftovers if p.name.endswith(".del") or (p / SENTINEL).exists()]
        replaced = [p for p in leftovers if p not in unfinished]
        target = self.target
        if not os.path.lexists(target) and replaced:
            os.rename(replaced.pop(), target)
            self.log(f"stsopt: {self.display}: restored the previous output (a run was killed while switching)")
        if target.is_dir() and (target / SENTINEL).exists():  # switched in, then killed before tidying
            (target / SENTINEL).unlink()
        for p in unfinished:
            shutil.rmtree(p, ignore_errors=True)
        done = read_marker(target) if target.is_dir() else None
        for p in replaced:
            if target.is_dir():
                _salvage(p, target, (done or {}).get("replaced", ()))
            _remove_tree(p)
        if leftovers:
            fsync_folder(self.parent)

    def _previous(self) -> dict[str, str | None]:
        """What this command wrote in `out` before (name -> SHA-256 or None)."""
        if not self.target.is_dir():
            return {}
        marker = read_marker(self.target)
        if marker is not None:
            return _section_files(marker, self.command)
        listed = self.legacy(self.target) if self.legacy else None
        return dict(listed or {})

    def _foreign(self, name: str) -> str:
        return (f"{self.label}: {name} there was not written by stsopt {self.command} (it is not listed in "
                f"{MARKER}); stsopt {self.command} would replace it: move it away or choose another folder")

    def _check_previous(self) -> None:
        for name in self.claims:
            if os.path.lexists(self.target / name) and name not in self.previous:
                raise self.error(self._foreign(name))
        for name, digest in self.previous.items():
            path = self.target / name
            if digest is not None and name not in self.volatile and path.is_file() and not path.is_symlink():
                if file_sha256(path) != digest:
                    raise self.error(f"{self.label}: {name} was changed since stsopt wrote it; writing would "
                                     f"replace it (move it away, or delete it to write anew)")

    # -- the transaction -----------------------------------------------------------
    def open(self) -> Path:
        """Check, lock, recover and create the staging folder; return it."""
        self._check()
        self._make_parents()
        self.target = Path(os.path.realpath(self.display))
        self.parent = self.target.parent
        if not self.target.name:
            raise self.error(f"{self.label}: expected a folder name")
        check_name_length(self.target, self.label, self.error)
        self.key = sibling_key(self.target.name)
        try:
            self._lock()
            self.recover()
            self.previous = self._previous()
            self._check_previous()
            stage = Path(tempfile.mkdtemp(prefix=f".stsopt-{self.key}.{os.getpid()}.", suffix=".new",
                                          dir=self.parent))
            os.chmod(stage, stat.S_IMODE(os.stat(self.target).st_mode) if self.target.is_dir()
                     else output_mode(executable=True))  # mkdtemp creates 0700
            (stage / SENTINEL).write_text(f"{os.getpid()} {self.command}\n")
        except BaseException as exc:
            self._unlock()
            self._remove_created()
            if isinstance(exc, OSError):
                raise self.error(f"{self.label}: cannot write in {self.parent} ({exc.strerror or exc})") from None
            raise
        self.stage = stage
        return stage

    def _remove_created(self) -> None:
        if self._created:
            shutil.rmtree(self._created[-1], ignore_errors=True)
            self._created = []

    def abort(self) -> None:
        """Delete the staging folder; `out` stays as it was."""
        if self.stage is not None:
            _remove_tree(self.stage)
            self.stage = None
        self._unlock()
        if not self.target.exists():
            self._remove_created()

    def commit(self) -> Path:
        """Write the manifest, carry the user's entries over and switch the staging folder in."""
        stage, target = self.stage, self.target
        written = sorted(e.name for e in os.scandir(stage) if e.name not in (SENTINEL, MARKER))
        old_marker = read_marker(target) if target.is_dir() else None
        for name in written:  # names the claims did not cover
            if os.path.lexists(target / name) and name not in self.previous:
                raise self.error(self._foreign(name))
        files = {name: (file_sha256(stage / name) if (stage / name).is_file() and name not in self.volatile else None)
                 for name in written}
        outputs = {k: v for k, v in (old_marker or {}).get("outputs", {}).items() if k != self.command}
        outputs[self.command] = {"files": files, "stsopt_version": _version(),
                                 "written": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")}
        if target.is_dir():  # the user's entries, and other commands' outputs, stay
            for entry in os.scandir(target):
                if entry.name not in self.previous and entry.name not in (MARKER, SENTINEL):
                    _link_copy(Path(entry.path), stage / entry.name)
        marker = {"format": MARKER_FORMAT, "format_version": MARKER_VERSION, "last": self.command,
                  "replaced": sorted(self.previous), "outputs": outputs}
        write_atomic(stage / MARKER, json.dumps(marker, indent=1) + "\n", error=self.error)
        fsync_folder(stage)
        fault_point("folder-staged", stage=stage, target=target)
        blocked = _block_signals()
        try:
            old = self._switch(stage, target)
            self.stage = None
            fault_point("folder-switched", old=old, target=target)
            if old is not None:
                _salvage(old, target, self.previous)
                _remove_tree(old)
            (target / SENTINEL).unlink(missing_ok=True)
            fsync_folder(self.parent)
        finally:
            _restore_signals(blocked)
        self._unlock()
        return target

    def _switch(self, stage: Path, target: Path) -> Path | None:
        """Put `stage` at `target`; return where the old folder went (None if there was none)."""
        if not os.path.lexists(target):
            os.rename(stage, target)
            return None
        if _rename_exchange(stage, target):
            return stage  # now holds the old folder
        old = stage.with_name(stage.name[: -len(".new")] + ".old")
        os.rename(target, old)
        fault_point("folder-between-renames", old=old, stage=stage, target=target)
        os.rename(stage, target)
        return old

    def __enter__(self) -> Path:
        return self.open()

    def __exit__(self, kind, exc, tb) -> bool:
        if exc is None:
            try:
                self.commit()
            except BaseException as failure:
                self.abort()
                if isinstance(failure, OSError):
                    raise self._os_error(failure) from None
                raise
            return False
        self.abort()
        if isinstance(exc, OSError) and exc.errno in FULL_DISK_ERRNOS:
            raise self._os_error(exc) from None
        return False

    def _os_error(self, exc: OSError) -> StsoptError:
        full = " (disk full)" if exc.errno in FULL_DISK_ERRNOS else ""
        where = f" ({exc.filename})" if getattr(exc, "filename", None) else ""
        return self.error(f"{self.label}: cannot write the output{full}: {exc.strerror or exc}{where}; "
                          f"the folder was left as it was")


def _version() -> str:
    from stsopt.version import __version__

    return __version__


def _block_signals():
    """Hold off Ctrl-C, SIGTERM and SIGHUP during the switch (main thread only; a kill -9 is recovered)."""
    import threading

    if threading.current_thread() is not threading.main_thread():
        return None
    return signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM, signal.SIGHUP})


def _restore_signals(previous) -> None:
    if previous is not None:
        signal.pthread_sigmask(signal.SIG_SETMASK, previous)


def repair_output_folder(path: str | Path, log: Callable[[str], None] | None = None) -> None:
    """Before reading the folder `path` (e.g. an export given to `simulate`): if a killed writer left it
    half-switched (absent, its old copy hidden next to it), put it back. Nothing when no leftover exists
    or a live writer holds it."""
    path = Path(path)
    target = Path(os.path.realpath(path))
    if not target.name or not target.parent.is_dir():
        return
    key = sibling_key(target.name)
    try:
        if not any(e.name.startswith(f".stsopt-{key}.") for e in os.scandir(target.parent)):
            return
    except OSError:
        return
    folder = OutputFolder(path, "repair", log=log)
    folder.target, folder.parent, folder.key = target, target.parent, key
    try:
        folder._lock()
    except StsoptError:
        return  # being written: the writer switches it in whole
    try:
        folder.recover()
    finally:
        folder._unlock()


def output_folder(out: str | Path, command: str = "output", option: str = "--out", inputs=(), claims=(),
                  legacy=None, volatile=(), log=None, error: type[StsoptError] = StsoptError) -> OutputFolder:
    """`with output_folder(out, "simulate") as stage:` write into `stage`; see `OutputFolder`.

    On success `out` becomes the staging folder's contents (plus the user's own entries of the old
    `out`) in one switch; on any error `out` is left as it was, and a folder this created is removed.
    """
    return OutputFolder(out, command, option, inputs, claims, legacy, volatile, log, error)


