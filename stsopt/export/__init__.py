"""Export of a manifold as C code, a header and a shared library; loading it back."""

from stsopt.export.export import (  # noqa: F401 - the package's public names
    DEFAULT_CFLAGS, EXPORT_FORMAT, EXPORT_FORMAT_VERSION, EvaluationError, ExportError, ExportResult,
    ExportedFunction, ExportedManifold, FUNCTIONS, LIBRARY_FLAGS, METADATA, SELF_CHECK_TOLERANCE,
    STATUS_MESSAGES, STATUS_NONFINITE_INPUT, STATUS_NONFINITE_RESULT, STATUS_OK, SymbolicExport,
    build_functions, check_against_toolkit, clamp01, configuration_names, export_manifold, find_compiler,
    load_exported, normalise_prefix, parse_cflags, quaternion_from_rotation, root_placement, symbolic_basis,
)

__all__ = ["DEFAULT_CFLAGS", "EXPORT_FORMAT", "EXPORT_FORMAT_VERSION", "EvaluationError", "ExportError", "ExportResult", "ExportedFunction", "ExportedManifold", "FUNCTIONS", "LIBRARY_FLAGS", "METADATA", "SELF_CHECK_TOLERANCE", "STATUS_MESSAGES", "STATUS_NONFINITE_INPUT", "STATUS_NONFINITE_RESULT", "STATUS_OK", "SymbolicExport", "build_functions", "check_against_toolkit", "clamp01", "configuration_names", "export_manifold", "find_compiler", "load_exported", "normalise_prefix", "parse_cflags", "quaternion_from_rotation", "root_placement", "symbolic_basis"]
