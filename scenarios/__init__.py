"""Scenario files (TOML data, no code): shipped as package data so an installed ``swarm``
finds them. See README.md in this folder."""

from importlib.resources import files
from pathlib import Path


def folder() -> Path:
    """Where the shipped scenario files are."""
    return Path(str(files(__name__)))
