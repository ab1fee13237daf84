"""The scenario schema (DESIGN.md section 2): its tables and keys with their types and
defaults, the checks of every value, the validated :class:`Scenario`, and its stages (the
law's tables in force between two times of the schedule; a change checked and merged).


A scenario is a TOML file (data, never code) in ``scenarios/`` named after the thesis figure
or table it reproduces. The same file configures the batch simulator and the distributed
runtime. Keys are the thesis's symbols, values are SI unless the key's name says otherwise
(``phi_deg``, ``psidot_max_deg``). Defaults live here and only here.

Every problem is reported as ``FILE:LINE: key: reason`` (or ``--set key: reason``) through
:class:`ScenarioError`, and nothing runs: an unknown key, a wrong type, a missing value and
an out-of-range value are all errors; a typo never falls back to a default.

Layout (see ``scenarios/README.md`` for the full key list)::

    title, reproduces, t_end
    [agents]       n, seed, init, spread, centre, velocity_spread, speed, planar, min_spacing
    [dynamics]     model, m, sigma, lambda_v, lambda_psi, Vdot_max, psidot_max_deg, V_max, u_c
    [steering]     kind, <the kind's parameters>, centre, phi_deg, theta_deg
    [walls]        Ac, Lc, x, y, z
    [[obstacles]]  centre, C_ob, L_ob
    [repulsion]    Cr, Lr, Zr          [attraction] Ca, La          [alignment] Co, Lo
    [actuator]     u_max
    [integration]  method, dt, sample_dt, rtol, atol, threads         [control] dt
    [safety]       d_collision
    [[schedule]]   t, then changes to steering/walls/obstacles/repulsion/attraction/alignment
                   and dynamics.sigma, dynamics.u_c, dynamics.V_max
    [[faults]]     t, and remove = k (or ids = [...], with how = leave|kill|hang, hang_for)
                   or add = k (with init, spread, centre); swarm up only: crash = "world",
                   router = "restart" (down), net = sense|command|all (latency, loss, ...)
    [network]      latency, jitter, loss, ge_p, ge_r, ge_loss, uplink_*, seed (distributed)
    [[links]]      agent, direction, and any of network's impairment keys for that agent
    [runtime]      clock, speed, deadline, watchdog, heartbeat, heartbeat_timeout, ...,
                   u_max, command_timeout, diverge_window, diverge_speed

Reading a file and ``--set`` overrides: :mod:`swarm.loader`.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from swarm_protocol.faults import (
    FAULT_KINDS,
    FAULT_NET,
    IMPAIRMENT_KEYS,
    IMPAIRMENT_TIMES,
    PROCESS_FAULTS,
    check_fault,
)
from swarm_protocol.validate import ParameterError, quote

__all__ = [
    "ARRAY_TABLES",
    "DEFAULT_ATOL",
    "DEFAULT_RTOL",
    "FAULT_NET",
    "IMPAIRMENT_KEYS",
    "IMPAIRMENT_TIMES",
    "LAW_TABLES",
    "METHODS",
    "PROCESS_FAULTS",
    "SCHEDULE_DYNAMICS",
    "Scenario",
    "ScenarioError",
    "Stage",
    "check_change",
    "check_entry",
    "merge_change",
    "stages",
    "validate",
]

#: integration.method: the continuous law, adaptive Dormand-Prince (the default), or sampled
#: control (a zero-order hold over each control period, RK4 between: the distributed run's)
METHODS = ("dopri5", "sampled")
#: dopri5's default tolerances. The thesis ran ode45 (Section 1.6) and prints none; at
#: ode45's own defaults (rtol 1e-3, atol 1e-6) E(t) rises by 1 % in one step at a close
#: approach (fig4_26) and a slow cluster settles 0.5 m off (table5_1), so the default is
#: tighter, where every scenario keeps the thesis's energy claim
DEFAULT_RTOL, DEFAULT_ATOL = 1e-6, 1e-9
#: dynamics.origin's default [deg, deg, m]: ArduPilot SITL's home (CMAC, Canberra), where
#: MAVProxy and QGroundControl users are used to seeing a simulated vehicle
DEFAULT_ORIGIN = (-35.363261, 149.165230, 584.0)


class ScenarioError(ValueError):
    """A bad scenario: ``where`` is ``FILE:LINE`` or ``--set``; ``key`` the dotted key."""

    def __init__(self, where: str, key: str, reason: str):
        self.where, self.key, self.reason = where, key, reason
        super().__init__(f"{where}: {key}: {reason}")


# --------------------------------------------------------------------------------------
# the schema: table -> key -> (type, default); REQUIRED marks a key without default

REQUIRED = object()
VEC3 = "vec3"  # three numbers
VEC3_OR_NUMBER = "vec3|number"
PAIR = "pair"  # two numbers (wall bounds)
NUMBER = "number"
INF = math.inf


SCHEMA: dict[str, dict[str, tuple[Any, Any]]] = {
    "": {
        "title": (str, ""),
        "reproduces": (str, ""),
        "notes": (str, ""),
        "t_end": (NUMBER, REQUIRED),
    },
    "agents": {
        "n": (int, REQUIRED),
        "seed": (int, 0),
        "init": (str, "randn"),  # randn: normal about centre; uniform: box centre +- spread;
        # pco: on the projected circular orbit pco_radius, phases alpha0_deg + k 360/n
        "pco_radius": (NUMBER, None),  # [m]
        # given: the positions, one [x, y, z] per agent, heading +x at `speed`, or with
        # `velocities`, one [vx, vy, vz] per agent
        "positions": (list, None),
        "velocities": (list, None),
        "alpha0_deg": (NUMBER, 0.0),  # [deg]
        "spread": (VEC3_OR_NUMBER, 1.0),  # [m] std (randn) or half-width (uniform) per axis
        "centre": (VEC3, (0.0, 0.0, 0.0)),  # [m]
        "velocity_spread": (NUMBER, 1.0),  # [m/s] std of each initial velocity component
        "speed": (NUMBER, None),  # [m/s] if given: every agent's initial speed, random heading
        "planar": (bool, False),  # z = 0 and vz = 0 initially
        "min_spacing": (NUMBER, 0.0),  # [m] no two agents start closer than this
    },
    "dynamics": {
        "model": (str, "point_mass"),
        "m": (NUMBER, 1.0),  # [kg]
        "sigma": (NUMBER, 0.0),  # [kg/s] dissipation of the second-order law
        "lambda_v": (NUMBER, 0.5),  # [1/s] speed/heading vehicle (Table 5.3)
        "lambda_psi": (NUMBER, 0.5),  # [1/s]
        "Vdot_max": (NUMBER, INF),  # [m/s^2]
        "psidot_max_deg": (NUMBER, INF),  # [deg/s]
        "V_max": (NUMBER, INF),  # [m/s] cap on the commanded speed (first order, guidance)
        "u_c": (NUMBER, 0.0),  # [m/s] forward drift of the speed/heading guidance (5.18)
        "R_t": (NUMBER, None),  # [m] the target's circular orbit (hcw, relative_two_body)
        "mu_g": (NUMBER, None),  # [m^3/s^2] gravitational parameter; default Earth's (6.4)
        # [deg, deg, m] the local frame's origin on WGS-84 (latitude, longitude, altitude
        # above mean sea level): a UAV's GLOBAL_POSITION_INT and HOME_POSITION
        "origin": (VEC3, DEFAULT_ORIGIN),
    },
    "steering": {  # plus the parameters of the kind (checked when the law is built)
        "kind": (str, REQUIRED),
        "centre": (VEC3, (0.0, 0.0, 0.0)),  # [m] where the pattern is centred
        "phi_deg": (NUMBER, 0.0),  # orientation, Eqs. 4.13-4.16 [deg]
        "theta_deg": (NUMBER, 0.0),
    },
    "walls": {"Ac": (NUMBER, REQUIRED), "Lc": (NUMBER, REQUIRED), "x": (PAIR, None),
              "y": (PAIR, None), "z": (PAIR, None)},
    "obstacles": {"centre": (VEC3, REQUIRED), "C_ob": (NUMBER, REQUIRED),
                  "L_ob": (NUMBER, REQUIRED)},
    "repulsion": {"Cr": (NUMBER, REQUIRED), "Lr": (NUMBER, REQUIRED), "Zr": (NUMBER, INF)},
    "attraction": {"Ca": (NUMBER, 0.0), "La": (NUMBER, 1.0)},
    "alignment": {"Co": (NUMBER, 0.0), "Lo": (NUMBER, 1.0)},
    "actuator": {"u_max": (NUMBER, INF)},  # [N] (second order) or [m/s] (first order)
    "integration": {"method": (str, "dopri5"), "dt": (NUMBER, 0.01),
                    "sample_dt": (NUMBER, 0.1), "rtol": (NUMBER, DEFAULT_RTOL),
                    "atol": (NUMBER, DEFAULT_ATOL),
                    # the continuous law's pair pass on this many threads (default: the
                    # CPUs the process may use, at most 8); the result is the same for any
                    "threads": (int, None)},
    "control": {"dt": (NUMBER, None)},  # [s] control period; default: integration.dt
    "safety": {"d_collision": (NUMBER, 0.05)},  # [m] closer than this is a collision
    "schedule": {"t": (NUMBER, REQUIRED)},  # plus changes (LAW_TABLES)
    "faults": {"t": (NUMBER, REQUIRED), "remove": (int, None), "ids": (list, None),
               "add": (int, None),
               # where added agents appear (default: as [agents]); they keep min_spacing
               # from every agent already flying
               "init": (str, None), "spread": (VEC3_OR_NUMBER, None), "centre": (VEC3, None),
               # how removed agents go (swarm up): told to leave, SIGKILL, or SIGSTOP
               # (SIGCONT after hang_for [s sim], if given); the batch simulator removes them
               "how": (str, "leave"), "hang_for": (NUMBER, None),
               # process faults (swarm up only): crash = "world"; router = "restart" with
               # down [s wall]; net = sense|command|all with impairment keys (and agent)
               "crash": (str, None), "router": (str, None), "down": (NUMBER, 1.0),
               "net": (str, None), "agent": (int, None),
               **{k: (NUMBER, None) for k in IMPAIRMENT_KEYS}},
    # the distributed runtime (swarm up / swarm world); the batch simulator ignores these
    "network": {  # every link's impairment (world.core.impairment), scheduled in sim time
        "latency": (NUMBER, 0.0),  # [s] fixed delay, world -> agent (what it senses)
        "jitter": (NUMBER, 0.0),  # [s] std of a normal added delay (never below 0)
        "loss": (NUMBER, 0.0),  # Bernoulli loss probability
        "ge_p": (NUMBER, 0.0),  # Gilbert-Elliott: P(good -> bad) per packet
        "ge_r": (NUMBER, 1.0),  # P(bad -> good)
        "ge_loss": (NUMBER, 1.0),  # loss probability in the bad state
        # agent -> world (its command); default: the same as the downlink
        "uplink_latency": (NUMBER, None), "uplink_jitter": (NUMBER, None),
        "uplink_loss": (NUMBER, None),
        # the command path: formation changes to an agent and its acknowledgements back
        # (relayed by the world); default: the same as the downlink
        "command_latency": (NUMBER, None), "command_jitter": (NUMBER, None),
        "command_loss": (NUMBER, None),
        "seed": (int, 0),
    },
    "links": {  # per-agent overrides of [network]: agent = id, direction = down|up|both
        "agent": (int, REQUIRED), "direction": (str, "both"),
        **{k: (NUMBER, None) for k in IMPAIRMENT_KEYS},
    },
    "runtime": {
        "clock": (str, "lockstep"),  # lockstep (deterministic) or realtime
        "speed": (NUMBER, 1.0),  # realtime: sim seconds per wall second
        "deadline": (NUMBER, 1.0),  # [s wall] lockstep: wait this long for a command
        "watchdog": (NUMBER, 0.5),  # [s sim] agent: no sense message -> failsafe
        # [s wall] agent heartbeat period (a command counts as one): 4 per timeout. An
        # agent's waker thread looks at its deadline twice a period, each look a wake-up
        # of the process, so a shorter period costs every agent CPU (swarm bench runtime)
        "heartbeat": (NUMBER, 0.25),
        "heartbeat_timeout": (NUMBER, 1.0),  # [s wall] world: silent this long -> failed
        "join_timeout": (NUMBER, 60.0),  # [s wall] world: wait for the agents to join
        # [s wall] a formation not acknowledged by every live agent by then has failed
        "order_deadline": (NUMBER, 10.0),
        "telemetry_dt": (NUMBER, 0.1),  # [s sim] telemetry period
        # agent: the world's liveliness token gone -> failsafe at once; then "exit" after
        # world_timeout [s wall] without a world, or "wait" (in failsafe) for a new one
        "world_lost": (str, "exit"),
        "world_timeout": (NUMBER, 3.0),
        # [s wall] a router gone this long is gone for good: the world stops with an
        # error, an agent takes its world for lost
        "router_timeout": (NUMBER, 30.0),
        # the actuator limit a realtime run flies when the scenario sets none
        # (actuator.u_max = inf): [N] (second order) or [m/s] (first order). A command
        # applied a period late can make the loop unstable where an unbounded field is
        # stiff; a bounded one cannot diverge (docs/operations.md)
        "u_max": (NUMBER, 50.0),
        # [s sim] the world flies a vehicle's failsafe when its latest command is older
        # than this (counted and reported); default: 5 control periods
        "command_timeout": (NUMBER, None),
        # the divergence watchdog (world.core.watchdog): its window [s sim] and the speed
        # [m/s] below which an agent's energy excess is never a divergence
        "diverge_window": (NUMBER, 0.5),
        "diverge_speed": (NUMBER, 5.0),
    },
}
#: tables whose contents a schedule entry may change (the law, not the vehicles)
LAW_TABLES = ("steering", "walls", "obstacles", "repulsion", "attraction", "alignment")
SCHEDULE_DYNAMICS = ("sigma", "u_c", "V_max")
ARRAY_TABLES = ("obstacles", "schedule", "faults", "links")
OPEN_TABLES = ("steering",)  # may hold the kind's own parameters


# --------------------------------------------------------------------------------------
# the typed result


@dataclass(frozen=True)
class Scenario:
    """A validated scenario: plain data (tables as dicts of checked, converted values).

    ``source`` the file (or "<string>"), ``lines`` dotted key -> line, for error messages
    raised later (when the law is built from ``steering``): use :meth:`error`.
    """

    name: str
    source: str
    data: Mapping[str, Any]
    lines: Mapping[str, int] = field(repr=False, compare=False)
    overridden: frozenset[str] = field(default=frozenset(), repr=False, compare=False)

    def __getitem__(self, table: str) -> Any:
        return self.data[table]

    @property
    def t_end(self) -> float:
        return self.data[""]["t_end"]

    def where(self, key: str) -> str:
        if key in self.overridden:
            return "--set"
        line = self.lines.get(key)
        while line is None and "." in key:
            key = key.rsplit(".", 1)[0]
            line = self.lines.get(key)
        return f"{self.source}:{line}" if line else self.source

    def error(self, key: str, reason: str) -> ScenarioError:
        return ScenarioError(self.where(key), key, reason)


# --------------------------------------------------------------------------------------
# conversion and checks


def _type_error(fail, key: str, expected: str, value: Any) -> None:
    fail(key, f"must be {expected}, got {quote(value)}")


_PLAIN = {str: "a string", bool: "true or false", list: "a list"}  # kind -> what it must be


def _convert(fail, key: str, kind: Any, value: Any) -> Any:
    if kind is NUMBER:
        if isinstance(value, bool) or not isinstance(value, int | float):
            _type_error(fail, key, "a number", value)
        if isinstance(value, float) and math.isnan(value):
            fail(key, "must be a number, got nan")
        return float(value)
    if kind is int:
        if isinstance(value, bool) or not isinstance(value, int):
            _type_error(fail, key, "a whole number", value)
        return value
    if kind in _PLAIN:
        if not isinstance(value, kind):
            _type_error(fail, key, _PLAIN[kind], value)
        return value
    if kind in (VEC3, PAIR, VEC3_OR_NUMBER):
        n = 2 if kind is PAIR else 3
        if kind is VEC3_OR_NUMBER and isinstance(value, int | float) and not isinstance(
            value, bool
        ):
            value = [value] * 3
        if not isinstance(value, list) or len(value) != n:
            _type_error(fail, key, f"a list of {n} numbers", value)
        return tuple(_convert(fail, f"{key}[{i}]", NUMBER, v) for i, v in enumerate(value))
    raise AssertionError(kind)  # pragma: no cover


def _check_table(fail, name: str, raw: Any, schema: Mapping[str, tuple[Any, Any]],
                 open_keys: bool = False) -> dict[str, Any]:
    if not isinstance(raw, dict):
        fail(name, f"must be a table, got {quote(raw)}")
    out: dict[str, Any] = {}
    for key, value in raw.items():
        full = f"{name}.{key}" if name else key
        if key in schema:
            out[key] = _convert(fail, full, schema[key][0], value)
        elif open_keys:
            if isinstance(value, list):
                out[key] = [_convert(fail, f"{full}[{i}]", NUMBER, v)
                            for i, v in enumerate(value)]
            elif isinstance(value, str | bool):
                out[key] = value
            else:
                out[key] = _convert(fail, full, NUMBER, value)
        else:
            known = ", ".join(sorted(schema))
            fail(full, f"unknown key; known: {known}")
    for key, (kind, default) in schema.items():
        if key not in out:
            if default is REQUIRED:
                fail(f"{name}.{key}" if name else key, "missing (required)")
            # defaults take the same conversion as written values (spread 1.0 -> 3 numbers)
            out[key] = default if default is None else _convert(fail, key, kind, (
                list(default) if isinstance(default, tuple) else default))
    return out


def validate(fail, doc: dict[str, Any]) -> dict[str, Any]:
    known_tables = set(SCHEMA) - {""}
    top = {k: v for k, v in doc.items() if not isinstance(v, dict | list) or k not in SCHEMA}
    for k, v in top.items():
        if k in known_tables:
            fail(k, f"must be a table, got {quote(v)}")
    data: dict[str, Any] = {"": _check_table(fail, "", top, SCHEMA[""])}
    for table in known_tables:
        raw = doc.get(table)
        if table in ARRAY_TABLES:
            if raw is None:
                data[table] = []
                continue
            if not isinstance(raw, list):
                fail(table, f"must be an array of tables ([[{table}]]), got {quote(raw)}")
            data[table] = [
                check_entry(fail, table, i, entry) for i, entry in enumerate(raw)
            ]
        elif raw is None:
            if table in ("agents", "steering", "repulsion"):
                fail(table, "missing (required table)")
            required = any(d is REQUIRED for _, d in SCHEMA[table].values())
            data[table] = None if required else _check_table(fail, table, {}, SCHEMA[table])
        else:
            data[table] = _check_table(fail, table, raw, SCHEMA[table], table in OPEN_TABLES)
    _check_values(fail, data)
    return data


def check_entry(fail, table: str, i: int, entry: Any) -> dict[str, Any]:
    name = f"{table}[{i}]"
    if table != "schedule":
        return _check_table(fail, name, entry, SCHEMA[table])
    if not isinstance(entry, dict):
        fail(name, f"must be a table, got {quote(entry)}")
    out: dict[str, Any] = {"t": None}
    for key, value in entry.items():
        full = f"{name}.{key}"
        if key == "t":
            out["t"] = _convert(fail, full, NUMBER, value)
        elif key == "obstacles":
            if not isinstance(value, list):
                fail(full, "must be a list of obstacle tables")
            out[key] = [_check_table(fail, f"{full}[{j}]", o, SCHEMA["obstacles"])
                        for j, o in enumerate(value)]
        elif key in LAW_TABLES:
            schema = {k: (t, None) for k, (t, _) in SCHEMA[key].items()}
            changes = _check_table(fail, full, value, schema, key in OPEN_TABLES)
            out[key] = {k: v for k, v in changes.items() if k in value}
        elif key == "dynamics":
            if not isinstance(value, dict):
                fail(full, f"must be a table, got {quote(value)}")
            for k in value:
                if k not in SCHEDULE_DYNAMICS:
                    fail(f"{full}.{k}", "a schedule may change only "
                         + ", ".join(f"dynamics.{d}" for d in SCHEDULE_DYNAMICS))
            out[key] = {k: _convert(fail, f"{full}.{k}", NUMBER, v) for k, v in value.items()}
        else:
            fail(full, "a schedule entry holds t and changes to "
                 + ", ".join((*LAW_TABLES, "dynamics")))
    if out["t"] is None:
        fail(f"{name}.t", "missing (required)")
    return out


def _check_values(fail, data: dict[str, Any]) -> None:
    """Ranges that the schema's types cannot say (the law's own checks come later)."""
    top, agents = data[""], data["agents"]
    if not top["t_end"] > 0:
        fail("t_end", f"must be > 0, got {quote(top['t_end'])}")
    if agents["n"] < 1:
        fail("agents.n", f"must be >= 1, got {quote(agents['n'])}")
    if agents["init"] not in ("randn", "uniform", "pco", "given"):
        fail("agents.init",
             f"unknown value {quote(agents['init'])}; known: given, pco, randn, uniform")
    if agents["init"] == "given":
        rows = agents["positions"]
        if not isinstance(rows, list) or len(rows) != agents["n"]:
            fail("agents.positions", f"needs {agents['n']} [x, y, z] rows for init = given")
        for i, row in enumerate(rows):
            _convert(fail, f"agents.positions[{i}]", VEC3, row)
        vels = agents["velocities"]
        if vels is not None:
            if not isinstance(vels, list) or len(vels) != agents["n"]:
                fail("agents.velocities", f"needs {agents['n']} [vx, vy, vz] rows")
            if agents["speed"] is not None:
                fail("agents.velocities", "give either velocities or speed, not both")
            for i, row in enumerate(vels):
                _convert(fail, f"agents.velocities[{i}]", VEC3, row)
    elif agents["velocities"] is not None:
        fail("agents.velocities", "only with init = \"given\"")
    if agents["init"] == "pco" and not (agents["pco_radius"] or 0) > 0:
        fail("agents.pco_radius", "must be > 0 when agents.init = \"pco\"")
    dyn = data["dynamics"]
    if dyn["model"] in ("hcw", "relative_two_body") and not (dyn["R_t"] or 0) > 0:
        fail("dynamics.R_t", f"must be > 0 for dynamics.model = {quote(dyn['model'])}")
    lat, lon, alt = dyn["origin"]
    if not (-90.0 < lat < 90.0 and -180.0 <= lon <= 180.0 and math.isfinite(alt)):
        fail("dynamics.origin", f"[latitude, longitude, altitude] within (-90, 90), "
             f"[-180, 180] deg and finite, got {list(dyn['origin'])!r}")
    if any(s < 0 for s in agents["spread"]):
        fail("agents.spread", f"must be >= 0, got {list(agents['spread'])!r}")
    integ = data["integration"]
    if integ["method"] == "rk4":
        fail("integration.method", '"rk4" is now called "sampled" (sampled control: the '
             'command held over each control period, RK4 between ticks); the default, '
             '"dopri5", is the continuous law')
    if integ["method"] not in METHODS:
        fail("integration.method", f"unknown value {quote(integ['method'])}; known: "
             f"{', '.join(METHODS)}")
    for key in ("dt", "sample_dt", "rtol", "atol"):
        if not 0 < integ[key] < math.inf:
            fail(f"integration.{key}", f"must be > 0 and finite, got {quote(integ[key])}")
    if integ["threads"] is not None and integ["threads"] < 1:
        fail("integration.threads", f"must be >= 1, got {quote(integ['threads'])}")
    if data["control"]["dt"] is not None:
        ratio = data["control"]["dt"] / integ["dt"]
        if (not 0 < data["control"]["dt"] < math.inf or not math.isfinite(ratio)
                or abs(ratio - round(ratio)) > 1e-9):
            fail("control.dt", f"must be a whole multiple of integration.dt = {integ['dt']}, "
                 f"got {data['control']['dt']!r}")
    if not data["safety"]["d_collision"] >= 0:
        fail("safety.d_collision", "must be >= 0")
    t_prev = 0.0
    for i, e in enumerate(data["schedule"]):
        if not t_prev < e["t"] < top["t_end"]:
            fail(f"schedule[{i}].t", f"must be after the previous change ({t_prev:g} s) and "
                 f"before t_end = {top['t_end']:g} s, got {e['t']:g}")
        t_prev = e["t"]
    net, rt = data["network"], data["runtime"]
    for key in (f"{path}{k}" for path in ("", "uplink_", "command_") for k in IMPAIRMENT_TIMES):
        if net[key] is not None and not net[key] >= 0:
            fail(f"network.{key}", f"must be >= 0 [s], got {quote(net[key])}")
    for i, ln in enumerate([net, *data["links"]]):
        where = "network" if i == 0 else f"links[{i - 1}]"
        for key in (*IMPAIRMENT_KEYS[len(IMPAIRMENT_TIMES):], "uplink_loss", "command_loss"):
            if ln.get(key) is not None and not 0 <= ln[key] <= 1:
                fail(f"{where}.{key}", f"must be a probability in [0, 1], got {quote(ln[key])}")
        if i and ln["direction"] not in ("down", "up", "both"):
            fail(f"{where}.direction", f"unknown value {quote(ln['direction'])}; known: both, "
                 "down, up")
        if i and ln["agent"] < 0:
            fail(f"{where}.agent", f"must be an agent id >= 0, got {quote(ln['agent'])}")
    if rt["clock"] not in ("lockstep", "realtime"):
        fail("runtime.clock", f"unknown value {quote(rt['clock'])}; known: lockstep, realtime")
    if rt["world_lost"] not in ("exit", "wait"):
        fail("runtime.world_lost", f"unknown value {quote(rt['world_lost'])}; known: exit, wait")
    for key in ("speed", "deadline", "watchdog", "heartbeat", "heartbeat_timeout",
                "join_timeout", "telemetry_dt", "order_deadline", "world_timeout",
                "router_timeout", "u_max", "diverge_window", "diverge_speed",
                "command_timeout"):
        if key == "command_timeout" and rt[key] is None:
            continue
        if not rt[key] > 0:
            fail(f"runtime.{key}", f"must be > 0, got {quote(rt[key])}")
    if not rt["heartbeat_timeout"] >= 2 * rt["heartbeat"]:  # beats come <= 1.5 periods apart
        fail("runtime.heartbeat_timeout", f"must be at least twice runtime.heartbeat "
             f"({rt['heartbeat']:g} s), got {quote(rt['heartbeat_timeout'])}")
    for i, f in enumerate(data["faults"]):
        kinds = [k for k in FAULT_KINDS if f[k] is not None]
        if len(kinds) != 1:
            fail(f"faults[{i}]", "needs exactly one of remove = k, ids = [...], add = k, "
                 'crash = "world", router = "restart", net = "sense|command|all"')
        check_fault(fail, f"faults[{i}]", f, kinds[0])
        if not 0 < f["t"] < top["t_end"]:
            fail(f"faults[{i}].t", f"must be inside (0, t_end), got {f['t']:g}")
        for k in ("remove", "add"):
            if f[k] is not None and f[k] < 1:
                fail(f"faults[{i}].{k}", f"must be >= 1, got {quote(f[k])}")
        if f["init"] is not None and f["init"] not in ("randn", "uniform"):
            fail(f"faults[{i}].init", f"unknown value {quote(f['init'])}; known: randn, uniform")
        if f["ids"] is not None and not all(isinstance(v, int) and not isinstance(v, bool)
                                            for v in f["ids"]):
            fail(f"faults[{i}].ids", f"must be whole numbers, got {quote(f['ids'])}")


# --------------------------------------------------------------------------------------
# stages: the parameter tables in force between two schedule times


@dataclass(frozen=True)
class Stage:
    """One interval [t0, t1) of the schedule and the law's tables in force there.

    ``index`` 0 for the initial parameters; ``key_prefix`` where its values were written
    (``""`` for the top-level tables, ``schedule[i].`` for a change), for error messages.
    """

    index: int
    t0: float
    t1: float
    tables: Mapping[str, Any]
    key_prefix: str


def merge_change(tables: Mapping[str, Any], change: Mapping[str, Any]) -> dict[str, Any]:
    """The law's tables after a change (a schedule entry, or a console's order): each
    table merges into the one in force; a new ``steering.kind`` replaces the steering
    table (keeping its placement) and ``obstacles`` replaces the list. A new dict."""
    current = copy.deepcopy(dict(tables))
    for table, values in change.items():
        if table == "t":
            continue
        if table == "obstacles":
            current["obstacles"] = copy.deepcopy(values)
        elif table == "steering" and "kind" in values:
            keep = {k: current["steering"][k] for k in ("centre", "phi_deg", "theta_deg")
                    if k in current["steering"]}
            current["steering"] = {**keep, **values}
        elif current.get(table) is None:
            current[table] = dict(values)
        else:
            current[table] = {**current[table], **values}
    return current


def check_change(change: Any, name: str = "order") -> dict[str, Any]:
    """A change as a schedule entry holds it (without ``t``), checked and converted;
    ParameterError naming the key (``steering.mu``) otherwise."""

    def fail(key: str, reason: str):
        raise ParameterError(key.removeprefix("schedule[0]."), reason)

    if not isinstance(change, dict) or not change:
        fail(name, "must be a non-empty table of changes")
    out = check_entry(fail, "schedule", 0, {"t": 0.0, **change})
    del out["t"]
    return out


def stages(sc: Scenario) -> list[Stage]:
    """The schedule as consecutive stages, each change merged into the previous tables
    (:func:`merge_change`)."""
    current = {t: copy.deepcopy(sc[t]) for t in LAW_TABLES}
    current["dynamics"] = dict(sc["dynamics"])  # a schedule changes only SCHEDULE_DYNAMICS
    times = [e["t"] for e in sc["schedule"]] + [sc.t_end]
    out = [Stage(0, 0.0, times[0], copy.deepcopy(current), "")]
    for i, change in enumerate(sc["schedule"]):
        current = merge_change(current, change)
        out.append(Stage(i + 1, change["t"], times[i + 1], copy.deepcopy(current),
                         f"schedule[{i}]."))
    return out
