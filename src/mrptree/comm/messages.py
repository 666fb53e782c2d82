"""Versioned, authenticated wire format for the per-tick team broadcast.

Every robot broadcasts one small :class:`TeamMessage` per 0.1 s control tick. This module turns
such a message into bytes and back, and filters what arrives.

Frame layout (all multi-byte numbers inside the msgpack body)::

    authenticated   : 0x01 || body || HMAC-SHA256(key, 0x01 || body)   (32-byte tag at the end)
    unauthenticated : 0x00 || body

``body`` is a msgpack array whose first element is the protocol version::

    [version, team_id, robot_id, tick, k, kind, fingerprint, send_time, state]
    [version, team_id, robot_id, tick, k, kind, fingerprint, send_time, state, sigma]
    [version, team_id, robot_id, tick, k, kind, fingerprint, send_time, state, sigma, ext]

``state`` is a msgpack ``bin`` holding the float64 little-endian state vector (8 bytes per entry).
The optional tenth element ``sigma`` is the sender's position-error std in metres (a float,
finite, in ``[0, MAX_POSITION_SIGMA_M]``), what the planners size their margins with; a message
without it (``position_sigma_m`` None) is encoded with nine elements, byte for byte as before
the field existed, and a nine-element frame decodes with ``position_sigma_m`` None (same
protocol version: the field is an optional extension).

The optional eleventh element ``ext`` (``sigma`` is then nil when not reported) is a msgpack map
with the membership and resync fields of :mod:`mrptree.net.peers`, each optional:

* ``"h"`` (*heard*): ``bin`` of ``(uint16 robot, int32 tick)`` records, little-endian: the peers
  the sender has not heard from at ``tick - 1`` or later, with the last tick it knows they were
  heard at (its own and its peers' reports; -1: never). A peer absent from ``h`` was heard at
  ``tick - 1`` or later (an empty ``h``: every peer was); no ``h``: the sender does not say;
* ``"r"`` (*removed*): same layout: the peers the sender has removed and the tick of removal;
* ``"y"`` (*resync*): ``[base_tick, k, stage, state_bin]``: the agreed resync the sender takes
  part in, and its own k, stage index and state (float64 little-endian, the sender's state
  size) of tick ``base_tick``.

A message without any of them is encoded as before (nine or ten elements).

Authentication policy is symmetric and strict: a receiver configured with a key accepts only
frames flagged ``0x01`` whose tag verifies (a missing or wrong tag is rejected with reason
``"mac"``); a receiver without a key accepts only unauthenticated frames and rejects an
authenticated one with ``"mac"`` too, because it cannot verify it (a team mixing keyed and
keyless robots is a configuration error that should surface, not half-work).

:func:`decode` checks, in this order, and raises :class:`~mrptree.errors.MessageError` whose
``reason`` is the first failed check: ``oversized`` (frame longer than
:data:`MAX_PAYLOAD_BYTES`), ``malformed`` (framing, msgpack, field types), ``version``, ``team``,
``mac``, ``robot`` (id outside ``[0, 65536)``), ``kind``, ``size`` (unknown robot, or state length
differing from ``state_sizes[robot_id]``), ``nonfinite`` (NaN/inf in state or send time),
``range`` (tick, k, fingerprint or state magnitude out of range). The version and team are read
before the tag is verified so that a message of another protocol version or team is reported as
such; nothing read before verification is ever returned.

:class:`MessageGuard` adds the per-receiver checks ``self``, ``stale`` and ``duplicate`` and
counts rejections by reason.
"""

from __future__ import annotations

import base64
import binascii
import collections
import hashlib
import hmac
import logging
import math
import os
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import msgpack
import numpy as np

from mrptree.errors import MessageError

__all__ = [
    "KINDS",
    "MAX_PAYLOAD_BYTES",
    "MAX_POSITION_SIGMA_M",
    "MAX_STATE_DIM",
    "MAX_TEAM_ID_LEN",
    "MIN_KEY_BYTES",
    "PROTOCOL_VERSION",
    "REASONS",
    "MessageGuard",
    "TeamMessage",
    "decode",
    "encode",
    "load_team_key",
]

PROTOCOL_VERSION = 1
MAX_PAYLOAD_BYTES = 4096
MAX_TEAM_ID_LEN = 32
MAX_ROBOTS = 65536
MAX_STATE_DIM = 256
MIN_KEY_BYTES = 16
MAX_POSITION_SIGMA_M = 1000.0
KINDS = frozenset({"state", "heartbeat", "bye"})

