"""One robot as one OS process: its body in the simulator, its :class:`~mrptree.agent.Agent`, a
transport (Zenoh in practice) and an append-only log.

:func:`run_agent` does, for one robot, exactly what :class:`~mrptree.sim.run.MissionRunner`
(``planners="per-robot"``) does for that robot inside its lockstep loop, so that with a perfect
network the trajectories of ``mrptree launch`` equal the in-process ones bit for bit:

* robot id = scenario index; team order = ``Team(scenario).order``; message team id =
  ``scenario.name[:32]``;
* every tick: read the own measured state, publish ``(tick, k, measured state, committed
  fingerprint, send time)``, gather the peers' messages *of that tick* (the own state is used
  directly; ``k_others`` are the k of the messages received for that tick), compare each message's
  fingerprint with ``agent.fp_history[tick - 1]`` (a mismatch calls ``agent.request_resync(tick)``),
  run ``agent.cycle``, apply the own reference;
* the mission is complete when the plan has arrived and every (live) robot's measured state of
  that tick is inside the last stage's goal disc; at ``max_duration_s`` the run ends too.

The body: the process runs :class:`~mrptree.sim.world_sim.WorldSim` for the whole team and uses
only its own robot's entries; the others get hold references (``Team.safety_reference`` of their
initial state). Noise generators are keyed by (seed, robot, purpose) and robots do not interact
physically, so the own trajectory is the in-process one. ``WorldSim`` is stepped one control step
at a time (``substeps = 1``, ``run_cycle`` called ``substeps`` times) so that the own true state of
every control step is logged; the launcher computes collisions and separations from those.

Modes
-----
*Lockstep* (default): after publishing, wait for every live peer's message of this tick up to
``peer_timeout_s``; a peer whose message has not come by then is predicted (``None``, the tree's
x_hat). Two refinements keep a slow robot from being mistaken for a lost message: a peer whose
previous message came only recently is waited for until ``behind_factor * peer_timeout_s`` after
it, and a peer whose liveness heartbeat (every ``alive_period_s``, from a background thread,
carrying the tick it is busy with) says it is still busy with the previous tick is waited for as
long as it says so, up to ``max_wait_s``. The liveness heartbeat repeats the fields (tick, k,
state, fingerprint) of the sender's last state message, so a state message lost on the way (e.g.
dropped by Zenoh's congestion control while the network is flooded, or by the fault injection) is
recovered from the next heartbeat that gets through (counted as ``recovered``;
``recover_from_heartbeats=False`` turns this off). Wall time per tick is whatever the slowest
robot (or the timeout) needs. With a perfect network the run is therefore the in-process one,
however loaded the machine.

*Realtime*: ticks at 10 Hz (``cycle_s``) on the wall clock from an epoch agreed in the handshake
(the latest "ready" time announced in the peers' heartbeats plus ``start_delay_s``). After
publishing, messages of this tick are taken until ``realtime_grace_s`` after the tick's start, no
longer; later ones are counted as late and dropped (robots on several machines need synchronized
clocks, e.g. NTP or PTP). With ``realtime_budget="time"`` (default) the
expansion budget is wall time: the agent expands in chunks of ``realtime_chunk`` samples until
``realtime_expand_frac`` of the cycle has passed (at least one chunk, at most
``realtime_max_samples``, default 4 x the scenario's budget, so that robots sharing one computer
do not starve each other); every robot's tree is cut
to the team's agreed k_team by :meth:`Agent.cycle` from the k of the messages (determinism rule 2),
so robots that expanded different amounts still agree. ``realtime_budget="samples"`` keeps the
scenario's fixed sample budget. A cycle that overruns is not skipped (the tree is rooted at the
next tick); the overrun is counted.

Start-up
--------
Before tick 0 the agent sends heartbeats (``kind="heartbeat"``, tick -1, its fingerprint and
"ready" wall time) until it has heard every peer (:func:`~mrptree.net.zenoh_transport.handshake`).
A peer whose initial tree fingerprint differs was started with another scenario or seed: the
agent stops with :data:`EXIT_CONFIG` rather than run an inconsistent team.

Peer failure (the agreed removal rule)
--------------------------------------
Each agent keeps ``last_heard[p]``, the highest tick of an authenticated state message from peer
``p`` (late messages count: the question is whether ``p`` is alive, not whether it was in time).
At tick ``T``, after the exchange, every peer with ``T - last_heard[p] > D`` ticks,
``D = ceil(dead_after_s / cycle_s)``, is removed: ``agent.remove_robots(dead, states_T, T)`` with
the survivors' states of tick ``T`` (own, received, and the tree's prediction for survivors whose
message is missing), and the cycle of ``T`` then runs on the new team with ``k_others = []`` (all
survivors expanded the same samples in the reset). Between the last message and ``T`` the peer is
predicted. The rule depends only on the tick of the peer's last message, which every survivor
receives (a publish reaches all subscribers or, under injected loss, none; the lockstep waits
make ``T`` arrive many timeouts after that message, long after any delayed copy), so survivors
remove the peer at the same tick and from the same states. Should they still disagree (a message
that reached only some survivors), the fingerprints differ, the mismatch is detected and the
resync machinery recovers. A peer that has sent ``bye`` is finished, not dead; a removed peer's
later messages are ignored (counted as ``from_removed``). Each detection is written to the log
(``"peer 3 declared dead at tick 305 (last heard at tick 294)"``).

End of the run
--------------
An agent that ends normally (mission complete or ``max_duration_s``) sends ``bye`` (tick = its
last tick) a few times. A peer that receives a ``bye`` of tick ``T`` does not start any tick after
``T``: this way a robot that missed a state message at the completing tick (and so could not
verify completion itself) ends with the others. SIGINT/SIGTERM end the agent without ``bye`` (its
peers then treat it as failed), after the log is closed.

Bad input: every payload goes through :class:`~mrptree.comm.messages.MessageGuard`, which drops and
counts malformed, oversized, unauthenticated, stale and duplicated messages; nothing a peer sends
can raise here.

Log format (``<out_dir>/log.msgpack``)
--------------------------------------
A stream of msgpack maps, appended and flushed once per tick (a killed process loses at most its
current tick; the file is not fsync'ed, so an OS crash may lose more). Arrays are float64
little-endian byte strings. ``type`` is one of

* ``header``: robot id and name, team-order index, scenario name, seed, mode, options, pid;
* ``tick``: ``tick``, ``wall`` (time.time()), ``true`` (own true state at the tick), ``meas``
  (own measured state), ``ref`` (own applied reference), ``true_sub`` (own true state after each
  control step of this cycle, ``(substeps, nx)``; empty at the final tick), ``k_team``, ``k``,
  ``fp`` (committed fingerprint after the cycle), ``stage``, ``safety``, ``arrived``,
  ``tree_nodes``, ``ids`` (team order, original ids), ``pred`` (``{robot id: x_hat}``),
  ``received`` / ``missing`` (peer ids), ``cycle_ms``, ``complete``, ``events`` and the
  cumulative counters ``rejected`` (by reason), ``late``, ``dropped`` (own publishes lost by the
  fault injection, any kind), ``state_dropped`` (own state messages lost), ``published``,
  ``fp_mismatches``, ``resyncs``, ``safety_count``, ``overruns``, ``recovered``;
* ``event``: ``tick`` and ``text`` (peer declared dead, peer ended, ...), written at once;
* ``end``: reason, last tick, completion, stage/tree-reached ticks, final fingerprint and k,
  counters, transport statistics.

Snapshots of the tree (for the figures) are written by the robot that is first in team order,
at the same moments as :class:`MissionRunner` takes them, to ``snapshots.msgpack``.
"""

