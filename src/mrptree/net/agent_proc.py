"""One robot as one OS process: its body in the simulator, its :class:`~mrptree.agent.Agent`, a
transport (Zenoh in practice) and an append-only log.

:class:`AgentProcess` (and :func:`run_agent`) does, for one robot, exactly what
:class:`~mrptree.sim.run.MissionRunner` (``planners="per-robot"``) does for that robot inside its
lockstep loop, so that with a perfect network the trajectories of ``mrptree launch`` equal the
in-process ones bit for bit:

* robot id = scenario index; team order = ``Team(scenario).order``; message team id =
  ``scenario.name[:32]``;
* every tick: read the own measured state, publish ``(tick, k, measured state, committed
  fingerprint, send time)``, gather the peers' messages *of that tick* (the own state is used
  directly), and hand them to the same :class:`~mrptree.tick.TickCore` as ``MissionRunner``:
  ``accept`` (each peer's last known k; fingerprint checked against ``agent.fp_history[tick -
  1]``, a mismatch requests a resync), the removal rule (:mod:`mrptree.net.peers`), ``step``
  (``agent.cycle`` with ``k_others`` = the last known k of every live peer); apply the own
  reference. A state message that arrives after its tick goes to ``TickCore.accept_late``: its
  fingerprint is checked against the agent's tree of *that* tick, so a late divergence is never
  silent;
* the mission is complete when the plan has arrived and every (live) robot's measured state of
  that tick is inside the last stage's goal disc; the run also ends when the team has made no
  progress toward the stage goal for ``timing.stall_s`` (``stalled``, decided by the tick core's
  :class:`~mrptree.tick.ProgressWatch` from the shared tree, so every agent decides it at the
  same tick; the references of that tick are not applied), and at ``max_duration_s``.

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
``recover_from_heartbeats=False`` turns this off). In lockstep the heartbeat also repeats the
message before the last: a robot whose message of tick t was lost for everyone has heard its
peers' messages of t and gone on to t + 1, while they still wait for its t (without the repeat
they waited the whole ``peer_timeout_s`` and predicted it). Wall time per tick is whatever the
slowest robot (or the timeout) needs. With a perfect network the run is therefore the in-process
one, however loaded the machine.

*Realtime*: ticks at 10 Hz (``cycle_s``) on the wall clock from an epoch agreed in the handshake
(the latest "ready" time announced in the peers' heartbeats plus ``start_delay_s``). After
publishing, messages of this tick are taken until ``realtime_grace_s`` after the tick's start, no
longer; later ones are counted as late and dropped (robots on several machines need synchronized
clocks, e.g. NTP or PTP). The loop never blocks on planning: with ``realtime_budget="time"``
(default) the agent expands in chunks of ``realtime_chunk`` samples until its budget
(``realtime_max_samples``, default the robot's nominal budget) is done or
``realtime_expand_frac`` of the cycle has passed (at least one chunk), and a reset of the tree
(an agreed resync, a stage switch, a removal) expands ``realtime_reset_samples`` (default the
budget) instead of the scenario's ``initial_samples``: the tree grows back by the budget in the
following cycles while the team follows what it has (or takes the safety action). Every robot's
tree is cut to the team's k_team by :meth:`Agent.cycle` (determinism rule 2); a peer whose message
is missing is taken to have kept the team's pace (:meth:`~mrptree.tick.TickCore._k_others`), which
it has whenever it expanded its budget, so a lost message does not make the trees differ.
``realtime_budget="samples"`` expands the fixed budget whatever the time, cut to
``realtime_core_share`` of it (the launcher gives agents that share cores their share: at the
full budget 5 agents on 2 cores fell up to 1 s behind their slots and removed live robots).
A cycle that overruns is not skipped (the tree is rooted at the next tick); the overrun is
counted.

Start-up
--------
Before tick 0 the agent sends heartbeats (``kind="heartbeat"``, tick -1, its fingerprint and
"ready" wall time) until it has heard every peer (:func:`~mrptree.net.session.handshake`).
A peer whose initial tree fingerprint differs was started with another scenario or seed: the
agent stops with :data:`EXIT_CONFIG` rather than run an inconsistent team.

Peer failure (the agreed removal rule, :mod:`mrptree.net.peers`)
-----------------------------------------------------------------
Each agent keeps ``last_heard[p]``, the highest tick of an authenticated state message from peer
``p`` (late messages count: the question is whether ``p`` is alive, not whether it was in time),
and ``known[p]``, the highest tick at which anyone heard ``p``: every state message carries the
sender's view (``heard``: the peers it has not heard at ``tick - 1`` or later, with its
``known``; ``removed``: its removals). At tick ``T``, after the exchange, every peer with
``T - known[p] > D`` ticks, ``D = ceil(dead_after_s / cycle_s)``, is removed:
``TickCore.remove_peers(dead, states_T, T)`` with the survivors' states of tick ``T`` (own,
received, and the tree's prediction for survivors whose message is missing), and the cycle of
``T`` then runs on the new team (all survivors expanded the same samples in the reset). Between
the last message and ``T`` the peer is predicted. A peer is thus removed only when no survivor
has heard it for ``D`` ticks (a message lost on the way to one survivor does not remove a live
peer), and a failed peer whose last message reached only some survivors is removed by all at the
same tick (the ones that got it say so within ``D`` ticks). A removal a survivor learns of from a
peer's ``removed`` and has not made is adopted at once (``adopted_removals``); the trees then
differ, the fingerprints show it and the resync brings them together. A robot that finds itself
in a peer's ``removed`` stops (reason ``removed_by_team``, :data:`EXIT_REMOVED`, no ``bye``). A
peer that has sent ``bye`` is finished, not dead; a removed peer's later messages are ignored
(counted as ``from_removed``). Each detection is written to the log (``"peer 3 declared dead at
tick 305 (last heard at tick 294, by anyone at tick 294)"``).

End of the run
--------------
An agent that ends normally (mission complete, stalled or ``max_duration_s``) sends ``bye``
(tick = its last tick) a few times. A peer that receives a ``bye`` of tick ``T`` does not start
any tick after ``T``: this way a robot that missed a state message at the completing tick (and so
could not verify completion itself) ends with the others. SIGINT/SIGTERM end the agent without
``bye`` (its peers then treat it as failed), after the log is closed.

Bad input: every payload goes through :class:`~mrptree.comm.messages.MessageGuard`, which drops and
counts malformed, oversized, unauthenticated, stale and duplicated messages; nothing a peer sends
can raise here.

Log format (``<out_dir>/log.msgpack``, :mod:`mrptree.net.agentlog`)
--------------------------------------------------------------------
A stream of msgpack maps, appended and flushed once per tick (a killed process loses at most its
current tick; the file is not fsync'ed, so an OS crash may lose more). Arrays are float64
little-endian byte strings. ``type`` is one of

* ``header``: robot id and name, team-order index, scenario name, seed, mode, options, pid;
* ``tick``: ``tick``, ``wall`` (time.time() when written), ``slot_wall`` (realtime: the wall
  time the tick's slot began, epoch + tick * cycle_s; lockstep: None), ``true`` (own true state
  at the tick), ``meas``
  (own measured state), ``ref`` (own applied reference), ``true_sub`` (own true state after each
  control step of this cycle, ``(substeps, nx)``; empty at the final tick), ``k_team``, ``k``,
  ``fp`` (committed fingerprint after the cycle), ``stage``, ``safety``, ``arrived``,
  ``tree_nodes``, ``ids`` (team order, original ids), ``pred`` (``{robot id: x_hat}``),
  ``received`` / ``missing`` (peer ids), ``cycle_ms``, ``plan_ms``, ``expand_ms``,
  ``complete``, ``events`` and the cumulative counters ``rejected`` (by reason), ``late``,
  ``dropped`` (own publishes lost by the fault injection, any kind), ``state_dropped`` (own
  state messages lost), ``published``, ``fp_mismatches`` (on-time and late),
  ``late_fp_mismatches``, ``resyncs``, ``k_clamps``, ``safety_count``, ``overruns``,
  ``recovered``;
* ``event``: ``tick`` and ``text`` (peer declared dead, peer ended, ...), written at once;
* ``end``: reason, last tick, completion, ``failure_reason`` (why the mission is not complete,
  :meth:`~mrptree.tick.ProgressWatch.failure_reason`; None when it is), stage/tree-reached ticks,
  final fingerprint and k, counters, transport statistics.

Snapshots of the tree (for the figures, with the path the team follows:
:func:`~mrptree.tick.tree_snapshot`) are taken by a :class:`~mrptree.tick.Snapshotter` at the
same moments as in :class:`MissionRunner` and written by the robot that is first in the current
team order to ``snapshots.msgpack``.
"""