#: Every reason :func:`decode` or :class:`MessageGuard` may report.
REASONS = (
    "oversized",
    "malformed",
    "version",
    "team",
    "mac",
    "robot",
    "size",
    "nonfinite",
    "range",
    "kind",
    "self",
    "stale",
    "duplicate",
)

_FLAG_PLAIN = 0x00
_FLAG_AUTH = 0x01
_MAC_LEN = 32
_N_FIELDS = 9
_N_FIELDS_SIGMA = 10
_N_FIELDS_EXT = 11
_PAIR = np.dtype([("robot", "<u2"), ("tick", "<i4")])
_UINT64_MAX = 2**64 - 1

_log = logging.getLogger("mrptree.net")


def _is_int(x: object) -> bool:
    # bool is a subclass of int; a msgpack ``true`` is not a valid integer field.
    return type(x) is int


def _check_common(
    team_id: object,
    robot_id: object,
    tick: object,
    k: object,
    kind: object,
    fingerprint: object,
    send_time: object,
) -> None:
    """Checks shared by :class:`TeamMessage` construction and :func:`decode`."""
    if not isinstance(team_id, str) or not 0 < len(team_id) <= MAX_TEAM_ID_LEN:
        raise MessageError("team", f"team_id must be a str of 1..{MAX_TEAM_ID_LEN} characters")
    if not _is_int(robot_id):
        raise MessageError("malformed", "robot_id must be an int")
    if not 0 <= robot_id < MAX_ROBOTS:  # type: ignore[operator]
        raise MessageError("robot", f"robot_id {robot_id} outside [0, {MAX_ROBOTS})")
    if not isinstance(kind, str):
        raise MessageError("malformed", "kind must be a str")
    if kind not in KINDS:
        raise MessageError("kind", f"unknown kind {kind[:16]!r}")
    if not (_is_int(tick) and _is_int(k) and _is_int(fingerprint)):
        raise MessageError("malformed", "tick, k and fingerprint must be ints")
    if not isinstance(send_time, float) and not _is_int(send_time):
        raise MessageError("malformed", "send_time must be a number")
    if not math.isfinite(send_time):  # type: ignore[arg-type]
        raise MessageError("nonfinite", "send_time is not finite")
    if tick < -1 or (kind == "state" and tick < 0):  # type: ignore[operator]
        raise MessageError("range", f"tick {tick} invalid for a {kind} message")
    if k < 0:  # type: ignore[operator]
        raise MessageError("range", f"k {k} < 0")
    if not 0 <= fingerprint <= _UINT64_MAX:  # type: ignore[operator]
        raise MessageError("range", "fingerprint is not a uint64")


