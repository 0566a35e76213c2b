"""Analysis of a solved manifold: dense verification in s and comparison metrics."""

