"""``swarm replay RECORD``: a flight record (:mod:`swarm_protocol.record`) played back.

``--json`` prints the recorded run's JSON contract: the world's own, written when the run
ended (so it equals what the live run printed), or, for a record whose world died, what
the record holds up to its last whole frame (``complete`` false, ``t_reached``, the last
tick's state, the events). ``--plot FILE`` draws the run as ``swarm sim --plot`` does. A
cut or corrupted record is read up to its last whole frame, and a one-line message says
where it stops.
"""

from __future__ import annotations

import json
import math
import sys
from typing import Any

import numpy as np

from engine.run import RunResult
from swarm.sinks import Sinks
from swarm_protocol.record import Record, RecordError, read_record
from swarm_protocol.scenario import Scenario, stages
from world.core.neighbours import closest_pair

__all__ = ["record_json", "record_result", "replay_main", "summary"]


def _scenario(rec: Record) -> Scenario:
    h = rec.header
    return Scenario(h["scenario"], h["source"], h["data"], {})


#: what drawing whole frames of the right kinds raises when their contents (the header's
#: tables, the result's stages) are not what this version writes
_FOREIGN = (KeyError, TypeError, ValueError, AttributeError, IndexError)


def _jsonable(v: Any) -> Any:
    """What json.dump cannot write itself: an event's arrays and bytes."""
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, bytes):
        return v.hex()
    raise TypeError(f"{type(v).__name__} is not JSON")


def record_json(rec: Record) -> dict[str, Any]:
    """The run's JSON contract (see the module docstring)."""
    if rec.result is not None:
        return rec.result
    sc = _scenario(rec)
    last = rec.ticks[-1] if rec.ticks else None
    return {
        "scenario": sc.name, "reproduces": sc[""].get("reproduces"), "complete": False,
        "stopped": rec.stopped or "the record ends before the run did (no result frame)",
        "n": int(last["ids"].size) if last else 0, "t_end": sc.t_end,
        "t_reached": float(last["t"]) if last else None,
        "final": ({"ids": last["ids"].tolist(), "positions": last["pos"].tolist(),
                   "velocities": last["vel"].tolist()} if last else None),
        "events": rec.events,
    }


def record_result(rec: Record, max_samples: int = 2000) -> RunResult:
    """The record as a RunResult (for the plots), at most ``max_samples`` ticks."""
    if not rec.ticks:
        raise RecordError(f"{rec.path}: no tick frames to draw")
    sc = _scenario(rec)
    step = max(1, len(rec.ticks) // max_samples)
    ticks = rec.ticks[::step]
    if ticks[-1] is not rec.ticks[-1]:
        ticks.append(rec.ticks[-1])
    if rec.result is not None:
        st = rec.result["stages"]
    else:  # what the scenario's schedule says, up to where the record stops
        t_last = float(rec.ticks[-1]["t"])
        st = [{"t0": s.t0, "t1": min(s.t1, t_last), "steering": dict(s.tables["steering"]),
               "pattern": None} for s in stages(sc) if s.t0 <= t_last]
    last = rec.ticks[-1]
    return RunResult(
        scenario=sc, t=[float(k["t"]) for k in ticks], positions=[k["pos"] for k in ticks],
        ids=[k["ids"] for k in ticks], commands=[k["u"] for k in ticks],
        final_state=last["x"], final_ids=last["ids"], stages=st, events=rec.events,
        model_name=rec.header["model"], final_velocities=last["vel"],
        states=[k["x"] for k in ticks])


def replay_to(view, rec: Record) -> None:
    """The record into a rerun view (:class:`swarm.viewer.SwarmView`): every tick, the
    law of each stage, the events, the stages' certificates."""
    st = stages(_scenario(rec))
    k = 0
    events = sorted(rec.events, key=lambda e: e["t"])
    e = 0
    for tick in rec.ticks:
        t = float(tick["t"])
        while k < len(st) and st[k].t0 <= t + 1e-9:
            view.law(st[k].t0, st[k].tables)
            k += 1
        while e < len(events) and events[e]["t"] <= t + 1e-9:
            view.event(events[e]["t"], events[e]["event"], events[e].get("text", ""))
            e += 1
        pos = tick["pos"]
        view.tick(t, tick["ids"], pos, tick["vel"], tick["u"],
                  closest_pair(pos) if pos.shape[0] > 1 else math.inf)
    for ev in events[e:]:
        view.event(ev["t"], ev["event"], ev.get("text", ""))
    for s in (rec.result or {}).get("stages", []):
        view.stage(s)


def replay_main(path: str, as_json: bool, plot: str | None, sinks: Sinks | None = None
                ) -> int:
    if plot:
        from swarm.plot import check_plot_path

        check_plot_path(plot)
    rec = read_record(path)
    if rec.header is None:
        raise RecordError(rec.stopped or f"{path}: no header frame")
    if rec.stopped:
        print(f"swarm replay: {rec.stopped}", file=sys.stderr)
    try:
        if sinks is not None and sinks.active:
            from swarm.viewer import SwarmView

            view = SwarmView(sinks, f"{rec.header['scenario']} (replay)")
            view.setup_for(_scenario(rec), link=False)
            try:
                replay_to(view, rec)
            except BaseException:
                view.close()
                raise
            view.close(serving=True)
            view.serve_until_interrupted("swarm replay")
        if plot:
            from swarm.plot import plot_run

            plot_run(record_result(rec), plot)
            print(f"swarm replay: wrote {plot}", file=sys.stderr)
    except _FOREIGN as exc:
        raise RecordError(f"{path}: a frame's contents cannot be drawn "
                          f"({type(exc).__name__}: {str(exc)[:200]})") from None
    if as_json:
        json.dump(record_json(rec), sys.stdout, default=_jsonable)
        sys.stdout.write("\n")
    elif not plot and not (sinks is not None and sinks.active):
        print(summary(rec))
    return 0


def summary(rec: Record) -> str:
    """One line: the scenario, frames, ticks and their span, events, complete or not."""
    n = len(rec.ticks)
    t = f"t = {rec.ticks[0]['t']:g} ... {rec.ticks[-1]['t']:g} s" if n else "no ticks"
    return (f"{rec.header['scenario']}: {rec.frames} frames, {n} ticks ({t}), "
            f"{len(rec.events)} events, {'complete' if rec.complete else 'incomplete'}")
