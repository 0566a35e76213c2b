"""The manifold q(s): basis functions, the Manifold, its artifact file and the artifact's schema."""

from stsopt.manifold.manifold import (  # noqa: F401 - the package's public names
    FORMAT, FORMAT_VERSION, InputError, Manifold, REQUIRED, load_manifold,
)

__all__ = ["FORMAT", "FORMAT_VERSION", "InputError", "Manifold", "REQUIRED", "load_manifold"]
