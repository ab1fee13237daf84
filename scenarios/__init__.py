"""Scenarios: the shipped files (TOML data, no code; package data, so an installed
``swarm`` finds them; see README.md in this folder) and their format: the schema and its
checks (:mod:`scenarios.schema`), reading a file with ``--set`` overrides
(:mod:`scenarios.loader`), the schedule's stages (:mod:`scenarios.stages`)."""

from importlib.resources import files
from pathlib import Path


def folder() -> Path:
    """Where the shipped scenario files are."""
    return Path(str(files(__name__)))
