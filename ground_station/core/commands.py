"""The console's command language: one line in, one checked command out (pure).

::

    status                                   the fleet table
    set mu=5 r=3.5 [at=+1s|at=40] [--force]  new steering (or repulsion, ...) parameters
    pattern ring|double_ring|sphere|lines|clusters|grid|hopf|cusp|KIND [params] [at=] [--force]
    orient phi=45 theta=45 [at=]             the pattern's orientation (Eqs. 4.13-4.16) [deg]
    obstacle add X,Y,Z C=2 L=1 [at=]         a Gaussian obstacle (Eq. 5.23); remove N|all
    net latency=100ms jitter=20ms loss=0.2 [agent=ID] [path=sense|command|all]
    kill ID [ID ...]    add N    pause    resume
    setpoint ID vx=5 vy=0 [yaw=90deg] [climb=1] | ID x=100 y=50 [h=40]   a UAV's guidance
    guidance ID [on|off]                     a UAV back to formation guidance (off: hold)
    mission run FILE    analyze [params]    history    help [COMMAND]    quit

Parameter names are the thesis's symbols; a bare name (``mu``) is looked up in the law's
tables in force (``steering.mu``), a dotted one (``repulsion.Cr``) names its table. Values
are numbers, ``inf``, ``X,Y,Z`` lists, with ``ms``/``s`` (times), ``%`` (loss) or ``deg``.
``at=+1s`` is one second of sim time after the world's time, ``at=40`` sim time 40 s.

:func:`parse` raises :class:`CommandError` (one line, naming the word at fault) and never
returns a half-parsed command.
"""

from __future__ import annotations

import difflib
import math
from collections.abc import Mapping
from dataclasses import MISSING, dataclass, field, fields
from typing import Any

from agent.core.steering import STEERING_KINDS
from swarm_protocol.scenario import IMPAIRMENT_KEYS, IMPAIRMENT_TIMES, SCHEDULE_DYNAMICS
from swarm_protocol.validate import quote

__all__ = ["COMMANDS", "EXAMPLES", "PATTERNS", "PATTERN_NAMES", "CommandError", "Outcome", "Parsed",
           "help_text", "parameter_names", "parse"]


@dataclass
class Outcome:
    """What a command came to: ``ok``, the text shown, ``quit`` the console."""

    ok: bool
    text: str
    quit: bool = False
    order: int | None = None  # the order it sent, if one


class CommandError(ValueError):
    """A command the console cannot send; the text names the word at fault."""


#: verb -> (arguments, help)
COMMANDS: dict[str, tuple[str, str]] = {
    "status": ("", "the fleet: id, state, position, last heard, formation; the orders"),
    "set": ("NAME=VALUE ... [at=+1s] [--force]",
            "new law parameters for every agent at once (steering, repulsion, ...)"),
    "pattern": ("NAME [NAME=VALUE ...] [at=] [--force]",
                "a new steering pattern (help pattern lists them), or a steering kind"),
    "orient": ("phi=DEG theta=DEG [at=]", "the pattern's orientation (Eqs. 4.13-4.16)"),
    "obstacle": ("add X,Y,Z [C=2] [L=1] | remove N|all", "Gaussian obstacles (Eq. 5.23)"),
    "net": ("latency=100ms jitter=20ms loss=0.2 [agent=ID] [path=sense|command|all]",
            "change the injected network impairment now"),
    "kill": ("ID [ID ...]", "SIGKILL agent processes (a failure the swarm must absorb)"),
    "hang": ("ID [ID ...] [for=5s]", "SIGSTOP agent processes (hung: their heartbeat stops), "
             "SIGCONT after for= sim seconds; they rejoin"),
    "cont": ("ID [ID ...]", "SIGCONT hung agent processes (they rejoin)"),
    "crash": ("world", "crash the world process (SIGKILL): the agents go failsafe"),
    "router": ("restart [down=1s]", "stop the router and start it again after down= wall "
               "seconds (swarm up): every client reconnects"),
    "add": ("N", "start N new agent processes that join the swarm"),
    "setpoint": ("ID vx=M/S vy=M/S [yaw=DEG] [climb=M/S] | ID x=M y=M [h=M]",
                 "a UAV flies this velocity (or toward this point) instead of its guidance "
                 "(MAVLink SET_POSITION_TARGET_LOCAL_NED, x north, y east), climbing at "
                 "climb= or to the height h= above home (else holding its altitude)"),
    "guidance": ("ID [on|off]", "a UAV back to formation guidance (on), or holding its "
                 "speed and heading (off): MAVLink COMMAND_LONG, acknowledged"),
    "pause": ("", "hold sim time"),
    "resume": ("", "let sim time run again"),
    "mission": ("run FILE", "run a mission: a timeline of commands at sim times"),
    "analyze": ("[NAME=VALUE ...]",
                "the verification a change gets, without sending it: the batch simulator's "
                "prediction from the live state and the certificates (5.13, 5.16, 5.26)"),
    "history": ("", "what was typed this session, each with how it ended (FAILED marked)"),
    "help": ("[COMMAND]", "this help"),
    "quit": ("", "leave the console (the swarm runs on; under swarm up it stops)"),
}

