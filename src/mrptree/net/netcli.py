"""The ``mrptree agent`` and ``mrptree launch`` commands (typer command functions).

Register them on the main app with ``app.command()(agent)`` and ``app.command()(launch)``. Until
then they run as ``python -m mrptree.net.agent_proc ...`` (``agent``) and
``python -m mrptree.net.launch ...`` (``launch``). Top-level imports are light; the planner and
Zenoh load inside the commands.

Exit codes. ``agent``: 0 normal end (mission complete, max duration, or the team ended), 2 bad
scenario or options, 3 handshake timed out, 4 the launcher went away, 5 configuration mismatch
with a peer, 1 any other error (e.g. the listen port is taken), 130 interrupted.
``launch``: 0 mission complete, 1 the run ended without completing the mission (as ``mrptree
run``), 2 bad scenario or options, 3 an agent failed or the launch timed out, 130 interrupted.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated

import typer

__all__ = ["agent", "agent_main", "launch", "launch_main"]


def _err(msg: str) -> None:
    typer.echo(f"error: {msg}", err=True)


def _load(scenario: str, **overrides):
    from mrptree.errors import ScenarioError
    from mrptree.net.agent_proc import load_scenario_arg

    try:
        return load_scenario_arg(scenario, **overrides)
    except ScenarioError as e:
        _err(str(e))
        raise typer.Exit(2) from None


def agent(
    scenario: Annotated[str, typer.Argument(help="bundled name, .toml/.yaml path, or .json dump")],
    robot: Annotated[int, typer.Option("--robot", help="robot id (scenario index)")],
    out: Annotated[Path, typer.Option("--out", help="directory for this robot's log")],
    transport: Annotated[str, typer.Option("--transport", help="only 'zenoh'")] = "zenoh",
    lockstep: Annotated[bool, typer.Option(
        "--lockstep/--realtime",
        help="lockstep: wait for every peer each tick; realtime: 10 Hz on the wall clock")] = True,
    listen: Annotated[list[str] | None, typer.Option(
        "--listen", help="endpoint to listen on, e.g. tcp/0.0.0.0:7447 (repeatable)")] = None,
    connect: Annotated[list[str] | None, typer.Option(
        "--connect", help="peer endpoint to dial (repeatable)")] = None,
    key_file: Annotated[Path | None, typer.Option(
        "--key-file", help="team HMAC key file (default: $MRPTREE_TEAM_KEY)")] = None,
    no_key: Annotated[bool, typer.Option(
        "--no-key", help="run unauthenticated (every robot must)")] = False,
    seed: Annotated[int | None, typer.Option(help="override the scenario seed")] = None,
    alpha: Annotated[float | None, typer.Option(help="correction gain of Eq. 21")] = None,
    max_duration: Annotated[float | None, typer.Option(
        help="stop after this mission time, s")] = None,
    peer_timeout: Annotated[float, typer.Option(help="lockstep wait for a peer, s")] = 2.0,
    dead_after: Annotated[float, typer.Option(help="silence before a peer is removed, s")] = 1.0,
    handshake_timeout: Annotated[float, typer.Option(help="start-up handshake limit, s")] = 60.0,
    loss: Annotated[float, typer.Option(help="injected loss of own publishes, 0..1")] = 0.0,
    delay: Annotated[float, typer.Option(help="injected delay of own publishes, ms")] = 0.0,
    fault_seed: Annotated[int | None, typer.Option(help="seed of the fault injection")] = None,
    realtime_budget: Annotated[str, typer.Option(
        help="realtime expansion budget: 'time' or 'samples'")] = "time",
    exit_with_parent: Annotated[bool, typer.Option(
        "--exit-with-parent", hidden=True, help="stop when the parent process ends")] = False,
    verbose: Annotated[bool, typer.Option("--verbose", "-v", help="log to stderr")] = False,
) -> None:
    """Run one robot's agent (its body, planner and network) as this process."""
    import logging

    if transport != "zenoh":
        _err(f"--transport must be 'zenoh', got {transport!r}")
        raise typer.Exit(2)
    for name, v, ok in (("--loss", loss, 0.0 <= loss <= 1.0), ("--delay", delay, delay >= 0),
                        ("--peer-timeout", peer_timeout, peer_timeout > 0),
                        ("--dead-after", dead_after, dead_after > 0)):
        if not ok:
            _err(f"{name} {v} is out of range")
            raise typer.Exit(2)
    sc = _load(scenario)
    if not 0 <= robot < len(sc.robots):
        _err(f"--robot {robot}: the scenario has robots 0..{len(sc.robots) - 1}")
        raise typer.Exit(2)
    logging.basicConfig(level=logging.INFO if verbose else logging.WARNING,
                        format="%(asctime)s %(name)s %(levelname)s %(message)s", stream=sys.stderr)
    from mrptree.errors import MessageError
    from mrptree.net.agent_proc import fault_seed_for, make_transport, run_agent
    from mrptree.comm.messages import load_team_key

    key = None
    if not no_key:
        try:
            key = load_team_key(str(key_file) if key_file else None)
        except (MessageError, OSError) as e:
            _err(f"team key: {e}")
            raise typer.Exit(2) from None
        if key is None:
            typer.echo("warning: no team key ($MRPTREE_TEAM_KEY or --key-file): messages are "
                       "not authenticated", err=True)
    seed_eff = sc.seed if seed is None else seed
    try:
        tr = make_transport(sc.name, robot, listen=list(listen or []),
                            connect=list(connect or []), loss=loss, delay_s=delay / 1e3,
                            reliable=lockstep,
                            fault_seed=fault_seed_for(seed_eff, robot) if fault_seed is None
                            else fault_seed)
    except Exception as e:  # zenoh raises its own error types (port taken, bad endpoint)
        _err(f"cannot open the Zenoh session for robot {robot}: {e}")
        raise typer.Exit(1) from None
    try:
        res = run_agent(sc, robot, transport=tr, out_dir=out, lockstep=lockstep,
                        realtime=not lockstep, key=key, seed=seed, alpha=alpha,
                        peer_timeout_s=peer_timeout, dead_after_s=dead_after,
                        max_duration_s=max_duration, handshake_timeout_s=handshake_timeout,
                        realtime_budget=realtime_budget, exit_with_parent=exit_with_parent,
                        install_signal_handlers=True)
    except ValueError as e:
        _err(str(e))
        raise typer.Exit(2) from None
    typer.echo(f"robot {robot}: {res.reason} at tick {res.last_tick}"
               + (f"; peers declared dead {res.dead}" if res.dead else ""), err=True)
    raise typer.Exit(res.exit_code)


