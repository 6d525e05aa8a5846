"""The installed version of the formation-companion distribution (``companion --version``,
``sim-bridge --version``), read from its metadata so that pyproject.toml is its one home."""

from __future__ import annotations

from importlib import metadata

DISTRIBUTION = "formation-companion"


def version() -> str:
    """The distribution's version, or a hint when the source tree is used without installing it."""
    try:
        return metadata.version(DISTRIBUTION)
    except metadata.PackageNotFoundError:
        return "unknown (not installed: pip install -e .)"
