"""The wire contract's messages (DESIGN.md section 3): every message is a frozen dataclass
declared once with its fields' kinds (:func:`swarm_protocol.codec.message`), encoded and
strictly decoded by :mod:`swarm_protocol.codec`. ``EXAMPLES`` holds one canonical instance
of every message (a test round-trips each and feeds every decoder garbage).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from swarm_protocol.codec import (
    BOOL,
    BYTES,
    DATA_KEY,
    FLOAT,
    ID,
    INT,
    MAX_BYTES,
    MESSAGES,
    OPT_ID,
    SCHEMA_VERSION,
    SHAPE_KEY,
    STR,
    TABLES,
    TYPE_KEY,
    V_KEY,
    DecodeError,
    Flat,
    Message,
    array,
    choice,
    decode,
    encode,
    fast_decoder,
    message,
    packer,
    plain,
)
from swarm_protocol.validate import strictly_ascending

Array = NDArray[np.float64]

__all__ = [
    "EXAMPLES",
    "MAX_BYTES",
    "MESSAGES",
    "ORDER_ACTIONS",
    "ORDER_STATES",
    "SCHEMA_VERSION",
    "Ack",
    "Command",
    "Control",
    "DecodeError",
    "Done",
    "Event",
    "Flat",
    "Formation",
    "Heartbeat",
    "Join",
    "Order",
    "OrderStatus",
    "Refusal",
    "Restart",
    "Sense",
    "SenseTick",
    "Signal",
    "Spawn",
    "Status",
    "Supervising",
    "Telemetry",
    "Tick",
    "Welcome",
    "decode",
    "encode",
    "fast_decoder",
    "plain",
]

# --------------------------------------------------------------------------------------
# the messages


@message("tick", tick=INT, t=FLOAT)
class Tick(Message):
    """The world's clock: control tick number and sim time [s]."""

    tick: int
    t: float


@message("join", nonce=STR, requested_id=OPT_ID, pid=INT, host=STR)
class Join(Message):
    """An agent asks to join; ``requested_id`` -1 lets the world choose; ``pid`` and
    ``host`` name its process in logs and events (nothing signals a PID an agent reports:
    kills and hangs go through the launcher that started it)."""

    nonce: str
    requested_id: int
    pid: int
    host: str


@message("welcome", nonce=STR, id=ID, tick=INT, t=FLOAT, model=STR, n_input=INT,
          tables=TABLES, formation=INT, clock=choice("lockstep", "realtime"), speed=FLOAT,
          watchdog=FLOAT, heartbeat=FLOAT, world_lost=choice("exit", "wait"),
          world_timeout=FLOAT, router_timeout=FLOAT)
class Welcome(Message):
    """The world's answer to a join: the agent's id, the law's tables in force (steering,
    repulsion, ..., dynamics), the formation sequence number they belong to, the clock
    mode and speed (sim s per wall s, realtime), the stale-data watchdog [s sim time],
    the heartbeat period [s wall], and what the agent does when the world's liveliness
    token goes (failsafe at once, then ``exit`` after ``world_timeout`` [s wall] or
    ``wait`` for a new world; a router gone ``router_timeout`` [s wall] counts as the
    world's loss)."""

    nonce: str
    id: int
    tick: int
    t: float
    model: str
    n_input: int
    tables: dict
    formation: int
    clock: str
    speed: float
    watchdog: float
    heartbeat: float
    world_lost: str
    world_timeout: float
    router_timeout: float


@message("refusal", nonce=STR, reason=STR)
class Refusal(Message):
    """The world's answer to a join it will not take (on the same key as a welcome): the
    id it asks for is flying in another process, whose pid and host ``reason`` names."""

    nonce: str
    reason: str


@message("supervising", host=STR, pid=INT, ids=array("<i8", None))
class Supervising(Message):
    """A per-host supervisor (``swarm supervise``, process ``pid`` on ``host``) started the
    processes of these agent ids, and says so about once a second: the world asks it, as
    it asks its launcher (world/signal), for their kills, hangs and continues. It signals
    only processes it started itself."""

    host: str
    pid: int
    ids: NDArray[np.int64]


