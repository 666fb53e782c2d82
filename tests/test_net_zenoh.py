"""Zenoh transport on loopback (marked ``network``) and the transport-agnostic handshake."""

from __future__ import annotations

import importlib.util
import socket
import subprocess
import sys
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

from mrptree.comm.messages import TeamMessage, decode, encode
from mrptree.comm.transport import MemoryBus, Transport
from mrptree.errors import MessageError
from mrptree.net.session import handshake
from mrptree.net.zenoh_transport import ZenohTransport, zenoh_config

TEAM = "t1"
KEY = b"0123456789abcdef0123456789abcdef"
SIZES = {0: 12, 1: 5, 2: 12}

needs_zenoh = pytest.mark.skipif(
    importlib.util.find_spec("zenoh") is None, reason="eclipse-zenoh not installed"
)


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def heartbeat(robot_id: int) -> Callable[[], bytes]:
    def make() -> bytes:
        msg = TeamMessage(
            team_id=TEAM,
            robot_id=robot_id,
            tick=-1,
            k=0,
            state=np.zeros(SIZES[robot_id]),
            fingerprint=123,
            send_time=time.time(),
            kind="heartbeat",
        )
        return encode(msg, KEY)

    return make


def expect(payload: bytes) -> int | None:
    try:
        return decode(payload, KEY, team_id=TEAM, state_sizes=SIZES).robot_id
    except MessageError:
        return None


def wait_for(t: ZenohTransport, n: int, timeout_s: float = 3.0) -> list[bytes]:
    """Collect ``n`` test payloads, skipping team messages (peers may still be lingering in
    their handshake and send a few more heartbeats after ours returned)."""
    out: list[bytes] = []
    deadline = time.monotonic() + timeout_s
    while len(out) < n and time.monotonic() < deadline:
        t.wait(deadline - time.monotonic())
        out.extend(p for p in t.receive() if expect(p) is None)
    return out


@pytest.fixture
def mesh():
    """Three peers on loopback, each listening on its own port and dialing the others."""
    ports = [free_port() for _ in range(3)]
    eps = [f"tcp/127.0.0.1:{p}" for p in ports]
    ts: list[ZenohTransport] = []
    try:
        for i in range(3):
            ts.append(
                ZenohTransport(
                    TEAM, i, listen=[eps[i]], connect=[e for j, e in enumerate(eps) if j != i]
                )
            )
        yield ts, eps
    finally:
        for t in ts:
            t.close()


def run_handshakes(ts: list[ZenohTransport], timeout_s: float = 5.0) -> list[set[int]]:
    ids = [t.robot_id for t in ts]
    with ThreadPoolExecutor(len(ts)) as pool:
        futs = [
            pool.submit(
                handshake,
                t,
                heartbeat(t.robot_id),
                expect,
                {i for i in ids if i != t.robot_id},
                period_s=0.02,
                timeout_s=timeout_s,
            )
            for t in ts
        ]
        return [f.result(timeout=timeout_s + 2) for f in futs]


def test_zenoh_config_keys() -> None:
    pytest.importorskip("zenoh")
    cfg = zenoh_config(listen=["tcp/127.0.0.1:7447"], connect=["tcp/127.0.0.1:7448"])
    assert cfg.get_json("mode") == '"peer"'
    assert cfg.get_json("listen/endpoints") == '["tcp/127.0.0.1:7447"]'
    assert cfg.get_json("connect/endpoints") == '["tcp/127.0.0.1:7448"]'
    assert cfg.get_json("scouting/multicast/enabled") == "false"
    assert cfg.get_json("scouting/delay") == "0"
    assert '"period_init_ms":50' in cfg.get_json("connect/retry")
    assert zenoh_config(multicast_scouting=True).get_json("scouting/multicast/enabled") == "true"
    with pytest.raises(ValueError):
        zenoh_config(mode="bogus")
    with pytest.raises(TypeError):
        zenoh_config(connect="tcp/127.0.0.1:7447")  # type: ignore[arg-type]


