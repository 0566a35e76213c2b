# PYTHON_ARGCOMPLETE_OK (argcomplete's global completion: `activate-global-python-argcomplete`)
"""The command line (`stsopt ...`): `main` plus one module per command that registers its sub-parser."""

from stsopt.cli.common import default_problem_path
from stsopt.cli.main import main

__all__ = ["default_problem_path", "main"]