@message("formation", seq=INT, apply_at=FLOAT, tables=TABLES)
class Formation(Message):
    """New law tables for every agent, applied at sim time ``apply_at`` [s] (the swarm
    bifurcates at once); applying one twice changes nothing. The world re-sends it to each
    agent, over that agent's command path, until the agent acknowledges it."""

    seq: int
    apply_at: float
    tables: dict


@message("ack", id=ID, seq=INT, state=choice("received", "applied"), t=FLOAT)
class Ack(Message):
    """Agent ``id`` has formation ``seq`` ("received": it will apply it at ``t`` [s sim]),
    or applied it at sim time ``t`` ("applied"). Sent for every copy received."""

    id: int
    seq: int
    state: str
    t: float


ORDER_ACTIONS = ("formation", "net", "kill", "hang", "cont", "add", "crash", "router",
                 "pause", "resume")


@message("order", origin=STR, seq=INT, action=choice(*ORDER_ACTIONS), apply_at=FLOAT,
          args=TABLES, forced=BOOL, text=STR)
class Order(Message):
    """A ground station's order to the world, ``seq`` counting per ``origin`` (the
    console's session); re-sent until the world answers, applied once.

    ``formation``: ``args`` is a schedule change (``{"steering": {"mu": 5.0}}``) that every
    agent applies at ``apply_at`` [s sim]; ``net``: impairment keys (``latency``, ``loss``,
    ...) plus optional ``agent`` and ``path`` (sense|command|all); ``kill``: ``ids``;
    ``hang``: ``ids`` and optional ``for`` [s sim] (SIGSTOP, SIGCONT after); ``cont``:
    ``ids`` (SIGCONT); ``add``: ``n``; ``crash``: none (the world kills itself);
    ``router``: ``down`` [s wall] (the launcher restarts it); ``pause``, ``resume``: none.
    ``forced``: sent past a failed pre-flight check (flagged in the events). ``text``: the
    command as typed."""

    origin: str
    seq: int
    action: str
    apply_at: float
    args: dict
    forced: bool
    text: str


ORDER_STATES = ("accepted", "refused", "delivered", "applied", "late", "failed")


@message("order_status", origin=STR, seq=INT, state=choice(*ORDER_STATES), formation=INT,
          apply_at=FLOAT, acked=array("<i8", None), missing=array("<i8", None), text=STR)
class OrderStatus(Message):
    """The world's answer to an order, re-published as its delivery progresses:
    ``accepted`` (formation seq assigned), ``refused`` (with the reason in ``text``),
    ``delivered`` (every live agent acknowledged), then the application report: ``applied``
    (every agent due applied it at ``apply_at``), ``late`` (every one applied it, some
    after ``apply_at``: ``text`` says who and by how much), or ``failed`` (the agents in
    ``missing`` had not acknowledged, or never applied it, by the deadline). Orders other
    than formations end ``applied`` or ``refused``."""

    origin: str
    seq: int
    state: str
    formation: int
    apply_at: float
    acked: NDArray[np.int64]
    missing: NDArray[np.int64]
    text: str


@message("status", t=FLOAT, tick=INT, clock=choice("lockstep", "realtime"), paused=BOOL,
          scenario=STR, model=STR, formation=INT, tables=TABLES, context=TABLES,
          fleet=TABLES)
class Status(Message):
    """The world's state for a ground station, about twice a second: sim time, the law's
    tables in force (formation ``formation``), what a pre-flight check needs (``context``:
    the scenario's dynamics, actuator, safety and control tables) and ``fleet``:
    ``{"agents": [[id, state, seconds since last heard, formation], ...]}``."""

    t: float
    tick: int
    clock: str
    paused: bool
    scenario: str
    model: str
    formation: int
    tables: dict
    context: dict
    fleet: dict


@message("sense", tick=INT, t=FLOAT, t_now=FLOAT, id=ID, pos=array("<f8", 3),
          vel=array("<f8", 3), nbr_ids=array("<i8", None), nbr_pos=array("<f8", None, 3),
          nbr_vel=array("<f8", None, 3), formation=INT)
