"""The realtime start (DESIGN.md section 5): what the world does before its clock starts so
that tick 0 is on time (the compiled kernels loaded, each agent's keys rehearsed, the
clock's one message sent ahead), and the SCHED_FIFO priority the clocked loop asks for.

Given the bus, keys and clocks (:class:`~world.runtime.context.Context`), what the agents
sense of a state (``sensed``) and ``pump`` (handle what arrives, waiting up to a
timeout)."""

from __future__ import annotations

import contextlib
import importlib
import math
import os
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from agent.core.guarantees import energy
from swarm_protocol.messages import Command, SenseTick, Tick, encode, fast_decoder
from world.core.neighbours import closest_pair, neighbours_within
from world.runtime.commands import REHEARSAL_TICK
from world.runtime.context import Context

__all__ = ["START_LEAD", "announce_start", "later_threads_ordinary", "realtime_priority",
           "rehearse", "warm_up"]

Array = NDArray[np.float64]
Sensed = Callable[[Array, Array], tuple[Array, Array, Any]]
REHEARSAL_WAIT = 2.0  # [s wall] the longest the rehearsal waits for the agents' answers
#: [s wall] realtime: the start's clock message goes out this long before tick 0's sense
#: messages, its time that much before the start (an agent's watchdog runs from when the
#: start falls due). Each agent takes it through its inbox and waker thread: sent with
#: tick 0's sense messages it would double every agent's work at the tick with the
#: largest burst; 30 ms ahead, it is handled before that burst comes
START_LEAD = 0.03


def warm_up(x: Array, model, law, model_params, sc, sensed: Sensed) -> None:
    """Load the compiled kernels a tick uses now, while the agents start, not on the
    first tick (that would be a late first tick in realtime)."""
    u = np.zeros((x.shape[0], law.n_input))
    pos, vel, _ = sensed(x, u)
    closest_pair(pos)
    # the run's collision search (engine.run: agents within safety.d_collision) takes
    # the cell list, which a swarm that senses everyone (Z_r = inf) loads nowhere else:
    # numba loading it at the first close pair would make that tick late
    if sc["safety"]["d_collision"] > 0:
        neighbours_within(pos, sc["safety"]["d_collision"])
    model.hold(0.0, x, u, model_params.vector(), sc["integration"]["dt"], 1)
    energy(0.0, pos, vel, sc["dynamics"]["m"], law.steering, law.pair)
    # a stage's metrics (at its end, mid-run) may need scipy.optimize (a bounded
    # steering's force bound), which the batch path imports only then: imported here,
    # or a realtime world would stall 0.2-0.7 s at its first stage's end
    importlib.import_module("scipy.optimize")
    fast_decoder(Command)  # compiled now, not at the first tick's commands


def rehearse(ctx: Context, sense: SenseTick, ids: NDArray[np.int64], answered: set[int],
             pump: Callable[[float], None]) -> None:
    """realtime, before the clock starts: one sense message of REHEARSAL_TICK to each
    agent (``sense``: the state at the start, out of band: no impairment), and a wait
    until each has answered (``answered`` fills; its command is dropped) or
    REHEARSAL_WAIT has passed. The first message on each agent's keys costs the router a
    route and, with access control, a policy check, which for a whole swarm at once would
    make the first tick late by hundreds of milliseconds: it is done before tick 0 falls
    due. The clock's key first, with a tick of REHEARSAL_TICK: its first message costs the
    router a route to every agent, and what the world puts next waits behind it on the
    one link. An agent takes any tick for the start of its wall-clock watchdog: it is
    re-armed at the real one."""
    ctx.bus.put(ctx.keys.tick, encode(Tick(tick=REHEARSAL_TICK, t=ctx.t)))
    for i, a in enumerate(ids.tolist()):
        ctx.bus.put(ctx.keys.sense(a), sense.encode(i, ctx.t))
    end = ctx.clock() + REHEARSAL_WAIT
    while len(answered) < ids.size and ctx.clock() < end:
        pump(0.05)


def announce_start(ctx: Context, period: float, speed: float,
                   pump: Callable[[float], None]) -> float:
    """realtime: the clock's one message (the start of every agent's wall-clock
    watchdog), START_LEAD before the start, with the sim time of its sending; then the
    wait for the start, handling what comes. Returns when the next clock message is due
    [s sim]: never (realtime sends no other)."""
    tick = Tick(tick=round(ctx.t / period), t=ctx.t - START_LEAD * speed)
    ctx.bus.put(ctx.keys.tick, encode(tick))
    start = ctx.clock() + START_LEAD
    while (left := start - ctx.clock()) > 0:
        pump(left)
    return math.inf


def realtime_priority(priority: int) -> tuple[int, str]:
    """Ask for SCHED_FIFO at ``priority`` (1-99; 0: do not) for the calling thread and the
    threads it starts from now on (zenoh's, when it opens the session next); returns the
    priority in effect (0: none) and one line for the log. A realtime world's packets leave
    when they fall due only if the threads each packet wakes (the router's, the agents')
    do not take its core between the puts of a tick's burst; at an ordinary priority they
    do, and the last packets of a burst leave milliseconds late (``swarm bench runtime``
    measures both: ``latency_error_p99_ms`` and ``latency_error_p99_ms_ordinary``). It
    needs root, CAP_SYS_NICE or an RLIMIT_RTPRIO of ``priority``; without
    it the world runs on at its ordinary priority and says so."""
    if priority == 0:
        return 0, "ordinary priority (--rt-priority 0)"
    what = f"SCHED_FIFO priority {priority}"
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except AttributeError:
        return 0, f"ordinary priority: no {what} on this system"
    except PermissionError:
        return 0, (f"ordinary priority: {what} not permitted (it needs root, CAP_SYS_NICE "
                   f"or an RLIMIT_RTPRIO of {priority}); on a loaded machine packets may "
                   "leave milliseconds late")
    return priority, f"the clock and zenoh's threads at {what} (--rt-priority 0: not)"


def later_threads_ordinary(priority: int) -> int:
    """Threads the calling thread starts from now on (telemetry's, the recorder's) run at
    an ordinary priority (SCHED_RESET_ON_FORK), its own stays at ``priority``; returns how
    many of the process's threads run at SCHED_FIFO (the caller and zenoh's)."""
    if not priority:
        return 0
    os.sched_setscheduler(0, os.SCHED_FIFO | os.SCHED_RESET_ON_FORK,
                          os.sched_param(priority))
    n = 0
    for tid in os.listdir("/proc/self/task"):
        with contextlib.suppress(OSError):  # a thread that ended meanwhile
            n += (os.sched_getscheduler(int(tid)) & ~os.SCHED_RESET_ON_FORK) == os.SCHED_FIFO
    return n
