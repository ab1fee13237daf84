"""The ground station's MAVLink bridge: a UAV swarm on one UDP link (DESIGN.md section 7).

An ordinary ground-control program (MAVProxy, QGroundControl, a pymavlink script) sees each
UAV as its own MAVLink 2 system (agent id + 1) with its HEARTBEAT (fixed wing), ATTITUDE,
LOCAL_POSITION_NED, VFR_HUD and SYS_STATUS, and the swarm itself as system 251
(:data:`~swarm_protocol.mavlink.SWARM_SYSID`, a HEARTBEAT each second).

* **Out** (bus -> UDP): every frame the UAVs send (``mavlink/<sysid>/up``) goes to the link,
  as it is (signed by the vehicle when signing is on). ``udpout:HOST:PORT`` (the default,
  ``udpout:127.0.0.1:14550``, where MAVProxy's and QGroundControl's default listeners are)
  sends there and takes replies on the same socket; ``udpin:HOST:PORT`` listens there.
* **Who may command**: only the configured ground station. With ``udpout`` that is the
  HOST:PORT sent to; with ``udpin``, the first peer whose datagram holds a MAVLink 2
  frame. A datagram from any other address is dropped unread and counted
  (:attr:`Bridge.refused`), with one line and one ``mavlink_refused`` event per new
  sender. With signing on (a key), any peer whose frames are signed with the key is
  taken, and answers go to the last one heard. The bridge's socket is bound to
  127.0.0.1 when the ground station is on this machine (udpout to a loopback address),
  to HOST for udpin; ``udpin:0.0.0.0:PORT`` opens it to the network.
* **In** (UDP -> bus): each frame is parsed (CRC, length, MAVLink 2, and with a key its
  signature: unsigned or wrongly signed frames are refused) and routed by its
  ``target_system``: a UAV's goes to ``mavlink/<sysid>/down`` (its autopilot answers
  COMMAND_LONG with COMMAND_ACK, :mod:`world.autopilot`); 0 goes to every UAV heard; the
  swarm's (251) are the formation commands below. A bad frame is counted and reported once
  per sender, in one line; nothing crashes.

Formation commands: COMMAND_LONG to system 251, answered under the MAVLink command protocol
(COMMAND_ACK IN_PROGRESS at once, then ACCEPTED when every live agent has the change,
DENIED when it is refused, by its pre-flight check for instance, with a STATUSTEXT saying
why, FAILED when it was not delivered; a retry of a command in progress or just done is
answered again, never run twice). Each becomes the console line shown, so the console's
checks apply:

=============================  ==================================================  ===========
command                        params                                              console
=============================  ==================================================  ===========
MAV_CMD_USER_1 (31010) SET     1-6: (code, value) pairs, code 0 unused;            ``set``
                               7: apply after this many sim seconds (0: default)
MAV_CMD_USER_2 (31011) PATTERN 1: pattern number (below); 2-5: (code, value)       ``pattern``
                               pairs; 7: delay
MAV_CMD_USER_3 (31012) ORIENT  1: phi [deg], 2: theta [deg]; 7: delay              ``orient``
DO_PAUSE_CONTINUE (193)        1: 0 pause, 1 continue                              ``pause`` /
                                                                                   ``resume``
=============================  ==================================================  ===========

Parameter codes (:data:`PARAM_CODES`): 1 mu, 2 r, 3 Ch, 4 Cz, 5 repulsion.Cr,
6 repulsion.Lr, 7 repulsion.Zr, 8 attraction.Ca, 9 attraction.La, 10 u_c, 11 V_max.
Pattern numbers (:data:`PATTERN_CODES`): 1 ring, 2 double_ring, 3 sphere, 4 double_sphere,
5 lines, 6 clusters, 7 grid, 8 hopf, 9 rotating_ring, 10 cusp, 11 multi_ring,
12 bounded_ring.
"""

from __future__ import annotations

import ipaddress
import math
import queue
import socket
import sys
import threading
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from ground_station.station import Station, StationError
from swarm_protocol.bus import Bus, Inbox
from swarm_protocol.keys import id_from_key
from swarm_protocol.mavlink import SWARM_SYSID, Endpoint, MavlinkError, agent_of, mav2
from swarm_protocol.validate import ParameterError

