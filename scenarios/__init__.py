"""Scenario files (TOML data, no code): shipped as package data so an installed ``swarm``
finds them. See README.md in this folder; their schema is :mod:`swarm_protocol.scenario`,
reading one :mod:`swarm.loader`."""

from importlib.resources import files
from pathlib import Path


def folder() -> Path:
    """Where the shipped scenario files are."""
    return Path(str(files(__name__)))
