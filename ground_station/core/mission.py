"""Missions: a TOML timeline of console commands at sim times (pure).

::

    scenario = "fig4_32_pitchfork"      # the swarm it is written for (a scenario name)
    reproduces = "Fig. 4.32"
    [[step]]
    t = 20.0                            # [s sim] when every agent applies it
    do = "set steering.mu=-5 steering.r=0"

Steps are in strictly increasing time; each ``do`` is one command of the console's language
(:mod:`ground_station.core.commands`) that sends an order: set, pattern, orient, obstacle,
net, kill, add, pause, resume (no ``at=``: the step's ``t`` is its time). Errors name the file,
line and key (``missions/x.toml:9: step[1].do: ...``) and nothing is run.
"""

from __future__ import annotations

import re
import tomllib
from dataclasses import dataclass
from pathlib import Path

from swarm_protocol.scenario import ScenarioError
from swarm_protocol.validate import quote

__all__ = ["ORDER_VERBS", "Mission", "Step", "load_mission", "parse_mission"]

ORDER_VERBS = ("set", "pattern", "orient", "obstacle", "net", "kill", "add", "pause",
               "resume")


@dataclass(frozen=True)
class Step:
    t: float  # [s sim]
    do: str
    key: str  # where it is written (step[i].do), for errors


@dataclass(frozen=True)
class Mission:
    name: str
    source: str
    scenario: str
    reproduces: str
    steps: tuple[Step, ...]


def parse_mission(text: str, source: str = "<string>") -> Mission:
    lines: dict[str, int] = {}
    count = -1
    for no, line in enumerate(text.splitlines(), start=1):
        if re.match(r"^\s*\[\[\s*step\s*\]\]", line):
            count += 1
            lines[f"step[{count}]"] = no
        m = re.match(r"^\s*([A-Za-z_]+)\s*=", line)
        if m:
            lines.setdefault(f"step[{count}].{m.group(1)}" if count >= 0 else m.group(1), no)

    def fail(key: str, reason: str):
        line = lines.get(key) or lines.get(key.split(".")[0])
        raise ScenarioError(f"{source}:{line}" if line else source, key, reason)

    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        m = re.search(r"line (\d+)", str(exc))
        raise ScenarioError(f"{source}:{m.group(1)}" if m else source, "toml",
                            str(exc).split(" (at")[0]) from None
    for k in doc:
        if k not in ("scenario", "reproduces", "step"):
            fail(k, "unknown key; known: reproduces, scenario, step")
    if not isinstance(doc.get("scenario"), str) or not doc["scenario"]:
        fail("scenario", "missing (the scenario this mission flies, by name or path)")
    raw = doc.get("step", [])
    if not isinstance(raw, list) or not raw:
        fail("step", "give at least one [[step]] with t and do")
    steps = []
    t_prev = -1.0
    for i, e in enumerate(raw):
        key = f"step[{i}]"
        if not isinstance(e, dict):
            fail(key, "must be a table with t and do")
        for k in e:
            if k not in ("t", "do"):
                fail(f"{key}.{k}", "unknown key; known: do, t")
        t = e.get("t")
        if isinstance(t, bool) or not isinstance(t, int | float) or not t >= 0:
            fail(f"{key}.t", f"must be a time >= 0 [s], got {quote(t)}")
        if not t > t_prev:
            fail(f"{key}.t", f"must be after the previous step's ({t_prev:g} s), got {t:g}")
        do = e.get("do")
        if not isinstance(do, str) or not do.strip():
            fail(f"{key}.do", "missing (a console command)")
        verb = do.split()[0].lower()
        if verb not in ORDER_VERBS:
            fail(f"{key}.do", f"{quote(verb)} is not a command a mission can send; use one of "
                 + ", ".join(ORDER_VERBS))
        if re.search(r"(^|\s)at=", do):
            fail(f"{key}.do", "no at= in a mission: the step's t is its time")
        steps.append(Step(float(t), do.strip(), f"{key}.do"))
        t_prev = float(t)
    return Mission(Path(source).stem, source, doc["scenario"], str(doc.get("reproduces", "")),
                   tuple(steps))


def load_mission(path: str | Path) -> Mission:
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ScenarioError(str(path), "file", exc.strerror or str(exc)) from None
    return parse_mission(text, str(path))
