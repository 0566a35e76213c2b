"""The solution memory: solved (values, x, multipliers) per NLP structure, to warm-start the next solve.

A "memory of motion" (Lembono et al. warm-started Crocoddyl on Talos from one): with
`solver.memory = true` (the default), every IPOPT solve of `stsopt.solve` (no `x0` or
`warm_start` given) starts from
the stored solution of the same NLP structure whose values are nearest, and a successful solve is
stored. A warm solve that fails is solved again cold and the better of the two is kept; a stored
solution is only replaced by a better one of the same values; a solution of the very same values
(distance 0) is re-used with `RESOLVE_OPTIONS`, so re-solving an NLP returns the stored optimum
(`stsopt.solver.solve`).

**Keys.** A store per NLP structure: `ManifoldNLP.function_digest` (the serialized (x, p) -> (f, g),
user terms included). An entry's *values* are the NLP's parameter vector and bounds
(`value_vector`); the nearest entry minimises the relative distance `distance`.

**Where.** `<cache>/memory/<structure>/<values hash>.npz` (the compile cache folder,
`stsopt.solver.compiled.cache_dir`), and read-only the store shipped with stsopt for the bundled
problems (`stsopt/solver/stored_solutions/`, made by `python -m stsopt.solver.ship_memory`: each problem
and variant at its own values and at a grid of zmp.delta and force.f_max, `ship_memory.GRID`; its entries
match only where CasADi serializes the NLP to the same bytes, i.e. the same CasADi version).

**Concurrency.** Entries are written whole (a held staging file, then one rename, as
`stsopt.files.write_atomic` does, without its fsync), so a reader lists and loads complete files only; a writer holds the store's lock file
(`flock`, released when the process dies) while it adds an entry and prunes the oldest beyond
`MAX_ENTRIES`. A damaged or foreign entry is skipped.
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import io
import os
import tempfile
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from stsopt.files import output_mode
from stsopt.staging import hold, remove_stale
from stsopt.nlp.builder import ManifoldNLP

#: Entries kept per NLP structure in the user's store (oldest removed first).
MAX_ENTRIES = 200
#: The store shipped for the bundled problems (read-only).
SHIPPED = Path(__file__).with_name("stored_solutions")
#: Added to |value| in `distance`, so zero values compare on an absolute scale.
VALUE_FLOOR = 1e-3


@dataclass(frozen=True)
class Entry:
    """A stored solution.

    Attributes:
        values: the NLP's parameter values and bounds it solves (`value_vector`).
        x: the decision vector.
        lam_x: bound multipliers; lam_g: constraint multipliers.
        objective: the NLP objective at x.
        source: the file it was read from.
    """

    values: np.ndarray
    x: np.ndarray
    lam_x: np.ndarray
    lam_g: np.ndarray
    objective: float
    source: Path


def value_vector(nlp: ManifoldNLP) -> np.ndarray:
    """The values that tell two NLPs of one structure apart: parameters and bounds (inf as 0)."""
    parts = [nlp.p_value, nlp.lbx, nlp.ubx, nlp.lbg, nlp.ubg]
    values = np.concatenate([np.ravel(np.asarray(v, dtype=float)) for v in parts])
    return np.where(np.isfinite(values), values, 0.0)


def distance(query: np.ndarray, values: np.ndarray) -> float:
    """Relative distance of stored `values` from `query`: || (values - query) / (|query| + VALUE_FLOOR) ||."""
    return float(np.linalg.norm((values - query) / (np.abs(query) + VALUE_FLOOR)))


def user_root() -> Path | None:
    """`<cache>/memory` of the compile cache folder; None when that cache is refused (relative, not
    UTF-8, not writable, a foreign temporary folder: `stsopt.solver.compiled.cache_problem`)."""
    from stsopt.solver.compiled import cache_dir, cache_problem

    cache = cache_dir()
    return None if cache_problem(cache) else cache / "memory"


def store_dir(nlp: ManifoldNLP, root: Path | None = None) -> Path | None:
    """The user's store of `nlp`'s structure (under the compile cache folder unless `root` is given);
    None when there is no usable cache folder."""
    root = user_root() if root is None else root
    return None if root is None else Path(root) / nlp.function_digest()[:24]


_LOADED: dict[tuple[str, int, int], Entry | None] = {}


def _file_key(path: Path) -> tuple[str, int, int] | None:
    """(name, size, mtime [ns]) of a file; None when it is gone."""
    try:
        st = path.stat()
    except OSError:
        return None
    return str(path), st.st_size, st.st_mtime_ns


def _load(path: Path, key: tuple[str, int, int] | None = None) -> Entry | None:
    """An entry file (remembered by `_file_key`); None when it is damaged or gone."""
    key = _file_key(path) if key is None else key
    if key is None:
        return None
    if key not in _LOADED:
        try:
            with np.load(path, allow_pickle=False) as data:
                entry = Entry(values=data["values"], x=data["x"], lam_x=data["lam_x"], lam_g=data["lam_g"],
                              objective=float(data["objective"]), source=path)
        except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile):
            entry = None
        _LOADED[key] = entry
    return _LOADED[key]


def entries(nlp: ManifoldNLP, root: Path | None = None, shipped: Path | None = SHIPPED) -> list[Entry]:
    """The stored solutions of `nlp`'s structure that fit its sizes (user store, then shipped)."""
    folders = [f for f in [store_dir(nlp, root)] if f is not None]
    folders += [Path(shipped) / nlp.function_digest()[:24]] if shipped else []
    n_x, n_g, n_v = nlp.x.numel(), nlp.g.numel(), len(value_vector(nlp))
    found = []
    for folder in folders:
        for entry in _folder_entries(folder):
            if (entry.x.shape == (n_x,) and entry.lam_x.shape == (n_x,) and entry.lam_g.shape == (n_g,)
                    and entry.values.shape == (n_v,) and np.all(np.isfinite(entry.x))):
                found.append(entry)
    return found


