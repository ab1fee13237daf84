"""The transport behind a small interface, and an in-memory fake of it.

Processes talk to a :class:`Bus`: ``put`` bytes on a key, ``subscribe`` a key expression
into an :class:`Inbox`, hold a liveliness ``token``, and ``watch`` liveliness tokens (which
report ``(key, True)`` when one appears and ``(key, False)`` when its process is gone).
:mod:`swarm_protocol.zenoh_bus` is the real one (the only module that imports zenoh);
:class:`MemoryBus` is the fake for fast unit tests, with zenoh's key-expression matching
(``*`` one chunk, ``**`` any number of chunks).

Delivery never runs user code on the transport's thread: a subscription only appends to an
inbox (bounded: when full the oldest message is dropped and counted, latest-value
semantics under a flood); the process's own loop takes messages out with ``get``. (That
append runs on a thread of zenoh-python's own per subscription, or with
``ZenohBus(direct=True)``, the world's, on zenoh's receive thread.)

A process's one hot key (an agent's ``sense``) may come instead through a :class:`Channel`
(``Bus.channel``), which its main thread reads itself: the transport wakes that thread and
nothing else, where a callback costs two thread wake-ups per message (the sense ->
command round trip of ``swarm bench runtime`` is mostly wake-ups). A channel has no timed
receive, so a :class:`Waker` thread stands in for one: it wakes the main thread (an empty
payload on the channel, from this process only) when the process's inbox has messages or
its deadline passes.
"""

from __future__ import annotations

import collections
import math
import threading
import time
from collections.abc import Callable
from typing import Any, Protocol

__all__ = ["Bus", "Channel", "Inbox", "MemoryBus", "Waker", "key_matches"]


class Inbox:
    """A bounded, thread-safe FIFO of ``(key, payload)`` items fed by subscriptions."""

    def __init__(self, capacity: int = 65_536):
        self._q: collections.deque = collections.deque()
        self._cv = threading.Condition()
        self.capacity = capacity
        self.dropped = 0
        self._poked = False

    def put(self, item: Any) -> None:
        """Append (never blocks; drops the oldest item when full)."""
        with self._cv:
            if len(self._q) >= self.capacity:
                self._q.popleft()
                self.dropped += 1
            self._q.append(item)
            self._cv.notify()

    def get(self, timeout: float | None = None) -> Any | None:
        """The next item, waiting up to ``timeout`` [s wall] (None: forever); None if none."""
        with self._cv:
            if not self._q:
                if timeout is not None and timeout <= 0:
                    return None
                self._cv.wait_for(lambda: bool(self._q), timeout)
            return self._q.popleft() if self._q else None

    def wait(self, timeout: float) -> bool:
        """Wait up to ``timeout`` [s wall] for an item (or :meth:`interrupt`); whether one
        is there. Takes nothing out."""
        with self._cv:
            if not self._q and timeout > 0:
                self._cv.wait_for(lambda: bool(self._q) or self._poked,
                                  timeout if math.isfinite(timeout) else None)
            self._poked = False
            return bool(self._q)

    def interrupt(self) -> None:
        """End a :meth:`wait` now (its caller looks again at why it waits)."""
        with self._cv:
            self._poked = True
            self._cv.notify_all()

    def drain(self) -> list:
        with self._cv:
            items = list(self._q)
            self._q.clear()
            return items

    def __len__(self) -> int:
        return len(self._q)


class Channel(Protocol):
    """One key's messages, read by the process's main thread itself (latest ``capacity``
    kept: when full the oldest goes)."""

    def recv(self) -> bytes:
        """The next payload, waiting as long as it takes; an empty one is a :meth:`wake`
        (no message on the bus is empty). Its key is the channel's (not read: making the
        zenoh sample's key a str would cost every message)."""
        ...

    def wake(self) -> None:
        """Make :meth:`recv` return b"" (another thread of this process calls it; nothing
        goes on the bus)."""
        ...