from __future__ import annotations

import logging
import math
import os
import signal
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from mrptree.comm.messages import MessageGuard, TeamMessage, encode
from mrptree.errors import ConfigurationError
from mrptree.net.agentlog import LOG_NAME, SNAP_NAME, LogWriter, f64, snapshot_record
from mrptree.net.options import AgentOptions
from mrptree.net.peers import PeerTable, Verdict, dead_after_ticks, survivor_states
from mrptree.net.session import (
    configuration_mismatch,
    handshake,
    mismatch_text,
    realtime_epoch,
    startup_heartbeat,
)

if TYPE_CHECKING:  # pragma: no cover
    from mrptree.agent import Agent
    from mrptree.comm.transport import Transport
    from mrptree.scenario import Scenario
    from mrptree.sim.world_sim import WorldSim
    from mrptree.tick import Snapshotter, TickCore

__all__ = [
    "EXIT_CONFIG",
    "EXIT_HANDSHAKE",
    "EXIT_INTERRUPTED",
    "EXIT_OK",
    "EXIT_PARENT_GONE",
    "EXIT_REMOVED",
    "AgentOutcome",
    "AgentProcess",
    "fault_seed_for",
    "make_transport",
    "run_agent",
    "team_key_expr",
]

_log = logging.getLogger("mrptree.net.agent")

