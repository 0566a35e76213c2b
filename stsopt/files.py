"""Input and output files: one reader of text inputs, one atomic write of a file.

Every output stsopt writes is complete or not there at all, under kill -9, a full disk or two
writers at once:

- A file (`write_atomic`): written to a short-named hidden file next to the target, flushed and
  renamed over it. Targets that are not regular files (devices, FIFOs, sockets, symlinks to them,
  `/dev/null`, `/proc/self/fd/1`) and names longer than the file system allows are refused with
  one line (`output_file_target`, `check_output_file`: before any work).
- A folder: `stsopt.folders` (staged, locked, switched in whole, repaired after a kill).

Every file gets the same permissions (`0666` minus the umask, as `open` would give),
whatever wrote it (text, figures, CSV); `output_mode` gives that mode.
`read_text` refuses folders, binary and non-UTF-8 files with one line.
"""

from __future__ import annotations

import errno
import hashlib
import os
import signal
import stat
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path

from stsopt.errors import StsoptError
from stsopt.staging import hold, remove_stale


def _current_umask() -> int:
    """The process's umask, read without changing it (Linux: /proc/self/status). Elsewhere it is set
    to 0 and back at once, which another thread creating a file at that instant would get."""
    try:
        with open("/proc/self/status", encoding="ascii", errors="replace") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    umask = os.umask(0)
    os.umask(umask)
    return umask


def _umask_mode() -> int:
    return 0o666 & ~_current_umask()


def output_mode(executable: bool = False) -> int:
    """The permissions of every file stsopt writes: `0666` minus the umask (`0777` for a shared library)."""
    mode = _umask_mode()
    return mode | ((mode & 0o444) >> 2) if executable else mode


def read_text(path: str | Path, what: str, error: type[StsoptError] = StsoptError,
              missing: str | None = None) -> str:
    """The contents of the UTF-8 text file `path`; one-line `error` otherwise.

    Args:
        what: what the file should be, for the messages (e.g. "manifold artifact").
        missing: the message when the file does not exist (default: "no such file").

    Raises:
        error: missing, a folder, unreadable, binary (NUL bytes) or not UTF-8.
    """
    path = Path(path)
    if path.is_dir():
        raise error(f"{path}: is a folder; expected a {what} file")
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise error(missing or f"{path}: no such file (expected a {what})") from None
    except OSError as exc:
        raise error(f"{path}: cannot read the {what} ({exc.strerror or exc})") from None
    if b"\0" in data:
        raise error(f"{path}: is a binary file, not a {what} (expected UTF-8 text)")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise error(f"{path}: not UTF-8 text (invalid byte at offset {exc.start}); a {what} is a UTF-8 "
                    f"text file") from None

def read_json_document(path: str | Path, what: str, fmt: str, version: int,
                       error: type[StsoptError] = StsoptError, missing: str | None = None) -> dict:
    """The JSON object in `path` whose `format` is `fmt` and `format_version` is `version`.

    One-line `error` for an unreadable, truncated or too deeply nested file, another format or
    another version (`what` names the kind of file, e.g. "manifold artifact").
    """
    import json

    path = Path(path)
    text = read_text(path, what, error=error, missing=missing)
    try:
        document = json.loads(text)
    except json.JSONDecodeError as exc:
        raise error(f"{path}: cannot read: truncated or corrupt {what} (invalid JSON: {exc.msg} "
                    f"at line {exc.lineno})") from None
    except RecursionError:
        raise error(f"{path}: not an stsopt {what} (JSON nested too deeply)") from None
    if not isinstance(document, dict) or document.get("format") != fmt:
        raise error(f"{path}: not an stsopt {what} (expected format {fmt!r})")
    if document.get("format_version") != version:
        raise error(f"{path}: {what} format version {document.get('format_version')!r}, "
                    f"this stsopt reads version {version}")
    return document


