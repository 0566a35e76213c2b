"""Staging folders and lock files held by their owner, and paths CasADi can be given.

Every folder or file a run stages in (the compile cache's `.build-*`, an
export's `.<out>.*.tmp`) and every `.building` lock is held with `flock` by
the process that made it, for as long as it lives. The kernel drops the lock
when that process ends, kill -9 included, so a later run recognises a
leftover without trusting a pid (pids are reused): `remove_stale` takes the
lock of each matching entry and removes the entries whose lock it gets.

CasADi takes paths as UTF-8 strings; a path that is not UTF-8 (a byte such as
0xfe from the file system) reaches it as an empty string, so its code
generator would write into the working folder. `generate_c` therefore always
generates into a fresh folder of the system temporary folder (checked to be
UTF-8) and moves the files into place with Python, which handles any path.
"""

from __future__ import annotations

import fcntl
import os
import shutil
import tempfile
import time
from pathlib import Path

from stsopt.errors import StsoptError

#: A leftover younger than this [s] is left alone: its owner may be between creating and locking it.
STALE_MIN_AGE = 10.0


def is_utf8_path(path: str | os.PathLike) -> bool:
    """True when `path` can be passed to CasADi (encodes as UTF-8; a raw 0xfe byte does not)."""
    try:
        os.fspath(path).encode("utf-8")
    except UnicodeEncodeError:
        return False
    return True


def printable_path(path: str | os.PathLike) -> str:
    """`path` for a message: bytes that are not UTF-8 shown as `\\xfe`."""
    return os.fsencode(path).decode("utf-8", errors="backslashreplace")


def safe_temp_root() -> Path:
    """A writable system temporary folder whose path is UTF-8: `tempfile.gettempdir()`, else `/tmp`.

    Raises:
        StsoptError: neither is usable (set TMPDIR to a writable folder with a plain name).
    """
    for candidate in (tempfile.gettempdir(), "/tmp"):
        if is_utf8_path(candidate) and os.path.isdir(candidate) and os.access(candidate, os.W_OK | os.X_OK):
            return Path(candidate)
    raise StsoptError(f"temporary folder {printable_path(tempfile.gettempdir())}: not writable or not a UTF-8 path; "
                      f"set TMPDIR to a writable folder with a plain name")


def generate_c(generator, folder: Path) -> list[str]:
    """Write the files of a `casadi.CodeGenerator` into `folder`; return their names.

    CasADi writes into a private folder of `safe_temp_root()` (never the working
    folder, whatever `folder` is called); the files are then moved with Python.
    """
    with tempfile.TemporaryDirectory(prefix="stsopt-gen-", dir=safe_temp_root()) as private:
        generator.generate(private + os.sep)
        names = sorted(os.listdir(private))
        if not names:  # pragma: no cover - CasADi ignored the folder
            raise StsoptError("casadi's code generator wrote no file into its staging folder")
        for name in names:
            shutil.move(os.path.join(private, name), os.path.join(folder, name))
    return names


def _lock(fd: int) -> bool:
    """Take the exclusive flock of `fd` without waiting; False when another process holds it."""
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        return False
    return True


class OwnedFolder:
    """A new folder (`tempfile.mkdtemp`) locked by this process until `close()`; a context manager
    that removes the folder on exit.

    Attributes:
        path: the folder.
    """

    def __init__(self, parent: str | Path, prefix: str, suffix: str = ""):
        self.path = Path(tempfile.mkdtemp(prefix=prefix, suffix=suffix, dir=parent))
        self._fd: int | None = os.open(self.path, os.O_RDONLY | os.O_DIRECTORY)
        os.set_inheritable(self._fd, False)
        _lock(self._fd)  # a new inode: nobody else can hold it

    def close(self, remove: bool = True) -> None:
        """Drop the lock (and remove the folder, unless it was renamed into place)."""
        if remove:
            shutil.rmtree(self.path, ignore_errors=True)
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None

    def __enter__(self) -> "OwnedFolder":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def hold(fd: int) -> None:
    """Hold the flock of a file this process has just created and opened as `fd` (a staging file),
    for as long as the descriptor stays open: `remove_stale` then leaves it alone."""
    _lock(fd)


def create_locked_file(path: Path) -> int:
    """Create `path` (which must not exist) and hold its flock; return the open descriptor.

    The lock lasts while any process holds the descriptor (it can be handed to a
    child with `pass_fds`). Raises `FileExistsError` when `path` exists.
    """
    fd = os.open(path, os.O_CREAT | os.O_EXCL | os.O_RDWR, 0o644)
    _lock(fd)
    return fd


def is_held(path: Path, min_age: float = STALE_MIN_AGE) -> bool:
    """True while the process that made `path` (an `OwnedFolder` or a `create_locked_file`) lives.

    An entry younger than `min_age` seconds counts as held (its owner may not have locked it yet).
    """
    try:
        fd = os.open(path, os.O_RDONLY | (os.O_DIRECTORY if path.is_dir() else 0))
    except OSError:
        return False  # gone
    try:
        if time.time() - os.fstat(fd).st_mtime < min_age:
            return True
        if not _lock(fd):
            return True
        fcntl.flock(fd, fcntl.LOCK_UN)
        return False
    finally:
        os.close(fd)


def remove_stale(parent: Path, pattern: str, min_age: float = STALE_MIN_AGE) -> list[Path]:
    """Remove the entries of `parent` matching `pattern` whose owner has died; return them.

    An entry is removed only while this process holds its lock and the name still
    refers to the locked inode, so an entry of a live run is never touched.
    """
    removed = []
    try:
        candidates = list(Path(parent).glob(pattern))
    except OSError:
        return removed
    for path in candidates:
        try:
            fd = os.open(path, os.O_RDONLY | (os.O_DIRECTORY if path.is_dir() else 0))
        except OSError:
            continue
        try:
            st = os.fstat(fd)
            if time.time() - st.st_mtime < min_age or not _lock(fd):
                continue
            now = os.stat(path, follow_symlinks=False)
            if (now.st_dev, now.st_ino) != (st.st_dev, st.st_ino):
                continue  # replaced meanwhile by a new entry of the same name
            if path.is_dir() and not path.is_symlink():
                shutil.rmtree(path, ignore_errors=True)
            else:
                path.unlink(missing_ok=True)
            removed.append(path)
        except OSError:
            continue
        finally:
            os.close(fd)
    return removed
