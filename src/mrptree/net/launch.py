"""``mrptree launch``: one OS process per robot over Zenoh on this machine, then one run log.

:func:`launch` writes the exact scenario (seed included) to ``<out>/scenario.json`` and starts
one agent process per robot (``python -m mrptree.cli agent``, see
:mod:`mrptree.net.agent_proc`) with the same :class:`~mrptree.net.options.AgentOptions`,
each listening on its own TCP port on 127.0.0.1 and dialing all the others (a full mesh of
Zenoh peers, multicast scouting off). The launcher process itself is
the *recorder*: a Zenoh session with ``robot_id=None`` subscribed to every robot, which counts
the traffic, measures the one-way latency (same clock) and drives the kill schedule.

* HMAC is on by default: a random 32-byte team key is generated and handed to the agents in the
  environment variable ``MRPTREE_TEAM_KEY`` (never on the command line, which other users can
  read). ``key=None`` runs unauthenticated.
* Loss and delay are injected by a :class:`~mrptree.comm.transport.FaultyTransport` around each
  agent's Zenoh transport, seeded per robot (:func:`~mrptree.net.agent_proc.fault_seed_for`).
  A lost publish is lost for every receiver.
* ``kill=[(robot, seconds)]`` SIGKILLs that robot's process as soon as the recorder sees one of
  its messages for tick ``round(seconds / cycle_s)`` (mission time, in lockstep and realtime).
* Every process is stopped on mission end (agents exit by themselves), on SIGINT/SIGTERM and on an
  unexpected death (an agent that was not killed exiting non-zero, or the overall ``timeout_s``):
  SIGTERM, a grace period, then SIGKILL; agents are also told to exit when the launcher goes away.
  Failures raise :class:`LaunchError` with the agent's exit code and the tail of its log.

The per-robot logs are then merged (:func:`merge_logs`) into ``summary.json`` and ``run.npz`` in
the layout of ``mrptree run`` (:mod:`mrptree.runlog`): the run-log arrays are assembled from the
agents' tick records the way :class:`~mrptree.sim.run.MissionRunner` records them (lead robot's
stage, tree and predictions; every robot's states, references and committed fingerprints), the
collisions and separations are counted per control step by the same
:class:`~mrptree.sim.world_sim.SafetyMonitor` on the robots' logged true states, and the summary
is built by the same :func:`~mrptree.summary.build_summary`; so the two summaries cannot drift.
Robots that have died have NaN rows after their last tick; ``alive`` (T, n) says who logged the
tick. What only a launched run has is in the summary's ``launch`` section
(:class:`~mrptree.summary.LaunchSection`): ``per_robot`` (dropped, rejected, late, missing and
recovered messages, fingerprint mismatches, exit code), ``dead`` (who was declared dead by whom
at which tick), ``kills``, ``lead_robot``, ``control_steps``, ``recorder``, the exit codes and the
options. In ``network``, ``messages_dropped`` counts the state messages lost by the fault
injection (one per lost publish, which every receiver misses; ``MissionRunner`` counts lost copies
per receiver), ``publishes_dropped`` every lost publish (heartbeats and byes too);
``messages_late`` counts state messages that arrived after their tick (fingerprint-checked all the
same); ``messages_rejected`` the guards' rejections by reason.

Files in ``out_dir``: ``scenario.json``, ``summary.json``, ``run.npz``, and per robot
``robot<i>/log.msgpack`` (its log), ``robot<i>/agent.log`` (its stdout/stderr) and, for the first
robot, ``robot<i>/snapshots.msgpack``.

The command line is ``mrptree launch`` (:mod:`mrptree.net.netcli`).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import secrets
import signal
import socket
import subprocess
import sys
import threading
import time
from collections import Counter
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

import numpy as np

from mrptree.errors import ConfigurationError, DataError, MrptreeError
from mrptree.net.agent_proc import EXIT_REMOVED
from mrptree.net.agentlog import read_agent_log, read_snapshots, unf64
from mrptree.net.options import AgentOptions

if TYPE_CHECKING:  # pragma: no cover
    from mrptree.net.zenoh_transport import ZenohTransport
    from mrptree.scenario import Scenario
    from mrptree.summary import NetworkSummary, RunSummary, SafetyCounts
    from mrptree.team import Team

__all__ = [
    "LaunchError",
    "auto_dead_after",
    "auto_realtime_budget",
    "free_ports",
    "launch",
    "launch_options",
    "merge_logs",
    "parse_kill",
]

KEY_ENV = "MRPTREE_TEAM_KEY"
_TERM_GRACE_S = 5.0


class LaunchError(MrptreeError, RuntimeError):
    """An agent failed, the launch timed out or was interrupted.

    ``summary`` holds the summary merged from the logs that exist (or None), ``exit_codes`` the
    agents' exit codes by robot id.
    """

    def __init__(
        self,
        message: str,
        summary: RunSummary | None = None,
        exit_codes: dict[int, int | None] | None = None,
    ) -> None:
        super().__init__(message)
        self.summary = summary
        self.exit_codes = exit_codes or {}


def free_ports(n: int, host: str = "127.0.0.1") -> list[int]:
    """``n`` distinct TCP ports that were free a moment ago (the OS picks them)."""
    socks = []
    try:
        for _ in range(n):
            s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            s.bind((host, 0))
            socks.append(s)
        return [s.getsockname()[1] for s in socks]
    finally:
        for s in socks:
            s.close()


def parse_kill(spec: str, scenario: Scenario) -> tuple[int, float]:
    """``"ROBOT@SECONDS"`` (robot id or name) -> ``(robot id, seconds)``; ConfigurationError."""
    if "@" not in spec:
        raise ConfigurationError(f"--kill {spec!r}: expected ROBOT@SECONDS, e.g. 3@30 or ugv2@30")
    who, _, when = spec.rpartition("@")
    names = {r.name: i for i, r in enumerate(scenario.robots)}
    if who in names:
        rid = names[who]
    else:
        try:
            rid = int(who)
        except ValueError:
            raise ConfigurationError(
                f"--kill {spec!r}: no robot {who!r} (ids 0..{len(scenario.robots) - 1}"
                f" or names {', '.join(names)})"
            ) from None
    if not 0 <= rid < len(scenario.robots):
        raise ConfigurationError(
            f"--kill {spec!r}: robot id must be in 0..{len(scenario.robots) - 1}"
        )
    try:
        sec = float(when)
    except ValueError:
        raise ConfigurationError(f"--kill {spec!r}: {when!r} is not a number of seconds") from None
    if not (math.isfinite(sec) and sec >= 0):
        raise ConfigurationError(f"--kill {spec!r}: seconds must be >= 0")
    return rid, sec


def auto_realtime_budget(n_robots: int) -> str:
    """``time`` when every agent can have a CPU core of its own, else ``samples`` (agents that
    share cores and expand by time would take each other's time)."""
    return "time" if n_robots <= (os.cpu_count() or 1) else "samples"


def auto_dead_after(n_robots: int, base_s: float = 1.0) -> float:
    """Silence (s) before a peer is removed: ``base_s`` when every agent has a CPU core of
    its own, else ``base_s`` times the agents per core. Agents that share cores fall behind
    their wall-clock slots by the others' cycles, and a robot behind by more than the
    silence is removed although it is alive: 5 agents on 2 cores lagged 0.5-1.14 s in the
    rescue stage in a CI run of the realtime test, and the one at 1.14 s was removed with
    1 s. Robots on computers of their own (``mrptree agent``) keep the agent's 1 s."""
    return base_s * math.ceil(n_robots / (os.cpu_count() or 1))


def auto_core_share(n_robots: int, realtime_budget: str) -> float:
    """The share of a CPU core each agent has (1 with a core each, or with the ``time``
    budget, which already stops expanding at the cycle's share): the ``samples`` budget per
    cycle is cut to it (:attr:`AgentOptions.realtime_core_share`)."""
    if realtime_budget != "samples":
        return 1.0
    return min(1.0, (os.cpu_count() or 1) / max(1, n_robots))


def launch_options(
    n_robots: int, *, delay_ms: float = 0.0, lockstep: bool = True, **changes: Any
) -> AgentOptions:
    """The launcher's default agent options: ``peer_timeout_s = 2 s + delay``,
    :func:`auto_realtime_budget`, :func:`auto_core_share` and :func:`auto_dead_after`;
    ``changes`` (AgentOptions fields, None: the default) win."""
    base: dict[str, Any] = {
        "mode": "lockstep" if lockstep else "realtime",
        "peer_timeout_s": 2.0 + delay_ms / 1e3,
        "realtime_budget": auto_realtime_budget(n_robots),
        "dead_after_s": auto_dead_after(n_robots),
    }
    base.update({k: v for k, v in changes.items() if v is not None})
    base.setdefault("realtime_core_share", auto_core_share(n_robots, base["realtime_budget"]))
    return AgentOptions(**base)


def _tail(path: Path, n: int = 15) -> str:
    try:
        lines = path.read_text(encoding="utf-8", errors="replace").splitlines()
    except OSError:
        return "(no log)"
    return "\n".join("    " + line for line in lines[-n:]) or "    (empty)"


def _resolve_key(key: bytes | str | None) -> bytes | None:
    from mrptree.comm.messages import MIN_KEY_BYTES

    if key is None or key is False:
        return None
    if isinstance(key, str):
        if key == "auto":
            return secrets.token_bytes(32)
        raise ConfigurationError("key must be bytes, 'auto' or None")
    key = bytes(key)
    if len(key) < MIN_KEY_BYTES:
        raise ConfigurationError(f"team key must be at least {MIN_KEY_BYTES} bytes")
    return key


def _ports(n: int, ports: Sequence[int] | None, base_port: int | None) -> list[int]:
    if ports is not None:
        out = [int(p) for p in ports]
        if len(out) != n or len(set(out)) != n:
            raise ConfigurationError(f"ports must be {n} distinct port numbers, got {out}")
        return out
    if base_port:
        return [base_port + i for i in range(n)]
    return free_ports(n)


# -- the recorder -----------------------------------------------------------------------------
class _Recorder:
    """The launcher's own Zenoh session: hears every robot, counts, measures latency."""

    def __init__(self, sc: Scenario, team: Team, key: bytes | None, eps: list[str]) -> None:
        from mrptree.net.agent_proc import team_key_expr
        from mrptree.net.zenoh_transport import ZenohTransport

        self.sc, self.team, self.key = sc, team, key
        n = team.n
        self.counts: Counter[str] = Counter()
        self.rejected: Counter[str] = Counter()
        self.latest = dict.fromkeys(range(n), -1)
        self.lat: dict[int, list[float]] = {i: [] for i in range(n)}
        self.byes: dict[int, int] = {}
        self.transport: ZenohTransport = ZenohTransport(
            team_key_expr(sc.name), None, listen=["tcp/127.0.0.1:0"], connect=eps
        )

    def feed(self) -> None:
        from mrptree.comm.messages import MessageError, decode

        for raw in self.transport.receive():
            try:
                m = decode(
                    raw, self.key, team_id=self.sc.name[:32], state_sizes=self.team.state_sizes
                )
            except MessageError as e:
                self.rejected[e.reason] += 1
                continue
            rid = m.robot_id
            self.counts[m.kind] += 1
            if m.kind == "state":
                self.latest[rid] = max(self.latest[rid], m.tick)
                self.lat[rid].append(time.time() - m.send_time)
            elif m.kind == "bye":
                self.byes.setdefault(rid, m.tick)

    def section(self) -> dict[str, Any]:
        lat = self.lat
        return {
            "messages": dict(self.counts),
            "rejected": dict(self.rejected),
            "highest_tick": {str(k): v for k, v in self.latest.items()},
            "mean_latency_ms": {
                str(k): round(1e3 * float(np.mean(v)), 3) for k, v in lat.items() if v
            },
            "max_latency_ms": {
                str(k): round(1e3 * float(np.max(v)), 3) for k, v in lat.items() if v
            },
            "bye_ticks": {str(k): v for k, v in sorted(self.byes.items())},
        }


# -- the launch -------------------------------------------------------------------------------
class _Launch:
    """One launch: start the agents, watch them, stop them, merge their logs."""

    def __init__(
        self,
        sc: Scenario,
        out: Path,
        opts: AgentOptions,
        *,
        loss: float,
        delay_ms: float,
        kills: dict[int, tuple[float, int]],
        key: bytes | None,
        ports: list[int],
        timeout_s: float,
        progress: Callable[[int, int], None] | None,
        python: str,
    ) -> None:
        from mrptree.team import Team

        self.sc, self.out, self.opts = sc, out, opts
        self.team = Team(sc)
        self.n = self.team.n
        self.loss, self.delay_ms, self.kills, self.key = loss, delay_ms, kills, key
        self.timeout_s, self.progress, self.python = timeout_s, progress, python
        self.max_ticks = round(
            (opts.max_duration_s or sc.timing.max_duration_s) / sc.timing.cycle_s
        )
        self.eps = [f"tcp/127.0.0.1:{p}" for p in ports]
        self.procs: dict[int, subprocess.Popen[bytes]] = {}
        self.logs: dict[int, IO[bytes]] = {}
        self.exit_codes: dict[int, int | None] = {}
        self.killed: dict[int, dict[str, Any]] = {}
        self.interrupted: list[int] = []
        self.failure: str | None = None
        self.recorder: _Recorder | None = None
        self.t0 = time.monotonic()

    def agent_cmd(self, rid: int, scen_path: Path) -> list[str]:
        """``python -m mrptree.cli agent ...`` for robot ``rid``."""
        from mrptree.net.agent_proc import fault_seed_for

        cmd = [
            self.python,
            "-m",
            "mrptree.cli",
            "agent",
            str(scen_path),
            "--robot",
            str(rid),
            "--transport",
            "zenoh",
            "--listen",
            self.eps[rid],
        ]
        for j in range(self.n):
            if j != rid:
                cmd += ["--connect", self.eps[j]]
        cmd += [
            "--out",
            str(self.out / f"robot{rid}"),
            "--loss",
            repr(float(self.loss)),
            "--delay",
            repr(float(self.delay_ms)),
            "--fault-seed",
            str(fault_seed_for(self.sc.seed, rid)),
        ]
        if self.key is None:
            cmd += ["--no-key"]
        return cmd + self.opts.to_argv()

    def _env(self) -> dict[str, str]:
        env = dict(os.environ)
        env.pop(KEY_ENV, None)
        if self.key is not None:
            env[KEY_ENV] = "hex:" + self.key.hex()
        env["PYTHONUNBUFFERED"] = "1"
        for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
            env.setdefault(var, "1")
        return env

    def start(self) -> None:
        scen_path = self.out / "scenario.json"
        scen_path.write_text(
            json.dumps(self.sc.model_dump(mode="json"), indent=1) + "\n", encoding="utf-8"
        )
        self.recorder = _Recorder(self.sc, self.team, self.key, self.eps)
        env = self._env()
        for rid in range(self.n):
            rdir = self.out / f"robot{rid}"
            rdir.mkdir(parents=True, exist_ok=True)
            self.logs[rid] = open(rdir / "agent.log", "wb")  # closed in stop_all
            self.procs[rid] = subprocess.Popen(
                self.agent_cmd(rid, scen_path),
                stdin=subprocess.DEVNULL,
                stdout=self.logs[rid],
                stderr=subprocess.STDOUT,
                env=env,
                start_new_session=True,
            )

    def _kill_due(self) -> None:
        assert self.recorder is not None
        latest = self.recorder.latest
        for rid, (sec, ktick) in self.kills.items():
            p = self.procs[rid]
            if rid not in self.killed and latest[rid] >= ktick and p.poll() is None:
                p.kill()
                self.killed[rid] = {
                    "robot": rid,
                    "name": self.sc.robots[rid].name,
                    "at_s": sec,
                    "at_tick": ktick,
                    "last_tick_seen": latest[rid],
                    "wall_s": round(time.monotonic() - self.t0, 3),
                }

    def _check_exits(self) -> None:
        for rid, p in self.procs.items():
            if rid in self.exit_codes:
                continue
            rc = p.poll()
            if rc is None:
                continue
            self.exit_codes[rid] = rc
            if rid in self.killed or rc in (0, EXIT_REMOVED):
                # a robot the team removed ended as designed: the summary counts it
                # (``false_removals``), the others go on
                continue
            alog = self.out / f"robot{rid}" / "agent.log"
            self.failure = (
                f"agent robot {rid} ({self.sc.robots[rid].name}) exited with code "
                f"{rc}; its log {alog} ends with:\n{_tail(alog)}"
            )

    def watch(self) -> None:
        """Until every agent has exited, one failed, the timeout, or a signal."""
        assert self.recorder is not None
        rec = self.recorder
        last_progress = 0.0
        while True:
            if self.interrupted:
                self.failure = f"interrupted by signal {self.interrupted[0]}"
                return
            rec.feed()
            self._kill_due()
            self._check_exits()
            if self.failure or len(self.exit_codes) == self.n:
                return
            if time.monotonic() - self.t0 > self.timeout_s:
                self.failure = (
                    f"launch timed out after {self.timeout_s:.0f} s; highest ticks seen "
                    f"{rec.latest}; agents still running: "
                    f"{sorted(set(self.procs) - set(self.exit_codes))}"
                )
                return
            if self.progress is not None and time.monotonic() - last_progress > 0.05:
                last_progress = time.monotonic()
                self.progress(max(rec.latest.values()) + 1, self.max_ticks)
            rec.transport.wait(0.05)

    def stop_all(self) -> None:
        """Stop every process still running: SIGTERM, grace, SIGKILL; close what was opened."""
        alive = [p for p in self.procs.values() if p.poll() is None]
        for p in alive:
            try:
                p.terminate()
            except OSError:
                pass
        deadline = time.monotonic() + _TERM_GRACE_S
        for p in alive:
            try:
                p.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        for rid, p in self.procs.items():
            self.exit_codes.setdefault(rid, p.returncode)
        for f in self.logs.values():
            f.close()
        if self.recorder is not None:
            self.recorder.transport.close()

    def _install_signals(self) -> dict[int, Any]:
        if threading.current_thread() is not threading.main_thread():
            return {}

        def on_signal(signum: int, frame: Any) -> None:
            self.interrupted.append(signum)

        return {sig: signal.signal(sig, on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}

    def launch_section(self) -> dict[str, Any]:
        """What :class:`~mrptree.summary.LaunchSection` gets from the launcher itself."""
        sc = self.sc
        kills = [
            self.killed.get(
                rid,
                {
                    "robot": rid,
                    "name": sc.robots[rid].name,
                    "at_s": sec,
                    "at_tick": kt,
                    "not_killed": "process had ended",
                },
            )
            for rid, (sec, kt) in sorted(self.kills.items())
        ]
        return {
            "kills": kills,
            "recorder": self.recorder.section() if self.recorder else {},
            "processes": len(self.procs),
            "exit_codes": {str(k): v for k, v in sorted(self.exit_codes.items())},
            "mode": self.opts.mode,
            "transport": "zenoh",
            "authenticated": self.key is not None,
            "loss": float(self.loss),
            "delay_ms": float(self.delay_ms),
            "endpoints": self.eps,
            "options": dataclasses.asdict(self.opts),
            "error": self.failure,
        }

    def run(self) -> RunSummary:
        from mrptree.runlog import save_run

        t_wall = time.perf_counter()
        old = self._install_signals()
        try:
            self.start()
            self.watch()
        finally:
            self.stop_all()
            for sig, h in old.items():
                signal.signal(sig, h)
        wall = time.perf_counter() - t_wall
        summary: RunSummary | None = None
        merge_error = None
        try:
            summary, log, snaps = merge_logs(
                self.out,
                self.sc,
                killed=set(self.killed),
                wall_s=wall,
                launch=self.launch_section(),
            )
            save_run(self.out, summary.to_dict(), log, snaps)
        except Exception as e:  # the logs may be empty after an early failure
            merge_error = f"{type(e).__name__}: {e}"
        if self.interrupted and self.interrupted[0] == signal.SIGINT:
            raise KeyboardInterrupt
        if self.failure:
            raise LaunchError(self.failure, summary, self.exit_codes)
        if summary is None:
            raise LaunchError(
                f"could not merge the agents' logs in {self.out}: {merge_error}",
                None,
                self.exit_codes,
            )
        return summary


def launch(
    scenario: Scenario | str | Path,
    *,
    out_dir: str | Path,
    options: AgentOptions | None = None,
    transport: str = "zenoh",
    loss: float = 0.0,
    delay_ms: float = 0.0,
    kill: Sequence[tuple[int, float]] = (),
    key: bytes | str | None = "auto",
    base_port: int | None = None,
    ports: Sequence[int] | None = None,
    timeout_s: float | None = None,
    progress: Callable[[int, int], None] | None = None,
    python: str = sys.executable,
) -> RunSummary:
    """Run the mission with one process per robot; return the merged summary (module docstring).

    ``options`` are every agent's (default: :func:`launch_options`); their ``seed`` and
    ``max_duration_s`` apply to the whole launch, and the launcher sets ``exit_with_parent``.
    ``loss`` is the probability that a robot's publish is lost (for every receiver), ``delay_ms``
    the delay added to every publish; ``kill`` SIGKILLs robots at mission times (seconds);
    ``key`` is the team HMAC key (``"auto"``: a random one, None: unauthenticated); robot i
    listens on ``ports[i]``, ``base_port + i`` or a free port; ``timeout_s`` is the overall
    wall-clock limit (default: generous, from the ticks and timeouts); ``progress(tick,
    max_ticks)`` is called about every 50 ms with the highest tick the recorder has seen.

    Raises :class:`LaunchError` when an agent failed (non-zero exit and not killed on purpose),
    the run timed out or was interrupted by SIGTERM (SIGINT raises KeyboardInterrupt); every
    process is stopped first. Raises :class:`~mrptree.errors.ConfigurationError` for bad
    arguments (nothing is started then).
    """
    if transport != "zenoh":
        raise ConfigurationError(f"transport must be 'zenoh', got {transport!r}")
    if not 0.0 <= loss <= 1.0:
        raise ConfigurationError(f"loss must be in [0, 1], got {loss}")
    if not delay_ms >= 0.0:
        raise ConfigurationError(f"delay_ms must be >= 0, got {delay_ms}")
    sc, opts = _scenario_and_options(scenario, options, delay_ms)
    cycle_s = sc.timing.cycle_s
    assert opts.max_duration_s is not None
    max_ticks = round(opts.max_duration_s / cycle_s)
    kills: dict[int, tuple[float, int]] = {}
    for rid, sec in kill:
        if not 0 <= int(rid) < len(sc.robots):
            raise ConfigurationError(f"kill: robot id {rid} not in 0..{len(sc.robots) - 1}")
        kills[int(rid)] = (float(sec), round(float(sec) / cycle_s))
    if timeout_s is None:
        timeout_s = _default_timeout(opts, max_ticks, cycle_s, delay_ms / 1e3, len(kills))
    team_key = _resolve_key(key)
    port_list = _ports(len(sc.robots), ports, base_port)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    return _Launch(
        sc,
        out,
        opts,
        loss=loss,
        delay_ms=delay_ms,
        kills=kills,
        key=team_key,
        ports=port_list,
        timeout_s=timeout_s,
        progress=progress,
        python=python,
    ).run()


def _scenario_and_options(
    scenario: Scenario | str | Path, options: AgentOptions | None, delay_ms: float
) -> tuple[Scenario, AgentOptions]:
    """The scenario the agents run (seed applied) and their options as the launcher sends them."""
    from mrptree.scenario import Scenario as _Scenario
    from mrptree.scenario import load_scenario

    sc = scenario if isinstance(scenario, _Scenario) else load_scenario(scenario)
    opts = options if options is not None else launch_options(len(sc.robots), delay_ms=delay_ms)
    if opts.seed is not None:
        sc = sc.model_copy(update={"seed": int(opts.seed)})
    cycle_s = sc.timing.cycle_s
    max_ticks = round((opts.max_duration_s or sc.timing.max_duration_s) / cycle_s)
    opts = opts.replace(
        seed=int(sc.seed), max_duration_s=max_ticks * cycle_s, exit_with_parent=True
    )
    return sc, opts


def _default_timeout(
    opts: AgentOptions, max_ticks: int, cycle_s: float, delay_s: float, n_kills: int
) -> float:
    per_tick = (opts.peer_timeout_s if opts.lockstep else cycle_s) + delay_s + 0.25
    return (
        opts.handshake_timeout_s
        + 60.0
        + max_ticks * min(per_tick, 1.0 + delay_s)
        + (opts.dead_after_s / cycle_s + 2) * opts.peer_timeout_s * n_kills
    )


# -- merging ----------------------------------------------------------------------------------
class _Logs:
    """The agents' logs of one launch, indexed by robot and tick."""

    def __init__(self, out: Path, team: Team) -> None:
        n = team.n
        self.team = team
        self.L = {rid: read_agent_log(out / f"robot{rid}") for rid in range(n)}
        if not any(self.L[r]["ticks"] for r in self.L):
            raise DataError("no agent logged a single tick")
        self.by_tick = {rid: {int(r["tick"]): r for r in self.L[rid]["ticks"]} for rid in range(n)}
        self.T = 1 + max(max(b) for b in self.by_tick.values() if b)
        self.order = list(team.order)
        self.tix = {rid: team.team_index(rid) for rid in range(n)}
        self.ends = {rid: self.L[rid]["end"] for rid in range(n) if self.L[rid]["end"] is not None}

    def records_at(self, tk: int) -> list[dict[str, Any]]:
        """The tick records of ``tk`` in team order."""
        return [self.by_tick[rid][tk] for rid in self.order if tk in self.by_tick[rid]]

    def last_rec(self, rid: int) -> dict[str, Any] | None:
        ticks = self.L[rid]["ticks"]
        return ticks[-1] if ticks else None

    def lead(self, killed: set[int]) -> tuple[int | None, dict[str, Any] | None]:
        """The first robot in team order that ended (not killed, if there is one)."""
        for rid in self.order:
            if rid in self.ends and rid not in killed:
                return rid, self.ends[rid]
        for rid in self.order:
            if rid in self.ends:
                return rid, self.ends[rid]
        return None, None


def _empty_log(T: int, nA: int, nG: int, n: int, cycle_s: float) -> dict[str, np.ndarray]:
    def nan(*shape: int) -> np.ndarray:
        return np.full(shape, np.nan)

    return {
        "t": np.array([tk * cycle_s for tk in range(T)]),  # as MissionRunner computes it
        "true_uav": nan(T, nA, 12),
        "true_ugv": nan(T, nG, 5),
        "meas_uav": nan(T, nA, 12),
        "meas_ugv": nan(T, nG, 5),
        "ref_uav": nan(T, nA, 4),
        "ref_ugv": nan(T, nG, 3),
        "pred_uav": nan(T, nA, 12),
        "pred_ugv": nan(T, nG, 5),
        "stage": np.zeros(T, dtype=np.int64),
        "safety": np.zeros(T, dtype=bool),
        "tree_nodes": np.zeros(T, dtype=np.int64),
        "k_team": np.zeros(T, dtype=np.int64),
        "cycle_ms": np.zeros(T),
        "plan_ms": np.zeros(T),
        "expand_ms": np.zeros(T),
        "fingerprint": np.zeros((T, n), dtype=np.uint64),
        "alive": np.zeros((T, n), dtype=bool),
    }


def _put(log: dict[str, np.ndarray], what: str, tk: int, t: int, nA: int, x: np.ndarray) -> None:
    if t < nA:
        log[f"{what}_uav"][tk, t] = x
    else:
        log[f"{what}_ugv"][tk, t - nA] = x


def _robot_rows(lg: _Logs, log: dict[str, np.ndarray]) -> None:
    """Every robot's own rows: true and measured state, reference, fingerprint, alive."""
    nA = lg.team.nA
    for rid, recs in lg.by_tick.items():
        t = lg.tix[rid]
        for tk, r in recs.items():
            _put(log, "true", tk, t, nA, unf64(r["true"]))
            _put(log, "meas", tk, t, nA, unf64(r["meas"]))
            _put(log, "ref", tk, t, nA, unf64(r["ref"]))
            log["fingerprint"][tk, t] = np.uint64(int(r["fp"]))
            log["alive"][tk, t] = True


def _team_rows(lg: _Logs, log: dict[str, np.ndarray]) -> int:
    """The lead robot's view per tick (stage, tree, k, predictions) and the team's means;
    returns the ticks at which the live robots' fingerprints differ."""
    nA = lg.team.nA
    disagree = 0
    for tk in range(lg.T):
        recs = lg.records_at(tk)
        if not recs:
            continue
        r0 = recs[0]
        log["stage"][tk] = int(r0["stage"])
        log["tree_nodes"][tk] = int(r0["tree_nodes"])
        log["k_team"][tk] = int(r0["k_team"])
        log["safety"][tk] = any(bool(r["safety"]) for r in recs)
        for key in ("cycle_ms", "plan_ms", "expand_ms"):
            log[key][tk] = float(np.mean([r.get(key, 0.0) for r in recs]))
        disagree += len({int(r["fp"]) for r in recs}) > 1
        for rid, p in r0["pred"].items():
            _put(log, "pred", tk, lg.tix[int(rid)], nA, unf64(p))
    return disagree


def _safety(lg: _Logs, substeps: int) -> SafetyCounts:
    """Collisions and separations per control step on the logged true states (SafetyMonitor)."""
    from mrptree.sim.world_sim import SafetyMonitor

    team, nA = lg.team, lg.team.nA
    mon = SafetyMonitor(team)
    rad = {rid: float(team.params[lg.tix[rid]].radius_m) for rid in lg.order}
    for tk in range(lg.T):
        subs = {}
        for rid in lg.order:
            r = lg.by_tick[rid].get(tk)
            if r is not None and r["true_sub"]:
                subs[rid] = unf64(r["true_sub"]).reshape(-1, 12 if lg.tix[rid] < nA else 5)
        if not subs:
            continue
        ua = [rid for rid in subs if lg.tix[rid] < nA]
        ug = [rid for rid in subs if lg.tix[rid] >= nA]
        radA = np.array([rad[r] for r in ua], dtype=np.float64).reshape(len(ua))
        radG = np.array([rad[r] for r in ug], dtype=np.float64).reshape(len(ug))
        for s in range(min(substeps, min(v.shape[0] for v in subs.values()))):
            xA = np.array([subs[r][s] for r in ua]).reshape(len(ua), 12)
            xG = np.array([subs[r][s] for r in ug]).reshape(len(ug), 5)
            mon.observe(xA, xG, radA, radG)
    return mon.counts()


def _per_robot(lg: _Logs, sc: Scenario, killed: set[int]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for rid in range(lg.team.n):
        e = lg.L[rid]["end"]
        lr = lg.last_rec(rid)
        src = e if e is not None else (lr or {})
        rej = dict(src.get("rejected", {}))
        dr_all = int((lr or {}).get("dropped", 0))
        if e is not None:
            dr_all = int(e.get("transport", {}).get("dropped", dr_all))
        own = int((e or {}).get("inner_transport", {}).get("own", 0)) or int(
            (e or {}).get("transport", {}).get("own", 0)
        )
        out[str(rid)] = {
            "name": sc.robots[rid].name,
            "team_index": lg.tix[rid],
            "ticks": len(lg.L[rid]["ticks"]),
            "last_tick": None if lr is None else int(lr["tick"]),
            "ended": None if e is None else e.get("reason"),
            "killed": rid in killed,
            "published": int(src.get("state_published", 0)),
            "message_bytes": int(src.get("state_bytes", 0)),
            "dropped": int(src.get("state_dropped", 0)),
            "publishes_dropped": dr_all,
            "rejected": rej,
            "rejected_total": int(sum(rej.values())),
            "own_key_dropped": own,
            "late": int(src.get("late", 0)),
            "missing": sum(len(r["missing"]) for r in lg.L[rid]["ticks"]),
            "recovered": int(src.get("recovered", 0)),
            "fingerprint_mismatches": int(src.get("fp_mismatches", 0)),
            "late_fingerprint_mismatches": int(src.get("late_fp_mismatches", 0)),
            "resyncs": int(src.get("resyncs", 0)),
            "k_clamps": int(src.get("k_clamps", 0)),
            "declared_dead": {k: int(v) for k, v in (e or {}).get("dead", {}).items()},
            "adopted_removals": int((e or {}).get("adopted_removals", 0)),
            "removed_by": {k: int(v) for k, v in (e or {}).get("removed_by", {}).items()},
            "overruns": int(src.get("overruns", 0)),
            "hold_cycles": int(src.get("hold_cycles", 0)),
            "resyncs_incomplete": int(src.get("resyncs_incomplete", 0)),
            "resync_waits": [int(w) for w in src.get("resync_waits", [])],
            "events": [ev["text"] for ev in lg.L[rid]["events"]],
        }
    return out


def _dead(lg: _Logs, sc: Scenario, per_robot: Mapping[str, Any]) -> list[dict[str, Any]]:
    """Who was declared dead, by whom, at which tick, and whether the survivors agreed."""
    dead: dict[int, dict[str, Any]] = {}
    for rid, pr in per_robot.items():
        for vid, tk in pr["declared_dead"].items():
            d = dead.setdefault(
                int(vid), {"robot": int(vid), "name": sc.robots[int(vid)].name, "declared_by": {}}
            )
            d["declared_by"][rid] = int(tk)
    for d in dead.values():
        ticks = set(d["declared_by"].values())
        d["removed_at_tick"] = min(ticks)
        d["removed_at_s"] = round(min(ticks) * sc.timing.cycle_s, 3)
        d["agreed"] = len(ticks) == 1
        d["killed"] = bool(per_robot[str(d["robot"])]["killed"])
        last = lg.last_rec(d["robot"])
        d["last_tick_logged"] = None if last is None else int(last["tick"])
    return [dead[k] for k in sorted(dead)]


def _network(
    lg: _Logs, per_robot: Mapping[str, Any], survivors: list[int], disagree: int
) -> NetworkSummary:
    from mrptree.summary import NetworkSummary

    prs = list(per_robot.values())
    rejected: Counter[str] = Counter()
    for p in prs:
        rejected.update(p["rejected"])
    final_fps = {int(lg.ends[r]["fp"]) for r in survivors if "fp" in lg.ends[r]}
    return NetworkSummary(
        messages=sum(p["published"] for p in prs),
        message_bytes=sum(p["message_bytes"] for p in prs),
        messages_dropped=sum(p["dropped"] for p in prs),
        messages_late=sum(p["late"] for p in prs),
        messages_recovered=sum(p["recovered"] for p in prs),
        messages_rejected=dict(rejected),
        fingerprint_mismatches=sum(p["fingerprint_mismatches"] for p in prs),
        late_fingerprint_mismatches=sum(p["late_fingerprint_mismatches"] for p in prs),
        resyncs=max(p["resyncs"] for p in prs),
        k_clamps=max(p["k_clamps"] for p in prs),
        fingerprint_disagreement_ticks=disagree,
        agents_agree=len(final_fps) == 1,
        publishes_dropped=sum(p["publishes_dropped"] for p in prs),
        hold_cycles=sum(p["hold_cycles"] for p in prs),
        resyncs_incomplete=sum(p["resyncs_incomplete"] for p in prs),
    )


def _snapshots(out: Path, lg: _Logs, lead_id: int | None) -> list[dict[str, Any]]:
    snaps: list[dict[str, Any]] = []
    if lead_id is not None:
        snaps = read_snapshots(out / f"robot{lead_id}")
    for rid in lg.order:
        if snaps:
            break
        snaps = read_snapshots(out / f"robot{rid}")
    return snaps


def _ending(
    lg: _Logs, lead_end: Mapping[str, Any], complete_tick: int | None
) -> tuple[str, str | None]:
    """``(end_reason, failure_reason)`` of a launched run.

    A robot that decided a stall ended the run for the others (they end on its ``bye``), so
    the first one in team order that stalled gives both; else the lead robot's end record.
    """
    if complete_tick is not None:
        return "complete", None
    for rid in lg.order:
        e = lg.ends.get(rid)
        if e is not None and e.get("reason") == "stalled":
            return "stalled", e.get("failure_reason")
    reason = str(lead_end.get("reason", "unknown"))
    return reason, lead_end.get("failure_reason") or reason


def _completion(lg: _Logs, sc: Scenario, killed: set[int]) -> tuple[int | None, int | None]:
    """``(robot, tick)`` of the mission's completion, ``(None, None)`` if it did not complete.

    A robot's ``complete`` counts only if it reached every stage (its end record) and its final
    team is every robot that was not killed: a robot that completed on a team it had split from
    (live peers removed) has not completed the team's mission.
    """
    n_stages = len(sc.mission.stages)
    alive = {r for r in range(lg.team.n) if r not in killed}
    best: tuple[int | None, int | None] = (None, None)
    for rid in lg.order:
        e = lg.ends.get(rid)
        ticks = [int(r["tick"]) for r in lg.L[rid]["ticks"] if r["complete"]]
        if e is None or not ticks:
            continue
        if len(e.get("stage_reached", {})) < n_stages or not alive <= set(e.get("ids", [])):
            continue
        if best[1] is None or min(ticks) < best[1]:
            best = (rid, min(ticks))
    return best


def merge_logs(
    out_dir: str | Path,
    scenario: Scenario,
    *,
    killed: set[int] | None = None,
    wall_s: float | None = None,
    launch: Mapping[str, Any] | None = None,
) -> tuple[RunSummary, dict[str, np.ndarray], list[dict[str, Any]]]:
    """Per-robot logs in ``out_dir/robot<i>`` -> ``(summary, log, snapshots)`` (module docstring).

    ``scenario`` must be the one the agents ran (seed included); ``launch`` holds the
    :class:`~mrptree.summary.LaunchSection` fields only the launcher knows (kills, recorder,
    exit codes, ...).
    """
    from mrptree.summary import LaunchSection, build_summary
    from mrptree.team import Team

    out, sc = Path(out_dir), scenario
    team = Team(sc)
    killed = set(killed or ())
    lg = _Logs(out, team)
    log = _empty_log(lg.T, team.nA, team.nG, team.n, sc.timing.cycle_s)
    _robot_rows(lg, log)
    disagree = _team_rows(lg, log)
    safety = _safety(lg, int(sc.timing.substeps))
    lead_id, lead_end = lg.lead(killed)
    le = lead_end or {}
    per_robot = _per_robot(lg, sc, killed)
    dead = _dead(lg, sc, per_robot)
    dead_ids = {d["robot"] for d in dead}
    survivors = [r for r in range(team.n) if r not in killed and r not in dead_ids and r in lg.ends]
    completer, complete_tick = _completion(lg, sc, killed)
    if completer is not None:  # the stages as the robot that saw the mission complete saw them
        le = lg.ends[completer]
    end_reason, failure = _ending(lg, le, complete_tick)
    if complete_tick is None and any(r["complete"] for rid in lg.L for r in lg.L[rid]["ticks"]):
        failure = "completed only by a robot whose team had lost a live robot or missed a stage" + (
            f" ({failure})" if failure else ""
        )
    section = LaunchSection(
        lead_robot=lead_id,
        control_steps=safety.control_steps,
        dead=dead,
        per_robot=per_robot,
        false_removals=sum(not d["killed"] for d in dead),
        adopted_removals=sum(p["adopted_removals"] for p in per_robot.values()),
        overruns=sum(p["overruns"] for p in per_robot.values()),
        **dict(launch or {}),
    )
    summary = build_summary(
        scenario=sc,
        planners="per-robot",
        alpha=le.get("alpha"),
        log=log,
        complete_tick=complete_tick,
        end_reason=end_reason,
        failure_reason=failure,
        tree_reached={int(k): int(v) for k, v in le.get("tree_reached", {}).items()},
        stage_reached={int(k): int(v) for k, v in le.get("stage_reached", {}).items()},
        safety=safety,
        safety_actions=le.get("safety_count"),
        tree_nodes=le.get("tree_nodes"),
        k_final=le.get("k"),
        fingerprint=le.get("fp"),
        network=_network(lg, per_robot, survivors, disagree),
        wall_s=wall_s,
        launch=section,
    )
    return summary, log, _snapshots(out, lg, lead_id)