def file_in_the_way(path: Path) -> Path | None:
    """The first part of `path`'s folders that exists and is not a folder, if any."""
    for parent in reversed(path.parents):
        if parent.exists() and not parent.is_dir():
            return parent
        if not parent.exists():
            return None
    return None


def _missing_folder(path: Path, option: str) -> str:
    blocker = file_in_the_way(path)
    if blocker is not None:
        return f"{option} {path}: folder {blocker} is a file, not a folder"
    return f"{option} {path}: folder {path.parent} does not exist"


def _same_path(a: Path, b: Path) -> bool:
    try:
        if a.exists() and b.exists():
            return os.path.samefile(a, b)
        return a.resolve() == b.resolve()
    except OSError:
        return False


def check_not_an_input(out: str | Path, inputs, option: str = "--out") -> None:
    """Refuse an output path that is one of `inputs` or, for a folder, holds one of them.

    Raises:
        StsoptError: `out` would overwrite or replace an input file.
    """
    out = Path(out)
    for given in inputs or ():
        if given is None:
            continue
        given = Path(given)
        if _same_path(out, given):
            raise StsoptError(f"{option} {out}: is also an input of this command; choose another output path")

# Output files -------------------------------------------------------------------------
#: Test-only fault injection: with `STSOPT_FAULT=<point>` a process kills itself (SIGKILL) when it reaches
#: that point of an output switch, one of `FAULT_POINTS`. Never set outside the tests.
FAULT_ENV = "STSOPT_FAULT"
FAULT_POINTS = ("file-staged", "folder-staged", "folder-between-renames", "folder-switched")
#: Test-only hook `switch_hook(point, paths)`, called at each of `FAULT_POINTS` (None: nothing is called).
switch_hook: Callable[[str, dict], None] | None = None
#: Errors of a full disk or quota: the messages name the output and say so.
FULL_DISK_ERRNOS = (errno.ENOSPC, errno.EDQUOT, errno.EFBIG)


def fault_point(point: str, **paths) -> None:
    """The fault-injection point `point` (see `FAULT_ENV` and `switch_hook`); nothing in normal use."""
    if switch_hook is not None:
        switch_hook(point, paths)
    if os.environ.get(FAULT_ENV) == point:
        sys.stderr.write(f"stsopt: test fault at {point}: SIGKILL\n")
        sys.stderr.flush()
        os.kill(os.getpid(), signal.SIGKILL)


def sibling_key(name: str) -> str:
    """16 hex digits naming the hidden siblings (staging, lock) of the output `name`, whatever its length."""
    return hashlib.sha256(os.fsencode(name)).hexdigest()[:16]


def _kind(mode: int) -> str:
    """What a non-regular file is, for messages."""
    for test, name in ((stat.S_ISCHR, "character device"), (stat.S_ISBLK, "block device"),
                       (stat.S_ISFIFO, "FIFO (named pipe)"), (stat.S_ISSOCK, "socket"), (stat.S_ISDIR, "folder")):
        if test(mode):
            return name
    return "special file"


