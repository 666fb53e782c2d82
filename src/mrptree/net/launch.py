"""``mrptree launch``: one OS process per robot over Zenoh on this machine, then one run log.

:func:`launch` writes the exact scenario (seed included) to ``<out>/scenario.json`` and starts
one agent process per robot (``python -m mrptree.net.agent_proc``, see
:mod:`mrptree.net.agent_proc`), each listening on its own TCP port on 127.0.0.1 and dialing all
the others (a full mesh of Zenoh peers, multicast scouting off). The launcher process itself is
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
the layout of ``mrptree run`` (:mod:`mrptree.runlog`), computed the way
:class:`~mrptree.sim.run.MissionRunner` computes them: collisions and separations per control step
from the robots' true states, prediction error of the team's first robot against the measured
states, stages and tree fingerprint of that robot. Robots that have died have NaN rows after their
last tick. ``run.npz`` has two more arrays, ``fingerprint`` (T, n) uint64 (committed fingerprint
of each robot's tree after the tick, team order, 0 where absent) and ``alive`` (T, n) bool. The
summary adds ``per_robot`` (dropped, rejected, late, missing and recovered messages, fingerprint
mismatches, exit code), ``dead`` (who was declared dead by whom at which tick), ``kills``,
``fingerprint_disagreement_ticks`` (ticks at which the live robots' committed fingerprints were not
all equal) and ``recorder``. ``messages_dropped`` counts the state messages lost by the fault
injection (one per lost publish, which every receiver misses; ``MissionRunner`` counts lost copies
per receiver), ``publishes_dropped`` every lost publish (heartbeats and byes too);
``messages_late`` counts state messages that arrived after their tick; ``messages_rejected`` the
guards' rejections by reason.

Files in ``out_dir``: ``scenario.json``, ``summary.json``, ``run.npz``, and per robot
``robot<i>/log.msgpack`` (its log), ``robot<i>/agent.log`` (its stdout/stderr) and, for the first
robot, ``robot<i>/snapshots.msgpack``.

Run ``python -m mrptree.net.launch --help`` for the command line (the ``mrptree launch`` command).
"""

from __future__ import annotations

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
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from mrptree.errors import MrptreeError

if TYPE_CHECKING:  # pragma: no cover
    from mrptree.scenario import Scenario

__all__ = ["LaunchError", "free_ports", "launch", "merge_logs", "parse_kill"]

KEY_ENV = "MRPTREE_TEAM_KEY"
_TERM_GRACE_S = 5.0


class LaunchError(MrptreeError, RuntimeError):
    """An agent failed, the launch timed out or was interrupted.

    ``summary`` holds the summary merged from the logs that exist (or None), ``exit_codes`` the
    agents' exit codes by robot id.
    """

    def __init__(self, message: str, summary: dict[str, Any] | None = None,
                 exit_codes: dict[int, int | None] | None = None) -> None:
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
    """``"ROBOT@SECONDS"`` (robot id or name) -> ``(robot id, seconds)``; ValueError if bad."""
    if "@" not in spec:
        raise ValueError(f"--kill {spec!r}: expected ROBOT@SECONDS, e.g. 3@30 or ugv2@30")
    who, _, when = spec.rpartition("@")
    names = {r.name: i for i, r in enumerate(scenario.robots)}
    if who in names:
        rid = names[who]
    else:
        try:
            rid = int(who)
        except ValueError:
            raise ValueError(f"--kill {spec!r}: no robot {who!r} (ids 0..{len(scenario.robots) - 1}"
                             f" or names {', '.join(names)})") from None
    if not 0 <= rid < len(scenario.robots):
        raise ValueError(f"--kill {spec!r}: robot id must be in 0..{len(scenario.robots) - 1}")
    try:
        sec = float(when)
    except ValueError:
        raise ValueError(f"--kill {spec!r}: {when!r} is not a number of seconds") from None
    if not (math.isfinite(sec) and sec >= 0):
        raise ValueError(f"--kill {spec!r}: seconds must be >= 0")
    return rid, sec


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
        raise ValueError("key must be bytes, 'auto' or None")
    key = bytes(key)
    if len(key) < MIN_KEY_BYTES:
        raise ValueError(f"team key must be at least {MIN_KEY_BYTES} bytes")
    return key


