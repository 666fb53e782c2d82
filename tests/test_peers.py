"""The peer table, the agreed removal rule, late/pending handling and the start-up session,
tested as pure objects (no transport, no planner, no clock)."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from mrptree.comm.messages import MessageGuard, TeamMessage, decode
from mrptree.comm.transport import MemoryBus
from mrptree.errors import ConfigurationError
from mrptree.net.peers import (
    MAX_PENDING_TICKS,
    PeerTable,
    Verdict,
    dead_after_ticks,
    survivor_states,
)
from mrptree.net.session import (
    configuration_mismatch,
    handshake,
    mismatch_text,
    realtime_epoch,
    startup_heartbeat,
)


def msg(
    rid: int,
    tick: int,
    kind: str = "state",
    *,
    k: int = 0,
    fp: int = 1,
    x: float = 0.0,
    send_time: float = 0.0,
) -> TeamMessage:
    return TeamMessage(
        team_id="t",
        robot_id=rid,
        tick=tick,
        k=k,
        state=np.full(5, x),
        fingerprint=fp,
        send_time=send_time,
        kind=kind,
    )


def table(peers=(1, 2), D: int = 3, **kw) -> PeerTable:
    return PeerTable(peers, dead_after_ticks=D, **kw)


# -- removal rule ---------------------------------------------------------------------------
def test_dead_after_ticks() -> None:
    assert dead_after_ticks(1.0, 0.1) == 10  # no float round-up to 11
    assert dead_after_ticks(0.5, 0.1) == 5
    assert dead_after_ticks(0.01, 0.1) == 1
    assert dead_after_ticks(0.25, 0.1) == 3


def test_silent_peer_is_removed_exactly_D_ticks_after_its_last_message() -> None:
    p = table(D=3)
    for t in range(6):
        p.ingest(msg(1, t), t, now=float(t))
        if t <= 2:
            p.ingest(msg(2, t), t, now=float(t))
    # peer 2 last heard at tick 2: removed at the first tick T with T - 2 > 3
    assert [T for T in range(3, 9) if p.due_for_removal(T)] == [6, 7, 8]
    assert p.due_for_removal(5) == [] and p.due_for_removal(6) == [2]
    texts = p.remove([2], 6)
    assert texts == ["peer 2 declared dead at tick 6 (last heard at tick 2, by anyone at tick 2)"]
    assert p.live == {1} and p.removed == {2: 6}
    assert p.due_for_removal(7) == []  # removed once
    # a removed peer's later messages are ignored and counted
    assert p.ingest(msg(2, 7), 7, now=7.0) == Verdict.FROM_REMOVED
    assert p.from_removed == 1 and 7 not in p.pending


def test_never_heard_peer_counts_from_tick_minus_one() -> None:
    p = table(peers=(1,), D=2)
    assert p.due_for_removal(1) == [] and p.due_for_removal(2) == [1]


def test_late_message_keeps_a_peer_alive_but_is_late() -> None:
    p = table(peers=(1,), D=3)
    assert p.ingest(msg(1, 0), 0, now=0.0) == Verdict.PENDING
    p.take(0)
    # the message of tick 3 arrives while this agent is at tick 5: late, yet alive
    assert p.ingest(msg(1, 3), 5, now=5.0) == Verdict.LATE
    assert p.late == 1 and p.last_heard[1] == 3
    assert p.due_for_removal(6) == [] and p.due_for_removal(7) == [1]
    assert 3 not in p.pending  # a late message is not kept for its (past) tick
    assert p.take(5) == {}


def test_finished_peer_is_not_dead_and_ends_the_team() -> None:
    p = table(D=1)
    assert p.ingest(msg(1, 4, "bye"), 4, now=4.0) == Verdict.BYE
    assert p.ingest(msg(1, 4, "bye"), 4, now=4.0) == Verdict.BYE_AGAIN
    assert p.finished == {1: 4} and p.end_tick() == 4
    assert not p.ended_before(4) and p.ended_before(5)
    assert 1 not in p.due_for_removal(50)  # finished, never declared dead
    assert p.waiting_for(5) == [2]  # nor waited for


def test_survivor_states_prefer_received_then_prediction_then_last_state() -> None:
    own = np.zeros(5)
    ids = [0, 1, 2, 3, 4]
    received = {1: np.full(5, 1.0)}
    preds = [None, np.full(5, 9.0), np.full(5, 2.0), None, None]
    last = {3: np.full(5, 3.0), 4: np.full(5, 4.0)}
    st = survivor_states(ids, 0, own, [4], received, preds, last)
    assert sorted(st) == [0, 1, 2, 3]
    assert st[0] is not None and (st[0] == 0).all()
    assert (st[1] == 1).all() and (st[2] == 2).all() and (st[3] == 3).all()


# -- pending / future / heartbeats ----------------------------------------------------------
def test_future_messages_wait_for_their_tick_and_older_ones_are_dropped() -> None:
    p = table()
    assert p.ingest(msg(1, 3), 1, now=0.0) == Verdict.PENDING
    assert p.ingest(msg(2, 2), 1, now=0.0) == Verdict.PENDING
    assert p.waiting_for(1) == [1, 2] and p.waiting_for(3) == [2]
    got = p.take(3)  # tick 2's buffer is dropped with it
    assert list(got) == [1] and got[1].tick == 3
    assert p.pending == {}
    far = msg(1, 1 + MAX_PENDING_TICKS + 1)
    assert p.ingest(far, 1, now=0.0) == Verdict.OVERFLOW and p.overflow == 1


def test_take_returns_live_peers_only_in_id_order() -> None:
    p = table(peers=(1, 2, 3))
    for rid in (3, 1, 2):
        p.ingest(msg(rid, 0), 0, now=0.0)
    p.remove([2], 0)
    assert list(p.take(0)) == [1, 3]


def test_liveness_heartbeat_stands_in_for_a_lost_state_message() -> None:
    p = table()
    assert p.ingest(msg(1, 4, "heartbeat", fp=7), 4, now=1.0) == Verdict.HEARTBEAT
    assert p.last_heard[1] == 4 and p.alive[1].tick == 4
    # the state message itself, if it comes after all, replaces the stand-in
    p.ingest(msg(1, 4, fp=7, x=2.0), 4, now=1.1)
    assert p.pending[4][1].kind == "state"
    # a heartbeat never replaces a state message
    p.ingest(msg(2, 4, fp=7), 4, now=1.2)
    p.ingest(msg(2, 4, "heartbeat", fp=7), 4, now=1.3)
    assert p.pending[4][2].kind == "state"
    off = table(recover_from_heartbeats=False)
    off.ingest(msg(1, 4, "heartbeat"), 4, now=1.0)
    assert 1 not in off.last_heard and off.pending == {}
    assert off.alive[1].tick == 4  # still liveness


def test_startup_heartbeat_records_ready_time_and_initial_tree() -> None:
    p = table()
    assert p.ingest(msg(1, -1, "heartbeat", fp=11, send_time=100.0), -1, now=0.0) == Verdict.STARTUP
    p.ingest(msg(1, -1, "heartbeat", fp=12, send_time=101.0), -1, now=0.1)
    assert p.ready == {1: 100.0} and p.initial_fp == {1: 11}  # the first one counts
    assert p.last_heard == {} and p.pending == {}


def test_lockstep_wait_extends_for_a_peer_behind_or_busy() -> None:
    p = table()
    p.ingest(msg(1, 4), 4, now=10.0)  # peer 1 heard at tick 4, at t = 10
    kw = {"peer_timeout_s": 2.0, "behind_factor": 1.5}
    # at tick 5, peer 1 is behind: waited for until 10 + 1.5 * 2
    assert p.wait_until(5, [1], 11.0, 99.0, **kw) == 13.0
    # a peer heard longer ago is not
    assert p.wait_until(6, [1], 11.0, 99.0, **kw) == 11.0
    # a heartbeat standing in for tick 4 makes peer 2 "behind" as well: 20 + 1.5 * 2
    p.ingest(msg(2, 4, "heartbeat"), 4, now=20.0)
    assert p.wait_until(5, [2], 11.0, 99.0, **kw) == 23.0
    # without the stand-in, only the liveness rule: busy with tick 4, waited for up to
    # peer_timeout after the heartbeat, and at most up to the cap
    q = table(recover_from_heartbeats=False)
    q.ingest(msg(2, 4, "heartbeat"), 4, now=20.0)
    assert q.wait_until(5, [2], 11.0, 99.0, **kw) == 22.0
    assert q.wait_until(5, [2], 11.0, 21.0, **kw) == 21.0
    assert q.wait_until(6, [2], 11.0, 99.0, **kw) == 11.0  # busy with an older tick: gone


# -- session --------------------------------------------------------------------------------
def test_configuration_mismatch_names_the_peers() -> None:
    assert configuration_mismatch(5, {1: 5, 2: 5}) == {}
    bad = configuration_mismatch(5, {2: 6, 1: 5, 3: 7})
    assert bad == {2: 6, 3: 7}
    text = mismatch_text(5, bad)
    assert "peers [2, 3]" in text and f"{5:016x}" in text


def test_realtime_epoch_is_the_latest_ready_time_plus_the_delay() -> None:
    assert realtime_epoch(10.0, {1: 12.5, 2: 11.0}, 1.0) == 13.5
    assert realtime_epoch(10.0, {}, 0.5) == 10.5


def test_startup_heartbeat_decodes_as_a_tick_minus_one_heartbeat() -> None:
    key = b"k" * 32
    raw = startup_heartbeat("t", 3, k=40, state=np.ones(5), fingerprint=99, ready_wall=7.5, key=key)
    m = decode(raw, key, team_id="t", state_sizes={3: 5})
    assert (m.kind, m.tick, m.k, m.fingerprint, m.send_time) == ("heartbeat", -1, 40, 99, 7.5)


def test_handshake_over_memory_bus_feeds_the_peer_table() -> None:
    """Three agents' start-up over the in-memory bus: each table learns the others' ready time
    and initial fingerprint (one of them differs: a configuration mismatch)."""
    key = b"k" * 32
    bus = MemoryBus()
    sizes = dict.fromkeys(range(3), 5)
    fps = {0: 1, 1: 1, 2: 2}
    tables = {r: table(peers=[p for p in range(3) if p != r]) for r in range(3)}
    guards = {r: MessageGuard("t", key, sizes, r) for r in range(3)}
    eps = {r: bus.endpoint(r) for r in range(3)}
    errors: list[BaseException] = []

    def one(r: int) -> None:
        def expect(raw: bytes) -> int | None:
            m = guards[r].accept(raw)
            if m is None:
                return None
            tables[r].ingest(m, -1, now=0.0)
            return m.robot_id

        try:
            handshake(
                eps[r],
                lambda: startup_heartbeat(
                    "t", r, k=0, state=np.zeros(5), fingerprint=fps[r], ready_wall=float(r), key=key
                ),
                expect,
                set(tables[r].live),
                period_s=0.01,
                timeout_s=5.0,
            )
        except BaseException as e:  # pragma: no cover - reported below
            errors.append(e)

    threads = [threading.Thread(target=one, args=(r,)) for r in range(3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(10)
    assert not errors, errors
    for r in range(3):
        assert set(tables[r].ready) == set(tables[r].live)
        assert realtime_epoch(float(r), tables[r].ready, 1.0) == 3.0
    assert configuration_mismatch(fps[0], tables[0].initial_fp) == {2: 2}
    assert configuration_mismatch(fps[2], tables[2].initial_fp) == {0: 1, 1: 1}


def test_handshake_argument_checks() -> None:
    ep = MemoryBus().endpoint(0)
    with pytest.raises(ConfigurationError, match="own robot id"):
        handshake(ep, lambda: b"", lambda raw: None, {0, 1})
    with pytest.raises(ValueError, match="period_s"):
        handshake(ep, lambda: b"", lambda raw: None, {1}, period_s=0)
    with pytest.raises(TimeoutError) as ei:
        handshake(ep, lambda: b"x", lambda raw: None, {1, 2}, period_s=0.01, timeout_s=0.05)
    assert ei.value.missing == {1, 2}  # type: ignore[attr-defined]


# -- membership by agreement ------------------------------------------------------------------
def gossip(rid: int, tick: int, heard=(), removed=()) -> TeamMessage:
    return TeamMessage(
        team_id="t",
        robot_id=rid,
        tick=tick,
        k=0,
        state=np.zeros(5),
        fingerprint=1,
        send_time=0.0,
        heard=tuple(heard),
        removed=tuple(removed),
    )


def test_a_peer_heard_by_another_survivor_is_not_removed() -> None:
    """Every message of peer 2 to this agent is lost, but peer 1 keeps hearing it: peer 2 is
    live, and is not removed however long the loss lasts."""
    p = table(peers=(1, 2), D=3, own_id=0)
    for t in range(40):
        p.ingest(gossip(1, t), t, now=float(t))  # peer 1 heard everyone at t - 1
        assert p.due_for_removal(t) == []
    assert p.last_heard.get(2, -1) == -1 and p.known[2] == 38
    # what this agent tells the others: it has not heard 2 itself, but knows it was heard
    assert p.membership(39) == ((), ())
    assert p.membership(40) == (((2, 38),), ())


def test_survivors_that_got_different_last_messages_remove_at_the_same_tick() -> None:
    """The failed peer 3's last message (tick 10) reached agent A only; B's last is tick 9.
    With the gossip of each other's messages, both remove 3 at tick 10 + D + 1."""
    D = 4
    A = table(peers=(1, 3), D=D, own_id=0)
    B = table(peers=(0, 3), D=D, own_id=1)
    for t in range(11):
        A.ingest(gossip(3, t), t, now=float(t))
        if t < 10:
            B.ingest(gossip(3, t), t, now=float(t))
    due_a, due_b = [], []
    for t in range(11, 20):
        ha, ra = A.membership(t)
        hb, rb = B.membership(t)
        B.ingest(gossip(0, t, ha, ra), t, now=float(t))
        A.ingest(gossip(1, t, hb, rb), t, now=float(t))
        if A.due_for_removal(t) and 3 in A.live:
            due_a.append(t)
            A.remove([3], t)
        if B.due_for_removal(t) and 3 in B.live:
            due_b.append(t)
            B.remove([3], t)
    assert due_a == due_b == [10 + D + 1]
    assert B.known[3] == 10 and B.last_heard[3] == 9
    # the old rule (own last_heard only) would have removed 3 one tick apart
    assert B.last_heard[3] + D + 1 != due_a[0]


def test_a_removal_made_elsewhere_is_adopted_and_a_removed_agent_knows() -> None:
    p = table(peers=(1, 2), D=50, own_id=0)
    p.ingest(gossip(1, 5, removed=((2, 4),)), 5, now=5.0)
    assert p.due_for_removal(5) == [2]
    (text,) = p.remove([2], 5)
    assert "adopted" in text and p.adopted == 1
    p.ingest(gossip(1, 6, removed=((0, 6), (2, 4))), 6, now=6.0)
    assert p.removed_by == {1: 6}


def test_a_sender_that_does_not_report_membership_vouches_for_nobody() -> None:
    p = table(peers=(1, 2), D=3, own_id=0)
    for t in range(8):
        p.ingest(msg(1, t), t, now=float(t))  # no heard field
    assert p.known.get(2, -1) == -1 and p.due_for_removal(7) == [2]
