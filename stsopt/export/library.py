"""The compiled library of an export folder, called from Python through ctypes.

`load_exported(folder)` reads `export.json` and loads `lib<base>.so`; each
exported function becomes an `ExportedFunction` with CasADi's calling
convention, and `ExportedManifold.casadi(name)` gives it as a
`casadi.external` for use in CasADi expressions and solvers.

Before `dlopen`, the library is checked to be a whole ELF file
(`elf_damage`): a truncated library would crash the process with SIGBUS
when its missing pages are touched. (Its SHA-256 in `export.json` is not
required to match: the README's build line rebuilds it in place.) A library
whose path is not UTF-8 is loaded from a private copy, so that
`casadi.external` can be given its path.
"""

from __future__ import annotations

import atexit
import ctypes
import hashlib
import shutil
import struct
import tempfile
import threading
from collections.abc import Sequence
from pathlib import Path

import casadi as ca
import numpy as np

from stsopt.errors import ArtifactError
from stsopt.export.format import EXPORT_FORMAT, EXPORT_FORMAT_VERSION, FUNCTIONS, METADATA, EvaluationError
from stsopt.staging import is_utf8_path, safe_temp_root

_LOADED: dict[str, tuple[str, str]] = {}  # library path -> (content hash, path actually loaded)
_LOADED_LOCK = threading.Lock()


def _load_library_path(path: Path) -> str:
    """Path to dlopen for `path`, a private copy if another build was loaded from that path or `path`
    is not UTF-8; `ArtifactError` when the file is not a whole ELF library.

    `dlopen` returns an already loaded library when the path matches, so a
    rebuilt export in the same folder would otherwise keep running the old code.
    """
    key = str(path.resolve())
    data = path.read_bytes()
    damage = elf_damage(data)
    if damage:
        raise ArtifactError(f"{path}: the library is damaged ({damage}); rebuild it with the README's build line "
                            f"or export again")
    digest = hashlib.sha256(data).hexdigest()
    with _LOADED_LOCK:
        known = _LOADED.get(key)
        if known is None and is_utf8_path(key):
            _LOADED[key] = (digest, key)
            return key
        if known is None:  # casadi.external cannot be given this path
            known = ("", "")
        if known[0] == digest:
            return known[1]
        copy = _private_copy_dir() / digest[:16] / path.name
        if not copy.exists():
            copy.parent.mkdir(exist_ok=True)
            copy.write_bytes(data)  # the bytes checked above
            shutil.copymode(path, copy)
        _LOADED[key] = (digest, str(copy))
        return str(copy)


_COPY_DIR: list[Path] = []


def _private_copy_dir() -> Path:
    """A temporary folder of this process for library copies, removed at exit."""
    if not _COPY_DIR:
        folder = Path(tempfile.mkdtemp(prefix="stsopt-export-", dir=safe_temp_root()))
        atexit.register(shutil.rmtree, folder, True)  # the loaded copies stay mapped
        _COPY_DIR.append(folder)
    return _COPY_DIR[0]


def elf_damage(data: bytes) -> str:
    """Empty string when `data` is a whole ELF file (every segment and the section table inside it),
    else what is wrong; only the sizes are checked, not the code."""
    if len(data) < 64 or data[:4] != b"\x7fELF" or data[4] not in (1, 2) or data[5] not in (1, 2):
        return "not an ELF shared library"
    wide, order = data[4] == 2, "<" if data[5] == 1 else ">"
    if wide:
        phoff, shoff = struct.unpack_from(order + "QQ", data, 32)
        phentsize, phnum, shentsize, shnum = struct.unpack_from(order + "HHHH", data, 54)
    else:
        phoff, shoff = struct.unpack_from(order + "II", data, 28)
        phentsize, phnum, shentsize, shnum = struct.unpack_from(order + "HHHH", data, 42)
    size = len(data)
    if phoff + phentsize * phnum > size or shoff + shentsize * shnum > size:
        return f"truncated: {size} bytes, its tables end beyond"
    word, at_offset, at_filesz = ("Q", 8, 32) if wide else ("I", 4, 16)  # fields of a program header
    for k in range(phnum):
        at = phoff + k * phentsize
        (offset,) = struct.unpack_from(order + word, data, at + at_offset)
        (filesz,) = struct.unpack_from(order + word, data, at + at_filesz)
        if offset + filesz > size:
            return f"truncated: {size} bytes, a segment ends at byte {offset + filesz}"
    return ""


