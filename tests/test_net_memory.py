"""In-memory network: delivery semantics, seeded loss, delay, reorder, determinism."""

from __future__ import annotations

import math
import threading
import time

import pytest

from mrptree.comm.transport import FaultyTransport, MemoryBus, Transport

DT = 0.1


def payload(sender: int, tick: int) -> bytes:
    return f"{sender}:{tick}".encode()


def run_lockstep(bus: MemoryBus, n: int, ticks: int) -> dict[int, list[tuple[int, bytes]]]:
    """Every robot publishes once per tick; returns per receiver (tick received, payload)."""
    eps = [bus.endpoint(i) for i in range(n)]
    got: dict[int, list[tuple[int, bytes]]] = {i: [] for i in range(n)}
    for t in range(ticks):
        bus.advance(t * DT)
        for ep in eps:
            ep.publish(payload(ep.robot_id, t))
        for ep in eps:
            got[ep.robot_id].extend((t, p) for p in ep.receive())
    return got


def test_endpoints_are_transports_and_ids_unique() -> None:
    bus = MemoryBus()
    ep = bus.endpoint(3)
    assert isinstance(ep, Transport)
    with pytest.raises(ValueError):
        bus.endpoint(3)
    ep.close()
    ep.close()  # idempotent
    bus.endpoint(3)  # id free again after close
    with pytest.raises(RuntimeError):
        ep.publish(b"x")
    assert ep.receive() == []


def test_zero_delay_same_tick_everyone_but_sender() -> None:
    bus = MemoryBus()
    a, b, c = (bus.endpoint(i) for i in range(3))
    bus.advance(0.0)
    a.publish(b"a0")
    b.publish(b"b0")
    assert a.receive() == [b"b0"]
    assert b.receive() == [b"a0"]
    assert c.receive() == [b"a0", b"b0"]  # delivery order = publish order
    assert c.receive() == []  # receive drains
    assert bus.stats == {"sent": 2, "copies": 4, "dropped": 0, "delivered": 4, "discarded": 0}
    got = run_lockstep(MemoryBus(), 3, 5)
    for rid, items in got.items():
        for t, p in items:
            assert int(p.split(b":")[1]) == t  # received in the tick it was sent
            assert not p.startswith(f"{rid}:".encode())
        assert len(items) == 2 * 5


@pytest.mark.parametrize("delay_ticks", [1, 2, 3, 7])
def test_delay_in_ticks(delay_ticks: int) -> None:
    bus = MemoryBus(delay_s=delay_ticks * DT)
    got = run_lockstep(bus, 2, 20)
    for items in got.values():
        lags = {t - int(p.split(b":")[1]) for t, p in items}
        assert lags == {delay_ticks}
        assert len(items) == 20 - delay_ticks
    assert bus.in_flight == 2 * delay_ticks
    s = bus.stats
    assert s["copies"] == s["delivered"] + s["dropped"] + s["discarded"] + bus.in_flight


def test_clock_must_not_go_backwards() -> None:
    bus = MemoryBus()
    bus.advance(1.0)
    with pytest.raises(ValueError):
        bus.advance(0.5)
    with pytest.raises(ValueError):
        MemoryBus(loss=1.5)
    with pytest.raises(ValueError):
        MemoryBus(delay_s=-1.0)


@pytest.mark.parametrize("p", [0.05, 0.3, 0.9])
def test_loss_rate_within_binomial_bound(p: float) -> None:
    bus = MemoryBus(loss=p, seed=11)
    n_robots, ticks = 4, 1000
    run_lockstep(bus, n_robots, ticks)
    s = bus.stats
    copies = n_robots * (n_robots - 1) * ticks
    assert s["sent"] == n_robots * ticks and s["copies"] == copies
    assert s["dropped"] + s["delivered"] == copies
    sigma = math.sqrt(copies * p * (1 - p))
    assert abs(s["dropped"] - p * copies) < 5 * sigma


def test_loss_exact_with_seed() -> None:
    """Same seed, same call sequence -> bit-identical statistics and deliveries."""
    runs = []
    for _ in range(2):
        bus = MemoryBus(loss=0.25, delay_s=0.2, jitter_s=0.15, reorder=True, seed=7)
        runs.append((run_lockstep(bus, 3, 200), dict(bus.stats)))
    assert runs[0] == runs[1]
    other = MemoryBus(loss=0.25, delay_s=0.2, jitter_s=0.15, reorder=True, seed=8)
    assert run_lockstep(other, 3, 200) != runs[0][0]
    assert 0 < runs[0][1]["dropped"] < runs[0][1]["copies"]


