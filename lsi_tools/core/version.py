"""The package version (one place: the root package and the manifest writer both read it)."""

__version__ = "0.1.0"
