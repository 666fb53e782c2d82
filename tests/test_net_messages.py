"""Wire format: round trips, every rejection reason, HMAC policy, and a fuzz test."""

from __future__ import annotations

import collections
import logging

import msgpack
import numpy as np
import pytest

from mrptree.comm import messages as m
from mrptree.comm.messages import (
    MAX_PAYLOAD_BYTES,
    PROTOCOL_VERSION,
    MessageGuard,
    TeamMessage,
    decode,
    encode,
    load_team_key,
)
from mrptree.errors import MessageError

TEAM = "alpha"
KEY = b"k" * 32
OTHER_KEY = b"z" * 32
SIZES = {0: 12, 1: 5, 2: 12}


def make(robot_id: int = 1, tick: int = 3, kind: str = "state", **kw) -> TeamMessage:
    nx = SIZES.get(robot_id, 5)
    fields = dict(
        team_id=TEAM,
        robot_id=robot_id,
        tick=tick,
        k=7,
        state=np.linspace(-1.0, 1.0, nx),
        fingerprint=2**64 - 1,
        send_time=12.5,
        kind=kind,
    )
    fields.update(kw)
    return TeamMessage(**fields)


def dec(data: bytes, key: bytes | None = KEY, **kw) -> TeamMessage:
    kw.setdefault("team_id", TEAM)
    kw.setdefault("state_sizes", SIZES)
    return decode(data, key, **kw)


def reason_of(data: bytes, key: bytes | None = KEY, **kw) -> str:
    with pytest.raises(MessageError) as ei:
        dec(data, key, **kw)
    return ei.value.reason


def raw_body(fields: list, key: bytes | None = KEY) -> bytes:
    """Frame an arbitrary body correctly (valid MAC), to reach the checks after the MAC."""
    body = msgpack.packb(fields, use_bin_type=True)
    if key is None:
        return b"\x00" + body
    signed = b"\x01" + body
    return signed + m._mac(key, signed)


def good_fields(**over) -> list:
    f = {
        "version": PROTOCOL_VERSION,
        "team": TEAM,
        "robot": 1,
        "tick": 3,
        "k": 7,
        "kind": "state",
        "fp": 42,
        "t": 1.0,
        "state": np.zeros(5).tobytes(),
    }
    f.update(over)
    return list(f.values())


@pytest.mark.parametrize("robot_id, nx", [(0, 12), (1, 5)])
@pytest.mark.parametrize("key", [KEY, None])
def test_round_trip(robot_id: int, nx: int, key: bytes | None) -> None:
    msg = make(robot_id=robot_id)
    data = encode(msg, key)
    assert len(data) < 200
    out = dec(data, key)
    assert out == msg
    assert out.state.shape == (nx,)
    assert out.state.dtype == np.float64
    assert not out.state.flags.writeable
    assert out.fingerprint == 2**64 - 1
    assert (data[0], len(data) - len(encode(msg, None))) == ((1, 32) if key else (0, 0))


@pytest.mark.parametrize("kind, tick", [("heartbeat", -1), ("bye", 10), ("heartbeat", 4)])
def test_round_trip_kinds(kind: str, tick: int) -> None:
    msg = make(kind=kind, tick=tick)
    assert dec(encode(msg, KEY)) == msg


def test_message_is_immutable_and_hashable() -> None:
    a, b = make(), make()
    assert a == b and hash(a) == hash(b)
    assert a != make(tick=4)
    with pytest.raises(AttributeError):
        a.tick = 5  # type: ignore[misc]
    with pytest.raises(ValueError):
        a.state[0] = 1.0


@pytest.mark.parametrize(
    "kw, reason",
    [
        ({"team_id": "x" * 33}, "team"),
        ({"robot_id": 65536}, "robot"),
        ({"robot_id": -1}, "robot"),
        ({"tick": -2}, "range"),
        ({"tick": -1}, "range"),  # a state message needs tick >= 0
        ({"k": -1}, "range"),
        ({"fingerprint": 2**64}, "range"),
        ({"kind": "hello"}, "kind"),
        ({"state": np.array([1.0, np.nan, 0, 0, 0])}, "nonfinite"),
        ({"send_time": float("inf")}, "nonfinite"),
        ({"state": np.zeros((2, 5))}, "size"),
    ],
)
def test_construction_validates(kw: dict, reason: str) -> None:
    with pytest.raises(MessageError) as ei:
        make(**kw)
    assert ei.value.reason == reason


