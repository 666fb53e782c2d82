"""Transport interface, a deterministic in-memory network, and a fault-injecting wrapper.

* :class:`Transport` is what the planner loop talks to: ``publish`` one payload to every other
  robot, ``receive`` (non-blocking) everything delivered since the previous call, ``close``.
* :class:`MemoryBus` simulates a broadcast network for lockstep simulation on one simulated
  clock, with seeded loss, delay, jitter and reordering, so runs are reproducible.
* :class:`FaultyTransport` wraps any transport (e.g. Zenoh) for wall-clock runs and drops or
  delays outgoing messages, seeded.

Lockstep use of the bus, one control tick of ``dt``::

    bus = MemoryBus(loss=0.1, delay_s=0.2, seed=3)
    eps = {i: bus.endpoint(i) for i in range(n)}
    for tick in range(T):
        bus.advance(tick * dt)                 # deliver what is due by now
        for i in eps: eps[i].publish(frame_i)  # stamped with the current clock
        for i in eps: inbox_i = eps[i].receive()

With ``delay_s == 0`` and ``jitter_s == 0`` a message is delivered at the moment it is published,
so the other robots receive it in the same tick; with ``delay_s = 0.2`` and ``dt = 0.1`` it is
received two ticks later.
"""

from __future__ import annotations

import heapq
import itertools
import threading
import time
from collections.abc import Callable
from typing import Protocol, runtime_checkable

import numpy as np

from mrptree.errors import ConfigurationError, ConfigurationTypeError, TransportError

__all__ = ["FaultyTransport", "MemoryBus", "MemoryTransport", "Transport"]

# Tolerance on the simulated clock, so that ``k * dt`` arithmetic does not shift deliveries by
# one tick (0.1 + 0.2 != 0.3 in binary floating point).
_CLOCK_EPS = 1e-9


def _rng(seed: int) -> np.random.Generator:
    return np.random.Generator(np.random.Philox(key=int(seed)))


def _check_prob(name: str, p: float) -> float:
    p = float(p)
    if not 0.0 <= p <= 1.0:
        raise ConfigurationError(f"{name} must be in [0, 1], got {p}")
    return p


def _check_nonneg(name: str, x: float) -> float:
    x = float(x)
    if not x >= 0.0:  # also rejects NaN
        raise ConfigurationError(f"{name} must be >= 0, got {x}")
    return x


@runtime_checkable
class Transport(Protocol):
    """Broadcast transport used by one robot (or a subscribe-only recorder)."""

    def publish(self, payload: bytes) -> None:
        """Send ``payload`` to every other participant (best effort)."""
        ...

    def receive(self) -> list[bytes]:
        """Non-blocking: every payload delivered since the last call, in delivery order."""
        ...

    def close(self) -> None:
        """Release resources; idempotent. ``publish`` after ``close`` raises ``RuntimeError``."""
        ...


class MemoryTransport:
    """One endpoint of a :class:`MemoryBus`; create it with :meth:`MemoryBus.endpoint`."""

    def __init__(self, bus: MemoryBus, robot_id: int) -> None:
        self._bus = bus
        self.robot_id = robot_id
        self._inbox: list[bytes] = []
        self.closed = False

    def publish(self, payload: bytes) -> None:
        if self.closed:
            raise TransportError(f"MemoryTransport {self.robot_id} is closed")
        self._bus._publish(self.robot_id, bytes(payload))

    def receive(self) -> list[bytes]:
        with self._bus._lock:
            out, self._inbox = self._inbox, []
        return out

    def close(self) -> None:
        self._bus._close(self)

    def __repr__(self) -> str:
        return f"MemoryTransport(robot_id={self.robot_id}, closed={self.closed})"