__all__ = ["DEFAULT_URL", "PARAM_CODES", "PATTERN_CODES", "Bridge", "BridgeConfig",
           "formation_line", "parse_url"]

DEFAULT_URL = "udpout:127.0.0.1:14550"
PARAM_CODES = ("mu", "r", "Ch", "Cz", "repulsion.Cr", "repulsion.Lr", "repulsion.Zr",
               "attraction.Ca", "attraction.La", "u_c", "V_max")
PATTERN_CODES = ("ring", "double_ring", "sphere", "double_sphere", "lines", "clusters", "grid",
                 "hopf", "rotating_ring", "cusp", "multi_ring", "bounded_ring")
SET, PATTERN, ORIENT = mav2.MAV_CMD_USER_1, mav2.MAV_CMD_USER_2, mav2.MAV_CMD_USER_3
PAUSE = mav2.MAV_CMD_DO_PAUSE_CONTINUE
_R = mav2
_DONE_FOR = 10.0  # [s wall] a retry of a command this recent gets its result again


def parse_url(url: str) -> tuple[str, str, int]:
    """``udpout:HOST:PORT`` or ``udpin:HOST:PORT`` -> (mode, host, port); ParameterError."""
    mode, _, rest = url.partition(":")
    host, _, port = rest.rpartition(":")
    if mode not in ("udpout", "udpin") or not host or not port.isdigit() \
            or not 0 < int(port) < 65536:
        raise ParameterError("--mavlink", f"{url!r}: use udpout:HOST:PORT or udpin:HOST:PORT")
    return mode, host, int(port)


def _num(v: float, what: str) -> str:
    if not math.isfinite(v):
        raise MavlinkError(f"COMMAND_LONG: {what}: {v} is not finite")
    return repr(float(v))


def _pairs(params: list[float], first: int, last: int) -> list[str]:
    out = []
    for i in range(first, last, 2):
        code, value = params[i], params[i + 1]
        if code == 0:
            continue
        if not (math.isfinite(code) and code == int(code) and 1 <= code <= len(PARAM_CODES)):
            raise MavlinkError(f"COMMAND_LONG: param{i + 1}: {code}: not a parameter code "
                               f"(1-{len(PARAM_CODES)})")
        out.append(f"{PARAM_CODES[int(code) - 1]}={_num(value, f'param{i + 2}')}")
    return out


def _at(delay: float) -> list[str]:
    if not math.isfinite(delay) or delay < 0:
        raise MavlinkError(f"COMMAND_LONG: param7: {delay}: a delay must be >= 0 s")
    return [f"at=+{delay!r}s"] if delay > 0 else []


def formation_line(m: Any) -> str:
    """A COMMAND_LONG to the swarm -> the console line it stands for (the table in the
    module docstring); MavlinkError for one that is not a formation command."""
    p = [m.param1, m.param2, m.param3, m.param4, m.param5, m.param6, m.param7]
    if m.command == SET:
        pairs = _pairs(p, 0, 6)
        if not pairs:
            raise MavlinkError("COMMAND_LONG SET: no (code, value) pair")
        return " ".join(["set", *pairs, *_at(p[6])])
    if m.command == PATTERN:
        n = p[0]
        if not (math.isfinite(n) and n == int(n) and 1 <= n <= len(PATTERN_CODES)):
            raise MavlinkError(f"COMMAND_LONG PATTERN: param1: {n}: not a pattern number "
                               f"(1-{len(PATTERN_CODES)})")
        return " ".join(["pattern", PATTERN_CODES[int(n) - 1], *_pairs(p, 1, 5), *_at(p[6])])
    if m.command == ORIENT:
        return " ".join(["orient", f"phi={_num(p[0], 'param1')}",
                         f"theta={_num(p[1], 'param2')}", *_at(p[6])])
    if m.command == PAUSE:
        if p[0] not in (0.0, 1.0):
            raise MavlinkError(f"COMMAND_LONG DO_PAUSE_CONTINUE: param1: {p[0]}: 0 or 1")
        return "resume" if p[0] == 1.0 else "pause"
    raise MavlinkError(f"COMMAND_LONG: command {m.command} is not a formation command")


@dataclass(frozen=True)
class BridgeConfig:
    """``url`` the UDP link; ``key`` the MAVLink 2 signing key (None: unsigned)."""

    url: str = DEFAULT_URL
    key: bytes | None = None


