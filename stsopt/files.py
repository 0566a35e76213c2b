"""Input and output files: one reader of text inputs, one atomic write, one check of output paths.

Readers never see a partial file: `write_atomic` writes a temporary
file in the same folder, flushes it and renames it over the target. Every file
gets the same permissions (`0666` minus the umask, as `open` would give),
whatever wrote it (text, figures, CSV); `output_mode` gives that mode.
`read_text` refuses folders, binary and non-UTF-8 files with one line.
`check_output_file` and `prepare_output_dir` refuse an output that is one of the
command's inputs, and name the path part that is a file when a folder is expected.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from pathlib import Path

from stsopt.errors import StsoptError


def _umask_mode() -> int:
    umask = os.umask(0)
    os.umask(umask)
    return 0o666 & ~umask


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


def _file_in_the_way(path: Path) -> Path | None:
    """The first part of `path`'s folders that exists and is not a folder, if any."""
    for parent in reversed(path.parents):
        if parent.exists() and not parent.is_dir():
            return parent
        if not parent.exists():
            return None
    return None


def _missing_folder(path: Path, option: str) -> str:
    blocker = _file_in_the_way(path)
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

def write_atomic(path: str | Path, data: str | bytes, error: type[StsoptError] = StsoptError) -> Path:
    """Write `data` (text as UTF-8, or bytes) to `path` atomically.

    Raises:
        error: the folder does not exist or is not writable, or `path` is a folder.
    """
    path = Path(path)
    directory = path.parent if str(path.parent) else Path(".")
    if path.is_dir():
        raise error(f"{path}: is a folder; expected a file name")
    if not directory.is_dir():
        blocker = _file_in_the_way(path)
        raise error(f"{path}: folder {blocker} is a file, not a folder" if blocker is not None
                    else f"{path}: folder {directory} does not exist")
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=directory)
    except OSError as exc:
        raise error(f"{path}: cannot write here ({exc.strerror})") from None
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data.encode("utf-8") if isinstance(data, str) else data)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, _umask_mode())  # mkstemp creates 0600
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    try:  # make the rename durable
        dir_fd = os.open(directory, os.O_RDONLY)
        try:
            os.fsync(dir_fd)
        finally:
            os.close(dir_fd)
    except OSError:
        pass
    return path


def save_figure(fig, path: str | Path, dpi: int = 150) -> Path:
    """Save a Matplotlib figure as PNG with `write_atomic` and close it."""
    import io

    import matplotlib.pyplot as plt

    buffer = io.BytesIO()
    try:
        fig.savefig(buffer, format="png", dpi=dpi)
    finally:
        plt.close(fig)
    return write_atomic(path, buffer.getvalue())


def prepare_output_dir(out: str | Path, option: str = "--out", inputs=()) -> Path:
    """Create the output folder `out` if needed and check it is writable.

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
    blocker = _file_in_the_way(out)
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


@contextlib.contextmanager
def output_folder(out: str | Path, option: str = "--out", inputs=()):
    """`prepare_output_dir` for the length of a command: a folder this created is removed again
    if the command fails, so a failure leaves no empty or partial output folder.

    Yields:
        The folder (a `Path`).
    """
    out = Path(out)
    created = [p for p in (out, *out.parents) if not p.exists()]
    prepare_output_dir(out, option, inputs)
    try:
        yield out
    except BaseException:
        if created:
            shutil.rmtree(created[-1], ignore_errors=True)
        raise


def check_output_file(out: str | Path, option: str = "--out", inputs=()) -> Path:
    """Refuse an output file path that is a folder or an input, or whose folder cannot be
    written, before any work.

    Args:
        inputs: the command's input files; `out` may be none of them.
    """
    out = Path(out)
    check_not_an_input(out, inputs, option)
    if out.is_dir():
        raise StsoptError(f"{option} {out}: is a folder; expected a file name such as {out / 'manifold.json'}")
    if not out.parent.is_dir():
        raise StsoptError(_missing_folder(out, option))
    try:
        with tempfile.TemporaryFile(dir=out.parent):
            pass
    except OSError as exc:
        raise StsoptError(f"{option} {out}: folder {out.parent} is not writable ({exc.strerror or exc})") from None
    return out