def test_missing_zenoh_gives_install_hint(monkeypatch) -> None:
    monkeypatch.setitem(sys.modules, "zenoh", None)  # makes `import zenoh` fail
    with pytest.raises(ImportError, match=r"pip install 'mrptree\[zenoh\]'"):
        ZenohTransport(TEAM, 0)


def test_bad_names_rejected() -> None:
    pytest.importorskip("zenoh")
    with pytest.raises(ValueError):
        ZenohTransport("a/b", 0)
    with pytest.raises(ValueError):
        ZenohTransport(TEAM, -1)


def test_handshake_over_memory_bus_threads() -> None:
    bus = MemoryBus()
    eps = [bus.endpoint(i) for i in range(3)]
    with ThreadPoolExecutor(3) as pool:
        futs = [
            pool.submit(
                handshake,
                ep,
                heartbeat(ep.robot_id),
                expect,
                {0, 1, 2} - {ep.robot_id},
                period_s=0.01,
                timeout_s=5.0,
            )
            for ep in eps
        ]
        results = [f.result(timeout=10) for f in futs]
    assert results == [{1, 2}, {0, 2}, {0, 1}]


def test_handshake_timeout_names_missing() -> None:
    bus = MemoryBus()
    ep = bus.endpoint(0)
    bus.endpoint(1).publish(heartbeat(1)())  # robot 1 is heard, robot 2 never
    with pytest.raises(TimeoutError, match=r"\[2\]") as ei:
        handshake(ep, heartbeat(0), expect, {1, 2}, period_s=0.01, timeout_s=0.2)
    assert ei.value.missing == {2}  # type: ignore[attr-defined]
    with pytest.raises(ValueError):
        handshake(ep, heartbeat(0), expect, {0, 1})


@pytest.mark.network
@needs_zenoh
def test_three_peers_handshake_and_traffic(mesh) -> None:
    ts, _ = mesh
    assert all(isinstance(t, Transport) for t in ts)
    heard = run_handshakes(ts)
    assert heard == [{1, 2}, {0, 2}, {0, 1}]
    # messages flow in every direction, own messages are never received
    for t in ts:
        for n in range(3):
            t.publish(f"{t.robot_id}:{n}".encode())
    for t in ts:
        got = wait_for(t, 6)
        senders = sorted(p.split(b":")[0] for p in got)
        others = sorted(str(i).encode() for i in range(3) if i != t.robot_id)
        assert senders == sorted(others * 3), (t.robot_id, got)
        # per-sender order is preserved (reliable, one session per pair)
        for s in others:
            assert [p for p in got if p.startswith(s + b":")] == [s + b":%d" % n for n in range(3)]
        assert t.stats["own"] >= 3


@pytest.mark.network
@needs_zenoh
def test_two_peers_start_in_either_order_and_close_cleanly() -> None:
    pa, pb = free_port(), free_port()
    ea, eb = f"tcp/127.0.0.1:{pa}", f"tcp/127.0.0.1:{pb}"
    # b dials a before a exists; connect/retry brings the link up quickly once a listens
    b = ZenohTransport(TEAM, 1, listen=[eb], connect=[ea])
    try:
        time.sleep(0.1)
        a = ZenohTransport(TEAM, 0, listen=[ea])
        try:
            assert run_handshakes([a, b]) == [{1}, {0}]
            a.publish(b"ping")
            assert wait_for(b, 1) == [b"ping"]
            b.publish(b"pong")
            assert wait_for(a, 1) == [b"pong"]
        finally:
            a.close()
        a.close()  # idempotent
        assert a.closed and a.receive() == [] and not a.wait(0.01)
        with pytest.raises(RuntimeError):
            a.publish(b"x")
    finally:
        b.close()
    assert b.closed