from __future__ import annotations

import json
import logging
import math
import os
import signal
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import msgpack
import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    from mrptree.agent import Agent
    from mrptree.comm.messages import TeamMessage
    from mrptree.comm.transport import Transport
    from mrptree.scenario import Scenario

__all__ = [
    "EXIT_CONFIG",
    "EXIT_HANDSHAKE",
    "EXIT_INTERRUPTED",
    "EXIT_OK",
    "EXIT_PARENT_GONE",
    "AgentOutcome",
    "load_scenario_arg",
    "read_agent_log",
    "read_snapshots",
    "run_agent",
    "team_key_expr",
]

_log = logging.getLogger("mrptree.net.agent")

EXIT_OK = 0
EXIT_HANDSHAKE = 3
EXIT_PARENT_GONE = 4
EXIT_CONFIG = 5
EXIT_INTERRUPTED = 130

LOG_NAME = "log.msgpack"
SNAP_NAME = "snapshots.msgpack"
MAX_PENDING_TICKS = 256
"""Future ticks buffered per agent (a teammate is at most a few ticks ahead in lockstep)."""
BYE_REPEATS = 3


class _Stop(Exception):
    """Internal: leave the run loop (reason in ``args[0]``)."""


@dataclass
class AgentOutcome:
    """How :func:`run_agent` ended."""

    robot_id: int
    reason: str
    """``complete``, ``max_duration``, ``peer_end``, ``interrupted``, ``parent_gone``,
    ``handshake_timeout`` or ``config_mismatch``."""
    last_tick: int
    complete: bool
    exit_code: int
    log_path: Path
    dead: dict[int, int] = field(default_factory=dict)
    """Peers declared dead: robot id -> tick of removal."""


# -- helpers --------------------------------------------------------------------------------
def team_key_expr(name: str) -> str:
    """A Zenoh key chunk for a scenario name (``[A-Za-z0-9_.-]``, other characters -> ``_``)."""
    out = "".join(c if (c.isascii() and (c.isalnum() or c in "_.-")) else "_" for c in name[:32])
    return out or "team"


def load_scenario_arg(spec: str | Path, **overrides: Any) -> Scenario:
    """Load a scenario given as a bundled name, a TOML/YAML path, or a ``.json`` dump.

    The launcher writes the exact scenario it runs (seed included) as JSON
    (``Scenario.model_dump(mode="json")``) and passes that file to every agent, so that all
    processes plan on the same numbers. Raises :class:`~mrptree.errors.ScenarioError`.
    """
    from mrptree.errors import ScenarioError
    from mrptree.scenario import load_scenario, parse_scenario

    p = Path(spec)
    if p.suffix == ".json":
        try:
            data = json.loads(p.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, ValueError) as e:
            raise ScenarioError(f"{p}: cannot read the JSON scenario ({e})") from None
        if not isinstance(data, dict):
            raise ScenarioError(f"{p}: the top level must be an object of fields")
        data.update(overrides)
        return parse_scenario(data, str(p))
    return load_scenario(spec, **overrides)


def _f64(a: np.ndarray | None) -> bytes:
    if a is None:
        return b""
    return np.ascontiguousarray(a, dtype="<f8").tobytes()


def _unf64(b: bytes, shape: tuple[int, ...] | None = None) -> np.ndarray:
    a = np.frombuffer(b, dtype="<f8").astype(np.float64)
    return a.reshape(shape) if shape is not None else a