def launch(
    scenario: Scenario | str | Path,
    *,
    out_dir: str | Path,
    transport: str = "zenoh",
    loss: float = 0.0,
    delay_ms: float = 0.0,
    kill: Sequence[tuple[int, float]] = (),
    lockstep: bool = True,
    key: bytes | str | None = "auto",
    base_port: int | None = None,
    ports: Sequence[int] | None = None,
    timeout_s: float | None = None,
    seed: int | None = None,
    max_duration_s: float | None = None,
    peer_timeout_s: float | None = None,
    dead_after_s: float = 1.0,
    handshake_timeout_s: float = 60.0,
    alpha: float | None = None,
    realtime_budget: str | None = None,
    progress: Callable[[int, int], None] | None = None,
    python: str = sys.executable,
    extra_args: Sequence[str] = (),
) -> dict[str, Any]:
    """Run the mission with one process per robot; return the merged summary (module docstring).

    Parameters
    ----------
    scenario : Scenario, or a bundled name / path
    out_dir : path
        Output directory (created).
    transport : str
        Only ``"zenoh"``.
    loss : float
        Probability that a robot's publish is lost (every receiver misses it), in [0, 1].
    delay_ms : float
        Delay added to every publish, ms.
    kill : [(robot id, seconds)]
        SIGKILL a robot's process at that mission time.
    lockstep : bool
        Lockstep (True) or realtime (False) agents.
    key : bytes, "auto" or None
        Team HMAC key; "auto" generates one; None disables authentication.
    base_port : int, optional
        Robot i listens on ``base_port + i`` (default: free ports chosen by the OS).
    ports : sequence of int, optional
        Robot i listens on ``ports[i]`` (overrides ``base_port``).
    timeout_s : float, optional
        Overall wall-clock limit (default: generous, from the number of ticks and timeouts).
    seed, alpha, max_duration_s : overrides, as for ``mrptree run``.
    peer_timeout_s : float, optional
        Lockstep wait for a peer's message (default ``2 s + delay``).
    dead_after_s : float
        Silence (mission time) after which survivors remove a peer.
    realtime_budget : "time", "samples" or None
        Realtime agents' expansion budget (see :mod:`mrptree.net.agent_proc`); None: "time" when
        every agent can have a CPU core of its own, else "samples" (the scenario's fixed budget),
        since agents that share cores and expand by time would take each other's time.
    progress : callable(tick, max_ticks), optional
        Called about every 50 ms with the highest tick the recorder has seen.
    extra_args : sequence of str
        More options for every agent (e.g. realtime tuning).

    Raises
    ------
    LaunchError
        An agent failed (non-zero exit and not killed on purpose), the run timed out, or it was
        interrupted by SIGTERM; SIGINT raises KeyboardInterrupt. Every process is stopped first.
    """
    from mrptree.net.agent_proc import fault_seed_for, load_scenario_arg, team_key_expr
    from mrptree.comm.messages import MessageError, decode
    from mrptree.scenario import Scenario as _Scenario
    from mrptree.team import Team

    if transport != "zenoh":
        raise ValueError(f"transport must be 'zenoh', got {transport!r}")
    if not 0.0 <= loss <= 1.0:
        raise ValueError(f"loss must be in [0, 1], got {loss}")
    if not delay_ms >= 0.0:
        raise ValueError(f"delay_ms must be >= 0, got {delay_ms}")
    sc = scenario if isinstance(scenario, _Scenario) else load_scenario_arg(scenario)
    if seed is not None:
        sc = sc.model_copy(update={"seed": int(seed)})
    from mrptree.net.zenoh_transport import ZenohTransport

    team = Team(sc)
    n = team.n
    cycle_s = sc.timing.cycle_s
    max_ticks = round((max_duration_s or sc.timing.max_duration_s) / cycle_s)
    delay_s = delay_ms / 1e3
    if peer_timeout_s is None:
        peer_timeout_s = 2.0 + delay_s
    kills: dict[int, tuple[float, int]] = {}
    for rid, sec in kill:
        rid = int(rid)
        if not 0 <= rid < n:
            raise ValueError(f"kill: robot id {rid} not in 0..{n - 1}")
        kills[rid] = (float(sec), round(float(sec) / cycle_s))
    if timeout_s is None:
        per_tick = (peer_timeout_s if lockstep else cycle_s) + delay_s + 0.25
        timeout_s = handshake_timeout_s + 60.0 + max_ticks * min(per_tick, 1.0 + delay_s) + \
            (dead_after_s / cycle_s + 2) * peer_timeout_s * len(kills)
    team_key = _resolve_key(key)
    rt_budget = realtime_budget or ("time" if n <= (os.cpu_count() or 1) else "samples")
    if rt_budget not in ("time", "samples"):
        raise ValueError(f"realtime_budget must be 'time' or 'samples', got {rt_budget!r}")
    if ports is not None:
        ports = [int(p) for p in ports]
        if len(ports) != n or len(set(ports)) != n:
            raise ValueError(f"ports must be {n} distinct port numbers, got {ports}")
    elif base_port:
        ports = [base_port + i for i in range(n)]
    else:
        ports = free_ports(n)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    scen_path = out / "scenario.json"
    scen_path.write_text(json.dumps(sc.model_dump(mode="json"), indent=1) + "\n",
                         encoding="utf-8")
    eps = [f"tcp/127.0.0.1:{p}" for p in ports]
    env = dict(os.environ)
    env.pop(KEY_ENV, None)
    if team_key is not None:
        env[KEY_ENV] = "hex:" + team_key.hex()
    env["PYTHONUNBUFFERED"] = "1"
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        env.setdefault(var, "1")

    interrupted: list[int] = []
    old_handlers: dict[int, Any] = {}
    if threading.current_thread() is threading.main_thread():
        def _on_signal(signum: int, frame: Any) -> None:
            interrupted.append(signum)

        for sig in (signal.SIGINT, signal.SIGTERM):
            old_handlers[sig] = signal.signal(sig, _on_signal)

    procs: dict[int, subprocess.Popen] = {}
    logs: dict[int, Any] = {}
    exit_codes: dict[int, int | None] = {}
    killed: dict[int, dict[str, Any]] = {}
    latest = dict.fromkeys(range(n), -1)
    rec_counts: Counter = Counter()
    rec_rejected: Counter = Counter()
    lat: dict[int, list[float]] = {i: [] for i in range(n)}
    byes: dict[int, int] = {}
    failure: str | None = None
    recorder = None
    t_wall = time.perf_counter()
    try:
        recorder = ZenohTransport(team_key_expr(sc.name), None, listen=["tcp/127.0.0.1:0"],
                                  connect=eps)
        for rid in range(n):
            rdir = out / f"robot{rid}"
            rdir.mkdir(parents=True, exist_ok=True)
            cmd = [python, "-m", "mrptree.net.agent_proc", str(scen_path), "--robot", str(rid),
                   "--transport", "zenoh", "--lockstep" if lockstep else "--realtime",
                   "--listen", eps[rid]]
            for j in range(n):
                if j != rid:
                    cmd += ["--connect", eps[j]]
            cmd += ["--out", str(rdir), "--seed", str(sc.seed),
                    "--peer-timeout", repr(float(peer_timeout_s)),
                    "--dead-after", repr(float(dead_after_s)),
                    "--max-duration", repr(max_ticks * cycle_s),
                    "--handshake-timeout", repr(float(handshake_timeout_s)),
                    "--loss", repr(float(loss)), "--delay", repr(float(delay_ms)),
                    "--fault-seed", str(fault_seed_for(sc.seed, rid)), "--exit-with-parent"]
            if team_key is None:
                cmd += ["--no-key"]
            if alpha is not None:
                cmd += ["--alpha", repr(float(alpha))]
            if not lockstep:
                cmd += ["--realtime-budget", rt_budget]
            cmd += list(extra_args)
            logs[rid] = open(rdir / "agent.log", "wb")
            procs[rid] = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=logs[rid],
                                          stderr=subprocess.STDOUT, env=env,
                                          start_new_session=True)
        t0 = time.monotonic()
        last_progress = 0.0
        while True:
            if interrupted:
                failure = f"interrupted by signal {interrupted[0]}"
                break
            for raw in recorder.receive():
                try:
                    m = decode(raw, team_key, team_id=sc.name[:32], state_sizes=team.state_sizes)
                except MessageError as e:
                    rec_rejected[e.reason] += 1
                    continue
                rid = m.robot_id
                rec_counts[m.kind] += 1
                if m.kind == "state":
                    latest[rid] = max(latest[rid], m.tick)
                    lat[rid].append(time.time() - m.send_time)
                elif m.kind == "bye":
                    byes.setdefault(rid, m.tick)
            for rid, (sec, ktick) in kills.items():
                p = procs[rid]
                if rid not in killed and latest[rid] >= ktick and p.poll() is None:
                    p.kill()
                    killed[rid] = {"robot": rid, "name": sc.robots[rid].name, "at_s": sec,
                                   "at_tick": ktick, "last_tick_seen": latest[rid],
                                   "wall_s": round(time.monotonic() - t0, 3)}
            for rid, p in procs.items():
                if rid in exit_codes:
                    continue
                rc = p.poll()
                if rc is None:
                    continue
                exit_codes[rid] = rc
                if rid in killed or rc == 0:
                    continue
                failure = (f"agent robot {rid} ({sc.robots[rid].name}) exited with code {rc}; "
                           f"its log {out / f'robot{rid}' / 'agent.log'} ends with:\n"
                           f"{_tail(out / f'robot{rid}' / 'agent.log')}")
            if failure:
                break
            if len(exit_codes) == n:
                break
            if time.monotonic() - t0 > timeout_s:
                failure = (f"launch timed out after {timeout_s:.0f} s; highest ticks seen "
                           f"{latest}; agents still running: "
                           f"{sorted(set(procs) - set(exit_codes))}")
                break
            if progress is not None and time.monotonic() - last_progress > 0.05:
                last_progress = time.monotonic()
                progress(max(latest.values()) + 1, max_ticks)
            recorder.wait(0.05)
    finally:
        # stop every process still running: SIGTERM, grace, SIGKILL
        alive = [p for p in procs.values() if p.poll() is None]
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
        for rid, p in procs.items():
            exit_codes.setdefault(rid, p.returncode)
        for f in logs.values():
            f.close()
        if recorder is not None:
            recorder.close()
        for sig, h in old_handlers.items():
            signal.signal(sig, h)
    wall = time.perf_counter() - t_wall

    extra = {
        "transport": transport, "mode": "lockstep" if lockstep else "realtime",
        "processes": len(procs), "loss": loss,
        "realtime_budget": None if lockstep else rt_budget, "delay_ms": delay_ms,
        "peer_timeout_s": peer_timeout_s, "dead_after_s": dead_after_s,
        "authenticated": team_key is not None, "endpoints": eps,
        "kills": [killed.get(rid, {"robot": rid, "name": sc.robots[rid].name, "at_s": sec,
                                   "at_tick": kt, "not_killed": "process had ended"})
                  for rid, (sec, kt) in sorted(kills.items())],
        "exit_codes": {str(k): v for k, v in sorted(exit_codes.items())},
        "recorder": {
            "messages": dict(rec_counts), "rejected": dict(rec_rejected),
            "highest_tick": {str(k): v for k, v in latest.items()},
            "mean_latency_ms": {str(k): round(1e3 * float(np.mean(v)), 3)
                                for k, v in lat.items() if v},
            "max_latency_ms": {str(k): round(1e3 * float(np.max(v)), 3)
                               for k, v in lat.items() if v},
            "bye_ticks": {str(k): v for k, v in sorted(byes.items())},
        },
    }
    summary: dict[str, Any] | None = None
    merge_error = None
    try:
        from mrptree.runlog import save_run

        summary, log, snaps = merge_logs(out, sc, killed=set(killed), wall_s=wall)
        summary.update(extra)
        if failure:
            summary["launch_error"] = failure
        save_run(out, summary, log, snaps)
    except Exception as e:  # the logs may be empty after an early failure
        merge_error = f"{type(e).__name__}: {e}"
    if interrupted and interrupted[0] == signal.SIGINT:
        raise KeyboardInterrupt
    if failure:
        raise LaunchError(failure, summary, exit_codes)
    if summary is None:
        raise LaunchError(f"could not merge the agents' logs in {out}: {merge_error}", None,
                          exit_codes)
    return summary