class ExportedFunction:
    """One compiled function, called through ctypes with CasADi's calling convention.

    Calling it evaluates the C code. A scalar input may be an array (then
    every input is broadcast and the function evaluated once per entry); a
    vector input may be an (N, size) array. Non-zero statuses raise
    `EvaluationError`. `raw` exposes the status and lets the
    caller provide the output buffers (to see that they stay untouched).

    Calls are serialised by a lock (the scratch buffers are shared).
    """

    def __init__(self, lib: ctypes.CDLL, spec: dict, library_path: str):
        self.key = spec["key"]
        self.name = spec["c_name"]
        self.library_path = library_path
        self.inputs = spec["inputs"]
        self.outputs = spec["outputs"]
        self._fn = getattr(lib, self.name)
        self._fn.restype = ctypes.c_int
        self._fn.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_int]
        work = getattr(lib, f"{self.name}_work")
        work.restype = ctypes.c_int
        sizes = [ctypes.c_longlong(0) for _ in range(4)]
        work(*[ctypes.byref(v) for v in sizes])
        sz_arg, sz_res, sz_iw, sz_w = (max(int(v.value), 1) for v in sizes)
        self._in = [np.zeros(max(i["size"], 1)) for i in self.inputs]
        self._out = [np.zeros(max(o["size"], 1)) for o in self.outputs]
        self._arg = (ctypes.c_void_p * max(sz_arg, len(self._in)))(*[a.ctypes.data for a in self._in])
        self._res = (ctypes.c_void_p * max(sz_res, len(self._out)))(*[o.ctypes.data for o in self._out])
        self._iw = (ctypes.c_longlong * sz_iw)()
        self._w = (ctypes.c_double * sz_w)()
        self._args = (ctypes.addressof(self._arg), ctypes.addressof(self._res),
                      ctypes.addressof(self._iw), ctypes.addressof(self._w), 0)
        self._lock = threading.Lock()
        # fast path for one plain number in (s or f): no array handling per call
        self._scalar_in = len(self.inputs) == 1 and self.inputs[0]["size"] == 1 and len(self.outputs) == 1
        self._scalar_out = self.outputs[0]["size"] == 1 and len(self.outputs) == 1

    def __repr__(self) -> str:
        ins = ", ".join(f"{i['name']}[{i['size']}]" for i in self.inputs)
        outs = ", ".join(f"{o['name']}[{o['size']}]" for o in self.outputs)
        return f"<exported {self.name}({ins}) -> {outs}>"

    def _shape_out(self, k: int, flat: np.ndarray):
        rows, cols = self.outputs[k]["shape"]
        if rows * cols == 1:
            return float(flat[0])
        if cols == 1:
            return flat.copy()
        return flat.reshape((cols, rows)).T.copy()  # CasADi is column-major

    def _evaluate(self, values: list[np.ndarray]) -> tuple[int, list[np.ndarray]]:
        with self._lock:
            for buf, v in zip(self._in, values):
                buf[: v.size] = v
            status = self._fn(*self._args)
            return status, [o.copy() for o in self._out]

    def raw(self, *args, out: Sequence[np.ndarray] | None = None) -> int:
        """Call the C function once on these inputs; return its status.

        Args:
            args: one value per input (flat sizes as in `inputs`).
            out: float64 C-contiguous output arrays the C code writes into
                directly (default: scratch arrays, discarded).
        """
        values = self._check_inputs(args, batch=False)
        buffers = list(out) if out is not None else [np.zeros(max(o["size"], 1)) for o in self.outputs]
        for b, o in zip(buffers, self.outputs):
            if b.dtype != np.float64 or not b.flags.c_contiguous or b.size < o["size"]:
                raise ValueError(f"{self.name}: output {o['name']} needs a float64 contiguous array of "
                                 f"{o['size']} values")
        inputs = [np.ascontiguousarray(v, dtype=float) for v in values]
        arg = (ctypes.c_void_p * len(self._arg))(*[a.ctypes.data for a in inputs])
        res = (ctypes.c_void_p * len(self._res))(*[b.ctypes.data for b in buffers])
        return int(self._fn(ctypes.addressof(arg), ctypes.addressof(res), self._args[2], self._args[3], 0))

    def _scalar_batch(self, values: np.ndarray) -> np.ndarray:
        size = self.outputs[0]["size"]
        result = np.empty((len(values), size))
        buf_in, buf_out, fn, fargs = self._in[0], self._out[0], self._fn, self._args
        with self._lock:
            for n, v in enumerate(values.tolist()):
                buf_in[0] = v
                status = fn(*fargs)
                if status:
                    raise EvaluationError(f"{self.name} (entry {n})", status)
                result[n] = buf_out[:size]
        if size == 1:
            return result[:, 0]
        rows, cols = self.outputs[0]["shape"]
        return result if cols == 1 else result.reshape(len(values), cols, rows).transpose(0, 2, 1)

    def _check_inputs(self, args, batch: bool):
        if len(args) != len(self.inputs):
            names = ", ".join(i["name"] for i in self.inputs)
            raise TypeError(f"{self.name}() takes {len(self.inputs)} inputs ({names}), got {len(args)}")
        values = []
        for a, spec in zip(args, self.inputs):
            v = np.asarray(a, dtype=float)
            if not batch and v.size != spec["size"]:
                raise ValueError(f"{self.name}: input {spec['name']} has {v.size} values, expected {spec['size']}")
            values.append(v)
        return values

    def __call__(self, *args):
        if self._scalar_in and len(args) == 1 and isinstance(args[0], (float, int)):
            with self._lock:
                self._in[0][0] = args[0]
                status = self._fn(*self._args)
                if status:
                    raise EvaluationError(self.name, status)
                return float(self._out[0][0]) if self._scalar_out else self._out[0].copy()
        values = self._check_inputs(args, batch=True)
        if self._scalar_in and values[0].ndim == 1:  # many s (or f) values: one tight loop
            return self._scalar_batch(values[0])
        count = None
        flat = []
        for v, spec in zip(values, self.inputs):
            size = spec["size"]
            if v.size == size and (size > 1 or v.ndim == 0):
                flat.append(None)
                continue
            if size == 1:
                rows = v.reshape(-1, 1)
            elif v.ndim >= 2 and v.shape[-1] == size:
                rows = v.reshape(-1, size)
            else:
                raise ValueError(f"{self.name}: input {spec['name']} has shape {v.shape}, expected "
                                 f"({size},) or (N, {size})")
            if count is not None and len(rows) != count:
                raise ValueError(f"{self.name}: batched inputs have different lengths ({count} and {len(rows)})")
            count = len(rows)
            flat.append(rows)
        if count is None:  # one evaluation
            status, outs = self._evaluate([v.ravel() for v in values])
            if status:
                raise EvaluationError(self.name, status)
            results = [self._shape_out(k, o) for k, o in enumerate(outs)]
            return results[0] if len(results) == 1 else tuple(results)
        columns: list[list] = [[] for _ in self.outputs]
        for n in range(count):
            row = [v.ravel() if r is None else r[n] for v, r in zip(values, flat)]
            status, outs = self._evaluate(row)
            if status:
                raise EvaluationError(f"{self.name} (entry {n})", status)
            for k, o in enumerate(outs):
                columns[k].append(self._shape_out(k, o))
        results = [np.array(c) for c in columns]
        return results[0] if len(results) == 1 else tuple(results)


