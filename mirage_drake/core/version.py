"""The package's version (also in pyproject.toml), importable without anything else."""

__version__ = "0.1.0"
