"""The package version (one definition; submodules import it from here)."""

__version__ = "0.1.0"