def launch(
    scenario: Annotated[str, typer.Argument(help="bundled name or path")] = "sar_1uav_4ugv",
    out: Annotated[Path, typer.Option("--out", help="output directory")] = Path("runs/launch"),
    transport: Annotated[str, typer.Option("--transport", help="only 'zenoh'")] = "zenoh",
    loss: Annotated[float, typer.Option(help="probability a publish is lost, 0..1")] = 0.0,
    delay: Annotated[float, typer.Option(help="delay added to every publish, ms")] = 0.0,
    kill: Annotated[list[str] | None, typer.Option(
        "--kill", help="ROBOT@SECONDS: kill that robot's process at that mission time "
                       "(robot id or name; repeatable)")] = None,
    lockstep: Annotated[bool, typer.Option("--lockstep/--realtime")] = True,
    seed: Annotated[int | None, typer.Option(help="override the scenario seed")] = None,
    alpha: Annotated[float | None, typer.Option(help="correction gain of Eq. 21")] = None,
    noise: Annotated[str | None, typer.Option(help="noise profile: none, default, paper")] = None,
    max_duration: Annotated[float | None, typer.Option(
        help="stop after this mission time, s")] = None,
    peer_timeout: Annotated[float | None, typer.Option(
        help="lockstep wait for a peer, s (default 2 + delay)")] = None,
    dead_after: Annotated[float, typer.Option(help="silence before a peer is removed, s")] = 1.0,
    timeout: Annotated[float | None, typer.Option(help="overall wall-clock limit, s")] = None,
    base_port: Annotated[int | None, typer.Option(
        help="robot i listens on BASE_PORT + i (default: free ports)")] = None,
    key: Annotated[bool, typer.Option("--key/--no-key", help="HMAC with a random team key")] = True,
    plots: Annotated[bool, typer.Option(help="write top_view.png and view_3d.png")] = True,
) -> None:
    """Run the mission with one OS process per robot over Zenoh; merge their logs."""
    if transport != "zenoh":
        _err(f"--transport must be 'zenoh', got {transport!r}")
        raise typer.Exit(2)
    sc = _load(scenario, **({"noise": {"profile": noise}} if noise else {}))
    from mrptree.net.launch import LaunchError, parse_kill
    from mrptree.net.launch import launch as _launch

    try:
        kills = [parse_kill(k, sc) for k in (kill or [])]
    except ValueError as e:
        _err(str(e))
        raise typer.Exit(2) from None
    try:
        s = _launch(sc, out_dir=out, transport=transport, loss=loss, delay_ms=delay, kill=kills,
                    lockstep=lockstep, key="auto" if key else None, base_port=base_port,
                    timeout_s=timeout, seed=seed, max_duration_s=max_duration,
                    peer_timeout_s=peer_timeout, dead_after_s=dead_after, alpha=alpha)
    except ValueError as e:
        _err(str(e))
        raise typer.Exit(2) from None
    except LaunchError as e:
        _err(f"launch failed: {e}")
        raise typer.Exit(3) from None
    except KeyboardInterrupt:
        _err("interrupted; every agent process was stopped")
        raise typer.Exit(130) from None
    if plots:
        _plots(sc, out, s)
    stages = ", ".join(f"{st['name']} {st['reached_at_s']} s" for st in s["stages"])
    dead = "; ".join(f"robot {d['robot']} ({d['name']}) declared dead at "
                     f"{d['removed_at_s']} s" for d in s["dead"])
    status = "mission complete" if s["mission_complete"] else "mission NOT complete"
    typer.echo(
        f"{status} in {s['completion_time_s']} s ({stages}); {s['processes']} processes, "
        f"collisions {s['collisions']}, min separation {s['min_separation_m']} m, "
        f"fingerprint mismatches {s['fingerprint_mismatches']}, disagreeing ticks "
        f"{s['fingerprint_disagreement_ticks']}, dropped {s['messages_dropped']}, late "
        f"{s['messages_late']}, rejected {sum(s['messages_rejected'].values())}"
        + (f"; {dead}" if dead else "") + f"; wall {s['wall_time_s']} s -> {out}"
    )
    raise typer.Exit(0 if s["mission_complete"] else 1)