EXIT_OK = 0
EXIT_HANDSHAKE = 3
EXIT_PARENT_GONE = 4
EXIT_CONFIG = 5
EXIT_REMOVED = 6
EXIT_INTERRUPTED = 130
_EXIT_CODES = {
    "complete": EXIT_OK,
    "max_duration": EXIT_OK,
    "stalled": EXIT_OK,
    "peer_end": EXIT_OK,
    "handshake_timeout": EXIT_HANDSHAKE,
    "parent_gone": EXIT_PARENT_GONE,
    "config_mismatch": EXIT_CONFIG,
    "removed_by_team": EXIT_REMOVED,
}
NORMAL_ENDS = ("complete", "max_duration", "stalled", "peer_end")
BYE_REPEATS = 3


class _Stop(Exception):
    """Internal: leave the run loop (reason in ``args[0]``)."""


@dataclass
class AgentOutcome:
    """How :meth:`AgentProcess.run` ended."""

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


def team_key_expr(name: str) -> str:
    """A Zenoh key chunk for a scenario name (``[A-Za-z0-9_.-]``, other characters -> ``_``)."""
    out = "".join(c if (c.isascii() and (c.isalnum() or c in "_.-")) else "_" for c in name[:32])
    return out or "team"


def fault_seed_for(seed: int, robot_id: int) -> int:
    """Seed of a robot's fault injection (distinct per robot, reproducible per run seed)."""
    return (int(seed) * 1_000_003 + 7919 * (int(robot_id) + 1)) % (2**63)


# -- publishing -------------------------------------------------------------------------------
class _Publisher:
    """This robot's outgoing messages and their counters (thread-safe: the liveness thread)."""

    def __init__(
        self,
        transport: Transport,
        team_id: str,
        robot_id: int,
        key: bytes | None,
        *,
        repeat_previous: bool = False,
    ):
        self.transport = transport
        self.team_id = team_id
        self.robot_id = robot_id
        self.key = key
        self.position_sigma_m: float | None = None
        """Declared position-error std sent with every message (None: not sent)."""
        self._lock = threading.Lock()
        self.last_fields: tuple[int, int, int, np.ndarray, dict[str, Any]] | None = None
        """(tick, k, fingerprint, state, extension fields) of the last state message."""
        self.prev_fields: tuple[int, int, int, np.ndarray, dict[str, Any]] | None = None
        """The same of the state message before it."""
        self.repeat_previous = bool(repeat_previous)
        """Liveness heartbeats repeat the state message before the last one too (lockstep: a
        robot whose message of tick t was lost has gone on to t + 1 once it heard everyone, and
        its peers still wait for t)."""
        self.published = self.message_bytes = 0
        self.state_published = self.state_bytes = self.state_dropped = 0

    def _dropped(self) -> int:
        stats = getattr(self.transport, "stats", None)
        return int(stats.get("dropped", 0)) if isinstance(stats, dict) else 0

    def _send(
        self,
        kind: str,
        tick: int,
        k: int,
        fp: int,
        state: np.ndarray,
        ext: dict[str, Any] | None = None,
    ) -> None:
        ext = ext or {}
        msg = TeamMessage(
            team_id=self.team_id,
            robot_id=self.robot_id,
            tick=tick,
            k=k,
            state=state,
            fingerprint=fp,
            send_time=time.time(),
            kind=kind,
            position_sigma_m=self.position_sigma_m,
            **ext,
        )
        data = encode(msg, self.key)
        lost0 = self._dropped()
        self.transport.publish(data)
        self.published += 1
        self.message_bytes += len(data)
        if kind == "state":
            self.prev_fields, self.last_fields = self.last_fields, (tick, k, fp, state, ext)
            self.state_published += 1
            self.state_bytes += len(data)
            self.state_dropped += self._dropped() > lost0

    def state(
        self, tick: int, k: int, fp: int, state: np.ndarray, ext: dict[str, Any] | None = None
    ) -> None:
        """A state message; ``ext``: the membership/resync fields of
        :class:`~mrptree.comm.messages.TeamMessage` (``heard``, ``removed``, ``resync``)."""
        with self._lock:
            self._send("state", tick, k, fp, state, ext)

    def bye(self, tick: int, k: int, fp: int, state: np.ndarray) -> None:
        with self._lock:
            self._send("bye", tick, k, fp, state)

    def liveness(self) -> None:
        """A liveness heartbeat: the fields of the last state message again (lock-ordered after
        it), so that it can stand in for that message if it was lost; with ``repeat_previous``
        first one with those of the message before it."""
        with self._lock:
            if self.repeat_previous and self.prev_fields is not None:
                self._send("heartbeat", *self.prev_fields)
            if self.last_fields is not None:
                self._send("heartbeat", *self.last_fields)

    def counters(self) -> dict[str, int]:
        return {
            "published": self.published,
            "message_bytes": self.message_bytes,
            "state_published": self.state_published,
            "state_bytes": self.state_bytes,
            "state_dropped": self.state_dropped,
        }