class Waker:
    """Wakes a main thread that waits in ``channel.recv()`` when ``inbox`` has messages or
    ``deadline`` [s, of ``clock``] has passed: one wake, then none until the main thread
    calls :meth:`rearm` (which it does when it has looked at both).

    ``slack`` [s]: a deadline that moved later is looked at again no sooner than ``slack``
    after the last look. A deadline pushed back on every message (an agent's next
    heartbeat, while its commands flow) then costs this thread one wake-up per ``slack``,
    not one per message; the deadline's wake comes up to ``slack`` late (messages in the
    inbox wake it at once all the same)."""

    def __init__(self, channel: Channel, inbox: Inbox,
                 clock: Callable[[], float] = time.monotonic, slack: float = 0.0):
        self.channel, self.inbox, self.clock, self.slack = channel, inbox, clock, slack
        self.deadline = math.inf
        self.looked = -math.inf  # [s] when it last found the deadline moved
        self.armed = threading.Event()
        self.armed.set()
        self._stopped = False
        self._thread = threading.Thread(target=self._run, name="waker", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while True:
            self.armed.wait()
            if self._stopped:
                return
            has = self.inbox.wait(max(self.deadline, self.looked + self.slack) - self.clock())
            if self._stopped:
                return
            now = self.clock()
            if not has and now < self.deadline:
                self.looked = now  # the deadline moved later
                continue
            self.armed.clear()
            self.channel.wake()

    def set_deadline(self, deadline: float) -> None:
        earlier = deadline < self.deadline
        self.deadline = deadline
        if earlier:
            self.inbox.interrupt()  # it may be waiting for a later one

    def rearm(self) -> None:
        if not self.armed.is_set():
            self.armed.set()

    def stop(self) -> None:
        self._stopped = True
        self.armed.set()
        self.inbox.interrupt()
        self._thread.join(5.0)


class Bus(Protocol):
    def declare(self, key: str) -> None: ...

    def put(self, key: str, payload: bytes) -> None: ...

    def subscribe(self, key_expr: str, inbox: Inbox) -> None: ...

    def channel(self, key: str, capacity: int = 64) -> Channel: ...

    def token(self, key: str) -> None: ...

    def watch(self, key_expr: str, inbox: Inbox) -> None: ...

    def routers(self) -> frozenset[str]:
        """The ids of the routers the bus reaches now: empty when its router went away
        (its session reconnects on its own), another set once it reached a restarted one
        (a router process takes a new random id at each start). A liveliness token lost
        with the router is no process's death: who watches tokens compares this set."""
        ...

    def close(self) -> None: ...


def key_matches(expr: str, key: str) -> bool:
    """Whether key expression ``expr`` (with ``*`` and ``**``) matches the concrete ``key``."""
    e, k = expr.split("/"), key.split("/")

    def match(i: int, j: int) -> bool:
        if i == len(e):
            return j == len(k)
        if e[i] == "**":
            return any(match(i + 1, jj) for jj in range(j, len(k) + 1))
        if j == len(k):
            return False
        return (e[i] == "*" or e[i] == k[j]) and match(i + 1, j + 1)

    return match(0, 0)


_MEMORY_ROUTER = frozenset({"memory"})


class _MemoryChannel:
    def __init__(self, key: str, capacity: int):
        self.key, self.inbox = key, Inbox(capacity)

    def recv(self) -> bytes:
        return self.inbox.get(None)[1]

    def wake(self) -> None:
        self.inbox.put((self.key, b""))


class _Hub:
    """The shared medium of MemoryBus instances (one per test)."""

    def __init__(self):
        self.lock = threading.Lock()
        self.subs: list[tuple[str, Inbox, object]] = []
        self.tokens: dict[str, int] = collections.Counter()
        self.watchers: list[tuple[str, Inbox, object]] = []


class MemoryBus:
    """An in-memory Bus: every MemoryBus made from the same hub sees the others' puts."""

    def __init__(self, hub: _Hub | None = None):
        self.hub = hub or _Hub()
        self._tokens: list[str] = []
        self.closed = False

    def peer(self) -> MemoryBus:
        """Another process's bus on the same medium."""
        return MemoryBus(self.hub)

    def declare(self, key: str) -> None:
        """Nothing to prepare in memory."""

    def put(self, key: str, payload: bytes) -> None:
        with self.hub.lock:
            targets = [inbox for expr, inbox, _ in self.hub.subs if key_matches(expr, key)]
        for inbox in targets:
            inbox.put((key, bytes(payload)))

    def subscribe(self, key_expr: str, inbox: Inbox) -> None:
        with self.hub.lock:
            self.hub.subs.append((key_expr, inbox, self))

    def channel(self, key: str, capacity: int = 64) -> Channel:
        ch = _MemoryChannel(key, capacity)
        self.subscribe(key, ch.inbox)
        return ch

    def token(self, key: str) -> None:
        with self.hub.lock:
            self.hub.tokens[key] += 1
            targets = [i for e, i, _ in self.hub.watchers if key_matches(e, key)]
        self._tokens.append(key)
        for inbox in targets:
            inbox.put((key, True))

    def routers(self) -> frozenset[str]:
        return _MEMORY_ROUTER  # in memory, there is nothing to lose

    def watch(self, key_expr: str, inbox: Inbox) -> None:
        with self.hub.lock:
            self.hub.watchers.append((key_expr, inbox, self))
            present = [k for k, c in self.hub.tokens.items() if c and key_matches(key_expr, k)]
        for k in present:
            inbox.put((k, True))

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        with self.hub.lock:
            self.hub.subs = [s for s in self.hub.subs if s[2] is not self]
            self.hub.watchers = [w for w in self.hub.watchers if w[2] is not self]
            gone = []
            for k in self._tokens:
                self.hub.tokens[k] -= 1
                if not self.hub.tokens[k]:
                    gone.append(k)
            targets = [(k, i) for k in gone for e, i, _ in self.hub.watchers
                       if key_matches(e, k)]
        for k, inbox in targets:
            inbox.put((k, False))

    def __enter__(self) -> MemoryBus:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