# -- merging ----------------------------------------------------------------------------------
def merge_logs(
    out_dir: str | Path,
    scenario: Scenario,
    *,
    killed: set[int] | None = None,
    wall_s: float | None = None,
) -> tuple[dict[str, Any], dict[str, np.ndarray], list[dict[str, Any]]]:
    """Per-robot logs in ``out_dir/robot<i>`` -> ``(summary, log, snapshots)`` (module docstring).

    ``scenario`` must be the one the agents ran (seed included).
    """
    from mrptree.net.agent_proc import read_agent_log, read_snapshots
    from mrptree.sim.world_sim import _collisions
    from mrptree.team import Team

    out = Path(out_dir)
    sc = scenario
    team = Team(sc)
    n, nA, nG = team.n, team.nA, team.nG
    cycle_s = sc.timing.cycle_s
    killed = set(killed or ())
    L = {rid: read_agent_log(out / f"robot{rid}") for rid in range(n)}
    if not any(L[r]["ticks"] for r in L):
        raise ValueError("no agent logged a single tick")
    by_tick = {rid: {int(r["tick"]): r for r in L[rid]["ticks"]} for rid in range(n)}
    T = 1 + max(max(b) for b in by_tick.values() if b)
    order = team.order
    tix = {rid: team.team_index(rid) for rid in range(n)}

    def nan(*shape: int) -> np.ndarray:
        return np.full(shape, np.nan)

    log = {
        "t": np.arange(T) * cycle_s,
        "true_uav": nan(T, nA, 12), "true_ugv": nan(T, nG, 5),
        "meas_uav": nan(T, nA, 12), "meas_ugv": nan(T, nG, 5),
        "ref_uav": nan(T, nA, 4), "ref_ugv": nan(T, nG, 3),
        "pred_uav": nan(T, nA, 12), "pred_ugv": nan(T, nG, 5),
        "stage": np.zeros(T, dtype=np.int64), "safety": np.zeros(T, dtype=bool),
        "tree_nodes": np.zeros(T, dtype=np.int64), "k_team": np.zeros(T, dtype=np.int64),
        "cycle_ms": np.zeros(T), "fingerprint": np.zeros((T, n), dtype=np.uint64),
        "alive": np.zeros((T, n), dtype=bool),
    }
    log["t"] = np.array([tk * cycle_s for tk in range(T)])  # as MissionRunner computes it
    f64 = np.float64
    meas_of: dict[tuple[int, int], np.ndarray] = {}
    true_of: dict[tuple[int, int], np.ndarray] = {}
    for rid in range(n):
        t = tix[rid]
        uav = t < nA
        for tk, r in by_tick[rid].items():
            tr = np.frombuffer(r["true"], "<f8").astype(f64)
            me = np.frombuffer(r["meas"], "<f8").astype(f64)
            rf = np.frombuffer(r["ref"], "<f8").astype(f64)
            meas_of[(tk, rid)] = me
            true_of[(tk, rid)] = tr
            if uav:
                log["true_uav"][tk, t], log["meas_uav"][tk, t], log["ref_uav"][tk, t] = tr, me, rf
            else:
                g = t - nA
                log["true_ugv"][tk, g], log["meas_ugv"][tk, g], log["ref_ugv"][tk, g] = tr, me, rf
            log["fingerprint"][tk, t] = np.uint64(int(r["fp"]))
            log["alive"][tk, t] = True

    def lead_at(tk: int) -> int | None:
        for rid in order:
            if tk in by_tick[rid]:
                return rid
        return None

    pred_err: list[float] = []
    pred_err_true: list[float] = []
    track_err: list[float] = []
    disagree = 0
    for tk in range(T):
        lead = lead_at(tk)
        recs = [by_tick[rid][tk] for rid in order if tk in by_tick[rid]]
        if lead is None:
            continue
        r0 = by_tick[lead][tk]
        log["stage"][tk] = int(r0["stage"])
        log["tree_nodes"][tk] = int(r0["tree_nodes"])
        log["k_team"][tk] = int(r0["k_team"])
        log["safety"][tk] = any(bool(r["safety"]) for r in recs)
        log["cycle_ms"][tk] = float(np.mean([r["cycle_ms"] for r in recs]))
        if len({int(r["fp"]) for r in recs}) > 1:
            disagree += 1
        preds = {int(k): np.frombuffer(v, "<f8").astype(f64) for k, v in r0["pred"].items()}
        for rid in r0["ids"]:
            p = preds.get(int(rid))
            if p is None:
                continue
            t = tix[int(rid)]
            if t < nA:
                log["pred_uav"][tk, t] = p
            else:
                log["pred_ugv"][tk, t - nA] = p
            if (tk, rid) not in meas_of:
                continue
            d = 3 if t < nA else 2
            pred_err.append(float(np.linalg.norm(p[:d] - meas_of[(tk, rid)][:d])))
            pred_err_true.append(float(np.linalg.norm(p[:d] - true_of[(tk, rid)][:d])))
        for rid in order:
            if (tk, rid) not in true_of:
                continue
            t = tix[rid]
            ref = np.frombuffer(by_tick[rid][tk]["ref"], "<f8")
            d = 3 if t < nA else 2
            track_err.append(float(np.linalg.norm(ref[:d] - true_of[(tk, rid)][:d])))

    # -- collisions and separations per control step, on true states (as WorldSim does) --
    w = team.world
    b3 = np.ascontiguousarray(w.obstacles, dtype=f64)
    b2 = np.ascontiguousarray(w.ground_obstacles, dtype=f64)
    size = np.ascontiguousarray(w.size, dtype=f64)
    rho = (sc.constraints.uav_rho_m, sc.constraints.ugv_rho_m)
    rad = [float(team.params[t].radius_m) for t in range(n)]
    substeps = int(sc.timing.substeps)
    obst = inter = 0
    sepA = sepG = math.inf
    steps = 0
    for tk in range(T):
        subs = {}
        for rid in order:
            r = by_tick[rid].get(tk)
            if r is None or not r["true_sub"]:
                continue
            nx = 12 if tix[rid] < nA else 5
            subs[rid] = np.frombuffer(r["true_sub"], "<f8").astype(f64).reshape(-1, nx)
        if not subs:
            continue
        ua = [rid for rid in order if rid in subs and tix[rid] < nA]
        ug = [rid for rid in order if rid in subs and tix[rid] >= nA]
        radA = np.array([rad[tix[r]] for r in ua], dtype=f64).reshape(len(ua))
        radG = np.array([rad[tix[r]] for r in ug], dtype=f64).reshape(len(ug))
        for s in range(min(substeps, min(v.shape[0] for v in subs.values()))):
            xA = np.ascontiguousarray(np.array([subs[r][s] for r in ua]).reshape(len(ua), 12))
            xG = np.ascontiguousarray(np.array([subs[r][s] for r in ug]).reshape(len(ug), 5))
            hits, viol, da, dg = _collisions(xA, xG, radA, radG, b3, b2, size, rho[0], rho[1])
            obst += int(hits > 0)
            inter += int(viol > 0)
            sepA = min(sepA, float(da))
            sepG = min(sepG, float(dg))
            steps += 1

    # -- the team's first robot gives stages, tree, k (as agents[0] in MissionRunner) --
    ends = {rid: L[rid]["end"] for rid in range(n) if L[rid]["end"] is not None}
    lead_end = next((ends[r] for r in order if r in ends and r not in killed), None)
    lead_id = next((r for r in order if r in ends and r not in killed), None)
    if lead_end is None and ends:
        lead_id = next(r for r in order if r in ends)
        lead_end = ends[lead_id]
    complete_ticks = [int(r["tick"]) for rid in range(n) for r in L[rid]["ticks"] if r["complete"]]
    complete_tick = min(complete_ticks) if complete_ticks else None
    stages = []
    for i, st in enumerate(sc.mission.stages):
        reached = (lead_end or {}).get("stage_reached", {}).get(str(i))
        tr = (lead_end or {}).get("tree_reached", {}).get(str(i))
        stages.append({
            "name": st.name,
            "tree_reached_at_s": None if tr is None else round(tr * cycle_s, 3),
            "reached_at_s": None if reached is None else round(reached * cycle_s, 3),
        })

    def last_rec(rid: int) -> dict[str, Any] | None:
        return L[rid]["ticks"][-1] if L[rid]["ticks"] else None

    rejected: Counter = Counter()
    per_robot: dict[str, Any] = {}
    late = dropped = dropped_all = mism = msgs = mbytes = 0
    resyncs = 0
    for rid in range(n):
        e = L[rid]["end"]
        lr = last_rec(rid)
        src = e if e is not None else (lr or {})
        rej = dict(src.get("rejected", {}))
        rejected.update(rej)
        missing = sum(len(r["missing"]) for r in L[rid]["ticks"])
        dr_all = int((lr or {}).get("dropped", 0))
        if e is not None:
            dr_all = int(e.get("transport", {}).get("dropped", dr_all))
        dr = int(src.get("state_dropped", 0))
        own = int((e or {}).get("inner_transport", {}).get("own", 0)) or \
            int((e or {}).get("transport", {}).get("own", 0))
        pr = {
            "name": sc.robots[rid].name, "team_index": tix[rid],
            "ticks": len(L[rid]["ticks"]), "last_tick": None if lr is None else int(lr["tick"]),
            "ended": None if e is None else e.get("reason"), "killed": rid in killed,
            "published": int(src.get("state_published", 0)),
            "dropped": dr, "publishes_dropped": dr_all, "rejected": rej,
            "rejected_total": int(sum(rej.values())),
            "own_key_dropped": own, "late": int(src.get("late", 0)), "missing": missing,
            "recovered": int(src.get("recovered", 0)),
            "fingerprint_mismatches": int(src.get("fp_mismatches", 0)),
            "resyncs": int(src.get("resyncs", 0)),
            "declared_dead": {k: int(v) for k, v in (e or {}).get("dead", {}).items()},
            "events": [ev["text"] for ev in L[rid]["events"]],
        }
        per_robot[str(rid)] = pr
        late += pr["late"]
        dropped += dr
        dropped_all += dr_all
        mism += pr["fingerprint_mismatches"]
        msgs += pr["published"]
        mbytes += int(src.get("state_bytes", 0))
        resyncs = max(resyncs, pr["resyncs"])
    dead: dict[int, dict[str, Any]] = {}
    for rid in range(n):
        for vid, tk in per_robot[str(rid)]["declared_dead"].items():
            d = dead.setdefault(int(vid), {"robot": int(vid), "name": sc.robots[int(vid)].name,
                                           "declared_by": {}})
            d["declared_by"][str(rid)] = int(tk)
    for d in dead.values():
        ticks = set(d["declared_by"].values())
        d["removed_at_tick"] = min(ticks)
        d["removed_at_s"] = round(min(ticks) * cycle_s, 3)
        d["agreed"] = len(ticks) == 1
        last = last_rec(d["robot"])
        d["last_tick_logged"] = None if last is None else int(last["tick"])
    survivors = [r for r in range(n) if r not in killed and r not in dead and ends.get(r)]
    final_fps = {int(ends[r]["fp"]) for r in survivors if "fp" in ends[r]}
    minsep = min(sepA, sepG)
    cyc = log["cycle_ms"][log["cycle_ms"] > 0] if T else np.zeros(1)
    if cyc.size == 0:
        cyc = np.zeros(1)
    summary: dict[str, Any] = {
        "scenario": sc.name,
        "seed": sc.seed,
        "planners": "per-robot",
        "alpha": None if lead_end is None else lead_end.get("alpha"),
        "noise_profile": sc.noise.profile,
        "mission_complete": complete_tick is not None,
        "completion_time_s": None if complete_tick is None else round(complete_tick * cycle_s, 3),
        "stages": stages,
        "collisions": {"obstacle": int(obst), "inter_robot": int(inter)},
        "collision_unit": "control steps with at least one collision / G violation, on true states",
        "min_separation_m": None if math.isinf(minsep) else round(minsep, 4),
        "min_separation_uav_m": None if math.isinf(sepA) else round(sepA, 4),
        "min_separation_ugv_m": None if math.isinf(sepG) else round(sepG, 4),
        "mean_prediction_error_m": round(float(np.mean(pred_err)), 5) if pred_err else None,
        "mean_prediction_error_true_m":
            round(float(np.mean(pred_err_true)), 5) if pred_err_true else None,
        "mean_tracking_error_m": round(float(np.mean(track_err)), 5) if track_err else None,
        "safety_actions": None if lead_end is None else int(lead_end.get("safety_count", 0)),
        "tree_nodes": None if lead_end is None else int(lead_end.get("tree_nodes", 0)),
        "cycles": int(T),
        "k_final": None if lead_end is None else int(lead_end.get("k", 0)),
        "messages": int(msgs),
        "message_bytes": int(mbytes),
        "messages_dropped": int(dropped),
        "publishes_dropped": int(dropped_all),
        "messages_late": int(late),
        "messages_recovered": int(sum(p["recovered"] for p in per_robot.values())),
        "messages_rejected": dict(rejected),
        "fingerprint_mismatches": int(mism),
        "resyncs": int(resyncs),
        "agents_agree": len(final_fps) == 1,
        "tree_fingerprint": None if lead_end is None or "fp" not in lead_end
        else f"{int(lead_end['fp']):016x}",
        "fingerprint_disagreement_ticks": int(disagree),
        "control_steps": int(steps),
        "lead_robot": lead_id,
        "dead": [dead[k] for k in sorted(dead)],
        "per_robot": per_robot,
        "mean_cycle_ms": round(float(cyc.mean()), 3),
        "max_cycle_ms": round(float(cyc.max()), 3),
        "mean_expand_ms": None,
        "mean_plan_ms": None,
        "wall_time_s": None if wall_s is None else round(wall_s, 3),
    }
    snaps: list[dict[str, Any]] = []
    if lead_id is not None:
        snaps = read_snapshots(out / f"robot{lead_id}")
    if not snaps:
        for rid in order:
            snaps = read_snapshots(out / f"robot{rid}")
            if snaps:
                break
    return summary, log, snaps


def main(argv: list[str] | None = None) -> None:
    """``python -m mrptree.net.launch ...``: the ``mrptree launch`` command."""
    from mrptree.net.netcli import launch_main

    launch_main(argv)


if __name__ == "__main__":  # pragma: no cover
    main()
