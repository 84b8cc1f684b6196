"""The version of cornermine (one place, read by the package and the build)."""

__version__ = "0.2.0"