class ExportedManifold:
    """The functions of an export folder, backed by its compiled library.

    Attributes:
        path: the export folder.
        metadata: the contents of `export.json`.
        q_of_s, active_of_s, dq_ds, s_of_f, zmp_static, com, hands:
            `ExportedFunction` callables.
    """

    def __init__(self, path: str | Path, metadata: dict | None = None):
        self.path = Path(path)
        if metadata is None:
            metadata = read_metadata(self.path)
        self.metadata = metadata
        lib_file = self.path / metadata["library"]
        if not lib_file.is_file():
            raise ArtifactError(f"{self.path}: library {metadata['library']} is missing (export it again)")
        try:
            self.library_path = _load_library_path(lib_file)
        except OSError as exc:
            raise ArtifactError(f"{lib_file}: cannot read the library ({exc.strerror or exc})") from None
        try:
            self._lib = ctypes.CDLL(self.library_path)
        except OSError as exc:
            raise ArtifactError(f"{lib_file}: cannot load the library ({exc})") from None
        self.functions: dict[str, ExportedFunction] = {}
        for spec in metadata["functions"]:
            try:
                self.functions[spec["key"]] = ExportedFunction(self._lib, spec, self.library_path)
            except AttributeError:
                raise ArtifactError(f"{lib_file}: has no function {spec['c_name']} (export it again)") from None
        for key, fn in self.functions.items():
            setattr(self, key, fn)

    @property
    def prefix(self) -> str:
        return self.metadata["prefix"]

    @property
    def q_names(self) -> list[str]:
        return list(self.metadata["q_names"])

    @property
    def joint_names(self) -> list[str]:
        return list(self.metadata["joint_names"])

    @property
    def f_max(self) -> float:
        return float(self.metadata["f_max"])

    def casadi(self, key: str) -> ca.Function:
        """The function as a `casadi.external` (usable in CasADi expressions and solvers)."""
        if key not in self.functions:
            raise KeyError(f"{key!r}: not an exported function ({', '.join(self.functions)})")
        return ca.external(self.functions[key].name, self.library_path)

    def __repr__(self) -> str:
        return f"<ExportedManifold {self.path} ({', '.join(self.functions)})>"