def _loopback(host: str) -> bool:
    try:
        return ipaddress.ip_address(socket.gethostbyname(host)).is_loopback
    except (OSError, ValueError):
        return False


class Bridge:
    """See the module docstring. Threads: bus -> UDP, UDP -> bus, formation commands, the
    swarm's heartbeat; ``close()`` stops them."""

    def __init__(self, bus: Bus, station: Station, cfg: BridgeConfig,
                 log: Callable[[str], None] | None = None):
        self.bus, self.station, self.cfg = bus, station, cfg
        self.keys = station.keys
        self.log = log or (lambda s: print(f"gs bridge: {s}", file=sys.stderr, flush=True))
        self.mode, host, port = parse_url(cfg.url)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.settimeout(0.1)
        try:
            if self.mode == "udpin":
                self.sock.bind((host, port))
                self.peer: tuple[str, int] | None = None
            else:
                self.peer = (socket.gethostbyname(host), port)
                self.sock.bind(("127.0.0.1" if _loopback(host) else "0.0.0.0", 0))
        except OSError as exc:
            self.sock.close()
            raise ParameterError("--mavlink", f"{cfg.url!r}: {exc.strerror or exc}") from None
        self.gcs = self.peer  # the configured ground station (udpin: its first peer)
        self.refused: Counter = Counter()  # datagrams from anyone else, per sender
        self.ep = Endpoint(SWARM_SYSID, _R.MAV_COMP_ID_AUTOPILOT1, cfg.key,
                           signed_only=cfg.key is not None)
        self.inbox = Inbox(capacity=100_000)
        bus.subscribe(self.keys.mavlink("*", "up"), self.inbox)
        self.uavs: set[int] = set()  # system ids heard
        self.sent = self.received = self.forwarded = 0
        self.bad: Counter = Counter()  # per sender
        self.work: queue.Queue = queue.Queue()
        self.inflight: set = set()
        self.done: dict = {}  # command key -> (wall, result)
        self.lock = threading.Lock()
        self._stop = threading.Event()
        self._threads = [threading.Thread(target=f, daemon=True, name=f"mav-{f.__name__}")
                         for f in (self._out, self._in, self._commands, self._heartbeat)]
        for th in self._threads:
            th.start()
        here = "{}:{}".format(*self.sock.getsockname())
        self.log(f"MAVLink 2 on {cfg.url} (this end {here}){' (signed)' if cfg.key else ''};"
                 f" the swarm is system {SWARM_SYSID}")

    def close(self) -> None:
        self._stop.set()
        for th in self._threads:
            th.join(2.0)
        self.sock.close()

    def _send(self, data: bytes) -> None:
        if self.peer is not None:
            try:
                self.sock.sendto(data, self.peer)
                self.sent += 1
            except OSError:  # nobody listening yet (ICMP port unreachable): UDP goes on
                pass

    def _bad(self, sender: str, reason: str) -> None:
        with self.lock:
            self.bad[sender] += 1
            first = self.bad[sender] == 1
        if first:  # once per sender
            self.log(f"dropped a bad MAVLink frame from {sender}: {reason}")

    # ---------------------------------------------------------------- bus -> UDP

    def _out(self) -> None:
        while not self._stop.is_set():
            item = self.inbox.get(0.1)
            if item is None:
                continue
            for key, payload in [item, *self.inbox.drain()]:  # a backlog in one go
                s = id_from_key(key, "mavlink") or ""
                if not (s.isdigit() and agent_of(int(s)) is not None):
                    self._bad(key, "not a UAV's key")
                    continue
                self.uavs.add(int(s))
                self._send(payload)
                self.forwarded += 1

    # ---------------------------------------------------------------- UDP -> bus

    def _in(self) -> None:
        while not self._stop.is_set():
            try:
                data, addr = self.sock.recvfrom(65536)
            except TimeoutError:
                continue
            except OSError:
                if self._stop.is_set():
                    return
                continue
            sender = f"{addr[0]}:{addr[1]}"
            signed = self.cfg.key is not None
            if self.gcs is not None and addr != self.gcs and not signed:
                self._refuse(sender)
                continue
            msgs, bad = self.ep.parse(data)
            if self.gcs is None and msgs:  # udpin: the first MAVLink 2 peer is the GCS
                self.gcs = addr
                self.log(f"ground station {sender}: only its datagrams are taken")
            if addr != self.gcs and not (signed and msgs):
                self._refuse(sender)
                continue
            if self.mode == "udpin":
                self.peer = addr  # answers go to it (with signing, to the last signer)
            self.received += 1
            for reason in bad:
                self._bad(sender, reason)
            for m in msgs:
                self._route(m, sender)

    def _refuse(self, sender: str) -> None:
        with self.lock:
            self.refused[sender] += 1
            first = self.refused[sender] == 1
        if first:  # once per sender: a line and an event
            text = (f"refused MAVLink from {sender}: not the ground station "
                    f"{self._gcs_name()}; its datagrams are dropped")
            self.log(text)
            self.station.event("mavlink_refused", text)

    def _gcs_name(self) -> str:
        return f"{self.gcs[0]}:{self.gcs[1]}" if self.gcs else "(none yet)"

    def _route(self, m: Any, sender: str) -> None:
        target = getattr(m, "target_system", None)
        if target is None:  # HEARTBEAT and the like from the ground-control program
            return
        frame = bytes(m.get_msgbuf())
        if target == SWARM_SYSID:
            if m.get_type() == "COMMAND_LONG":
                self._formation(m)
            return
        if agent_of(target) is not None:
            if target not in self.uavs:
                self._bad(sender, f"{m.get_type()}: target_system: {target}: no such UAV "
                          f"(heard: {sorted(self.uavs)})")
                return
            self.bus.put(self.keys.mavlink(target, "down"), frame)
        elif target == 0:
            for s in sorted(self.uavs):
                self.bus.put(self.keys.mavlink(s, "down"), frame)
        else:
            self._bad(sender, f"{m.get_type()}: target_system: {target}: not in this swarm")

    # ---------------------------------------------------------------- formation commands

    def _ack(self, m: Any, result: int, progress: int = 0) -> None:
        self._send(self.ep.command_ack(m.command, result, m.get_srcSystem(),
                                       m.get_srcComponent(), progress))

    def _formation(self, m: Any) -> None:
        k = (m.get_srcSystem(), m.get_srcComponent(), m.command,
             (m.param1, m.param2, m.param3, m.param4, m.param5, m.param6, m.param7))
        with self.lock:
            if k in self.inflight:  # a retry: still working on it
                self._ack(m, _R.MAV_RESULT_IN_PROGRESS)
                return
            done = self.done.get(k)
            if done is not None and time.monotonic() - done[0] < _DONE_FOR:
                self._ack(m, done[1])  # a retry whose ACK was lost: the same answer
                return
        try:
            line = formation_line(m)
        except MavlinkError as exc:
            self._send(self.ep.statustext(str(exc)))
            self._ack(m, _R.MAV_RESULT_UNSUPPORTED if "not a formation command" in str(exc)
                      else _R.MAV_RESULT_DENIED)
            return
        with self.lock:
            self.inflight.add(k)
        self._ack(m, _R.MAV_RESULT_IN_PROGRESS)
        self.work.put((k, m, line))

    def _commands(self) -> None:
        while not self._stop.is_set():
            try:
                k, m, line = self.work.get(timeout=0.1)
            except queue.Empty:
                continue
            try:
                out = self.station.run(line)
            except StationError as exc:  # no world (yet, or any more): not delivered
                ok, first, result = False, str(exc), _R.MAV_RESULT_FAILED
            else:
                ok = out.ok
                first = out.text.splitlines()[0] if out.text else ""
                if out.ok:
                    result = _R.MAV_RESULT_ACCEPTED
                elif first.startswith(("refused", "error")):
                    result = _R.MAV_RESULT_DENIED
                else:
                    result = _R.MAV_RESULT_FAILED
            self.log(f"COMMAND_LONG {m.command} from {m.get_srcSystem()}: {line!r}: {first}")
            with self.lock:
                self.inflight.discard(k)
                self.done[k] = (time.monotonic(), result)
            self._send(self.ep.statustext(first, _R.MAV_SEVERITY_INFO if ok
                                          else _R.MAV_SEVERITY_WARNING))  # why, then the ACK
            self._ack(m, result)

    def _heartbeat(self) -> None:
        while not self._stop.wait(1.0):
            self._send(self.ep.heartbeat("formation", vehicle=False))