class MemoryBus:
    """Deterministic simulated broadcast network on a simulated clock.

    Every endpoint receives every other open endpoint's publishes, never its own. Each
    (message, receiver) pair is one *copy*: it is lost with probability ``loss``; otherwise it is
    due at ``sent + delay_s + U(0, jitter_s)``, where ``sent`` is the bus clock at publish time.
    A copy is delivered into the receiver's inbox as soon as the clock reaches its due time:
    immediately in :meth:`MemoryTransport.publish` if it is already due, else during the
    :meth:`advance` that reaches it. Copies becoming due in the same :meth:`advance` are
    delivered in (due time, publish order), or in a seeded random order when ``reorder`` is set.

    All random draws come from one ``Philox(key=seed)`` generator in a fixed order (publish order,
    then receivers by ascending robot id), so the same sequence of calls gives the same deliveries.

    ``stats`` counts ``sent`` (publish calls), ``copies`` (message x receiver pairs), ``dropped``
    (lost copies), ``delivered`` (copies put in an inbox) and ``discarded`` (in-flight copies whose
    receiver closed). ``copies == dropped + delivered + discarded + in_flight``.
    """

    def __init__(
        self,
        *,
        loss: float = 0.0,
        delay_s: float = 0.0,
        jitter_s: float = 0.0,
        reorder: bool = False,
        seed: int = 0,
    ) -> None:
        self.loss = _check_prob("loss", loss)
        self.delay_s = _check_nonneg("delay_s", delay_s)
        self.jitter_s = _check_nonneg("jitter_s", jitter_s)
        self.reorder = bool(reorder)
        self.seed = int(seed)
        self._rng = _rng(self.seed)
        self._lock = threading.RLock()
        self._endpoints: dict[int, MemoryTransport] = {}
        # heap of (due, seq, receiver_id, payload)
        self._pending: list[tuple[float, int, int, bytes]] = []
        self._seq = itertools.count()
        self.now = 0.0
        self.stats: dict[str, int] = {
            "sent": 0,
            "copies": 0,
            "dropped": 0,
            "delivered": 0,
            "discarded": 0,
        }

    @property
    def in_flight(self) -> int:
        """Copies not yet due."""
        return len(self._pending)

    def endpoint(self, robot_id: int) -> MemoryTransport:
        """Create the endpoint of ``robot_id`` (one open endpoint per id)."""
        robot_id = int(robot_id)
        with self._lock:
            if robot_id in self._endpoints:
                raise ConfigurationError(
                    f"robot {robot_id} already has an open endpoint on this bus"
                )
            ep = MemoryTransport(self, robot_id)
            self._endpoints[robot_id] = ep
            return ep

    def advance(self, now_s: float) -> None:
        """Move the simulated clock to ``now_s`` (non-decreasing) and deliver what is due."""
        now_s = float(now_s)
        with self._lock:
            if not now_s >= self.now:
                raise ConfigurationError(f"clock must not go backwards: {now_s} < {self.now}")
            self.now = now_s
            due: list[tuple[float, int, int, bytes]] = []
            while self._pending and self._pending[0][0] <= now_s + _CLOCK_EPS:
                due.append(heapq.heappop(self._pending))
            if self.reorder and len(due) > 1:
                order = self._rng.permutation(len(due))
                due = [due[i] for i in order]
            for _, _, rid, payload in due:
                self._deliver(rid, payload)

    def _deliver(self, rid: int, payload: bytes) -> None:
        ep = self._endpoints.get(rid)
        if ep is None:  # pragma: no cover - copies of closed receivers are purged in _close
            self.stats["discarded"] += 1
            return
        ep._inbox.append(payload)
        self.stats["delivered"] += 1

    def _publish(self, sender: int, payload: bytes) -> None:
        with self._lock:
            self.stats["sent"] += 1
            receivers = sorted(r for r in self._endpoints if r != sender)
            n = len(receivers)
            if n == 0:
                return
            self.stats["copies"] += n
            lost = self._rng.random(n) < self.loss if self.loss > 0.0 else np.zeros(n, bool)
            if self.jitter_s > 0.0:
                jitter = self._rng.uniform(0.0, self.jitter_s, n)
            else:
                jitter = np.zeros(n)
            sent = self.now
            for rid, is_lost, jit in zip(receivers, lost, jitter, strict=True):
                if is_lost:
                    self.stats["dropped"] += 1
                    continue
                due = sent + self.delay_s + float(jit)
                if due <= self.now + _CLOCK_EPS:
                    self._deliver(rid, payload)
                else:
                    heapq.heappush(self._pending, (due, next(self._seq), rid, payload))

    def _close(self, ep: MemoryTransport) -> None:
        with self._lock:
            if ep.closed:
                return
            ep.closed = True
            ep._inbox.clear()
            if self._endpoints.get(ep.robot_id) is ep:
                del self._endpoints[ep.robot_id]
            keep = [item for item in self._pending if item[2] != ep.robot_id]
            self.stats["discarded"] += len(self._pending) - len(keep)
            heapq.heapify(keep)
            self._pending = keep