def test_encode_rejects_oversized_and_short_key() -> None:
    msg = make(state=np.zeros(m.MAX_STATE_DIM))
    assert len(encode(msg, KEY)) <= MAX_PAYLOAD_BYTES  # the largest state still fits
    with pytest.raises(MessageError) as ei:
        encode(make(), b"short")
    assert ei.value.reason == "key"


def test_hmac_required_when_key_set() -> None:
    msg = make()
    plain, signed = encode(msg, None), encode(msg, KEY)
    assert reason_of(plain, KEY) == "mac"  # no MAC at all
    assert reason_of(signed, OTHER_KEY) == "mac"  # wrong key
    forged = signed[:-1] + bytes([signed[-1] ^ 1])
    assert reason_of(forged, KEY) == "mac"  # bad tag
    # tampering with the body is caught by the MAC (a float byte of the state)
    tampered = bytearray(signed)
    tampered[-40] ^= 0x10
    assert reason_of(bytes(tampered), KEY) == "mac"
    # body signed but sent with the "plain" flag
    assert reason_of(b"\x00" + signed[1:-32], KEY) == "mac"
    # a keyless receiver rejects authenticated frames consistently
    assert reason_of(signed, None) == "mac"
    assert dec(plain, None) == msg


def test_each_decode_reason() -> None:
    ok = raw_body(good_fields())
    assert dec(ok).robot_id == 1
    cases = {
        "oversized": b"\x01" + b"\x00" * MAX_PAYLOAD_BYTES,
        "malformed": b"\x07" + ok[1:],
        "version": raw_body(good_fields(version=PROTOCOL_VERSION + 1)),
        "team": encode(make(team_id="bravo"), KEY),
        "mac": encode(make(), OTHER_KEY),
        "robot": raw_body(good_fields(robot=70000)),
        "size": raw_body(good_fields(state=np.zeros(12).tobytes())),
        "nonfinite": raw_body(good_fields(state=np.array([0, 0, np.inf, 0, 0.0]).tobytes())),
        "range": encode(make(state=np.full(5, 2e4)), KEY),
        "kind": raw_body(good_fields(kind="ping")),
    }
    for reason, data in cases.items():
        assert reason_of(data) == reason, reason
    assert reason_of(encode(make(robot_id=9), KEY)) == "size"  # unknown robot
    assert dec(encode(make(state=np.full(5, 2e4)), KEY), max_abs_state=1e5).state[0] == 2e4


@pytest.mark.parametrize(
    "fields",
    [
        good_fields(robot=True),
        good_fields(robot=1.0),
        good_fields(tick="3"),
        good_fields(fp=-1),
        good_fields(t="now"),
        good_fields(state=[0.0] * 5),
        good_fields(state=b"\x00" * 7),
        good_fields(kind=5),
        good_fields()[:-1],
        [*good_fields(), 1],
        {"version": 1},
        [],
        ["1", TEAM],
        3,
    ],
)
def test_wrong_types_are_rejected(fields: object) -> None:
    assert reason_of(raw_body(fields)) in {"malformed", "range", "team"}


def test_garbage_never_escapes_as_other_exception() -> None:
    for data in [b"", b"\x01", b"\x00", b"\x00\xc1", b"\x00" + b"\xdd\xff\xff\xff\xff", "str"]:
        assert reason_of(data) in {"malformed", "mac"}  # type: ignore[arg-type]
    # huge ints beyond uint64 make msgpack fail; nested junk too
    big = b"\x00" + msgpack.packb([1, TEAM, 2**64 - 1, 2**63, 0, "state", 0, 0.0, b""])
    assert reason_of(big, None) in {"robot", "malformed"}
    nested = b"\x00" + msgpack.packb([[[[[[[[]]]]]]]] * 10)
    assert reason_of(nested, None) == "malformed"


