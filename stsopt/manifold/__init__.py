"""The manifold q(s): basis functions, the Manifold and its artifact file."""

from stsopt.manifold.manifold import (  # noqa: F401 - the package's public names
    FORMAT, FORMAT_VERSION, Manifold, REQUIRED, load_manifold,
)

__all__ = ["FORMAT", "FORMAT_VERSION", "Manifold", "REQUIRED", "load_manifold"]