class FaultyTransport:
    """Wrap a transport for wall-clock runs: drop and delay outgoing messages, seeded.

    Each published payload is dropped with probability ``loss``; otherwise it is forwarded to the
    inner transport after ``delay_s + U(0, jitter_s)`` seconds by a daemon timer thread (started on
    the first delayed message), or immediately when both are zero. ``receive`` passes through.
    Thread-safe. ``close`` stops the timer thread, discards messages still waiting, and closes
    the inner transport. ``stats`` counts ``sent``, ``dropped``, ``forwarded``, ``discarded``.
    """

    def __init__(
        self,
        inner: Transport,
        *,
        loss: float = 0.0,
        delay_s: float = 0.0,
        jitter_s: float = 0.0,
        seed: int = 0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.inner = inner
        self.loss = _check_prob("loss", loss)
        self.delay_s = _check_nonneg("delay_s", delay_s)
        self.jitter_s = _check_nonneg("jitter_s", jitter_s)
        self._rng = _rng(seed)
        self._clock = clock
        self._cond = threading.Condition()
        self._queue: list[tuple[float, int, bytes]] = []
        self._seq = itertools.count()
        self._thread: threading.Thread | None = None
        self._closed = False
        self.stats: dict[str, int] = {"sent": 0, "dropped": 0, "forwarded": 0, "discarded": 0}

    @property
    def robot_id(self) -> int | None:
        return getattr(self.inner, "robot_id", None)

    def publish(self, payload: bytes) -> None:
        payload = bytes(payload)
        with self._cond:
            if self._closed:
                raise TransportError("FaultyTransport is closed")
            self.stats["sent"] += 1
            if self.loss > 0.0 and self._rng.random() < self.loss:
                self.stats["dropped"] += 1
                return
            delay = self.delay_s
            if self.jitter_s > 0.0:
                delay += float(self._rng.uniform(0.0, self.jitter_s))
            if delay > 0.0:
                heapq.heappush(self._queue, (self._clock() + delay, next(self._seq), payload))
                if self._thread is None:
                    self._thread = threading.Thread(
                        target=self._run, name="mrptree-faulty-transport", daemon=True
                    )
                    self._thread.start()
                self._cond.notify()
                return
            self.stats["forwarded"] += 1
        self.inner.publish(payload)

    def _run(self) -> None:
        while True:
            with self._cond:
                while not self._closed:
                    if self._queue:
                        wait = self._queue[0][0] - self._clock()
                        if wait <= 0.0:
                            break
                        self._cond.wait(wait)
                    else:
                        self._cond.wait()
                if self._closed:
                    return
                _, _, payload = heapq.heappop(self._queue)
                self.stats["forwarded"] += 1
            try:
                self.inner.publish(payload)
            except Exception:  # inner closed underneath us: stop quietly
                return

    def receive(self) -> list[bytes]:
        return self.inner.receive()

    def wait(self, timeout_s: float) -> bool:
        """Delegate to the inner transport's ``wait`` (e.g. :class:`ZenohTransport`)."""
        inner_wait = getattr(self.inner, "wait", None)
        if inner_wait is None:
            raise ConfigurationTypeError(f"{type(self.inner).__name__} has no wait()")
        return bool(inner_wait(timeout_s))

    def close(self) -> None:
        with self._cond:
            if self._closed:
                return
            self._closed = True
            self.stats["discarded"] += len(self._queue)
            self._queue.clear()
            self._cond.notify_all()
            thread = self._thread
        if thread is not None:
            thread.join(timeout=5.0)
        self.inner.close()
