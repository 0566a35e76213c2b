"""Output files: one atomic write and one check of output paths for every command.

Readers never see a partial file: `write_atomic` writes a temporary
file in the same folder, flushes it and renames it over the target. Every file
gets the same permissions (`0666` minus the umask, as `open` would give),
whatever wrote it (text, figures, CSV).
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from stsopt.errors import StsoptError


def _umask_mode() -> int:
    umask = os.umask(0)
    os.umask(umask)
    return 0o666 & ~umask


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
        raise error(f"{path}: folder {directory} does not exist"
                    + (" (it is a file)" if directory.exists() else ""))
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


def prepare_output_dir(out: str | Path, option: str = "--out") -> Path:
    """Create the output folder `out` if needed and check it is writable.

    Raises:
        StsoptError: `out` is a file, or the folder cannot be created or written.
    """
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise StsoptError(f"{option} {out}: is a file; expected a folder")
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


def check_output_file(out: str | Path, option: str = "--out") -> Path:
    """Refuse an output file path that is a folder or whose folder cannot be written, before any work."""
    out = Path(out)
    if out.is_dir():
        raise StsoptError(f"{option} {out}: is a folder; expected a file name such as {out / 'manifold.json'}")
    if not out.parent.is_dir():
        what = "is a file, not a folder" if out.parent.exists() else "does not exist"
        raise StsoptError(f"{option} {out}: folder {out.parent} {what}")
    try:
        with tempfile.TemporaryFile(dir=out.parent):
            pass
    except OSError as exc:
        raise StsoptError(f"{option} {out}: folder {out.parent} is not writable ({exc.strerror or exc})") from None
    return out