def _arr_rec(a: np.ndarray) -> dict[str, Any]:
    a = np.ascontiguousarray(a)
    return {"dtype": a.dtype.str, "shape": list(a.shape), "data": a.tobytes()}


def _arr_from(rec: dict[str, Any]) -> np.ndarray:
    return np.frombuffer(rec["data"], dtype=np.dtype(rec["dtype"])).reshape(rec["shape"]).copy()


class _LogWriter:
    """Append-only msgpack record stream, flushed after every record."""

    def __init__(self, path: Path) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        self.path = path
        self._f = open(path, "wb")

    def write(self, rec: dict[str, Any]) -> None:
        if self._f.closed:
            return
        self._f.write(msgpack.packb(rec, use_bin_type=True))
        self._f.flush()

    def close(self) -> None:
        if not self._f.closed:
            self._f.close()


def _records(path: Path) -> Iterator[dict[str, Any]]:
    """Records of a log stream; a truncated last record (killed writer) is skipped."""
    try:
        f = open(path, "rb")
    except OSError:
        return
    with f:
        unpacker = msgpack.Unpacker(f, raw=False, strict_map_key=False)
        while True:
            try:
                rec = unpacker.unpack()
            except msgpack.OutOfData:
                return
            except Exception:  # corrupt tail: keep what was read
                return
            if isinstance(rec, dict):
                yield rec


def read_agent_log(path: str | Path) -> dict[str, Any]:
    """Read one agent's log (a file or its directory).

    Returns ``{"header": dict | None, "ticks": [tick records], "events": [event records],
    "end": dict | None}``; arrays stay as bytes (see the module docstring; use
    ``np.frombuffer(b, "<f8")``).
    """
    p = Path(path)
    if p.is_dir():
        p = p / LOG_NAME
    out: dict[str, Any] = {"header": None, "ticks": [], "events": [], "end": None}
    for rec in _records(p):
        kind = rec.get("type")
        if kind == "header":
            out["header"] = rec
        elif kind == "tick":
            out["ticks"].append(rec)
        elif kind == "event":
            out["events"].append(rec)
        elif kind == "end":
            out["end"] = rec
    return out


def read_snapshots(path: str | Path) -> list[dict[str, Any]]:
    """Tree snapshots written by the team's first robot, in the run-log snapshot layout."""
    p = Path(path)
    if p.is_dir():
        p = p / SNAP_NAME
    snaps = []
    for rec in _records(p):
        snaps.append({
            "tick": int(rec["tick"]), "t_s": float(rec["t_s"]), "label": str(rec["label"]),
            "stage": int(rec["stage"]), "centres": _arr_from(rec["centres"]),
            "parents": _arr_from(rec["parents"]), "path": _arr_from(rec["path"]),
        })
    return snaps


def _predictions(agent: Agent) -> list[np.ndarray | None]:
    """x_hat of every robot of the agent's current team (team order) from the tree root."""
    try:
        tree = agent.tree
        return agent._unpack(tree.X[tree.root].copy())
    except Exception:  # pragma: no cover - defensive (internal API)
        return [None] * agent.team.n


# -- the agent process ----------------------------------------------------------------------
class _Peers:
    """What this agent knows about the other robots (ids are original scenario indices)."""

    def __init__(self, peer_ids: list[int]) -> None:
        self.live: set[int] = set(peer_ids)
        self.removed: dict[int, int] = {}
        self.finished: dict[int, int] = {}  # bye tick
        self.last_heard: dict[int, int] = {}
        self.arrival: dict[int, float] = {}  # monotonic time the last_heard message came
        self.alive_tick: dict[int, int] = {}  # tick of the peer's latest liveness heartbeat
        self.alive_at: dict[int, float] = {}
        self.pending: dict[int, dict[int, TeamMessage]] = {}
        self.last_state: dict[int, np.ndarray] = {}
        self.ready: dict[int, float] = {}
        self.initial_fp: dict[int, int] = {}
        self.late = 0
        self.from_removed = 0
        self.heartbeats = 0
        self.overflow = 0

    def end_tick(self) -> int | None:
        """Earliest tick at which a live peer ended (sent ``bye``)."""
        ticks = [t for p, t in self.finished.items() if p not in self.removed]
        return min(ticks) if ticks else None


class _Run:
    """State of one :func:`run_agent` call (kept in an object to keep the loop readable)."""

    def __init__(self, **kw: Any) -> None:
        self.__dict__.update(kw)