def test_load_team_key(tmp_path, monkeypatch) -> None:
    monkeypatch.delenv("MRPTREE_TEAM_KEY", raising=False)
    assert load_team_key() is None
    monkeypatch.setenv("MRPTREE_TEAM_KEY", "hex:" + "ab" * 16)
    assert load_team_key() == b"\xab" * 16
    monkeypatch.setenv("MRPTREE_TEAM_KEY", "a-long-passphrase-for-the-team")
    assert load_team_key() == b"a-long-passphrase-for-the-team"
    monkeypatch.setenv("MRPTREE_TEAM_KEY", "short")
    with pytest.raises(MessageError, match="key"):
        load_team_key()
    p = tmp_path / "team.key"
    p.write_text("base64:" + "QUJDREVGR0hJSktMTU5PUFFSU1RVVg==\n")
    assert load_team_key(str(p)) == b"ABCDEFGHIJKLMNOPQRSTUV"  # the file wins over the env
    p.write_text("hex:zz")
    with pytest.raises(MessageError, match="cannot be decoded"):
        load_team_key(str(p))
    with pytest.raises(OSError):
        load_team_key(str(tmp_path / "missing"))


def test_guard_self_stale_duplicate_heartbeat(caplog) -> None:
    g = MessageGuard(TEAM, KEY, SIZES, own_robot_id=0)
    f = lambda **kw: encode(make(**kw), KEY)  # noqa: E731
    with caplog.at_level(logging.DEBUG, logger="mrptree.net"):
        assert g.accept(f(robot_id=0, tick=1)) is None  # own message
    assert "self" in caplog.text
    assert g.accept(f(robot_id=1, kind="heartbeat", tick=-1)) is not None
    assert g.accept(f(robot_id=1, kind="heartbeat", tick=-1)) is not None  # before first state
    assert g.accept(f(robot_id=1, tick=5)).tick == 5
    assert g.accept(f(robot_id=1, tick=5)) is None  # duplicate
    assert g.accept(f(robot_id=1, tick=4)) is None  # stale
    assert g.accept(f(robot_id=1, kind="heartbeat", tick=-1)) is None  # stale heartbeat
    # a lockstep sender's heartbeat repeats the message before its last one too: one tick
    # behind the last state passes (that state message may be the one that was lost), two not
    assert g.accept(f(robot_id=1, kind="heartbeat", tick=4)).tick == 4
    assert g.accept(f(robot_id=1, kind="heartbeat", tick=3)) is None
    assert g.accept(f(robot_id=2, tick=1)) is not None  # other senders are independent
    assert g.accept(f(robot_id=1, tick=6)) is not None
    assert g.accept(f(robot_id=1, kind="bye", tick=6)) is not None
    assert g.accept(f(robot_id=1, kind="bye", tick=2)) is None  # old bye replayed
    assert g.accept(b"junk") is None
    assert g.accepted == 7
    assert g.rejected == collections.Counter(
        {"self": 1, "duplicate": 1, "stale": 4, "malformed": 1}
    )
    assert g.last_tick == {1: 6, 2: 1}