class _Liveness:
    """Background thread: "I am alive and busy with tick t" every ``period_s``.

    Lets lockstep peers tell a robot that is slow (a long cycle, a first-call compilation) from
    one that is gone.
    """

    def __init__(self, pub: _Publisher, period_s: float, robot_id: int) -> None:
        self.pub = pub
        self.period_s = period_s
        self._stop = threading.Event()
        self._thread = threading.Thread(
            target=self._loop, name=f"mrptree-alive-{robot_id}", daemon=True
        )

    def start(self) -> None:
        if self.period_s > 0:
            self._thread.start()

    def _loop(self) -> None:
        while not self._stop.wait(self.period_s):
            try:
                self.pub.liveness()
            except Exception:  # transport closed underneath: stop quietly
                return

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)


# -- the agent process ------------------------------------------------------------------------
class AgentProcess:
    """One robot until the mission ends (see the module docstring).

    Parameters
    ----------
    scenario : Scenario, or a bundled name / TOML, YAML or JSON path
    robot_id : int
        Scenario index of the robot this process is.
    transport : Transport
        This robot's transport (e.g. a ``ZenohTransport``, possibly wrapped in a
        ``FaultyTransport``); it is closed at the end. A ``wait(timeout_s)`` method is used when
        present.
    out_dir : path
        Where ``log.msgpack`` (and, for the team's lead robot, ``snapshots.msgpack``) go.
    options : AgentOptions
    key : bytes or None
        Team HMAC key (None: unauthenticated frames).
    stop : threading.Event, optional
        Set it to end the run (as if interrupted).
    install_signal_handlers : bool
        Turn SIGTERM into an orderly stop (main thread only; SIGINT already is).
    """

    def __init__(
        self,
        scenario: Scenario | str | Path,
        robot_id: int,
        *,
        transport: Transport,
        out_dir: str | Path,
        options: AgentOptions | None = None,
        key: bytes | None = None,
        stop: threading.Event | None = None,
        install_signal_handlers: bool = False,
    ) -> None:
        from mrptree.scenario import Scenario as _Scenario
        from mrptree.scenario import load_scenario
        from mrptree.team import Team

        opts = options if options is not None else AgentOptions()
        sc = scenario if isinstance(scenario, _Scenario) else load_scenario(scenario)
        if opts.seed is not None:
            sc = sc.model_copy(update={"seed": int(opts.seed)})
        self.team0 = Team(sc)
        n = self.team0.n
        if type(robot_id) is not int or not 0 <= robot_id < n:
            raise ConfigurationError(
                f"robot_id must be a scenario index in [0, {n}), got {robot_id!r}"
            )
        self.sc, self.robot_id, self.opts, self.key = sc, robot_id, opts, key
        self.transport, self.stop_event = transport, stop
        self._signalled = threading.Event()  # SIGTERM received (see _install_sigterm)
        self.install_signal_handlers = install_signal_handlers
        self.own_t0 = self.team0.team_index(robot_id)
        self.cycle_s = sc.timing.cycle_s
        self.max_ticks = round((opts.max_duration_s or sc.timing.max_duration_s) / self.cycle_s)
        self.team_id = sc.name[:32]
        self.out = Path(out_dir)
        self.out.mkdir(parents=True, exist_ok=True)
        self.log = LogWriter(self.out / LOG_NAME)
        self.snap_log = LogWriter(self.out / SNAP_NAME)
        self.peers = PeerTable(
            [i for i in range(n) if i != robot_id],
            dead_after_ticks=dead_after_ticks(opts.dead_after_s, self.cycle_s),
            recover_from_heartbeats=opts.recover_from_heartbeats,
            own_id=robot_id,
        )
        self.guard = MessageGuard(self.team_id, key, self.team0.state_sizes, robot_id)
        self.pub = _Publisher(transport, self.team_id, robot_id, key, repeat_previous=opts.lockstep)
        sig = sc.position_sigma(robot_id)
        self.pub.position_sigma_m = sig if sig > 0.0 else None
        self.alive = _Liveness(self.pub, opts.alive_period_s, robot_id)
        self._agent: Agent | None = None
        self._core: TickCore | None = None
        self._snaps: Snapshotter | None = None
        self._sim: WorldSim | None = None
        self._snaps_written = 0
        self._ppid = os.getppid()
        self._wait_fn: Callable[[float], Any] | None = getattr(transport, "wait", None)
        self.tick = -1
        self.reason = "interrupted"
        self.complete = False
        self.recovered = self.overruns = 0
        self.events: list[str] = []
        self.last_rec: dict[str, Any] | None = None
        self.epoch_mono = 0.0
        self.epoch_wall: float | None = None
        self.rt_max_samples = 0
        self.substeps = int(sc.timing.substeps)
        self.final_state = np.zeros(self.team0.nx(self.own_t0))
        """The own state the ``bye`` carries (the last measured one)."""

    # -- typed access to what _setup creates ---------------------------------------------------
    @property
    def agent(self) -> Agent:
        assert self._agent is not None
        return self._agent

    @property
    def core(self) -> TickCore:
        assert self._core is not None
        return self._core

    @property
    def sim(self) -> WorldSim:
        assert self._sim is not None
        return self._sim

    @property
    def time_budget(self) -> bool:
        return self.opts.realtime and self.opts.realtime_budget == "time"

    # -- run ------------------------------------------------------------------------------------
    def run(self) -> AgentOutcome:
        """Run until the mission ends; the log is complete when this returns."""
        old_term = self._install_sigterm()
        try:
            self._setup()
            self._start_up()
            for tick in range(self.max_ticks):
                end = self._tick(tick)
                if end is not None:
                    raise _Stop(end)
            raise _Stop("max_duration")
        except _Stop as s:
            self.reason = str(s.args[0])
        except KeyboardInterrupt:
            self.reason = "interrupted"
        finally:
            if old_term is not None:
                signal.signal(signal.SIGTERM, old_term)
            self._finish()
        return AgentOutcome(
            robot_id=self.robot_id,
            reason=self.reason,
            last_tick=self._last_tick(),
            complete=self.complete,
            exit_code=self.exit_code,
            log_path=self.log.path,
            dead=dict(self.peers.removed),
        )

    def _install_sigterm(self) -> Any:
        if not (
            self.install_signal_handlers and threading.current_thread() is threading.main_thread()
        ):
            return None

        def on_term(signum: int, frame: Any) -> None:
            # a flag, not an exception: an exception raised here could land inside a compiled
            # kernel (numba then reports a SystemError instead); the loop checks the flag at
            # every tick and while it waits (:meth:`_check_stop`)
            self._signalled.set()

        return signal.signal(signal.SIGTERM, on_term)

    @property
    def exit_code(self) -> int:
        return _EXIT_CODES.get(self.reason, EXIT_INTERRUPTED)

    def _last_tick(self) -> int:
        return int(self.last_rec["tick"]) if self.last_rec is not None else -1

    # -- small helpers --------------------------------------------------------------------------
    def _check_stop(self) -> None:
        if self._signalled.is_set() or (self.stop_event is not None and self.stop_event.is_set()):
            raise _Stop("interrupted")
        if self.opts.exit_with_parent and os.getppid() != self._ppid:
            raise _Stop("parent_gone")

    def _event(self, tick: int, text: str) -> None:
        _log.info("robot %d: %s", self.robot_id, text)
        self.events.append(text)
        self.log.write({"type": "event", "tick": int(tick), "wall": time.time(), "text": text})

    def _ingest(self, raw: bytes, cur_tick: int) -> int | None:
        """One received payload; the sender's id (None: dropped or from a removed peer)."""
        m = self.guard.accept(raw)
        if m is None:
            return None
        verdict = self.peers.ingest(m, cur_tick, time.monotonic())
        if verdict == Verdict.FROM_REMOVED:
            return None
        if verdict == Verdict.BYE:
            self._event(max(cur_tick, 0), f"peer {m.robot_id} ended at tick {m.tick}")
        elif verdict == Verdict.LATE:
            self.core.accept_late(cur_tick, m)
        return int(m.robot_id)

    def _drain(self, cur_tick: int) -> None:
        for raw in self.transport.receive():
            self._ingest(raw, cur_tick)

    def _wait(self, timeout_s: float) -> None:
        if timeout_s <= 0:
            return
        if self._wait_fn is not None:
            self._wait_fn(min(timeout_s, 0.25))
        else:
            time.sleep(min(timeout_s, 0.002))

    def _flush_snapshots(self) -> None:
        """Write the snapshots taken since the last call if this robot leads the team now."""
        assert self._snaps is not None
        new = self._snaps.snapshots[self._snaps_written :]
        self._snaps_written += len(new)
        if self.agent.ids[0] == self.robot_id:
            for s in new:
                self.snap_log.write(snapshot_record(s))

    # -- set-up and start-up --------------------------------------------------------------------
    def _setup(self) -> None:
        from mrptree.agent import Agent
        from mrptree.sim.world_sim import WorldSim
        from mrptree.tick import Snapshotter, TickCore

        sc, team, t0 = self.sc, self.team0, self.own_t0
        noise = sc.noise.resolved()
        agent = Agent(team, t0, alpha=self.opts.alpha)
        self._agent = agent
        if self.opts.realtime:
            if not self.time_budget:
                agent.set_budget(math.ceil(agent.budget * self.opts.realtime_core_share))
            rs = self.opts.realtime_reset_samples
            agent.reset_samples = agent.budget if rs is None else rs
        if self.time_budget:
            self.rt_max_samples = self.opts.realtime_max_samples or agent.budget
            agent.set_budget(0)  # expanded by wall time after each cycle
        if self.opts.realtime:
            agent.warm_up()  # compile every kernel now, not in the 10 Hz loop
            WorldSim.warm_up(team, noise, sc.seed)
        self._sim = WorldSim(team, noise, sc.seed)
        self.substeps = int(self.sim.substeps)
        self.sim.substeps = 1  # stepped one control step at a time to log every own true state
        self.holdA, self.holdG = team.hold_references()
        last = sc.mission.stages[-1]
        self._snaps = Snapshotter(agent, [st.name for st in sc.mission.stages])
        self._core = TickCore(
            agent, np.asarray(last.goal.center_m), float(last.goal.radius_m), snapshots=self._snaps
        )
        self.log.write(self._header())

    def _header(self) -> dict[str, Any]:
        sc, o = self.sc, self.opts
        return {
            "type": "header",
            "robot_id": self.robot_id,
            "name": sc.robots[self.robot_id].name,
            "team_index": self.own_t0,
            "order": list(self.team0.order),
            "scenario": sc.name,
            "seed": int(sc.seed),
            "nx": self.team0.nx(self.own_t0),
            "substeps": self.substeps,
            "cycle_s": self.cycle_s,
            "mode": o.mode,
            "peer_timeout_s": o.peer_timeout_s,
            "dead_after_ticks": self.peers.D,
            "max_ticks": self.max_ticks,
            "pid": os.getpid(),
            "wall": time.time(),
            "keyed": self.key is not None,
            "initial_fp": int(self.agent.committed_fp),
        }

    def _start_up(self) -> None:
        """Handshake, configuration check, first snapshot, liveness, realtime epoch."""
        agent, o = self.agent, self.opts
        meas0 = self.sim.measured()[self.own_t0]
        ready_wall = time.time()
        t_hs = time.perf_counter()

        def beat() -> bytes:
            self._check_stop()
            return startup_heartbeat(
                self.team_id,
                self.robot_id,
                k=agent.k,
                state=meas0,
                fingerprint=agent.committed_fp,
                ready_wall=ready_wall,
                key=self.key,
            )

        try:
            handshake(
                self.transport,
                beat,
                lambda raw: self._ingest(raw, -1),
                set(self.peers.live),
                period_s=o.handshake_period_s,
                timeout_s=o.handshake_timeout_s,
            )
        except TimeoutError as e:
            self._event(-1, f"handshake failed: {e}")
            raise _Stop("handshake_timeout") from None
        heard = sorted(self.peers.ready) or sorted(self.peers.last_heard)
        self._event(-1, f"handshake done in {time.perf_counter() - t_hs:.2f} s, heard {heard}")
        bad = configuration_mismatch(agent.committed_fp, self.peers.initial_fp)
        if bad:
            self._event(-1, mismatch_text(agent.committed_fp, bad))
            raise _Stop("config_mismatch")
        self._flush_snapshots()
        self.final_state = meas0
        self.alive.start()
        if o.realtime:
            epoch_wall = realtime_epoch(ready_wall, self.peers.ready, o.start_delay_s)
            self.epoch_wall = epoch_wall
            self.epoch_mono = time.monotonic() + (epoch_wall - time.time())

    # -- one tick -------------------------------------------------------------------------------
    def _tick(self, tick: int) -> str | None:
        """Tick ``tick``: exchange, removal rule, cycle, reference; ``complete`` or ``stalled``
        when the run ends at this tick (the reference is then not applied), else None."""
        self.tick = tick
        self._check_stop()
        self._drain(tick)
        if self.peers.ended_before(tick):
            raise _Stop("peer_end")
        t_start = self._tick_start(tick)
        meas = self.sim.measured()
        true = self.sim.true_states()
        own = meas[self.own_t0]
        heard, removed = self.peers.membership(tick)
        ext = {"heard": heard, "removed": removed, "resync": self.core.outgoing(tick, own)}
        self.pub.state(tick, self.agent.k, self.agent.committed_fp, own, ext)
        msgs = self._gather(tick, t_start)
        if self.peers.removed_by:
            # the team has removed this robot: it is no longer planned for, so it stops here
            # (holds its last reference: the process ends, no bye) and says by whom
            by = ", ".join(
                f"robot {r} at tick {t}" for r, t in sorted(self.peers.removed_by.items())
            )
            self._event(tick, f"removed from the team by {by}")
            raise _Stop("removed_by_team")
        self.recovered += sum(m.kind == "heartbeat" for m in msgs.values())
        self.core.accept(tick, list(msgs.values()))
        states = {p: np.asarray(m.state) for p, m in msgs.items()}
        self._apply_removal(tick, own, states)
        c0 = time.perf_counter()
        out = self.core.step(tick, own, states)
        self._expand_by_time(t_start)
        cycle_ms = 1e3 * (time.perf_counter() - c0)
        res = out.result
        me, nA = self.agent.robot, self.agent.team.nA
        assert me is not None  # a robot's agent, not the shared planner
        own_ref = res.refA[me] if me < nA else res.refG[me - nA]
        rec = self._tick_record(tick, true[self.own_t0], own, own_ref, out, states, cycle_ms)
        self.final_state = own
        self._flush_snapshots()
        if out.complete:
            self.complete = True
        if out.complete or out.stalled:
            rec["true_sub"] = b""
        else:
            rec["true_sub"] = f64(self._drive(own_ref, bool(res.safety)))
        self.log.write(rec)
        self.last_rec = rec
        return "complete" if out.complete else "stalled" if out.stalled else None

    def _tick_start(self, tick: int) -> float:
        """Lockstep: now. Realtime: sleep until the tick's slot (an overrun is counted)."""
        if not self.opts.realtime:
            return time.monotonic()
        t_start = self.epoch_mono + tick * self.cycle_s
        now = time.monotonic()
        if now < t_start:
            time.sleep(t_start - now)
        elif now - t_start > self.cycle_s:
            self.overruns += 1
        return t_start

    def _gather(self, tick: int, t_start: float) -> dict[int, Any]:
        """The live peers' messages of ``tick`` (lockstep: waited for; realtime: the grace)."""
        o, peers = self.opts, self.peers
        now = time.monotonic()
        deadline = now + o.peer_timeout_s if o.lockstep else t_start + o.realtime_grace_s
        cap = now + o.max_wait
        while True:
            self._drain(tick)
            if peers.ended_before(tick):
                raise _Stop("peer_end")
            need = peers.waiting_for(tick)
            if not need:
                break
            until = deadline
            if o.lockstep:
                until = peers.wait_until(
                    tick,
                    need,
                    deadline,
                    cap,
                    peer_timeout_s=o.peer_timeout_s,
                    behind_factor=o.behind_factor,
                )
            now = time.monotonic()
            if now >= until:
                break
            self._check_stop()
            self._wait(until - now)
        return peers.take(tick)

    def _apply_removal(self, tick: int, own: np.ndarray, states: dict[int, np.ndarray]) -> None:
        """The agreed removal rule at ``tick`` (:mod:`mrptree.net.peers`)."""
        dead = self.peers.due_for_removal(tick)
        if not dead:
            return
        agent = self.agent
        st = survivor_states(
            agent.ids, self.robot_id, own, dead, states, agent.predictions(), self.peers.last_state
        )
        self.core.remove_peers(dead, st, tick)
        for text in self.peers.remove(dead, tick):
            self._event(tick, text)

    def _expand_by_time(self, t_start: float) -> None:
        """Realtime time budget: expand in chunks until the expansion share of the cycle."""
        if not self.time_budget:
            return
        agent, o = self.agent, self.opts
        t_exp = t_start + o.realtime_expand_frac * self.cycle_s
        top = max(self.rt_max_samples, o.realtime_chunk)
        done = 0
        while not agent.arrived and done < top and (done == 0 or time.monotonic() < t_exp):
            agent.expand(o.realtime_chunk)
            done += o.realtime_chunk

    def _drive(self, own_ref: np.ndarray, hold: bool = False) -> np.ndarray:
        """Apply the own reference for one cycle; the own true state after each control step."""
        t0, nA0 = self.own_t0, self.team0.nA
        refA, refG = self.holdA.copy(), self.holdG.copy()
        if t0 < nA0:
            refA[t0] = own_ref
        else:
            refG[t0 - nA0] = own_ref
        sub = np.empty((self.substeps, self.team0.nx(t0)))
        for s in range(self.substeps):
            self.sim.run_cycle(refA, refG, hold=hold)
            sub[s] = self.sim.true_states()[t0]
        return sub

    def _counters(self) -> dict[str, Any]:
        core, agent = self.core, self.agent
        return {
            "rejected": dict(self.guard.rejected),
            "late": core.late,
            "dropped": int(getattr(self.transport, "stats", {}).get("dropped", 0)),
            **self.pub.counters(),
            "fp_mismatches": core.fp_mismatches,
            "late_fp_mismatches": core.late_fp_mismatches,
            "resyncs": int(agent.resyncs),
            "resyncs_incomplete": int(core.resyncs_incomplete),
            "resync_waits": list(core.resync_waits),
            "hold_cycles": int(agent.hold_cycles),
            "predicted_k": int(core.predicted_k),
            "k_clamps": int(agent.k_clamps),
            "safety_count": int(agent.safety_count),
            "overruns": self.overruns,
            "recovered": self.recovered,
        }

    def _tick_record(
        self,
        tick: int,
        true: np.ndarray,
        meas: np.ndarray,
        ref: np.ndarray,
        out: Any,
        received: dict[int, np.ndarray],
        cycle_ms: float,
    ) -> dict[str, Any]:
        agent, res = self.agent, out.result
        ids = agent.ids
        rec = {
            "type": "tick",
            "tick": tick,
            "wall": time.time(),
            "slot_wall": None if self.epoch_wall is None else self.epoch_wall + tick * self.cycle_s,
            "true": f64(true),
            "meas": f64(meas),
            "ref": f64(ref),
            "k_team": int(res.k_team),
            "k": int(agent.k),
            "fp": int(agent.fp_history.get(tick, agent.committed_fp)),
            "stage": int(res.stage),
            "safety": bool(res.safety),
            "arrived": bool(res.arrived),
            "tree_nodes": int(agent.tree.n_alive),
            "ids": [int(i) for i in ids],
            "pred": {int(ids[j]): f64(p) for j, p in enumerate(res.prediction) if p is not None},
            "received": sorted(int(p) for p in received),
            "missing": [int(p) for p in out.missing],
            "cycle_ms": cycle_ms,
            "plan_ms": float(res.plan_ms),
            "expand_ms": float(res.expand_ms),
            "complete": bool(out.complete),
            "events": [*res.events, *self.events],
            **self._counters(),
        }
        self.events = []
        return rec

    # -- the end --------------------------------------------------------------------------------
    def _finish(self) -> None:
        """Bye, final snapshot, transport closed, end record; never raises for the network."""
        self.alive.stop()
        normal = self.reason in NORMAL_ENDS
        try:
            self._say_bye(normal)
        except Exception as e:  # never mask the outcome because the network is gone
            _log.debug("bye failed: %s", e)
        if self._agent is not None and self._snaps is not None and self.tick >= 0:
            self._snaps.final(max(self._last_tick(), 0), self.complete)
            self._flush_snapshots()
        end = self._end_record()
        try:
            self.transport.close()
        except Exception as e:  # pragma: no cover
            _log.debug("transport close failed: %s", e)
        try:
            self.log.write(end)
        finally:
            self.log.close()
            self.snap_log.close()

    def _say_bye(self, normal: bool) -> None:
        """After a normal end: ``bye`` a few times (not after the team ended), then linger so
        that delayed outgoing messages leave."""
        if not normal:
            return
        if self._agent is not None and self.reason != "peer_end":
            agent = self.agent
            for _ in range(BYE_REPEATS):
                self.pub.bye(max(self.tick, 0), agent.k, agent.committed_fp, self.final_state)
                time.sleep(0.02)
        pause = self.opts.linger_s
        if pause is None:
            tr = self.transport
            pause = float(getattr(tr, "delay_s", 0.0)) + float(getattr(tr, "jitter_s", 0.0)) + 0.1
        time.sleep(max(0.0, pause))

    def _end_record(self) -> dict[str, Any]:
        tr = self.transport
        inner = getattr(tr, "inner", None)
        p = self.peers
        rec: dict[str, Any] = {
            "type": "end",
            "reason": self.reason,
            "exit_code": self.exit_code,
            "wall": time.time(),
            "last_tick": self._last_tick(),
            "complete": self.complete,
            "failure_reason": self._failure_reason(),
            "transport": dict(getattr(tr, "stats", {}) or {}),
            "inner_transport": dict(getattr(inner, "stats", {}) or {}) if inner else {},
            "rejected": dict(self.guard.rejected),
            "accepted": int(self.guard.accepted),
            "from_removed": p.from_removed,
            "adopted_removals": p.adopted,
            "removed_by": {str(k): v for k, v in p.removed_by.items()},
            "heartbeats": p.heartbeats,
            "overflow_future": p.overflow,
            **self.pub.counters(),
            "recovered": self.recovered,
            "overruns": self.overruns,
            "dead": {str(k): v for k, v in p.removed.items()},
            "finished_peers": {str(k): v for k, v in p.finished.items()},
            "events": self.events,
        }
        if self._agent is not None and self._core is not None:
            rec.update(self._counters())
            rec.update(self._agent_end())
        return rec

    def _failure_reason(self) -> str | None:
        if self.complete:
            return None
        if self._core is None:
            return self.reason
        return self.core.progress.failure_reason(self.reason, self.max_ticks * self.cycle_s)

    def _agent_end(self) -> dict[str, Any]:
        agent = self.agent
        return {
            "fp": int(agent.committed_fp),
            "k": int(agent.k),
            "ids": list(agent.ids),
            "stage_reached": {str(k): int(v) for k, v in agent.stage_reached.items()},
            "tree_reached": {str(k): int(v) for k, v in agent.tree_reached.items()},
            "safety_count": int(agent.safety_count),
            "resyncs": int(agent.resyncs),
            "tree_nodes": int(agent.tree.n_alive),
            "alpha": float(agent.alpha),
            "agent_events": [[int(t), str(e)] for t, e in agent.events],
        }