def run_agent(
    scenario: Scenario | str | Path,
    robot_id: int,
    *,
    transport: Transport,
    out_dir: str | Path,
    lockstep: bool = True,
    realtime: bool = False,
    key: bytes | None = None,
    seed: int | None = None,
    alpha: float | None = None,
    peer_timeout_s: float = 2.0,
    dead_after_s: float = 1.0,
    max_duration_s: float | None = None,
    handshake_timeout_s: float = 60.0,
    handshake_period_s: float = 0.05,
    start_delay_s: float = 1.0,
    realtime_budget: str = "time",
    realtime_grace_s: float = 0.03,
    realtime_expand_frac: float = 0.6,
    realtime_chunk: int = 5,
    realtime_max_samples: int | None = None,
    behind_factor: float = 1.5,
    alive_period_s: float = 0.1,
    recover_from_heartbeats: bool = True,
    max_wait_s: float | None = None,
    exit_with_parent: bool = False,
    linger_s: float | None = None,
    stop: threading.Event | None = None,
    install_signal_handlers: bool = False,
) -> AgentOutcome:
    """Run one robot until the mission ends (see the module docstring).

    Parameters
    ----------
    scenario : Scenario, or a name/path for :func:`load_scenario_arg`
    robot_id : int
        Scenario index of the robot this process is.
    transport : Transport
        This robot's transport (e.g. a ``ZenohTransport``, possibly wrapped in a
        ``FaultyTransport``); it is closed at the end. A ``wait(timeout_s)`` method is used when
        present.
    out_dir : path
        Where ``log.msgpack`` (and, for the team's first robot, ``snapshots.msgpack``) go.
    lockstep, realtime : bool
        Exactly one must be true.
    key : bytes or None
        Team HMAC key (None: unauthenticated frames).
    seed, alpha : optional overrides of the scenario's seed and correction gain.
    peer_timeout_s : float
        Lockstep: wait for a peer's message of the current tick. A peer whose message of the
        previous tick arrived at time ``a`` is waited for until at least
        ``a + behind_factor * peer_timeout_s``: it is behind (it waited for someone itself), and a
        robot whose own message was lost would otherwise run ahead of the team and miss all of
        the next tick's messages. A peer whose liveness heartbeat (sent every ``alive_period_s``
        by a background thread, carrying the tick it is busy with) says it is still busy with
        the previous tick is waited for as long as it keeps saying so, up to ``max_wait_s``
        (default ``max(60 s, 10 * peer_timeout_s)``): a long cycle or a first-call compilation
        is not a lost message. ``alive_period_s = 0`` turns the heartbeats off.
    dead_after_s : float
        Mission time (ticks * cycle_s) of silence after which a peer is removed.
    max_duration_s : float, optional
        End of the run (default: the scenario's ``timing.max_duration_s``).
    exit_with_parent : bool
        Stop (``parent_gone``) when the parent process goes away (used by the launcher).
    linger_s : float, optional
        Pause before closing the transport so that delayed outgoing messages leave (default:
        the transport's ``delay_s + jitter_s`` plus 0.1 s).
    stop : threading.Event, optional
        Set it to end the run (as if interrupted).
    install_signal_handlers : bool
        Turn SIGTERM into an orderly stop (main thread only; SIGINT already is).
    """
    from mrptree.agent import Agent
    from mrptree.comm.messages import MessageGuard
    from mrptree.scenario import Scenario as _Scenario
    from mrptree.sim.world_sim import WorldSim
    from mrptree.team import Team

    if lockstep == realtime:
        raise ValueError("exactly one of lockstep and realtime must be true")
    if realtime_budget not in ("time", "samples"):
        raise ValueError("realtime_budget must be 'time' or 'samples'")
    if peer_timeout_s <= 0 or dead_after_s <= 0:
        raise ValueError("peer_timeout_s and dead_after_s must be > 0")
    sc = scenario if isinstance(scenario, _Scenario) else load_scenario_arg(scenario)
    if seed is not None:
        sc = sc.model_copy(update={"seed": int(seed)})
    team0 = Team(sc)
    n0 = team0.n
    if type(robot_id) is not int or not 0 <= robot_id < n0:
        raise ValueError(f"robot_id must be a scenario index in [0, {n0}), got {robot_id!r}")
    own_t0 = team0.team_index(robot_id)
    cycle_s = sc.timing.cycle_s
    max_ticks = round((max_duration_s or sc.timing.max_duration_s) / cycle_s)
    D = max(1, math.ceil(dead_after_s / cycle_s - 1e-9))
    max_wait = max(60.0, 10 * peer_timeout_s) if max_wait_s is None else float(max_wait_s)
    team_id = sc.name[:32]
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    logw = _LogWriter(out / LOG_NAME)
    snapw: _LogWriter | None = None
    ppid0 = os.getppid()
    old_term = None
    if install_signal_handlers and threading.current_thread() is threading.main_thread():
        def _on_term(signum: int, frame: Any) -> None:
            raise KeyboardInterrupt(f"signal {signum}")

        old_term = signal.signal(signal.SIGTERM, _on_term)

    R = _Run(tick=-1, complete=False, reason="interrupted", exit_code=EXIT_INTERRUPTED,
             published=0, message_bytes=0, state_published=0, state_bytes=0, state_dropped=0,
             fp_mismatches=0, overruns=0, recovered=0, events=[], published_tick=-1,
             last_state=None, last_fields=None)
    peers = _Peers([i for i in range(n0) if i != robot_id])
    guard = MessageGuard(team_id, key, team0.state_sizes, robot_id)
    agent: Agent | None = None

    def check_stop() -> None:
        if stop is not None and stop.is_set():
            raise _Stop("interrupted")
        if exit_with_parent and os.getppid() != ppid0:
            raise _Stop("parent_gone")

    def event(tick: int, text: str) -> None:
        _log.info("robot %d: %s", robot_id, text)
        R.events.append(text)
        logw.write({"type": "event", "tick": int(tick), "wall": time.time(), "text": text})

    def ingest(raw: bytes, cur_tick: int) -> int | None:
        m = guard.accept(raw)
        if m is None:
            return None
        rid = m.robot_id
        if rid in peers.removed:
            peers.from_removed += 1
            return None
        if m.kind == "heartbeat":
            peers.heartbeats += 1
            if m.tick < 0:  # start-up heartbeat: ready time and initial tree
                peers.ready.setdefault(rid, float(m.send_time))
                peers.initial_fp.setdefault(rid, int(m.fingerprint))
            if m.tick >= peers.alive_tick.get(rid, -2):
                peers.alive_tick[rid] = m.tick
                peers.alive_at[rid] = time.monotonic()
            if m.tick >= 0 and recover_from_heartbeats:
                # a liveness heartbeat repeats the fields of the sender's last state message:
                # it stands in for that message if the message itself was lost
                if m.tick > peers.last_heard.get(rid, -1):
                    peers.last_heard[rid] = m.tick
                    peers.arrival[rid] = time.monotonic()
                if cur_tick <= m.tick <= max(cur_tick, 0) + MAX_PENDING_TICKS and \
                        rid not in peers.pending.get(m.tick, {}):
                    peers.pending.setdefault(m.tick, {})[rid] = m
            return rid
        if m.kind == "bye":
            if rid not in peers.finished:
                peers.finished[rid] = int(m.tick)
                event(max(cur_tick, 0), f"peer {rid} ended at tick {m.tick}")
            return rid
        # state
        if m.tick > peers.last_heard.get(rid, -1):
            peers.last_heard[rid] = m.tick
            peers.arrival[rid] = time.monotonic()
        peers.last_state[rid] = np.asarray(m.state)
        if m.tick < cur_tick:
            peers.late += 1
        elif m.tick - max(cur_tick, 0) > MAX_PENDING_TICKS:
            peers.overflow += 1
        else:
            peers.pending.setdefault(m.tick, {})[rid] = m
        return rid

    def drain(cur_tick: int) -> None:
        for raw in transport.receive():
            ingest(raw, cur_tick)

    tw = getattr(transport, "wait", None)

    def wait(timeout_s: float) -> None:
        if timeout_s <= 0:
            return
        if tw is not None:
            tw(min(timeout_s, 0.25))
        else:
            time.sleep(min(timeout_s, 0.002))

    from mrptree.comm.messages import TeamMessage, encode

    pub_lock = threading.Lock()

    def publish(kind: str, tick: int | None, state: np.ndarray | None) -> None:
        """Publish one message; ``tick``/``state`` None: the last published state's (liveness)."""
        assert agent is not None
        with pub_lock:  # also orders liveness heartbeats after the state they refer to
            if tick is None and R.last_fields is not None:
                # liveness: the fields of the last state message again (see ingest)
                tick, k, fp, state = R.last_fields
            else:
                tick = R.published_tick if tick is None else tick
                state = R.last_state if state is None else state
                k, fp = agent.k, agent.committed_fp
            msg = TeamMessage(team_id=team_id, robot_id=robot_id, tick=tick, k=k, state=state,
                              fingerprint=fp, send_time=time.time(), kind=kind)
            data = encode(msg, key)
            stats = getattr(transport, "stats", None)
            lost0 = stats.get("dropped", 0) if isinstance(stats, dict) else 0
            transport.publish(data)
            R.published += 1
            R.message_bytes += len(data)
            if kind == "state":
                R.published_tick = tick
                R.last_state = state
                R.last_fields = (tick, k, fp, state)
                R.state_published += 1
                R.state_bytes += len(data)
                if isinstance(stats, dict) and stats.get("dropped", 0) > lost0:
                    R.state_dropped += 1

    alive_stop = threading.Event()

    def alive_loop() -> None:
        # "I am alive and busy with tick R.published_tick": lets lockstep peers tell a robot that
        # is slow (a long cycle, a first-call compilation) from one that is gone
        while not alive_stop.wait(alive_period_s):
            if R.last_fields is None:  # tick -1 heartbeats belong to the handshake
                continue
            try:
                publish("heartbeat", None, None)
            except Exception:  # transport closed underneath: stop quietly
                return

    alive_thread = threading.Thread(target=alive_loop, name=f"mrptree-alive-{robot_id}",
                                    daemon=True)

    last_tick_rec: dict[str, Any] | None = None
    try:
        agent = Agent(team0, own_t0, alpha=alpha)
        if realtime and realtime_budget == "time":
            if realtime_max_samples is None:
                realtime_max_samples = 4 * agent.budget
            agent.set_budget(0)  # expanded by wall time after each cycle
        noise = sc.noise.resolved()
        sim = WorldSim(team0, noise, sc.seed)
        substeps = int(sim.substeps)
        sim.substeps = 1  # stepped one control step at a time to log every own true state
        nA0 = team0.nA
        x0 = team0.initial_states()
        holdA = np.array([Team.safety_reference(x) for x in x0[:nA0]]).reshape(nA0, 4)
        holdG = np.array([Team.safety_reference(x) for x in x0[nA0:]]).reshape(team0.nG, 3)
        last = sc.mission.stages[-1]
        goal_c = np.asarray(last.goal.center_m)
        goal_r = float(last.goal.radius_m)
        nx = team0.nx(own_t0)
        logw.write({
            "type": "header", "robot_id": robot_id, "name": sc.robots[robot_id].name,
            "team_index": own_t0, "order": list(team0.order), "scenario": sc.name,
            "seed": int(sc.seed), "nx": nx, "substeps": substeps, "cycle_s": cycle_s,
            "mode": "lockstep" if lockstep else "realtime", "peer_timeout_s": peer_timeout_s,
            "dead_after_ticks": D, "max_ticks": max_ticks, "pid": os.getpid(),
            "wall": time.time(), "keyed": key is not None,
            "initial_fp": int(agent.committed_fp),
        })
        is_lead = team0.order[0] == robot_id

        def snap(tick: int, label: str) -> None:
            nonlocal snapw
            assert agent is not None
            if agent.ids[0] != robot_id:
                return
            if snapw is None:
                snapw = _LogWriter(out / SNAP_NAME)
            tree = agent.tree
            s = tree.snapshot()
            best = tree.best_node()
            path = tree.path_to(best) if best >= 0 else []
            pth = tree.C[path].copy() if path else np.zeros((0, tree.dim))
            snapw.write({"tick": int(tick), "t_s": tick * cycle_s, "label": label,
                         "stage": int(agent.stage_index), "centres": _arr_rec(s["centres"]),
                         "parents": _arr_rec(s["parents"]), "path": _arr_rec(pth)})

        # -- handshake ------------------------------------------------------------------
        from mrptree.net.zenoh_transport import handshake

        meas0 = sim.measured()[own_t0]
        ready_wall = time.time()
        t_hs = time.perf_counter()

        def heartbeat() -> bytes:
            check_stop()
            msg = TeamMessage(team_id=team_id, robot_id=robot_id, tick=-1, k=agent.k,
                              state=meas0, fingerprint=agent.committed_fp, send_time=ready_wall,
                              kind="heartbeat")
            return encode(msg, key)

        try:
            handshake(transport, heartbeat, lambda raw: ingest(raw, -1), set(peers.live),
                      period_s=handshake_period_s, timeout_s=handshake_timeout_s)
        except TimeoutError as e:
            event(-1, f"handshake failed: {e}")
            raise _Stop("handshake_timeout") from None
        event(-1, f"handshake done in {time.perf_counter() - t_hs:.2f} s, heard "
                  f"{sorted(peers.ready) or sorted(peers.last_heard)}")
        bad = {p: f for p, f in peers.initial_fp.items() if f != agent.committed_fp}
        if bad:
            event(-1, f"configuration mismatch: initial tree fingerprint of peers {sorted(bad)} "
                      f"differs from ours ({agent.committed_fp:016x}): another scenario or seed?")
            raise _Stop("config_mismatch")
        if is_lead:
            snap(0, "initial configuration")
        R.last_state = meas0
        if alive_period_s > 0:
            alive_thread.start()

        epoch_mono = 0.0
        if realtime:
            epoch_wall = max([ready_wall, *peers.ready.values()]) + start_delay_s
            epoch_mono = time.monotonic() + (epoch_wall - time.time())
        grace = realtime_grace_s
        last_stage = 0
        snapped: set[str] = set()

        for tick in range(max_ticks):
            R.tick = tick
            check_stop()
            drain(tick)
            end = peers.end_tick()
            if end is not None and end < tick:
                raise _Stop("peer_end")
            t_start = time.monotonic()
            if realtime:
                t_start = epoch_mono + tick * cycle_s
                now = time.monotonic()
                if now < t_start:
                    time.sleep(t_start - now)
                elif now - t_start > cycle_s:
                    R.overruns += 1
            meas = sim.measured()
            true = sim.true_states()
            own_meas = meas[own_t0]
            publish("state", tick, own_meas)
            # -- gather the peers' messages of this tick --
            deadline = (time.monotonic() + peer_timeout_s) if lockstep else (t_start + grace)
            cap = time.monotonic() + max_wait
            while True:
                drain(tick)
                end = peers.end_tick()
                if end is not None and end < tick:
                    raise _Stop("peer_end")
                got = peers.pending.get(tick, {})
                need = [p for p in peers.live if p not in got and p not in peers.finished]
                if not need:
                    break
                now = time.monotonic()
                until = deadline
                if lockstep:
                    for p in need:
                        # a peer whose previous message came only recently is behind, not gone:
                        # it sends this tick's message within its own wait after that one
                        if peers.last_heard.get(p) == tick - 1:
                            until = max(until, peers.arrival[p] + behind_factor * peer_timeout_s)
                        # a peer that says it is still busy with the previous tick is waited
                        # for while it keeps saying so (up to max_wait_s)
                        if peers.alive_tick.get(p, -2) == tick - 1:
                            until = max(until, min(peers.alive_at[p] + peer_timeout_s, cap))
                if now >= until:
                    break
                check_stop()
                wait(until - now)
            for old in [t for t in peers.pending if t < tick]:
                del peers.pending[old]
            received = {p: m for p, m in peers.pending.pop(tick, {}).items() if p in peers.live}
            R.recovered += sum(m.kind == "heartbeat" for m in received.values())
            # -- fingerprint check (against the tree committed in the previous cycle) --
            prev = agent.fp_history.get(tick - 1)
            for _p, m in sorted(received.items()):
                if prev is not None and m.fingerprint != prev:
                    R.fp_mismatches += 1
                    agent.request_resync(tick)
            # -- the agreed removal rule --
            dead = sorted(p for p in peers.live if p not in peers.finished
                          and tick - peers.last_heard.get(p, -1) > D)
            ks = [m.k for _p, m in sorted(received.items())]
            if dead:
                pred = _predictions(agent)
                states: dict[int, np.ndarray] = {robot_id: own_meas}
                for j, rid in enumerate(agent.ids):
                    if rid in dead or rid == robot_id:
                        continue
                    if rid in received:
                        states[rid] = np.asarray(received[rid].state)
                    elif pred[j] is not None:
                        states[rid] = np.asarray(pred[j])
                    elif rid in peers.last_state:
                        states[rid] = peers.last_state[rid]
                agent.remove_robots(dead, states, tick, k_team=min(ks) if ks else None)
                for p in dead:
                    peers.live.discard(p)
                    peers.removed[p] = tick
                    event(tick, f"peer {p} declared dead at tick {tick} "
                                f"(last heard at tick {peers.last_heard.get(p, -1)})")
                ks = []  # every survivor expanded the same samples in the reset
            ids = agent.ids
            team_meas: list[np.ndarray | None] = [None] * len(ids)
            team_meas[agent.robot] = own_meas
            for p, m in received.items():
                team_meas[ids.index(p)] = np.asarray(m.state)
            missing = [ids[j] for j, x in enumerate(team_meas) if x is None]
            c0 = time.perf_counter()
            res = agent.cycle(tick, team_meas, ks)
            if realtime and realtime_budget == "time":
                t_exp = t_start + realtime_expand_frac * cycle_s
                done = 0
                while not agent.arrived and done < max(realtime_max_samples, realtime_chunk) and (
                        done == 0 or time.monotonic() < t_exp):
                    agent.expand(realtime_chunk)
                    done += realtime_chunk
            cyc_ms = 1e3 * (time.perf_counter() - c0)
            nA = agent.team.nA
            me = agent.robot
            own_ref = res.refA[me] if me < nA else res.refG[me - nA]
            complete = bool(res.arrived) and all(
                x is not None and bool(np.hypot(x[0] - goal_c[0], x[1] - goal_c[1]) <= goal_r)
                for x in team_meas
            )
            # -- snapshots (first robot of the team, like MissionRunner) --
            if agent.ids[0] == robot_id:
                if res.stage != last_stage:
                    snap(tick, f"{sc.mission.stages[res.stage].name} begins")
                for i_st in list(agent.tree_reached):
                    lbl = f"tree reaches goal of {sc.mission.stages[i_st].name}"
                    if lbl not in snapped:
                        snapped.add(lbl)
                        snap(tick, lbl)
            last_stage = res.stage
            pred_rec = {int(ids[j]): _f64(p) for j, p in enumerate(res.prediction)
                        if p is not None}
            rec = {
                "type": "tick", "tick": tick, "wall": time.time(), "true": _f64(true[own_t0]),
                "meas": _f64(own_meas), "ref": _f64(own_ref), "k_team": int(res.k_team),
                "k": int(agent.k), "fp": int(agent.fp_history.get(tick, agent.committed_fp)),
                "stage": int(res.stage), "safety": bool(res.safety), "arrived": bool(res.arrived),
                "tree_nodes": int(agent.tree.n_alive), "ids": [int(i) for i in ids],
                "pred": pred_rec, "received": sorted(int(p) for p in received),
                "missing": [int(p) for p in missing], "cycle_ms": cyc_ms,
                "complete": complete, "events": [*res.events, *R.events],
                "rejected": dict(guard.rejected), "late": peers.late,
                "dropped": int(getattr(transport, "stats", {}).get("dropped", 0)),
                "published": R.published, "message_bytes": R.message_bytes,
                "state_published": R.state_published, "state_bytes": R.state_bytes,
                "state_dropped": R.state_dropped, "fp_mismatches": R.fp_mismatches,
                "resyncs": int(agent.resyncs),
                "safety_count": int(agent.safety_count), "overruns": R.overruns,
                "recovered": R.recovered,
            }
            R.events = []
            if complete:
                rec["true_sub"] = b""
                logw.write(rec)
                last_tick_rec = rec
                R.complete = True
                raise _Stop("complete")
            refA = holdA.copy()
            refG = holdG.copy()
            if own_t0 < nA0:
                refA[own_t0] = own_ref
            else:
                refG[own_t0 - nA0] = own_ref
            sub = np.empty((substeps, nx))
            for s in range(substeps):
                sim.run_cycle(refA, refG)
                sub[s] = sim.true_states()[own_t0]
            rec["true_sub"] = _f64(sub)
            logw.write(rec)
            last_tick_rec = rec
        raise _Stop("max_duration")
    except _Stop as s:
        R.reason = str(s.args[0])
    except KeyboardInterrupt:
        R.reason = "interrupted"
    finally:
        if old_term is not None:
            try:
                signal.signal(signal.SIGTERM, old_term)
            except Exception:  # pragma: no cover
                pass
        alive_stop.set()
        if alive_thread.is_alive():
            alive_thread.join(timeout=2.0)
        normal = R.reason in ("complete", "max_duration", "peer_end")
        try:
            if normal and agent is not None and R.reason != "peer_end":
                st = np.frombuffer(last_tick_rec["meas"], "<f8") if last_tick_rec else \
                    np.zeros(team0.nx(own_t0))
                for _ in range(BYE_REPEATS):
                    publish("bye", max(R.tick, 0), st)
                    time.sleep(0.02)
            if normal:
                pause = linger_s
                if pause is None:
                    pause = float(getattr(transport, "delay_s", 0.0)) + float(
                        getattr(transport, "jitter_s", 0.0)) + 0.1
                time.sleep(max(0.0, pause))
        except Exception as e:  # never mask the outcome because the network is gone
            _log.debug("bye failed: %s", e)
        if agent is not None and is_lead_final(agent, robot_id) and R.tick >= 0:
            try:
                if snapw is None:
                    snapw = _LogWriter(out / SNAP_NAME)
                tree = agent.tree
                s_ = tree.snapshot()
                best = tree.best_node()
                path = tree.path_to(best) if best >= 0 else []
                pth = tree.C[path].copy() if path else np.zeros((0, tree.dim))
                lt = last_tick_rec["tick"] if last_tick_rec else 0
                snapw.write({"tick": int(lt), "t_s": lt * cycle_s,
                             "label": "mission complete" if R.complete else "end of run",
                             "stage": int(agent.stage_index), "centres": _arr_rec(s_["centres"]),
                             "parents": _arr_rec(s_["parents"]), "path": _arr_rec(pth)})
            except Exception as e:  # pragma: no cover
                _log.debug("final snapshot failed: %s", e)
        if R.reason == "handshake_timeout":
            R.exit_code = EXIT_HANDSHAKE
        elif R.reason == "parent_gone":
            R.exit_code = EXIT_PARENT_GONE
        elif R.reason == "config_mismatch":
            R.exit_code = EXIT_CONFIG
        elif normal:
            R.exit_code = EXIT_OK
        else:
            R.exit_code = EXIT_INTERRUPTED
        tstats = dict(getattr(transport, "stats", {}) or {})
        inner = getattr(transport, "inner", None)
        istats = dict(getattr(inner, "stats", {}) or {}) if inner is not None else {}
        try:
            transport.close()
        except Exception as e:  # pragma: no cover
            _log.debug("transport close failed: %s", e)
        end_rec: dict[str, Any] = {
            "type": "end", "reason": R.reason, "exit_code": R.exit_code, "wall": time.time(),
            "last_tick": int(last_tick_rec["tick"]) if last_tick_rec else -1,
            "complete": bool(R.complete), "transport": tstats, "inner_transport": istats,
            "rejected": dict(guard.rejected), "accepted": int(guard.accepted),
            "late": peers.late, "from_removed": peers.from_removed,
            "heartbeats": peers.heartbeats, "overflow_future": peers.overflow,
            "published": R.published, "message_bytes": R.message_bytes,
            "state_published": R.state_published, "state_bytes": R.state_bytes,
            "state_dropped": R.state_dropped, "recovered": R.recovered,
            "fp_mismatches": R.fp_mismatches, "overruns": R.overruns,
            "dead": {str(k): v for k, v in peers.removed.items()},
            "finished_peers": {str(k): v for k, v in peers.finished.items()},
            "events": R.events,
        }
        if agent is not None:
            end_rec.update({
                "fp": int(agent.committed_fp), "k": int(agent.k), "ids": list(agent.ids),
                "stage_reached": {str(k): int(v) for k, v in agent.stage_reached.items()},
                "tree_reached": {str(k): int(v) for k, v in agent.tree_reached.items()},
                "safety_count": int(agent.safety_count), "resyncs": int(agent.resyncs),
                "tree_nodes": int(agent.tree.n_alive), "alpha": float(agent.alpha),
                "agent_events": [[int(t), str(e)] for t, e in agent.events],
            })
        try:
            logw.write(end_rec)
        finally:
            logw.close()
            if snapw is not None:
                snapw.close()
    return AgentOutcome(robot_id=robot_id, reason=R.reason, last_tick=end_rec["last_tick"],
                        complete=R.complete, exit_code=R.exit_code, log_path=logw.path,
                        dead=dict(peers.removed))