#: the console's pattern names -> (steering kind, a check on the parameters)
PATTERNS: dict[str, tuple[str, str | None]] = {
    "ring": ("pitchfork_ring", None),
    "double_ring": ("pitchfork_ring", "mu>0"),
    "sphere": ("pitchfork_sphere", None),
    "double_sphere": ("pitchfork_sphere", "mu>0"),
    "lines": ("pitchfork_lines", None),
    "clusters": ("pitchfork_clusters", None),
    "grid": ("grid", None),
    "hopf": ("hopf", None),
    "rotating_ring": ("hopf", "mu>0"),
    "cusp": ("cusp_ring", None),
    "multi_ring": ("multi_ring", None),
    "bounded_ring": ("bounded_ring", None),
    **{k: (k, None) for k in STEERING_KINDS},
}

#: the console's own pattern names, as help and completion offer them
PATTERN_NAMES = tuple(n for n in PATTERNS if n not in STEERING_KINDS)

#: a command that makes each pattern from any law: the parameters its kind requires, with
#: a shipped scenario's values (radii in m, mu in m^2)
PATTERN_EXAMPLES = {
    "ring": "pattern ring mu=-2 r=4", "double_ring": "pattern double_ring mu=3 r=5",
    "sphere": "pattern sphere mu=-5 r=5", "double_sphere": "pattern double_sphere mu=3 r=5",
    "lines": "pattern lines mu_y=4", "clusters": "pattern clusters mu_x=4 mu_y=4",
    "grid": "pattern grid Ax=-1 Ay=1 Mx=10 My=10", "hopf": "pattern hopf mu=-5",
    "rotating_ring": "pattern rotating_ring mu=16", "cusp": "pattern cusp mu1=-1 mu2=0 r=2",
    "cusp_sphere": "pattern cusp_sphere mu1=-1 mu2=0 r=2",
    "cusp_ring": "pattern cusp_ring mu1=-1 mu2=0 r=2",
    "pitchfork_ring": "pattern pitchfork_ring mu=-2 r=4",
    "pitchfork_sphere": "pattern pitchfork_sphere mu=-5 r=5",
    "multi_ring": "pattern multi_ring Am=1 eta=10",
    "bounded_ring": "pattern bounded_ring Ch=1 r=25 Cz=1",
    "bounded_sphere": "pattern bounded_sphere Ch=1 r=25", "point": "pattern point alpha=0.5",
    "line": "pattern line alpha=1", "plane": "pattern plane alpha=1",
    "track": "pattern track alpha=10", "transcritical_line": "pattern transcritical_line mu=8",
    "pco": "pattern pco Ch=0.3 Cx=0.3 rho_c=5",
}


def pattern_example(name: str) -> str:
    """A command making pattern ``name`` (one with no required parameter: its name)."""
    return PATTERN_EXAMPLES.get(name, f"pattern {name}")


_FORMATION_VERBS = ("set", "pattern", "orient", "obstacle")
_NET_KEYS = IMPAIRMENT_KEYS
_TABLE_KEYS = {
    "repulsion": ("Cr", "Lr", "Zr"),
    "attraction": ("Ca", "La"),
    "alignment": ("Co", "Lo"),
    "walls": ("Ac", "Lc"),
    "dynamics": SCHEDULE_DYNAMICS,
}


@dataclass(frozen=True)
class Parsed:
    """A checked command. ``change``: a schedule change (formation verbs, analyze);
    ``at``: ("rel" | "abs", seconds) or None (the console's default lead); ``args``: the
    order's arguments (net, kill, add), or ``file`` (mission), ``topic`` (help)."""

    verb: str
    text: str
    change: dict | None = None
    at: tuple[str, float] | None = None
    force: bool = False
    args: dict = field(default_factory=dict)

    @property
    def is_formation(self) -> bool:
        return self.verb in _FORMATION_VERBS