#: the loadable entries of each store folder, by the folder's (inode, mtime [ns]) when listed
_LISTED: dict[str, tuple[tuple[int, int], list[Entry]]] = {}


def _folder_entries(folder: Path) -> list[Entry]:
    """The loadable entries of one store folder, in name order.

    Listed again only when the folder changed: every entry is added, replaced or removed by a rename
    or an unlink in the folder, which sets its mtime. (Listing and checking 200 files on every solve
    cost milliseconds.)
    """
    try:
        st = os.stat(folder)
    except OSError:
        return []
    key = str(folder)
    stamp = (st.st_ino, st.st_mtime_ns)
    known = _LISTED.get(key)
    if known is not None and known[0] == stamp:
        return known[1]
    try:
        names = sorted(os.listdir(folder))
    except OSError:
        return []
    listed = {}
    for path in (folder / n for n in names if n.endswith(".npz") and not n.startswith(".")):
        file_key = _file_key(path)
        if file_key is not None:
            listed[file_key] = _load(path, file_key)
    inside = str(folder) + os.sep
    for gone in [k for k in _LOADED if k[0].startswith(inside) and k not in listed]:
        del _LOADED[gone]  # removed or replaced since: as many loaded as stored, however many solves run
    _LISTED[key] = (stamp, [e for e in listed.values() if e is not None])
    return _LISTED[key][1]


def nearest(nlp: ManifoldNLP, root: Path | None = None, shipped: Path | None = SHIPPED) -> tuple[Entry, float] | None:
    """The stored solution nearest to `nlp`'s values and its `distance`; None when there is none."""
    query = value_vector(nlp)
    found = entries(nlp, root, shipped)
    if not found:
        return None
    # `distance` to every entry at once (one loop of `distance` per entry cost 1 ms for 40 entries)
    d = np.linalg.norm((np.stack([e.values for e in found]) - query) / (np.abs(query) + VALUE_FLOOR), axis=1)
    i = int(np.argmin(d))  # the first of equally near entries
    return found[i], float(d[i])


@contextlib.contextmanager
def _locked(folder: Path):
    """Hold the store's lock file (blocking `flock`; the kernel releases it when the process dies)."""
    fd = os.open(folder / ".lock", os.O_CREAT | os.O_RDWR, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)


def _write_whole(path: Path, data: bytes) -> None:
    """Write `path` whole: a held staging file in the same folder, then one rename.

    Not fsynced (unlike `stsopt.files.write_atomic`): an entry is a start point, and one torn by a
    power loss fails to load and is skipped; a solve does not wait for the disk (9 ms measured).
    """
    fd, tmp = tempfile.mkstemp(prefix=".entry-", suffix=".tmp", dir=path.parent)
    hold(fd)
    os.fchmod(fd, output_mode())  # mkstemp creates 0600
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def remember(nlp: ManifoldNLP, x: np.ndarray, lam_x: np.ndarray, lam_g: np.ndarray, objective: float,
             root: Path | None = None, compress: bool = False) -> Path | None:
    """Store a solution of `nlp`; None when the store is not writable.

    `compress`: a zip-compressed entry (a third of the size, for the shipped store); a solve's own
    store writes it plain (faster).

    A stored solution of the same values is replaced only by one with a lower NLP objective
    (`objective`), so a warm solve that ends in a worse local optimum never displaces a better one.
    The entry is written whole under the store's lock, and the oldest entries beyond `MAX_ENTRIES`
    (and staging files of killed writers) are removed.
    """
    folder = store_dir(nlp, root)
    if folder is None:
        return None
    values = value_vector(nlp)
    buf = io.BytesIO()
    (np.savez_compressed if compress else np.savez)(buf, values=values, x=np.asarray(x, dtype=float), lam_x=np.asarray(lam_x, dtype=float),
             lam_g=np.asarray(lam_g, dtype=float), objective=np.float64(objective))
    path = folder / f"{hashlib.sha256(values.tobytes()).hexdigest()[:24]}.npz"
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with _locked(folder):
            known = _load(path) if path.exists() else None
            if known is not None and np.array_equal(known.values, values) and known.objective <= objective:
                return path  # as good or better already
            remove_stale(folder, ".entry-*.tmp")
            _write_whole(path, buf.getvalue())
            names = [e.name for e in os.scandir(folder) if e.name.endswith(".npz") and not e.name.startswith(".")]
            if len(names) > MAX_ENTRIES:
                stored = sorted((folder / n for n in names), key=lambda p: p.stat().st_mtime_ns)
                for old in stored[:-MAX_ENTRIES]:
                    old.unlink(missing_ok=True)
    except OSError:
        return None  # a store that cannot be written is a slower next solve, not an error
    return path
