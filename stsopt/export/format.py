"""What an export folder is: the exported functions, their return statuses, the metadata format.

The contract between the writer (`stsopt.export.export`) and the reader
(`stsopt.export.library`), and the errors of both.
"""

from __future__ import annotations

from stsopt.errors import StsoptError

#: Exported functions, in header order.
FUNCTIONS = ("q_of_s", "active_of_s", "dq_ds", "s_of_f", "zmp_static", "com", "hands")
#: Return statuses of the checked C functions.
STATUS_OK = 0
STATUS_NONFINITE_INPUT = 1
STATUS_NONFINITE_RESULT = 2
STATUS_MESSAGES = {
    STATUS_NONFINITE_INPUT: "an input is NaN or infinite",
    STATUS_NONFINITE_RESULT: "the result is not finite (input outside the model's domain, e.g. fz >= m g)",
}
#: `format` and `format_version` of the metadata file.
EXPORT_FORMAT = "stsopt-export"
EXPORT_FORMAT_VERSION = 1
#: The metadata file of an export folder (what `load_exported` reads).
METADATA = "export.json"
#: The artifact an export was made from, copied into the export folder.
ARTIFACT = "manifold.json"
#: The manifold as a ROS 2 joint trajectory over s (`stsopt export --mcap`; `stsopt.export.trajectory`).
MCAP_FILE = "manifold.mcap"


def export_files(base: str, mcap: bool = False) -> list[str]:
    """The files an export with sources `<base>` writes (the metadata file last; with `mcap`, the ROS 2
    trajectory `manifold.mcap` too).

    Only these are replaced when exporting into a previous export; `export.json` lists
    them with their SHA-256, and anything else in the folder is the user's and stays.
    """
    return [f"{base}.h", f"{base}.c", f"{base}_casadi.c", f"{base}_casadi.h", f"lib{base}.so", "main.c",
            "README.md", ARTIFACT, *([MCAP_FILE] if mcap else []), METADATA]


class ExportError(StsoptError):
    """An export cannot be made (no compiler, unwritable folder, unverified artifact, ...)."""


class EvaluationError(StsoptError, ValueError):
    """A compiled function returned a non-zero status (see `STATUS_MESSAGES`).

    Attributes:
        status: the C return status.
        function: the exported function's name.
    """

    def __init__(self, function: str, status: int):
        self.function = function
        self.status = status
        reason = STATUS_MESSAGES.get(status, "unknown failure")
        super().__init__(f"{function}: returned status {status} ({reason}); outputs left untouched")