def _close(word: str, known) -> str:
    near = difflib.get_close_matches(word, list(known), n=1)
    return f"; did you mean {quote(near[0])}?" if near else ""


def number(key: str, text: str) -> float:
    """A number with an optional unit: ``100ms`` -> 0.1, ``20%`` -> 0.2, ``45deg``, ``inf``."""
    t = text.strip().lower()
    scale = 1.0
    for suffix, s in (("ms", 1e-3), ("deg", 1.0), ("s", 1.0), ("%", 1e-2)):
        if t.endswith(suffix):
            t, scale = t[: -len(suffix)], s
            break
    try:
        v = float(t)
    except ValueError:
        raise CommandError(f"{key}: {quote(text)} is not a number") from None
    if math.isnan(v):
        raise CommandError(f"{key}: NaN is not a value")
    return v * scale


def _value(key: str, text: str) -> Any:
    if "," in text:
        return [number(f"{key}[{i}]", p) for i, p in enumerate(text.split(","))]
    if text.lower() in ("true", "false"):
        return text.lower() == "true"
    return number(key, text)


def parameter_names(tables: Mapping[str, Any] | None) -> dict[str, tuple[str, str]]:
    """Bare parameter name -> (table, key) for the law in force (its steering kind's own
    parameters, placement, repulsion, attraction, alignment, walls, dynamics)."""
    names: dict[str, tuple[str, str]] = {}
    for table, keys in _TABLE_KEYS.items():
        for k in keys:
            names[k] = (table, k)
    kind = (tables or {}).get("steering", {}).get("kind") if tables else None
    if kind in STEERING_KINDS:
        build = STEERING_KINDS[kind][0]
        for f in fields(build.cls):  # type: ignore[attr-defined]
            if f.init and f.name not in build.preset:  # type: ignore[attr-defined]
                names[f.name] = ("steering", f.name)
    for k in ("centre", "phi_deg", "theta_deg"):
        names[k] = ("steering", k)
    return names


def required(kind: str) -> list[str]:
    """The parameters a steering kind has no default for (its builder's fields)."""
    build = STEERING_KINDS[kind][0]
    return [f.name for f in fields(build.cls)  # type: ignore[attr-defined]
            if f.init and f.name not in build.preset  # type: ignore[attr-defined]
            and f.default is MISSING and f.default_factory is MISSING]


def _pairs(words: list[str], verb: str) -> list[tuple[str, str]]:
    out = []
    for w in words:
        if "=" not in w:
            raise CommandError(f"{verb}: {quote(w)}: expected NAME=VALUE")
        k, v = w.split("=", 1)
        if not k or not v:
            raise CommandError(f"{verb}: {quote(w)}: expected NAME=VALUE")
        out.append((k, v))
    return out


def _at(pairs: list[tuple[str, str]]) -> tuple[list[tuple[str, str]], tuple[str, float] | None]:
    at = None
    rest = []
    for k, v in pairs:
        if k == "at":
            if at is not None:
                raise CommandError("at: given twice")
            rel = v.startswith("+")
            t = number("at", v[1:] if rel else v)
            if not math.isfinite(t) or t < 0:
                raise CommandError(f"at: must be a finite time >= 0, got {quote(v)}")
            at = ("rel" if rel else "abs", t)
        else:
            rest.append((k, v))
    return rest, at


def _law_change(pairs: list[tuple[str, str]], tables: Mapping[str, Any] | None,
                verb: str) -> dict[str, dict[str, Any]]:
    names = parameter_names(tables)
    change: dict[str, dict[str, Any]] = {}
    for k, v in pairs:
        if "." in k:
            table, key = k.split(".", 1)
            if table not in ("steering", *_TABLE_KEYS):
                raise CommandError(f"{verb}: {k}: unknown table {quote(table)}"
                                   f"{_close(table, ('steering', *_TABLE_KEYS))}")
        elif k in names:
            table, key = names[k]
        else:
            own = [n for n, (t, _k) in names.items() if t == "steering"
                   and n not in ("centre", "phi_deg", "theta_deg")]
            kind = (tables or {}).get("steering", {}).get("kind", "?")
            raise CommandError(f"{verb}: {k}: unknown parameter{_close(k, names)} (the law "
                               f"in force, {kind}, takes {', '.join(own) or 'none of its own'}"
                               f"; help {verb} lists all)")
        value = _value(k, v)
        if key in change.get(table, {}):
            raise CommandError(f"{verb}: {k}: given twice")
        change.setdefault(table, {})[key] = value
    return change


