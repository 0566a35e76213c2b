"""Export of a manifold as C code, a header and a shared library; loading it back.

- `stsopt.export.format`: the exported functions, return statuses, metadata format, errors.
- `stsopt.export.symbolic`: the functions as CasADi expressions (root placement, quaternion).
- `stsopt.export.codegen`: flags and prefix, the staging folder, C generation, the compiler.
- `stsopt.export.c_templates`: the checked C wrapper layer, the example and the README.
- `stsopt.export.library`: the compiled library called from Python (ctypes), `load_exported`.
- `stsopt.export.export`: `export_manifold`, which ties them together and checks the result.
"""

from stsopt.export.codegen import DEFAULT_CFLAGS, LIBRARY_FLAGS, normalise_prefix, parse_cflags
from stsopt.export.export import SELF_CHECK_TOLERANCE, ExportResult, check_against_toolkit, export_manifold
from stsopt.export.format import (EXPORT_FORMAT, EXPORT_FORMAT_VERSION, FUNCTIONS, METADATA, STATUS_MESSAGES,
                                  STATUS_NONFINITE_INPUT, STATUS_NONFINITE_RESULT, STATUS_OK, EvaluationError,
                                  ExportError)
from stsopt.export.library import ExportedFunction, ExportedManifold, load_exported
from stsopt.export.symbolic import (SymbolicExport, build_functions, clamp01, configuration_names,
                                    quaternion_from_rotation, root_placement)
from stsopt.solver.compiled import find_compiler

__all__ = ["DEFAULT_CFLAGS", "EXPORT_FORMAT", "EXPORT_FORMAT_VERSION", "EvaluationError", "ExportError",
           "ExportResult", "ExportedFunction", "ExportedManifold", "FUNCTIONS", "LIBRARY_FLAGS", "METADATA",
           "SELF_CHECK_TOLERANCE", "STATUS_MESSAGES", "STATUS_NONFINITE_INPUT", "STATUS_NONFINITE_RESULT",
           "STATUS_OK", "SymbolicExport", "build_functions", "check_against_toolkit", "clamp01",
           "configuration_names", "export_manifold", "find_compiler", "load_exported", "normalise_prefix",
           "parse_cflags", "quaternion_from_rotation", "root_placement"]