def is_lead_final(agent: Agent, robot_id: int) -> bool:
    """Whether ``robot_id`` is the first robot of the agent's current team."""
    try:
        return bool(agent.ids) and agent.ids[0] == robot_id
    except Exception:  # pragma: no cover
        return False


def make_transport(
    scenario_name: str,
    robot_id: int,
    *,
    listen: list[str],
    connect: list[str],
    loss: float = 0.0,
    delay_s: float = 0.0,
    jitter_s: float = 0.0,
    fault_seed: int = 0,
    multicast_scouting: bool = False,
    reliable: bool = True,
) -> Transport:
    """A robot's ZenohTransport, wrapped in a FaultyTransport when loss or delay is asked for.

    ``reliable`` (lockstep): publish with Zenoh's ``CongestionControl.BLOCK`` instead of the
    transport's ``DROP``. With ``DROP``, Zenoh discards a message whose transmission queue is not
    free within ``wait_before_drop`` (1 ms by default); on a loaded computer (five agents on two
    busy cores) 2 of 60 000 deliveries of a 3000-tick run were lost that way, each costing a
    lockstep timeout and the bit-for-bit equality with the in-process run. Realtime agents keep
    ``DROP`` (a publish must never hold up the 10 Hz loop; a lost state is recovered from the
    liveness heartbeat or predicted).
    """
    from mrptree.comm.transport import FaultyTransport
    from mrptree.net.zenoh_transport import ZenohTransport

    zt = ZenohTransport(team_key_expr(scenario_name), robot_id, listen=listen, connect=connect,
                        multicast_scouting=multicast_scouting)
    if reliable:
        _use_blocking_publisher(zt)
    if loss > 0 or delay_s > 0 or jitter_s > 0:
        return FaultyTransport(zt, loss=loss, delay_s=delay_s, jitter_s=jitter_s, seed=fault_seed)
    return zt


def _use_blocking_publisher(zt: Any) -> None:
    """Re-declare a ZenohTransport's publisher with ``CongestionControl.BLOCK``.

    Uses the transport's private ``_session``/``_publisher``: ZenohTransport has no option for the
    congestion control yet (asked for in the hand-over notes); drop this when it has.
    """
    import zenoh

    old = getattr(zt, "_publisher", None)
    session = getattr(zt, "_session", None)
    if old is None or session is None:  # pragma: no cover - a recorder, or another transport
        return
    pub = session.declare_publisher(
        zt.publish_key, congestion_control=zenoh.CongestionControl.BLOCK, express=True)
    zt._publisher = pub
    old.undeclare()


def fault_seed_for(seed: int, robot_id: int) -> int:
    """Seed of a robot's fault injection (distinct per robot, reproducible per run seed)."""
    return (int(seed) * 1_000_003 + 7919 * (int(robot_id) + 1)) % (2**63)


def main_cli(argv: list[str] | None = None) -> None:
    """``python -m mrptree.net.agent_proc ...``: the ``mrptree agent`` command."""
    from mrptree.net.netcli import agent_main

    agent_main(argv)


if __name__ == "__main__":  # pragma: no cover - exercised through the launcher
    main_cli()