def parse(line: str, tables: Mapping[str, Any] | None = None) -> Parsed:
    """One console line -> a checked command (``tables``: the law in force, for bare
    parameter names and obstacles); CommandError otherwise."""
    text = line.strip()
    words = text.split()
    if not words:
        raise CommandError("empty command; type help")
    verb, rest = words[0].lower(), words[1:]
    if verb in ("exit", "q"):
        verb = "quit"
    if verb not in COMMANDS:
        raise CommandError(f"{words[0]}: unknown command{_close(verb, COMMANDS)}; type help")
    force = "--force" in rest
    rest = [w for w in rest if w != "--force"]
    if force and verb not in _FORMATION_VERBS:
        raise CommandError(f"{verb}: --force applies to formation commands only")

    if verb in ("status", "pause", "resume", "history", "quit"):
        if rest:
            raise CommandError(f"{verb}: takes no arguments, got {quote(rest[0])}")
        return Parsed(verb, text)
    if verb == "help":
        if len(rest) > 1 or (rest and rest[0] not in COMMANDS):
            raise CommandError(f"help: {quote(rest[-1])}: no such command"
                               f"{_close(rest[-1], COMMANDS)}")
        return Parsed(verb, text, args={"topic": rest[0] if rest else None})
    if verb == "set":
        pairs, at = _at(_pairs(rest, verb))
        if not pairs:
            raise CommandError("set: give at least one NAME=VALUE")
        return Parsed(verb, text, _law_change(pairs, tables, verb), at, force)
    if verb == "analyze":
        pairs, at = _at(_pairs(rest, verb))
        if at is not None:
            raise CommandError("analyze: at= does not apply")
        return Parsed(verb, text, _law_change(pairs, tables, verb) if pairs else None)
    if verb == "pattern":
        if not rest:
            raise CommandError("pattern: give a pattern name: " + ", ".join(
                n for n in PATTERNS if n not in STEERING_KINDS))
        name = rest[0].lower()
        if name not in PATTERNS:
            raise CommandError(f"pattern: {rest[0]}: unknown pattern{_close(name, PATTERNS)}")
        kind, rule = PATTERNS[name]
        pairs, at = _at(_pairs(rest[1:], verb))
        steering: dict[str, Any] = {"kind": kind}
        same = tables is not None and tables.get("steering", {}).get("kind") == kind
        if same:  # the same kind: keep the parameters not given
            steering = {**{k: v for k, v in tables["steering"].items()
                           if k not in ("centre", "phi_deg", "theta_deg")}, **steering}
        change = _law_change(pairs, {"steering": {"kind": kind}}, verb)
        steering.update(change.pop("steering", {}))
        need = [k for k in required(kind) if k not in steering]
        if need:
            raise CommandError(f"pattern: {name} needs {' and '.join(f'{k}=' for k in need)}"
                               f" (the law in force has no {kind} to take them from); e.g. "
                               f"{pattern_example(name)}")
        if rule == "mu>0" and not steering.get("mu", 0) > 0:
            raise CommandError(f"pattern: {name} needs mu > 0 (the bifurcated branch)")
        return Parsed(verb, text, {"steering": steering, **change}, at, force)
    if verb == "orient":
        pairs, at = _at(_pairs(rest, verb))
        steering = {}
        for k, v in pairs:
            if k not in ("phi", "theta"):
                raise CommandError(f"orient: {k}: unknown; use phi= and theta= [deg]")
            steering[f"{k}_deg"] = number(k, v)
        if not steering:
            raise CommandError("orient: give phi= and/or theta= [deg]")
        return Parsed(verb, text, {"steering": steering}, at, force)
    if verb == "obstacle":
        return _obstacle(text, rest, tables, force)
    if verb == "net":
        pairs = _pairs(rest, verb)
        args: dict[str, Any] = {}
        for k, v in pairs:
            if k == "agent":
                args[k] = _id("net: agent", v)
            elif k == "path":
                if v not in ("sense", "command", "all"):
                    raise CommandError(f"net: path: {quote(v)}; known: all, command, sense")
                args[k] = v
            elif k in _NET_KEYS:
                x = number(k, v)
                if k in IMPAIRMENT_TIMES and not 0 <= x < math.inf:
                    raise CommandError(f"net: {k}: must be a time >= 0, got {quote(v)}")
                if k not in IMPAIRMENT_TIMES and not 0 <= x <= 1:
                    raise CommandError(f"net: {k}: must be a probability in [0, 1], got {quote(v)}")
                args[k] = x
            else:
                raise CommandError(f"net: {k}: unknown{_close(k, (*_NET_KEYS, 'agent', 'path'))}")
        if not any(k in _NET_KEYS for k in args):
            raise CommandError("net: give at least one of " + ", ".join(_NET_KEYS))
        return Parsed(verb, text, args=args)
    if verb == "kill":
        if not rest:
            raise CommandError("kill: give the agent ids")
        return Parsed(verb, text, args={"ids": [_id("kill", w) for w in rest]})
    if verb in ("hang", "cont"):
        words = [w for w in rest if not w.startswith("for=")]
        if not words:
            raise CommandError(f"{verb}: give the agent ids")
        args: dict[str, Any] = {"ids": [_id(verb, w) for w in words]}
        for _k, v in _pairs([w for w in rest if w.startswith("for=")], verb):
            if verb == "cont":
                raise CommandError("cont: for=: only hang takes a time")
            args["for"] = number("for", v)
            if not args["for"] > 0:
                raise CommandError(f"for: {quote(v)}: must be > 0 [s sim]")
        return Parsed(verb, text, args=args)
    if verb == "crash":
        if rest != ["world"]:
            raise CommandError("crash: use crash world")
        return Parsed(verb, text, args={})
    if verb == "router":
        if not rest or rest[0] != "restart":
            raise CommandError("router: use router restart [down=1s]")
        args = {"down": 1.0}
        for k, v in _pairs(rest[1:], "router restart"):
            if k != "down":
                raise CommandError(f"router restart: {k}=: unknown; known: down=")
            args["down"] = number("down", v)
            if not args["down"] >= 0:
                raise CommandError(f"down: {quote(v)}: must be >= 0 [s wall]")
        return Parsed(verb, text, args=args)
    if verb == "add":
        if len(rest) != 1:
            raise CommandError("add: give how many agents (add 5)")
        n = _id("add", rest[0])
        if not 1 <= n <= 1000:
            raise CommandError(f"add: {rest[0]}: must be in [1, 1000]")
        return Parsed(verb, text, args={"n": n})
    if verb == "setpoint":
        return _setpoint(text, rest)
    if verb == "guidance":
        if not rest or len(rest) > 2 or (len(rest) == 2 and rest[1] not in ("on", "off")):
            raise CommandError("guidance: use guidance ID [on|off]")
        return Parsed(verb, text, args={"id": _id("guidance", rest[0]),
                                        "on": len(rest) == 1 or rest[1] == "on"})
    if verb == "mission":
        if len(rest) != 2 or rest[0] != "run":
            raise CommandError("mission: use mission run FILE")
        return Parsed(verb, text, args={"file": rest[1]})
    raise AssertionError(verb)  # pragma: no cover