@dataclass(frozen=True, eq=False)
class TeamMessage:
    """One robot's per-tick broadcast.

    ``state`` is stored as a read-only float64 copy. Construction validates the fields and raises
    :class:`MessageError` (a ``ValueError``) with the same reasons :func:`decode` uses.
    Equality compares all fields, the state element-wise.
    """

    team_id: str
    robot_id: int
    tick: int
    k: int
    state: np.ndarray
    fingerprint: int
    send_time: float
    kind: str = "state"
    position_sigma_m: float | None = None
    """The sender's position-error std (m), when it reports one (optional wire field)."""
    heard: tuple[tuple[int, int], ...] | None = None
    """``(robot, tick)``: peers not heard at ``tick - 1`` or later, their last known tick
    (None: the sender does not report what it heard; empty: it heard every peer)."""
    removed: tuple[tuple[int, int], ...] = ()
    """``(robot, tick)``: peers the sender removed, and when."""
    resync: tuple[int, int, int, np.ndarray] | None = None
    """``(base_tick, k, stage, state)``: the agreed resync the sender takes part in, and its
    own k, stage index and state of tick ``base_tick``."""

    def __post_init__(self) -> None:
        fp = self.fingerprint
        if isinstance(fp, np.integer):  # accept numpy uint64 fingerprints
            object.__setattr__(self, "fingerprint", int(fp))
        for name in ("robot_id", "tick", "k"):
            v = getattr(self, name)
            if isinstance(v, np.integer):
                object.__setattr__(self, name, int(v))
        if isinstance(self.send_time, np.floating | np.integer):
            object.__setattr__(self, "send_time", float(self.send_time))
        _check_common(
            self.team_id,
            self.robot_id,
            self.tick,
            self.k,
            self.kind,
            self.fingerprint,
            self.send_time,
        )
        try:
            state = np.array(self.state, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise MessageError("malformed", f"state is not a float array: {exc}") from None
        if state.ndim != 1 or not 1 <= state.shape[0] <= MAX_STATE_DIM:
            raise MessageError("size", f"state must have shape (nx,), got {state.shape}")
        if not np.all(np.isfinite(state)):
            raise MessageError("nonfinite", "state contains NaN or inf")
        state.flags.writeable = False
        object.__setattr__(self, "state", state)
        object.__setattr__(self, "send_time", float(self.send_time))
        sig = self.position_sigma_m
        if sig is not None:
            if isinstance(sig, bool) or not isinstance(sig, int | float | np.floating):
                raise MessageError("malformed", "position_sigma_m must be a number")
            sig = float(sig)
            if not math.isfinite(sig):
                raise MessageError("nonfinite", "position_sigma_m is not finite")
            if not 0.0 <= sig <= MAX_POSITION_SIGMA_M:
                raise MessageError("range", f"position_sigma_m outside [0, {MAX_POSITION_SIGMA_M}]")
            object.__setattr__(self, "position_sigma_m", sig)
        if self.heard is not None:
            object.__setattr__(self, "heard", _pairs(self.heard, "heard"))
        object.__setattr__(self, "removed", _pairs(self.removed, "removed"))
        if self.resync is not None:
            try:
                base, rk, rstage, xs = self.resync
                xs = np.array(xs, dtype=np.float64)
            except (TypeError, ValueError):
                raise MessageError(
                    "malformed", "resync must be (base_tick, k, stage, state)"
                ) from None
            if not all(_is_int(v) or isinstance(v, np.integer) for v in (base, rk, rstage)):
                raise MessageError("malformed", "resync base tick, k and stage must be ints")
            base, rk, rstage = int(base), int(rk), int(rstage)
            if not 0 <= base <= max(int(self.tick), 0):
                raise MessageError("range", f"resync base tick {base} outside [0, {self.tick}]")
            if not (0 <= rk < 2**63 and 0 <= rstage < 2**16):
                raise MessageError("range", "resync k or stage out of range")
            if xs.shape != state.shape:
                raise MessageError("size", "resync state differs in size from the state")
            if not np.all(np.isfinite(xs)):
                raise MessageError("nonfinite", "resync state contains NaN or inf")
            xs.flags.writeable = False
            object.__setattr__(self, "resync", (base, rk, rstage, xs))

    @property
    def has_ext(self) -> bool:
        """Whether the message carries any of the membership/resync fields."""
        return self.heard is not None or bool(self.removed) or self.resync is not None

    def _key(self) -> tuple[Any, ...]:
        return (
            self.team_id,
            self.robot_id,
            self.tick,
            self.k,
            self.kind,
            self.fingerprint,
            self.send_time,
            self.state.tobytes(),
            self.position_sigma_m,
            self.heard,
            self.removed,
            None if self.resync is None else (*self.resync[:3], self.resync[3].tobytes()),
        )

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, TeamMessage):
            return NotImplemented
        return self._key() == other._key()

    def __hash__(self) -> int:
        return hash(self._key())


def _pairs(v: Any, name: str) -> tuple[tuple[int, int], ...]:
    """Validated ``(robot, tick)`` records, sorted by robot (one per robot)."""
    try:
        out = tuple(sorted((int(r), int(t)) for r, t in v))
    except (TypeError, ValueError):
        raise MessageError("malformed", f"{name} must be (robot, tick) pairs") from None
    if len({r for r, _ in out}) != len(out):
        raise MessageError("malformed", f"{name} names a robot twice")
    for r, t in out:
        if not 0 <= r < MAX_ROBOTS or not -1 <= t < 2**31:
            raise MessageError("range", f"{name} record ({r}, {t}) out of range")
    return out


def _pack_pairs(pairs: tuple[tuple[int, int], ...]) -> bytes:
    return np.array([tuple(p) for p in pairs], dtype=_PAIR).tobytes()


def _unpack_pairs(b: object, name: str) -> tuple[tuple[int, int], ...]:
    if not isinstance(b, bytes) or len(b) % _PAIR.itemsize:
        raise MessageError("malformed", f"{name} is not a (uint16, int32) record string")
    a = np.frombuffer(b, dtype=_PAIR)
    return _pairs(zip(a["robot"].tolist(), a["tick"].tolist(), strict=True), name)