def run_agent(
    scenario: Scenario | str | Path,
    robot_id: int,
    *,
    transport: Transport,
    out_dir: str | Path,
    options: AgentOptions | None = None,
    key: bytes | None = None,
    stop: threading.Event | None = None,
    install_signal_handlers: bool = False,
) -> AgentOutcome:
    """Run one robot until the mission ends: ``AgentProcess(...).run()``."""
    return AgentProcess(
        scenario,
        robot_id,
        transport=transport,
        out_dir=out_dir,
        options=options,
        key=key,
        stop=stop,
        install_signal_handlers=install_signal_handlers,
    ).run()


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

    ``reliable`` (lockstep): publish with Zenoh's ``CongestionControl.BLOCK`` (see
    :class:`~mrptree.net.zenoh_transport.ZenohTransport`); realtime agents keep ``DROP``.
    """
    from mrptree.comm.transport import FaultyTransport
    from mrptree.net.zenoh_transport import ZenohTransport

    zt = ZenohTransport(
        team_key_expr(scenario_name),
        robot_id,
        listen=listen,
        connect=connect,
        multicast_scouting=multicast_scouting,
        reliable=reliable,
    )
    if loss > 0 or delay_s > 0 or jitter_s > 0:
        return FaultyTransport(zt, loss=loss, delay_s=delay_s, jitter_s=jitter_s, seed=fault_seed)
    return zt