def output_file_target(path: str | Path, label: str | None = None,
                       error: type[StsoptError] = StsoptError) -> Path:
    """The regular file that writing the output `path` replaces: `path`, or the file its symlink points to.

    Raises:
        error: `path` is a folder, a device node, a FIFO, a socket, a dangling symlink or a symlink to one
            of those (e.g. `/dev/null`, `/proc/self/fd/1`), or its name is longer than the file system allows.
    """
    path = Path(path)
    label = label or str(path)
    check_name_length(path, label, error)
    try:
        st = os.lstat(path)
    except (FileNotFoundError, NotADirectoryError):  # the caller names a missing folder or a file in the way
        return path
    except OSError as exc:
        raise error(f"{label}: cannot be used as an output ({exc.strerror or exc})") from None
    if stat.S_ISREG(st.st_mode):
        return path
    if stat.S_ISDIR(st.st_mode):
        raise error(f"{label}: is a folder; expected a file name")
    if not stat.S_ISLNK(st.st_mode):
        raise error(f"{label}: is a {_kind(st.st_mode)}, not a regular file; refusing to replace it "
                    f"(choose a new file name)")
    special = _link_into_proc_or_dev(path)
    if special is not None:
        what = f"lies in /{Path(os.path.abspath(path)).parts[1]}" if special == os.path.abspath(path) else \
            f"is a symbolic link to {special}"
        raise error(f"{label}: {what} (a device or a process's file descriptor, such as stdout); refusing to "
                    f"replace it (expected a regular file or a new file name)")
    try:
        followed = os.stat(path)
    except OSError:
        raise error(f"{label}: is a symbolic link to {os.readlink(path)}, which does not exist; expected a "
                    f"regular file or a new file name") from None
    if not stat.S_ISREG(followed.st_mode):
        raise error(f"{label}: is a symbolic link to {os.readlink(path)}, a {_kind(followed.st_mode)}; refusing "
                    f"to replace it (expected a regular file or a new file name)")
    return Path(os.path.realpath(path))  # the link stays; the file it points to is replaced


def _link_into_proc_or_dev(path: Path) -> str | None:
    """The first link target in `path`'s symlink chain inside /proc or /dev (e.g. /proc/self/fd/1), if any."""
    current = Path(os.path.abspath(path))
    for _ in range(40):  # the kernel's own limit of link hops
        if current.parts[1:2] in (("proc",), ("dev",)):
            return str(current)
        if not current.is_symlink():
            return None
        link = os.readlink(current)
        current = Path(os.path.abspath(current.parent / link))
        if current.parts[1:2] in (("proc",), ("dev",)):
            return link
    return None


def check_name_length(path: Path, label: str, error: type[StsoptError]) -> None:
    """Refuse a file name longer than the file system's NAME_MAX (before any work)."""
    size = len(os.fsencode(path.name))
    folder = path.parent if str(path.parent) else Path(".")
    try:
        limit = os.pathconf(folder, "PC_NAME_MAX")
    except (OSError, ValueError):
        limit = 255
    if size > limit:
        raise error(f"{label}: the file name is {size} bytes long; the file system allows at most {limit} "
                    f"(choose a shorter name)")


def fsync_folder(directory: Path) -> None:
    """Make the renames in `directory` durable (best effort)."""
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def write_atomic(path: str | Path, data: str | bytes, error: type[StsoptError] = StsoptError) -> Path:
    """Write `data` (text as UTF-8, or bytes) to `path` atomically: complete or not there at all.

    The data goes to a short-named hidden file next to the target (`.stsopt-<16 hex>.*.tmp`, held with flock while it is written, so any
    name the file system allows works), is flushed and renamed over the target. A symlink to a regular file
    is followed (the file it points to is replaced). Staging files of killed writers are removed.

    Raises:
        error: the folder does not exist or is not writable, `path` is not a regular file (a folder,
            device, FIFO, socket, or a symlink to one), the name is too long, or the disk is full
            (the message names `path`).
    """
    path = Path(path)
    target = output_file_target(path, error=error)
    directory = target.parent if str(target.parent) else Path(".")
    if not directory.is_dir():
        blocker = file_in_the_way(target)
        raise error(f"{path}: folder {blocker} is a file, not a folder" if blocker is not None
                    else f"{path}: folder {directory} does not exist")
    key = sibling_key(target.name)
    remove_stale(directory, f".stsopt-{key}.*.tmp")  # of killed writers: their locks are gone
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".stsopt-{key}.", suffix=".tmp", dir=directory)
    except OSError as exc:
        raise error(f"{path}: cannot write here ({exc.strerror or exc})") from None
    hold(fd)  # held until the file is renamed or removed (`stsopt.staging`)
    try:
        with os.fdopen(fd, "wb") as fh:  # open (and so locked) until the rename
            fh.write(data.encode("utf-8") if isinstance(data, str) else data)
            fh.flush()
            os.fsync(fh.fileno())
            os.chmod(tmp, _umask_mode())  # mkstemp creates 0600
            fault_point("file-staged", tmp=tmp, target=target)
            output_file_target(target, str(path), error)  # again: nothing special may have appeared there
            os.replace(tmp, target)
    except OSError as exc:
        Path(tmp).unlink(missing_ok=True)
        full = " (disk full)" if exc.errno in FULL_DISK_ERRNOS else ""
        raise error(f"{path}: cannot write{full}: {exc.strerror or exc}; the file was left as it was") from None
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    fsync_folder(directory)
    return path


