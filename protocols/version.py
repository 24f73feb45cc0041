"""The software version recorded with every run, read from the installed distribution's metadata."""

from importlib.metadata import version

__all__ = ["SOFTWARE_VERSION"]

#: the version ``pyproject.toml`` gives the distribution ``bdft-bench``
SOFTWARE_VERSION: str = version("bdft-bench")