def _ext_fields(msg: TeamMessage) -> dict[str, Any]:
    ext: dict[str, Any] = {}
    if msg.heard is not None:
        ext["h"] = _pack_pairs(msg.heard)
    if msg.removed:
        ext["r"] = _pack_pairs(msg.removed)
    if msg.resync is not None:
        b, rk, rs, xs = msg.resync
        ext["y"] = [int(b), int(rk), int(rs), np.ascontiguousarray(xs, "<f8").tobytes()]
    return ext


def _parse_ext(ext: object) -> dict[str, Any]:
    """The eleventh element -> TeamMessage keyword arguments (types checked here)."""
    if not isinstance(ext, dict) or not set(ext) <= {"h", "r", "y"}:
        raise MessageError("malformed", "extension must be a map with keys h, r, y")
    out: dict[str, Any] = {}
    if "h" in ext:
        out["heard"] = _unpack_pairs(ext["h"], "heard")
    if "r" in ext:
        out["removed"] = _unpack_pairs(ext["r"], "removed")
    if "y" in ext:
        y = ext["y"]
        if (
            not isinstance(y, list)
            or len(y) != 4
            or not all(_is_int(v) for v in y[:3])
            or not isinstance(y[3], bytes)
            or len(y[3]) % 8
        ):
            raise MessageError("malformed", "resync must be [base_tick, k, stage, float64 bytes]")
        out["resync"] = (y[0], y[1], y[2], np.frombuffer(y[3], dtype="<f8").astype(np.float64))
    return out


def _check_key(key: bytes | None) -> bytes | None:
    if key is None:
        return None
    if not isinstance(key, bytes | bytearray) or len(key) < MIN_KEY_BYTES:
        raise MessageError("key", f"team key must be bytes of at least {MIN_KEY_BYTES} bytes")
    return bytes(key)


def _mac(key: bytes, signed: bytes) -> bytes:
    return hmac.new(key, signed, hashlib.sha256).digest()


def encode(msg: TeamMessage, key: bytes | None) -> bytes:
    """Serialise ``msg``; authenticated with HMAC-SHA256 when ``key`` is given.

    Raises :class:`MessageError` (``"oversized"``) if the frame would exceed
    :data:`MAX_PAYLOAD_BYTES`, or (``"key"``) for a key shorter than :data:`MIN_KEY_BYTES`.
    """
    key = _check_key(key)
    fields: list[Any] = [
        PROTOCOL_VERSION,
        msg.team_id,
        msg.robot_id,
        msg.tick,
        msg.k,
        msg.kind,
        msg.fingerprint,
        float(msg.send_time),
        np.ascontiguousarray(msg.state, dtype="<f8").tobytes(),
    ]
    ext = _ext_fields(msg)
    if msg.position_sigma_m is not None or ext:
        fields.append(None if msg.position_sigma_m is None else float(msg.position_sigma_m))
    if ext:
        fields.append(ext)
    body = msgpack.packb(fields, use_bin_type=True)
    if key is None:
        frame = bytes((_FLAG_PLAIN,)) + body
    else:
        signed = bytes((_FLAG_AUTH,)) + body
        frame = signed + _mac(key, signed)
    if len(frame) > MAX_PAYLOAD_BYTES:
        raise MessageError("oversized", f"{len(frame)} bytes > {MAX_PAYLOAD_BYTES}")
    return frame


def _unpack(body: bytes) -> list[Any]:
    try:
        obj = msgpack.unpackb(
            body,
            raw=False,
            use_list=True,
            strict_map_key=True,
            max_str_len=MAX_PAYLOAD_BYTES,
            max_bin_len=MAX_PAYLOAD_BYTES,
            max_array_len=64,
            max_map_len=64,
            max_ext_len=MAX_PAYLOAD_BYTES,
        )
    except Exception as exc:  # msgpack raises many types (ValueError, ExtraData, ...)
        raise MessageError("malformed", f"msgpack: {type(exc).__name__}") from None
    if not isinstance(obj, list) or not obj or not _is_int(obj[0]):
        raise MessageError("malformed", "body is not an array starting with the version")
    return obj


