"""The command line (stsopt ...): one module per command group."""

from stsopt.cli.main import main  # noqa: F401

__all__ = ["main"]