def _id(what: str, w: str) -> int:
    if not w.isdigit():
        raise CommandError(f"{what}: {quote(w)} is not a whole number >= 0")
    return int(w)


def _setpoint(text: str, rest: list[str]) -> Parsed:
    """``setpoint ID vx= vy= [yaw=] [climb=]`` (m/s, deg; x north, y east, climb up) or
    ``setpoint ID x= y= [h=]`` [m, h up]: args ``id``, ``velocity`` (vx, vy) or ``position``
    (x, y), ``yaw`` [rad] or None, ``up`` (climb [m/s] or h [m]) or None (altitude held)."""
    if not rest:
        raise CommandError("setpoint: give the UAV's agent id, then vx= vy= [yaw=] [climb=] "
                           "or x= y= [h=]")
    a = _id("setpoint", rest[0])
    got: dict[str, float] = {}
    keys = ("vx", "vy", "yaw", "climb", "x", "y", "h")
    for k, v in _pairs(rest[1:], "setpoint"):
        if k not in keys:
            raise CommandError(f"setpoint: {k}: unknown{_close(k, keys)}")
        if k in got:
            raise CommandError(f"setpoint: {k}: given twice")
        got[k] = number(k, v)
        if not math.isfinite(got[k]):
            raise CommandError(f"setpoint: {k}: must be finite, got {quote(v)}")
    vel, pos = {"vx", "vy"} & got.keys(), {"x", "y"} & got.keys()
    if vel and pos:
        raise CommandError("setpoint: give a velocity (vx= vy=) or a position (x= y=), not both")
    need = ("vx", "vy") if vel or not pos else ("x", "y")
    for k in need:
        if k not in got:
            raise CommandError(f"setpoint: {k}: missing (give {' and '.join(need)})")
    if pos and "yaw" in got:
        raise CommandError("setpoint: yaw: a position target flies its own bearing")
    wrong = "climb" if pos and "climb" in got else "h" if not pos and "h" in got else None
    if wrong:
        raise CommandError(f"setpoint: {wrong}: a {'position' if pos else 'velocity'} takes "
                           f"{'h= (the height to fly at)' if pos else 'climb= (a rate)'}")
    args: dict[str, Any] = {"id": a, "yaw": math.radians(got["yaw"]) if "yaw" in got else None,
                            "up": got.get("h" if pos else "climb")}
    if vel:
        args["velocity"] = [got["vx"], got["vy"]]
    else:
        args["position"] = [got["x"], got["y"]]
    return Parsed("setpoint", text, args=args)


