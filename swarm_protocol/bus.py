"""The transport behind a small interface, and an in-memory fake of it.

Processes talk to a :class:`Bus`: ``put`` bytes on a key, ``subscribe`` a key expression
into an :class:`Inbox`, hold a liveliness ``token``, and ``watch`` liveliness tokens (which
report ``(key, True)`` when one appears and ``(key, False)`` when its process is gone).
:mod:`swarm_protocol.zenoh_bus` is the real one (the only module that imports zenoh);
:class:`MemoryBus` is the fake for fast unit tests, with zenoh's key-expression matching
(``*`` one chunk, ``**`` any number of chunks).

Delivery never runs user code on the transport's thread: a subscription only appends to an
inbox (bounded: when full the oldest message is dropped and counted, latest-value
semantics under a flood); the process's own loop takes messages out with ``get``.
"""

from __future__ import annotations

import collections
import threading
from typing import Any, Protocol

__all__ = ["Bus", "Inbox", "MemoryBus", "key_matches"]


class Inbox:
    """A bounded, thread-safe FIFO of ``(key, payload)`` items fed by subscriptions."""

    def __init__(self, capacity: int = 65_536):
        self._q: collections.deque = collections.deque()
        self._cv = threading.Condition()
        self.capacity = capacity
        self.dropped = 0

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

    def drain(self) -> list:
        with self._cv:
            items = list(self._q)
            self._q.clear()
            return items

    def __len__(self) -> int:
        return len(self._q)


class Bus(Protocol):
    def declare(self, key: str) -> None: ...

    def put(self, key: str, payload: bytes) -> None: ...

    def subscribe(self, key_expr: str, inbox: Inbox) -> None: ...

    def token(self, key: str) -> None: ...

    def watch(self, key_expr: str, inbox: Inbox) -> None: ...

    def connected(self) -> bool:
        """Whether the bus reaches its router now (a client whose router went away is
        not; its session reconnects on its own)."""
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

    def token(self, key: str) -> None:
        with self.hub.lock:
            self.hub.tokens[key] += 1
            targets = [i for e, i, _ in self.hub.watchers if key_matches(e, key)]
        self._tokens.append(key)
        for inbox in targets:
            inbox.put((key, True))

    def connected(self) -> bool:
        return True  # in memory, there is nothing to lose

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

