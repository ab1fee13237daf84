"""Scenario files read (DESIGN.md section 2): TOML text parsed, ``--set`` overrides applied,
every key's line found for the error messages, then checked (:mod:`swarm_protocol.scenario`);
a scenario found by name among the shipped ones or by path."""

from __future__ import annotations

import copy
import re
import tomllib
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from swarm_protocol.scenario import Scenario, ScenarioError, validate

__all__ = ["apply_overrides", "find_scenario", "list_scenarios", "load_scenario",
           "parse_scenario"]


# --------------------------------------------------------------------------------------
# line numbers: where each dotted key is written


_HEADER = re.compile(r"^\s*(\[\[?)\s*([A-Za-z0-9_.\-\"' ]+?)\s*\]\]?\s*(#.*)?$")
_KEY = re.compile(r"^\s*([A-Za-z0-9_.\-\"']+)\s*=")


def _locate(text: str) -> dict[str, int]:
    """Dotted key (``schedule[1].steering.mu``) -> 1-based line where it is written."""
    lines: dict[str, int] = {}
    prefix = ""
    counts: dict[str, int] = {}
    for no, line in enumerate(text.splitlines(), start=1):
        h = _HEADER.match(line)
        if h:
            name = h.group(2).replace('"', "").replace("'", "").strip()
            if h.group(1) == "[[":
                counts[name] = counts.get(name, -1) + 1
                prefix = f"{name}[{counts[name]}]"
            else:
                prefix = name
            lines.setdefault(prefix, no)
            continue
        k = _KEY.match(line)
        if k:
            key = k.group(1).replace('"', "").replace("'", "")
            full = f"{prefix}.{key}" if prefix else key
            lines.setdefault(full, no)
            parts = full.split(".")
            for i in range(1, len(parts)):  # dotted keys also locate their parents
                lines.setdefault(".".join(parts[:i]), no)
    return lines


# --------------------------------------------------------------------------------------
# overrides


def _parse_value(text: str) -> Any:
    """A --set value: TOML syntax (1.5, true, [1, 2, 3], "s"); a bare word is a string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def apply_overrides(doc: dict[str, Any], overrides: Iterable[str]) -> tuple[dict, set[str]]:
    """Apply ``dotted.key=value`` strings to a raw TOML document; returns (doc, keys)."""
    doc = copy.deepcopy(doc)
    keys: set[str] = set()
    for item in overrides:
        if "=" not in item:
            raise ScenarioError("--set", item, "expected dotted.key=value")
        key, text = (s.strip() for s in item.split("=", 1))
        if not key or any(not p for p in key.split(".")):
            raise ScenarioError("--set", key or item, "expected dotted.key=value")
        parts = key.split(".")
        node = doc
        for i, p in enumerate(parts[:-1]):
            m = re.fullmatch(r"(\w+)\[(\d+)\]", p)
            if m:
                arr = node.get(m.group(1))
                idx = int(m.group(2))
                if not isinstance(arr, list) or idx >= len(arr):
                    raise ScenarioError("--set", key, f"there is no {'.'.join(parts[:i + 1])}")
                node = arr[idx]
            else:
                node = node.setdefault(p, {})
                if not isinstance(node, dict):
                    raise ScenarioError("--set", key, f"{'.'.join(parts[:i + 1])} is a value")
        node[parts[-1]] = _parse_value(text)
        keys.add(key)
    return doc, keys


# --------------------------------------------------------------------------------------
# entry points


def parse_scenario(text: str, source: str = "<string>", name: str | None = None,
                   overrides: Iterable[str] = ()) -> Scenario:
    """Parse and validate a scenario from TOML text (see the module docstring)."""
    lines = _locate(text)
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        m = re.search(r"line (\d+)", str(exc))
        where = f"{source}:{m.group(1)}" if m else source
        raise ScenarioError(where, "toml", str(exc).split(" (at")[0]) from None
    doc, overridden = apply_overrides(doc, overrides)

    def fail(key: str, reason: str):
        if key in overridden or any(key.startswith(o + ".") for o in overridden):
            raise ScenarioError("--set", key, reason)
        line = lines.get(key)
        k = key
        while line is None and "." in k:
            k = k.rsplit(".", 1)[0]
            line = lines.get(k)
        if line is None:
            line = lines.get(re.sub(r"\[\d+\]$", "", k))
        raise ScenarioError(f"{source}:{line}" if line else source, key, reason)

    data = validate(fail, doc)
    return Scenario(name or Path(source).stem, source, data, lines, frozenset(overridden))


def load_scenario(path: str | Path, overrides: Iterable[str] = ()) -> Scenario:
    """Load a scenario file; ``overrides`` are ``dotted.key=value`` strings (``--set``)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ScenarioError(str(path), "file", exc.strerror or str(exc)) from None
    return parse_scenario(text, str(path), path.stem, overrides)


def _natural(path: Path) -> list:
    return [int(p) if p.isdigit() else p for p in re.split(r"(\d+)", path.stem)]


def list_scenarios(folder: str | Path) -> list[Path]:
    """The scenario files of a folder, in figure order (fig4_2 before fig4_10)."""
    return sorted(Path(folder).glob("*.toml"), key=_natural)


def find_scenario(name_or_path: str, folder: str | Path) -> Path:
    """A scenario by name (``fig4_14_ring``, from ``folder``) or by path."""
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.exists():
        if not p.exists():
            raise ScenarioError(str(p), "file", "no such file")
        return p
    candidate = Path(folder) / f"{name_or_path}.toml"
    if candidate.exists():
        return candidate
    names = [q.stem for q in list_scenarios(folder)]
    close = [n for n in names if name_or_path.lower() in n.lower()][:5]
    hint = f"; did you mean {', '.join(close)}?" if close else "; see swarm sim --list"
    raise ScenarioError(name_or_path, "scenario", f"no scenario of that name{hint}")