class Sense(Message):
    """What agent ``id`` senses: its own position [m] and velocity [m/s] and its neighbours
    within Z_r (ids ascending), as the world saw them at sim time ``t``, delivered at
    ``t_now`` (later by the link's latency); ``formation`` the latest formation issued."""

    tick: int
    t: float
    t_now: float
    id: int
    pos: Array
    vel: Array
    nbr_ids: NDArray[np.int64]
    nbr_pos: Array
    nbr_vel: Array
    formation: int

    def check(self) -> None:
        k = self.nbr_ids.shape[0]
        if self.nbr_pos.shape[0] != k or self.nbr_vel.shape[0] != k:
            raise DecodeError(f"sense: nbr_pos: {self.nbr_pos.shape[0]} rows for {k} ids")
        ids = self.nbr_ids.tolist()
        if not strictly_ascending(ids):
            raise DecodeError("sense: nbr_ids: not strictly ascending")
        if self.id in ids:
            raise DecodeError("sense: nbr_ids: contains the agent itself")


@message("command", tick=INT, id=ID, u=array("<f8", None), mode=choice("law", "failsafe"),
          formation=INT, mavlink=BYTES)
class Command(Message):
    """Agent ``id``'s command for control tick ``tick`` (force [N], velocity [m/s], or
    speed [m/s] and heading [rad]); ``mode`` "failsafe" asks the vehicle to brake (second
    order) or slow down and hold heading (speed/heading) on its own. A UAV's guidance
    travels as its autopilot takes it: ``u`` empty and ``mavlink`` one MAVLink 2
    SET_POSITION_TARGET_LOCAL_NED frame (:mod:`swarm_protocol.mavlink`)."""

    tick: int
    id: int
    u: Array
    mode: str
    formation: int
    mavlink: bytes = b""

    def check(self) -> None:
        if self.mavlink:
            if self.u.shape[0] or self.mode != "law":
                raise DecodeError("command: mavlink: a guidance frame comes with an empty u "
                                  "and mode law")
        elif not 1 <= self.u.shape[0] <= 3:
            raise DecodeError(f"command: u: {self.u.shape[0]} components, expected 1-3")


@message("heartbeat", id=ID, seq=INT, state=choice("ok", "failsafe"), t=FLOAT)
class Heartbeat(Message):
    """The agent's application heartbeat (``t`` the last sim time it saw)."""

    id: int
    seq: int
    state: str
    t: float


@message("control", id=ID, action=choice("leave", "rejoin"), reason=STR, nonce=STR)
class Control(Message):
    """The world tells an agent it was removed: ``leave`` (exit), or ``rejoin`` (it was
    taken for hung: join again, asking for the same id). ``nonce`` is the join request of
    the membership it ends: a copy that comes after the agent has joined again (the world
    re-tells a removed agent that still talks) ends nothing."""

    id: int
    action: str
    reason: str
    nonce: str


@message("spawn", ids=array("<i8", None), t=FLOAT)
class Spawn(Message):
    """The world asks the launcher for agent processes with these ids (a fault adds them)."""

    ids: NDArray[np.int64]
    t: float


@message("signal", ids=array("<i8", None), how=choice("kill", "stop", "cont"), t=FLOAT)
class Signal(Message):
    """The world asks the launcher to signal the agent processes it started with these
    ids: SIGKILL (``kill``), SIGSTOP (``stop``: a hang) or SIGCONT (``cont``), at sim time
    ``t``. Only the launcher knows its processes' PIDs; nothing signals a PID an agent
    reported about itself."""

    ids: NDArray[np.int64]
    how: str
    t: float


@message("restart", role=choice("router"), down=FLOAT, t=FLOAT)
class Restart(Message):
    """The world asks the launcher to stop a process it started and start it again after
    ``down`` [s wall] (a fault: the router restarts; sim time ``t``)."""

    role: str
    down: float
    t: float


@message("done", t=FLOAT, reason=STR)
class Done(Message):
    """The run is over at sim time ``t``."""

    t: float
    reason: str