def _decode(
    data: bytes,
    key: bytes | None,
    team_id: str,
    state_sizes: Mapping[int, int],
    max_abs_state: float,
) -> TeamMessage:
    if not isinstance(data, bytes | bytearray | memoryview):
        raise MessageError("malformed", f"payload is {type(data).__name__}, not bytes")
    data = bytes(data)
    if len(data) > MAX_PAYLOAD_BYTES:
        raise MessageError("oversized", f"{len(data)} bytes > {MAX_PAYLOAD_BYTES}")
    if len(data) < 2:
        raise MessageError("malformed", "frame too short")
    flag = data[0]
    if flag == _FLAG_AUTH:
        if len(data) < 2 + _MAC_LEN:
            raise MessageError("malformed", "authenticated frame too short")
        body, tag = data[1:-_MAC_LEN], data[-_MAC_LEN:]
    elif flag == _FLAG_PLAIN:
        body, tag = data[1:], b""
    else:
        raise MessageError("malformed", f"unknown frame flag 0x{flag:02x}")

    fields = _unpack(body)
    if fields[0] != PROTOCOL_VERSION:
        raise MessageError("version", f"protocol version {fields[0]}, expected {PROTOCOL_VERSION}")
    if len(fields) not in (_N_FIELDS, _N_FIELDS_SIGMA, _N_FIELDS_EXT):
        raise MessageError(
            "malformed",
            f"{len(fields)} fields, expected {_N_FIELDS}, {_N_FIELDS_SIGMA} or {_N_FIELDS_EXT}",
        )
    _, m_team, robot_id, tick, k, kind, fingerprint, send_time, state_bin = fields[:_N_FIELDS]
    sigma = fields[_N_FIELDS] if len(fields) >= _N_FIELDS_SIGMA else None
    if len(fields) == _N_FIELDS_SIGMA and sigma is None:
        raise MessageError("malformed", "position_sigma_m must be a float")
    if sigma is not None and not isinstance(sigma, float):
        # encode always writes a msgpack float; anything else is not this field
        raise MessageError("malformed", "position_sigma_m must be a float")
    if m_team != team_id:
        raise MessageError("team", "message is for another team")

    if key is None:
        if flag != _FLAG_PLAIN:
            raise MessageError("mac", "authenticated frame but no team key configured")
    else:
        if flag != _FLAG_AUTH:
            raise MessageError("mac", "frame carries no MAC but a team key is configured")
        if not hmac.compare_digest(tag, _mac(key, data[:-_MAC_LEN])):
            raise MessageError("mac", "MAC verification failed")

    _check_common(m_team, robot_id, tick, k, kind, fingerprint, send_time)
    if not isinstance(state_bin, bytes) or len(state_bin) % 8 != 0:
        raise MessageError("malformed", "state is not a float64 byte string")
    expected = state_sizes.get(robot_id)
    nx = len(state_bin) // 8
    if expected is None:
        raise MessageError("size", f"unknown robot {robot_id}")
    if nx != expected:
        raise MessageError("size", f"robot {robot_id} sent nx={nx}, expected {expected}")
    state = np.frombuffer(state_bin, dtype="<f8").astype(np.float64)
    if not np.all(np.isfinite(state)):
        raise MessageError("nonfinite", "state contains NaN or inf")
    if np.any(np.abs(state) > max_abs_state):
        raise MessageError("range", f"|state| exceeds {max_abs_state}")
    ext = _parse_ext(fields[_N_FIELDS_EXT - 1]) if len(fields) == _N_FIELDS_EXT else {}
    if "resync" in ext:
        xs = ext["resync"][3]
        if xs.shape != state.shape:
            raise MessageError("size", f"robot {robot_id} sent a resync state of another size")
        if np.all(np.isfinite(xs)) and np.any(np.abs(xs) > max_abs_state):
            raise MessageError("range", f"|resync state| exceeds {max_abs_state}")
    return TeamMessage(
        team_id=m_team,
        robot_id=robot_id,
        tick=tick,
        k=k,
        state=state,
        fingerprint=fingerprint,
        send_time=float(send_time),
        kind=kind,
        position_sigma_m=None if sigma is None else float(sigma),
        **ext,
    )


def decode(
    data: bytes,
    key: bytes | None,
    *,
    team_id: str,
    state_sizes: Mapping[int, int],
    max_abs_state: float = 1e4,
) -> TeamMessage:
    """Parse and validate one frame. Raises only :class:`MessageError` (see module docstring).

    A ``key`` shorter than :data:`MIN_KEY_BYTES` is a configuration error (reason ``"key"``).
    """
    key = _check_key(key)
    try:
        return _decode(data, key, team_id, state_sizes, max_abs_state)
    except MessageError:
        raise
    except Exception as exc:  # defensive: no other exception type may escape
        raise MessageError("malformed", f"unexpected {type(exc).__name__}") from None