def test_fuzz_guard_counts_everything() -> None:
    """>= 10 000 hostile inputs interleaved with valid traffic: exact accept/reject counts."""
    rng = np.random.default_rng(1234)
    guard = MessageGuard(TEAM, KEY, SIZES, own_robot_id=0)
    tick = {1: 0, 2: 0}
    old_valid: list[bytes] = []
    n_valid = n_bad = 0
    expected = collections.Counter()

    def valid() -> bytes:
        rid = int(rng.integers(1, 3))
        tick[rid] += 1
        msg = make(robot_id=rid, tick=tick[rid], state=rng.normal(size=SIZES[rid]))
        return encode(msg, KEY)

    def junk_structure(depth: int = 0):
        c = int(rng.integers(0, 9 if depth < 3 else 6))
        if c == 0:
            return int(rng.integers(-(2**63), 2**63 - 1))
        if c == 1:
            return float(rng.normal()) * 10.0 ** int(rng.integers(-5, 300))
        if c == 2:
            return rng.bytes(int(rng.integers(0, 40)))
        if c == 3:
            return "".join(chr(int(x)) for x in rng.integers(32, 0x2FF, int(rng.integers(0, 10))))
        if c == 4:
            return None
        if c == 5:
            return bool(rng.integers(0, 2))
        if c == 6:
            return [junk_structure(depth + 1) for _ in range(int(rng.integers(0, 10)))]
        if c == 7:
            return {str(i): junk_structure(depth + 1) for i in range(int(rng.integers(0, 4)))}
        # a plausible message with one field replaced by junk
        # (robot 0 is the guard itself, so even if the junk happens to fit, it is rejected)
        f = good_fields(robot=0, tick=int(rng.integers(0, 10**6)), state=bytes(96))
        f[int(rng.integers(0, len(f)))] = junk_structure(depth + 1)
        return f

    for i in range(12_000):
        if i % 4 == 0:
            data = valid()
            if rng.random() < 0.3:
                old_valid.append(data)
            assert guard.accept(data) is not None
            n_valid += 1
            continue
        c = i % 6
        base = bytearray(valid_peek := encode(make(robot_id=1, tick=10**6), KEY))
        if c == 1:  # random bytes
            data = rng.bytes(int(rng.integers(0, 300)))
        elif c == 2:  # bit-flipped valid message
            pos = int(rng.integers(0, len(base)))
            base[pos] ^= 1 << int(rng.integers(0, 8))
            data = bytes(base)
        elif c == 3:  # truncation
            data = valid_peek[: int(rng.integers(0, len(valid_peek)))]
        elif c == 5:  # msgpack of random structures, framed with a valid MAC or not at all
            body = raw_body(junk_structure(), KEY if rng.random() < 0.5 else None)
            data = body
        elif old_valid and rng.random() < 0.5:  # replay
            data = old_valid[int(rng.integers(0, len(old_valid)))]
            expected["replay"] += 1
        else:  # wrong key
            data = encode(make(robot_id=2, tick=10**6), OTHER_KEY)
            expected["mac"] += 1
        assert guard.accept(data) is None, (i, c)
        n_bad += 1

    assert n_bad >= 9_000 and n_valid == 3_000
    assert guard.accepted == n_valid
    assert sum(guard.rejected.values()) == n_bad
    assert guard.rejected["stale"] + guard.rejected["duplicate"] == expected["replay"]
    assert guard.rejected["mac"] >= expected["mac"]
    assert set(guard.rejected) <= set(m.REASONS)
    assert {"malformed", "mac", "stale", "self", "version", "team"} <= set(guard.rejected)


def test_membership_and_resync_fields_round_trip_and_are_validated() -> None:
    from mrptree.comm.messages import MessageError, TeamMessage, decode, encode

    def m(**kw):
        return TeamMessage(
            team_id="t",
            robot_id=3,
            tick=10,
            k=5,
            state=np.arange(4.0),
            fingerprint=7,
            send_time=1.0,
            **kw,
        )

    full = m(heard=((2, 7), (1, -1)), removed=((4, 9),), resync=(9, 40, 1, np.ones(4)))
    for key in (None, b"k" * 16):
        back = decode(encode(full, key), key, team_id="t", state_sizes={3: 4})
        assert back == full and back.heard == ((1, -1), (2, 7)) and back.resync[0] == 9
    # "heard nobody missing" (empty) differs from "does not say" (None)
    assert decode(encode(m(heard=()), None), None, team_id="t", state_sizes={3: 4}).heard == ()
    plain = m()
    assert decode(encode(plain, None), None, team_id="t", state_sizes={3: 4}).heard is None
    assert len(encode(plain, None)) < len(encode(m(heard=()), None))
    for bad in (
        dict(heard=((2, 7), (2, 8))),
        dict(heard=((70000, 1),)),
        dict(removed=((1, -5),)),
        dict(resync=(11, 40, 0, np.ones(4))),
        dict(resync=(9, 40, 0, np.ones(3))),
        dict(resync=(9, 40, 0, np.full(4, np.nan))),
        dict(resync=(9, -1, 0, np.ones(4))),
        dict(resync=(9, np.ones(4))),
    ):
        with pytest.raises(MessageError):
            m(**bad)