def _plots(sc, out: Path, s: dict) -> None:
    try:
        from mrptree.runlog import load_run
        from mrptree.viz.plots import top_view, view_3d

        log, snaps = load_run(out / "run.npz")
        title = (f"{sc.name} (launch, {s['processes']} processes): seed {s['seed']}, "
                 f"{'complete' if s['mission_complete'] else 'incomplete'} at "
                 f"{s['completion_time_s'] or s['cycles'] * sc.timing.cycle_s:.1f} s")
        if snaps:
            top_view(sc, log, snaps[-1], out / "top_view.png", title)
        view_3d(sc, log, out / "view_3d.png", title)
    except Exception as e:  # figures are a convenience; the run itself succeeded
        typer.echo(f"warning: could not draw the figures: {e}", err=True)


def _single(cmd) -> typer.Typer:
    app = typer.Typer(add_completion=False, pretty_exceptions_enable=False)
    app.command()(cmd)
    return app


def agent_main(argv: list[str] | None = None) -> None:
    """Entry point of ``python -m mrptree.net.agent_proc``."""
    _single(agent)(args=argv, prog_name="mrptree agent")


def launch_main(argv: list[str] | None = None) -> None:
    """Entry point of ``python -m mrptree.net.launch``."""
    _single(launch)(args=argv, prog_name="mrptree launch")