@message("telemetry", tick=INT, t=FLOAT, ids=array("<i8", None), pos=array("<f8", None, 3),
          vel=array("<f8", None, 3), u=array("<f8", None, None), min_separation=FLOAT)
class Telemetry(Message):
    """A swarm snapshot at sim time ``t``: ids (N,), positions (N, 3) [m], velocities
    (N, 3) [m/s], commands in force (N, k), and the smallest separation [m] (0 for N < 2)."""

    tick: int
    t: float
    ids: NDArray[np.int64]
    pos: Array
    vel: Array
    u: Array
    min_separation: float

    def check(self) -> None:
        n = self.ids.shape[0]
        if self.pos.shape[0] != n or self.vel.shape[0] != n or self.u.shape[0] != n:
            raise DecodeError(f"telemetry: pos: rows do not match {n} ids")


@message("event", t=FLOAT, kind=STR, agent=OPT_ID, text=STR, origin=STR)
class Event(Message):
    """Something that happened (join, leave, fail, hang, collision, fault, bad_message...)
    at sim time ``t`` [s], about ``agent`` (-1: none). ``origin``: the ground station
    whose order it answers (an order accepted or refused, the formation it starts) or
    that put it; "" for the world's own events. A console does not print those of its
    own origin: it printed the command's outcome."""

    t: float
    kind: str
    agent: int
    text: str
    origin: str = ""


# --------------------------------------------------------------------------------------
# codec


#: each thread's msgpack Packer (msgpack.packb makes one per call, which costs an agent a
#: fresh object on every command)
class SenseTick:
    """Every agent's sense message of one control tick, each ``encode(Sense(...))`` byte for
    byte, at a fraction of its cost: the states and the neighbour rows are gathered and made
    bytes once for the tick (one numpy call each, not three per agent), and each message is
    its slices of them in the wire map. ``ids`` (N,) int, ``pos`` and ``vel`` (N, 3) [m, m/s],
    the neighbour lists CSR (``indptr`` (N+1,), ``indices`` (K,), rows of ascending ids, as
    :func:`world.core.neighbours.neighbours_within` gives). A realtime world builds N of
    them every control period on its main thread, so this is on the world's critical path
    (``swarm bench runtime``)."""

    def __init__(self, tick: int, t: float, ids: NDArray[np.int64], pos: NDArray[np.float64],
                 vel: NDArray[np.float64], indptr: NDArray[np.int64],
                 indices: NDArray[np.int64], formation: int):
        self.head = {V_KEY: SCHEMA_VERSION, TYPE_KEY: Sense.TYPE, "tick": int(tick),
                     "t": float(t)}
        self.formation = int(formation)
        self.ids = ids.tolist()
        self.ptr = indptr.tolist()
        self.pos = np.ascontiguousarray(pos, dtype="<f8").tobytes()
        self.vel = np.ascontiguousarray(vel, dtype="<f8").tobytes()
        self.nbr_ids = np.ascontiguousarray(ids[indices], dtype="<i8").tobytes()
        self.nbr_pos = np.ascontiguousarray(pos[indices], dtype="<f8").tobytes()
        self.nbr_vel = np.ascontiguousarray(vel[indices], dtype="<f8").tobytes()

    def encode(self, i: int, t_now: float) -> bytes:
        """Row i's message, delivered at sim time ``t_now`` [s]."""
        a, b = self.ptr[i], self.ptr[i + 1]
        k = b - a
        wire = {**self.head, "t_now": float(t_now), "id": self.ids[i],
                "pos": {SHAPE_KEY: [3], DATA_KEY: self.pos[24 * i:24 * i + 24]},
                "vel": {SHAPE_KEY: [3], DATA_KEY: self.vel[24 * i:24 * i + 24]},
                "nbr_ids": {SHAPE_KEY: [k], DATA_KEY: self.nbr_ids[8 * a:8 * b]},
                "nbr_pos": {SHAPE_KEY: [k, 3], DATA_KEY: self.nbr_pos[24 * a:24 * b]},
                "nbr_vel": {SHAPE_KEY: [k, 3], DATA_KEY: self.nbr_vel[24 * a:24 * b]},
                "formation": self.formation}
        return packer().pack(wire)


