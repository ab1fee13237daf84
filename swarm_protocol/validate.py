"""Validation of numerical parameters: one error type, one message shape.

Every frozen parameter object of the pure cores checks itself with these helpers, so a bad
value is reported as ``<name>: <reason>, got <value>`` wherever it comes from (a scenario
file, a ``--set`` override, a console command, a bus message). The scenario loader adds the
file and line in front.
"""

from __future__ import annotations

import math
import operator
import reprlib
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

__all__ = [
    "ParameterError",
    "RunFailure",
    "check_choice",
    "check_finite",
    "check_kwargs",
    "check_nonnegative",
    "check_positive",
    "check_positive_or_inf",
    "quote",
    "strictly_ascending",
]

#: [characters] the most of a received or written value an error message quotes
QUOTE = 200
_REPR = reprlib.Repr()
_REPR.maxstring = _REPR.maxother = QUOTE
_REPR.maxlist, _REPR.maxdict, _REPR.maxlevel = 12, 6, 2


def quote(v: object) -> str:
    """A value as an error message quotes it: its repr, at most QUOTE characters (a
    368 KB field makes a short line, and building it costs no more than that)."""
    r = _REPR.repr(v)
    return r if len(r) <= QUOTE else r[:QUOTE - 3] + "..."


class RunFailure(RuntimeError):
    """A run cannot go on for a reason the user can act on (the bus, a process, a join):
    one line, no traceback, exit ``exit_code``."""

    exit_code = 1


class ParameterError(ValueError):
    """A parameter value or name is invalid. ``key`` names the parameter."""

    def __init__(self, key: str, reason: str):
        self.key = key
        self.reason = reason
        super().__init__(f"{key}: {reason}")


def _number(key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        try:
            import numpy as np

            if isinstance(value, np.floating | np.integer):
                return float(value)
        except ImportError:  # pragma: no cover - numpy is a dependency
            pass
        raise ParameterError(key, f"must be a number, got {quote(value)}")
    return float(value)


def check_finite(key: str, value: Any) -> float:
    """Return ``value`` as float; it must be a finite number."""
    v = _number(key, value)
    if not math.isfinite(v):
        raise ParameterError(key, f"must be finite, got {quote(v)}")
    return v


def check_positive(key: str, value: Any) -> float:
    """A finite number > 0 (length scales, masses, time constants)."""
    v = check_finite(key, value)
    if v <= 0.0:
        raise ParameterError(key, f"must be > 0, got {quote(v)}")
    return v


def check_nonnegative(key: str, value: Any) -> float:
    """A finite number >= 0 (amplitudes of dissipative terms)."""
    v = check_finite(key, value)
    if v < 0.0:
        raise ParameterError(key, f"must be >= 0, got {quote(v)}")
    return v


def check_positive_or_inf(key: str, value: Any) -> float:
    """A number > 0, +inf allowed (a sensing radius Z_r, a speed limit)."""
    v = _number(key, value)
    if math.isnan(v) or v <= 0.0:
        raise ParameterError(key, f"must be > 0 (inf allowed), got {quote(v)}")
    return v


def check_choice(key: str, value: Any, choices: Iterable[str]) -> str:
    """One of a fixed set of names; the message lists the known ones."""
    options = sorted(choices)
    if value not in options:
        raise ParameterError(key, f"unknown value {quote(value)}; known: {', '.join(options)}")
    return value


def check_kwargs(owner: str, given: Mapping[str, Any], allowed: Iterable[str]) -> None:
    """Reject parameter names that ``owner`` does not take (a typo is never ignored)."""
    allowed = set(allowed)
    for name in given:
        if name not in allowed:
            known = ", ".join(sorted(allowed)) or "none"
            raise ParameterError(name, f"not a parameter of {owner}; known: {known}")


def strictly_ascending(values: Sequence[Any]) -> bool:
    """Whether each value is less than the next (neighbour ids, checked per message on an
    agent's hot path: the comparison loop runs in C, not in a generator)."""
    return all(map(operator.lt, values, values[1:]))