def file_sha256(path: str | Path) -> str:
    """SHA-256 (hex) of the file `path`, read in 1 MiB blocks."""
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def new_figure(nrows: int = 1, ncols: int = 1, *, figsize=None, layout=None, **subplots):
    """`(figure, axes)` as `plt.subplots` gives them, but outside pyplot: no backend is chosen and
    nothing is registered, so a caller's session (a Jupyter notebook's inline plots) is left alone."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize, layout=layout)
    return fig, fig.subplots(nrows, ncols, **subplots)


def save_figure(fig, path: str | Path, dpi: int = 150) -> Path:
    """Save a Matplotlib figure as PNG with `write_atomic` (and release it, if it is pyplot's)."""
    import io

    buffer = io.BytesIO()
    try:
        fig.savefig(buffer, format="png", dpi=dpi)
    finally:
        if getattr(fig.canvas, "manager", None) is not None:
            import matplotlib.pyplot as plt

            plt.close(fig)
    return write_atomic(path, buffer.getvalue())


def prepare_output_dir(out: str | Path, option: str = "--out", inputs=()) -> Path:
    """Create the folder `out` if needed and check it is writable (for folders inside an `output_folder`
    staging folder, and `stsopt bench`; a command's own `--out DIR` goes through `output_folder`).

    Args:
        inputs: the command's input files; `out` may be none of them.

    Raises:
        StsoptError: `out` is a file or an input, a part of its path is a file, or the folder
            cannot be created or written.
    """
    out = Path(out)
    check_not_an_input(out, inputs, option)
    if out.exists() and not out.is_dir():
        raise StsoptError(f"{option} {out}: is a file; expected a folder")
    blocker = file_in_the_way(out)
    if blocker is not None:
        raise StsoptError(f"{option} {out}: cannot create the folder: {blocker} is a file, not a folder")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise StsoptError(f"{option} {out}: cannot create the folder ({exc.strerror or exc})") from None
    try:
        with tempfile.TemporaryFile(dir=out):
            pass
    except OSError as exc:
        raise StsoptError(f"{option} {out}: output folder is not writable ({exc.strerror or exc})") from None
    return out


# Output folders -----------------------------------------------------------------------
def check_output_file(out: str | Path, option: str = "--out", inputs=()) -> Path:
    """Refuse an output file path that is a folder, an input, not a regular file (device, FIFO,
    socket, a symlink to one), too long a name, or whose folder cannot be written, before any work.

    Args:
        inputs: the command's input files; `out` may be none of them.
    """
    out = Path(out)
    check_name_length(out, f"{option} {out}", StsoptError)
    check_not_an_input(out, inputs, option)
    if out.is_dir():
        raise StsoptError(f"{option} {out}: is a folder; expected a file name such as {out / 'manifold.json'}")
    target = output_file_target(out, f"{option} {out}")
    if not target.parent.is_dir():
        raise StsoptError(_missing_folder(out, option))
    try:
        with tempfile.TemporaryFile(dir=target.parent):
            pass
    except OSError as exc:
        raise StsoptError(f"{option} {out}: folder {target.parent} is not writable ({exc.strerror or exc})") from None
    return out