def test_loss_extremes() -> None:
    bus = MemoryBus(loss=1.0)
    got = run_lockstep(bus, 3, 10)
    assert all(items == [] for items in got.values())
    assert bus.stats["dropped"] == bus.stats["copies"] == 60


def test_reorder_shuffles_batches_that_become_due_together() -> None:
    bus = MemoryBus(delay_s=0.5, reorder=True, seed=3)
    tx, rx = bus.endpoint(0), bus.endpoint(1)
    bus.advance(0.0)
    sent = [bytes([i]) for i in range(50)]
    for p in sent:
        tx.publish(p)
    bus.advance(0.4)
    assert rx.receive() == []
    bus.advance(0.5)
    got = rx.receive()
    assert sorted(got) == sent and got != sent
    # without reorder the same batch keeps publish order
    bus2 = MemoryBus(delay_s=0.5, seed=3)
    tx2, rx2 = bus2.endpoint(0), bus2.endpoint(1)
    for p in sent:
        tx2.publish(p)
    bus2.advance(1.0)
    assert rx2.receive() == sent


def test_jitter_reorders_by_due_time() -> None:
    bus = MemoryBus(delay_s=0.1, jitter_s=0.3, seed=5)
    got = run_lockstep(bus, 2, 100)
    lags = [t - int(p.split(b":")[1]) for t, p in got[1]]
    assert set(lags) <= {1, 2, 3, 4} and len(set(lags)) > 1
    sent_ticks = [int(p.split(b":")[1]) for _, p in got[1]]
    assert sent_ticks != sorted(sent_ticks)  # jitter alone reorders


def test_close_discards_in_flight_copies() -> None:
    bus = MemoryBus(delay_s=1.0)
    a, b = bus.endpoint(0), bus.endpoint(1)
    a.publish(b"x")
    b.close()
    bus.advance(2.0)
    assert bus.stats["discarded"] == 1 and bus.stats["delivered"] == 0
    assert bus.in_flight == 0


def test_faulty_transport_loss_and_delay() -> None:
    bus = MemoryBus()
    inner, rx = bus.endpoint(0), bus.endpoint(1)
    lossy = FaultyTransport(inner, loss=0.5, seed=1)
    for i in range(2000):
        lossy.publish(str(i).encode())
    got = rx.receive()
    assert lossy.stats["dropped"] + lossy.stats["forwarded"] == 2000
    assert len(got) == lossy.stats["forwarded"]
    assert abs(len(got) - 1000) < 5 * math.sqrt(500)
    # same seed, same drops
    bus_b = MemoryBus()
    lossy_b = FaultyTransport(bus_b.endpoint(0), loss=0.5, seed=1)
    rx_b = bus_b.endpoint(1)
    for i in range(2000):
        lossy_b.publish(str(i).encode())
    assert rx_b.receive() == got
    lossy.close()
    lossy_b.close()
    assert inner.closed


def test_faulty_transport_delay_thread_safe() -> None:
    bus = MemoryBus()
    rx = bus.endpoint(1)
    delayed = FaultyTransport(bus.endpoint(0), delay_s=0.2, jitter_s=0.02, seed=2)
    t0 = time.monotonic()

    def burst(k: int) -> None:
        for i in range(50):
            delayed.publish(f"{k}-{i}".encode())

    threads = [threading.Thread(target=burst, args=(k,)) for k in range(4)]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    assert rx.receive() == []  # nothing before the delay
    got: list[bytes] = []
    while len(got) < 200 and time.monotonic() - t0 < 3.0:
        time.sleep(0.01)
        got.extend(rx.receive())
    assert time.monotonic() - t0 >= 0.2
    assert sorted(got) == sorted(f"{k}-{i}".encode() for k in range(4) for i in range(50))
    # pending messages are discarded on close, and publishing afterwards fails loudly
    delayed.publish(b"late")
    delayed.close()
    assert delayed.stats["discarded"] == 1
    with pytest.raises(RuntimeError):
        delayed.publish(b"x")
    time.sleep(0.1)
    assert rx.receive() == []