def load_team_key(path: str | None = None, env: str = "MRPTREE_TEAM_KEY") -> bytes | None:
    """Load the team's shared HMAC key.

    Reads the file at ``path`` if given, else the environment variable ``env``; returns ``None``
    when no path is given and the variable is unset or empty (unauthenticated mode). The text
    (surrounding whitespace stripped) is ``hex:<hex digits>``, ``base64:<base64>``, or anything
    else, taken as its UTF-8 bytes. The key must be at least :data:`MIN_KEY_BYTES` bytes long;
    otherwise :class:`MessageError` with reason ``"key"`` is raised. A missing file raises
    ``OSError``.
    """
    if path is not None:
        with open(path, encoding="utf-8") as f:
            text = f.read().strip()
        origin = f"file {path}"
    else:
        text = os.environ.get(env, "").strip()
        if not text:
            return None
        origin = f"environment variable {env}"
    try:
        if text.startswith("hex:"):
            key = bytes.fromhex(text[4:])
        elif text.startswith("base64:"):
            key = base64.b64decode(text[7:], validate=True)
        else:
            key = text.encode("utf-8")
    except (ValueError, binascii.Error) as exc:
        raise MessageError("key", f"team key in {origin} cannot be decoded: {exc}") from None
    if len(key) < MIN_KEY_BYTES:
        raise MessageError(
            "key", f"team key in {origin} is {len(key)} bytes, need at least {MIN_KEY_BYTES}"
        )
    return key


class MessageGuard:
    """Stateful receive filter for one agent.

    :meth:`accept` decodes a frame and additionally rejects the agent's own messages (``"self"``)
    and out-of-order or repeated ticks per sender: a ``state`` message whose tick equals the last
    accepted state tick from that robot is a ``"duplicate"``, an older one is ``"stale"``.
    Heartbeats and byes are not ordered among themselves, but a bye whose tick is older than the
    last accepted state tick from its sender is ``"stale"``, and so is a heartbeat more than one
    tick older (start-up heartbeats, tick -1, pass until the first state message of that sender
    after tick 0, and an old ``bye`` cannot be replayed). A heartbeat one tick behind is a
    lockstep sender's repeat of the state message before its last one, which the receiver may
    have lost while it got the last one.

    ``rejected`` counts rejections by reason, ``accepted`` counts accepted messages, and
    ``last_tick`` maps a robot id to its last accepted state tick. Never raises.
    """

    def __init__(
        self,
        team_id: str,
        key: bytes | None,
        state_sizes: Mapping[int, int],
        own_robot_id: int | None,
        *,
        max_abs_state: float = 1e4,
    ) -> None:
        self.team_id = team_id
        self._key = _check_key(key)
        self.state_sizes = dict(state_sizes)
        self.own_robot_id = own_robot_id
        self.max_abs_state = max_abs_state
        self.rejected: collections.Counter[str] = collections.Counter()
        self.accepted = 0
        self.last_tick: dict[int, int] = {}

    def _reject(self, reason: str, detail: str) -> None:
        self.rejected[reason] += 1
        _log.debug("rejected team message: %s (%s)", reason, detail)

    def accept(self, data: bytes) -> TeamMessage | None:
        """Return the decoded message if it passes every check, else ``None`` (counted)."""
        try:
            msg = decode(
                data,
                self._key,
                team_id=self.team_id,
                state_sizes=self.state_sizes,
                max_abs_state=self.max_abs_state,
            )
        except MessageError as exc:
            self._reject(exc.reason, str(exc))
            return None
        except Exception as exc:  # pragma: no cover - decode only raises MessageError
            self._reject("malformed", repr(exc))
            return None
        rid = msg.robot_id
        if rid == self.own_robot_id:
            self._reject("self", f"own message, tick {msg.tick}")
            return None
        last = self.last_tick.get(rid)
        if last is not None:
            if msg.kind == "state" and msg.tick == last:
                self._reject("duplicate", f"robot {rid} tick {msg.tick} again")
                return None
            oldest = last - 1 if msg.kind == "heartbeat" else last
            if msg.tick < oldest:
                self._reject("stale", f"robot {rid} tick {msg.tick} < last {last}")
                return None
        if msg.kind == "state":
            self.last_tick[rid] = msg.tick
        self.accepted += 1
        return msg