def _obstacle(text: str, rest: list[str], tables, force: bool) -> Parsed:
    current = list((tables or {}).get("obstacles") or [])
    if not rest or rest[0] not in ("add", "remove"):
        raise CommandError("obstacle: use obstacle add X,Y,Z [C=2] [L=1] or obstacle remove "
                           "N|all")
    if rest[0] == "remove":
        if len(rest) != 2:
            raise CommandError("obstacle remove: give an index or all")
        if rest[1] == "all":
            return Parsed("obstacle", text, {"obstacles": []}, None, force)
        i = _id("obstacle remove", rest[1])
        if i >= len(current):
            raise CommandError(f"obstacle remove: {i}: there are {len(current)} obstacles")
        return Parsed("obstacle", text, {"obstacles": current[:i] + current[i + 1:]}, None,
                      force)
    if len(rest) < 2:
        raise CommandError("obstacle add: give the centre X,Y,Z")
    centre = _value("centre", rest[1])
    if not isinstance(centre, list) or len(centre) != 3:
        raise CommandError(f"obstacle add: centre: {quote(rest[1])} is not X,Y,Z")
    pairs, at = _at(_pairs(rest[2:], "obstacle add"))
    ob = {"centre": centre, "C_ob": 2.0, "L_ob": 1.0}
    for k, v in pairs:
        key = {"C": "C_ob", "L": "L_ob", "C_ob": "C_ob", "L_ob": "L_ob"}.get(k)
        if key is None:
            raise CommandError(f"obstacle add: {k}: unknown; use C= and L=")
        ob[key] = number(k, v)
    return Parsed("obstacle", text, {"obstacles": [*current, ob]}, at, force)


#: one example per command, shown by ``help COMMAND``
EXAMPLES = {"set": "set mu=0.5 at=+2s", "pattern": "pattern double_ring mu=3",
            "orient": "orient phi=45 theta=0", "analyze": "analyze mu=0.5",
            "net": "net latency=100ms loss=0.2 agent=3", "hang": "hang 5 for=4s",
            "kill": "kill 3", "add": "add 2", "obstacle": "obstacle add 10,0,0 C=2 L=1",
            "setpoint": "setpoint 2 vx=0 vy=14 yaw=90", "guidance": "guidance 2 on"}


def help_text(topic: str | None, tables: Mapping[str, Any] | None = None) -> str:
    """The commands, or one with its syntax, an example and, for those that change the
    law, the names valid for the law in force (``tables``; None: not known yet)."""
    if topic:
        args, text = COMMANDS[topic]
        out = [f"{topic} {args}", f"  {text}"]
        if topic in ("set", "analyze"):
            names = sorted(parameter_names(tables), key=str.lower) if tables else []
            kind = (tables or {}).get("steering", {}).get("kind")
            out.append(f"  parameters of the law in force ({kind}): {', '.join(names)}"
                       if names else "  parameters: (no world heard yet)")
        if topic == "pattern":
            out.append("  patterns: " + ", ".join(PATTERN_NAMES))
            out.append("  or a steering kind: " + ", ".join(
                k for k in PATTERNS if k not in PATTERN_NAMES))
        if topic in EXAMPLES:
            out.append(f"  example: {EXAMPLES[topic]}")
        return "\n".join(out)
    w = max(len(k) for k in COMMANDS)
    return "\n".join(f"{k:<{w}}  {a}\n{'':<{w}}    {t}" for k, (a, t) in COMMANDS.items())