# --------------------------------------------------------------------------------------
# one canonical example per message

#: the law's tables as a scenario's stage holds them (Fig. 4.14's ring)
_TABLES = {
    "steering": {"kind": "pitchfork_ring", "mu": -5.0, "r": 10.0, "alpha": 5.0,
                 "centre": [0.0, 0.0, 0.0], "phi_deg": 0.0, "theta_deg": 0.0},
    "walls": None, "obstacles": [],
    "repulsion": {"Cr": 1.0, "Lr": 0.5, "Zr": math.inf},
    "attraction": {"Ca": 0.0, "La": 1.0}, "alignment": {"Co": 0.0, "Lo": 1.0},
    "dynamics": {"model": "point_mass", "m": 1.0, "sigma": 2.0, "lambda_v": 0.5,
                 "lambda_psi": 0.5, "Vdot_max": math.inf, "psidot_max_deg": math.inf,
                 "V_max": math.inf, "u_c": 0.0, "R_t": None, "mu_g": None},
}

EXAMPLES: dict[str, Message] = {
    "tick": Tick(tick=42, t=4.2),
    "join": Join(nonce="3f2a9c", requested_id=-1, pid=4242, host="ground-1"),
    "welcome": Welcome(nonce="3f2a9c", id=7, tick=0, t=0.0, model="point_mass", n_input=3,
                       tables=_TABLES, formation=0, clock="lockstep", speed=1.0, watchdog=1.0,
                       heartbeat=0.1, world_lost="exit", world_timeout=3.0,
                       router_timeout=30.0),
    "refusal": Refusal(nonce="3f2a9c", reason="agent 7 flies in pid 4242 on ground-1"),
    "supervising": Supervising(host="ground-2", pid=5150, ids=np.array([10, 11, 12])),
    "formation": Formation(seq=1, apply_at=30.0, tables=_TABLES),
    "ack": Ack(id=7, seq=1, state="received", t=30.0),
    "order": Order(origin="a41c", seq=3, action="formation", apply_at=31.0,
                   args={"steering": {"mu": 5.0}}, forced=False, text="set mu=5 at=+1s"),
    "order_status": OrderStatus(origin="a41c", seq=3, state="accepted", formation=2,
                                apply_at=31.0, acked=np.array([0, 1]), missing=np.array([2]),
                                text="formation 2 at t = 31 s"),
    "status": Status(t=30.0, tick=300, clock="lockstep", paused=False,
                     scenario="fig4_14_ring", model="point_mass", formation=1,
                     tables=_TABLES, context={"actuator": {"u_max": math.inf}},
                     fleet={"agents": [[0, "ok", 0.02, 1], [1, "failsafe", 0.5, 1]]}),
    "sense": Sense(tick=42, t=4.1, t_now=4.2, id=7, pos=np.array([1.0, 2.0, 0.0]),
                   vel=np.array([0.1, 0.0, 0.0]), nbr_ids=np.array([2, 9]),
                   nbr_pos=np.array([[1.5, 2.0, 0.0], [0.0, 2.5, 0.0]]),
                   nbr_vel=np.zeros((2, 3)), formation=0),
    "command": Command(tick=42, id=7, u=np.array([0.5, -0.25, 0.0]), mode="law", formation=0),
    "heartbeat": Heartbeat(id=7, seq=120, state="ok", t=4.2),
    "control": Control(id=7, action="leave", reason="removed by faults[0]",
                       nonce="3f2a9c"),
    "spawn": Spawn(ids=np.array([30, 31]), t=40.0),
    "restart": Restart(role="router", down=2.0, t=40.0),
    "signal": Signal(ids=np.array([3]), how="kill", t=40.0),
    "done": Done(t=100.0, reason="t_end"),
    "telemetry": Telemetry(tick=42, t=4.2, ids=np.array([0, 1]),
                           pos=np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]]),
                           vel=np.zeros((2, 3)), u=np.zeros((2, 3)), min_separation=1.0),
    "event": Event(t=4.2, kind="join", agent=7, text="agent 7 joined (pid 4242)"),
}
