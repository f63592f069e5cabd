"""The package's version, in one place (read by pyproject.toml and every writer of a manifest)."""

__version__ = "0.1.0"