@pytest.mark.network
@needs_zenoh
def test_recorder_hears_everyone(mesh) -> None:
    ts, eps = mesh
    rec = ZenohTransport(TEAM, None, listen=[f"tcp/127.0.0.1:{free_port()}"], connect=eps)
    try:
        with pytest.raises(RuntimeError):
            rec.publish(b"x")
        # publish until the recorder's subscription has propagated to all three peers
        deadline = time.monotonic() + 5.0
        seen: set[bytes] = set()
        while len(seen) < 3 and time.monotonic() < deadline:
            for t in ts:
                t.publish(str(t.robot_id).encode())
            rec.wait(0.02)
            seen.update(rec.receive())
        assert seen == {b"0", b"1", b"2"}
    finally:
        rec.close()


@pytest.mark.network
@needs_zenoh
def test_other_team_is_not_heard() -> None:
    pa, pb = free_port(), free_port()
    ea, eb = f"tcp/127.0.0.1:{pa}", f"tcp/127.0.0.1:{pb}"
    a = ZenohTransport(TEAM, 0, listen=[ea], connect=[eb])
    other = ZenohTransport("t2", 1, listen=[eb], connect=[ea])
    same = ZenohTransport(TEAM, 1, connect=[ea, eb], listen=[f"tcp/127.0.0.1:{free_port()}"])
    try:
        deadline = time.monotonic() + 5.0
        got: list[bytes] = []
        while not got and time.monotonic() < deadline:
            other.publish(b"other")
            same.publish(b"same")
            a.wait(0.02)
            got.extend(a.receive())
        assert got and set(got) == {b"same"}
    finally:
        for t in (a, other, same):
            t.close()


@pytest.mark.network
@needs_zenoh
def test_open_and_handshake_timing_report() -> None:
    """Measure the loopback numbers quoted in the docs (shown with ``-s``)."""
    eps = [f"tcp/127.0.0.1:{free_port()}" for _ in range(2)]
    ts: list[ZenohTransport] = []
    first: dict[int, float] = {}
    try:
        for i in range(2):
            ts.append(ZenohTransport(TEAM, i, listen=[eps[i]], connect=[eps[1 - i]]))
        t0 = time.monotonic()

        def timed_expect(payload: bytes) -> int | None:
            rid = expect(payload)
            if rid is not None:
                first.setdefault(rid, time.monotonic() - t0)
            return rid

        with ThreadPoolExecutor(2) as pool:
            futs = [
                pool.submit(handshake, t, heartbeat(t.robot_id), timed_expect, {1 - t.robot_id})
                for t in ts
            ]
            assert [f.result(timeout=10) for f in futs] == [{1}, {0}]
        total = time.monotonic() - t0
    finally:
        for t in ts:
            t.close()
    opened = ", ".join(f"{1e3 * t.open_time_s:.1f}" for t in ts)
    print(
        f"\nzenoh session open: {opened} ms; both peers heard after "
        f"{1e3 * max(first.values()):.1f} ms; handshake returned after {1e3 * total:.0f} ms "
        "(period 50 ms, 5 linger heartbeats)"
    )
    # timings are reported, not asserted (benchmarks measure, tests check behaviour)
    assert set(first) == {0, 1}


@pytest.mark.network
@needs_zenoh
def test_wait_times_out_when_nothing_arrives() -> None:
    lone = ZenohTransport(TEAM, 5, listen=[f"tcp/127.0.0.1:{free_port()}"])
    try:
        assert not lone.wait(0.05)
        assert lone.receive() == []
    finally:
        lone.close()


@pytest.mark.network
@needs_zenoh
def test_unclosed_transport_does_not_hang_interpreter_exit() -> None:
    # Zenoh's Python callback thread is not a daemon; an open transport must not block exit.
    code = (
        "from mrptree.net.zenoh_transport import ZenohTransport\n"
        f"kept = ZenohTransport('t1', 0, listen=['tcp/127.0.0.1:{free_port()}'])\n"
        f"dropped = ZenohTransport('t1', 1, listen=['tcp/127.0.0.1:{free_port()}'])\n"
        "del dropped\n"
        "print('done')\n"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=20, check=False
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "done"