def read_metadata(path: Path) -> dict:
    """The checked contents of `path/export.json`.

    Raises:
        ArtifactError: `path` is no folder, no metadata file, unreadable, binary or not UTF-8,
            not an export of this format version, or a field the loader needs is missing or
            malformed (the field is named).
    """
    from stsopt.files import read_json_document

    path = Path(path)
    if not path.is_dir():
        raise ArtifactError(f"{path}: " + ("is a file; expected an export folder" if path.exists()
                                           else "no such export folder"))
    meta = path / METADATA
    if not meta.exists():
        raise ArtifactError(f"{path}: no {METADATA}; not an stsopt export folder")
    data = read_json_document(meta, "export", EXPORT_FORMAT, EXPORT_FORMAT_VERSION, error=ArtifactError)
    _check_metadata(data, meta)
    return data


def _check_metadata(data: dict, meta: Path) -> None:
    def fail(field: str, expected: str):
        raise ArtifactError(f"{meta}: field {field} is missing or malformed (expected {expected}); export again")

    def is_size(v) -> bool:
        return isinstance(v, int) and not isinstance(v, bool) and 0 <= v < 1_000_000

    library = data.get("library")
    if not isinstance(library, str) or not library or "/" in library or library in (".", ".."):
        fail("library", "a file name in the folder")
    for key in ("prefix",):
        if not isinstance(data.get(key), str):
            fail(key, "a string")
    for key in ("q_names", "joint_names"):
        if not isinstance(data.get(key), list) or not all(isinstance(v, str) for v in data[key]):
            fail(key, "a list of names")
    if not is_size(data.get("nq")):
        fail("nq", "an integer")
    f_max = data.get("f_max")
    if not isinstance(f_max, (int, float)) or isinstance(f_max, bool) or not f_max > 0 or f_max == float("inf"):
        fail("f_max", "a force > 0")
    functions = data.get("functions")
    if not isinstance(functions, list) or not functions:
        fail("functions", "a list of the exported functions")
    for i, spec in enumerate(functions):
        where = f"functions[{i}]"
        if not isinstance(spec, dict):
            fail(where, "a table")
        if spec.get("key") not in FUNCTIONS:
            fail(f"{where}.key", "one of " + ", ".join(FUNCTIONS))
        if not isinstance(spec.get("c_name"), str) or not spec["c_name"].isidentifier():
            fail(f"{where}.c_name", "a C name")
        for io in ("inputs", "outputs"):
            entries = spec.get(io)
            if not isinstance(entries, list) or (io == "outputs" and not entries):
                fail(f"{where}.{io}", "a list of {name, size, shape}")
            for j, entry in enumerate(entries):
                shape = entry.get("shape") if isinstance(entry, dict) else None
                if not (isinstance(entry, dict) and isinstance(entry.get("name"), str) and is_size(entry.get("size"))
                        and isinstance(shape, list) and len(shape) == 2 and all(is_size(v) for v in shape)
                        and shape[0] * shape[1] == entry["size"]):
                    fail(f"{where}.{io}[{j}]", "{name, size, shape} with size = rows x cols")


def load_exported(path: str | Path) -> ExportedManifold:
    """Load an export folder written by `export_manifold`.

    Returns:
        An `ExportedManifold` whose `q_of_s`, `active_of_s`,
        `dq_ds`, `s_of_f`, `zmp_static`, `com` and `hands` call the
        compiled library (ctypes); `.casadi(name)` gives `casadi.external`.

    Raises:
        ArtifactError: not a folder, not an export folder, malformed `export.json`, or its
            library is missing, not a shared library, or lacks a listed function.
    """
    return ExportedManifold(path)
