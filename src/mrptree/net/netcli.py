"""The ``mrptree agent`` and ``mrptree launch`` commands (typer command functions).

:mod:`mrptree.cli` registers them on the main app (``app.command()(agent)``,
``app.command()(launch)``); they run as ``python -m mrptree.cli agent ...`` and ``python -m
mrptree.cli launch ...`` (the launcher starts its agents that way). Top-level imports are light;
the planner and Zenoh load inside the commands.

Every agent option is an :class:`~mrptree.net.options.AgentOptions` field; ``mrptree agent``
has one flag per field (:meth:`AgentOptions.flag`), which is how the launcher hands its options
to the agents (:meth:`AgentOptions.to_argv`).

Exit codes. ``agent``: 0 normal end (mission complete, max duration, or the team ended), 2 bad
scenario or options, 3 handshake timed out, 4 the launcher went away, 5 configuration mismatch
with a peer, 1 any other error (e.g. the listen port is taken), 130 interrupted.
``launch``: 0 mission complete, 1 the run ended without completing the mission (as ``mrptree
run``), 2 bad scenario or options, 3 an agent failed or the launch timed out, 130 interrupted.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

if TYPE_CHECKING:  # pragma: no cover
    from mrptree.net.options import AgentOptions
    from mrptree.scenario import Scenario
    from mrptree.summary import RunSummary

__all__ = ["agent", "launch", "one_line"]


def _err(msg: str) -> None:
    typer.echo(f"error: {msg}", err=True)


def _load(scenario: str, **overrides: Any) -> Scenario:
    from mrptree.errors import ScenarioError
    from mrptree.scenario import load_scenario

    try:
        return load_scenario(scenario, **overrides)
    except ScenarioError as e:
        _err(str(e))
        raise typer.Exit(2) from None


def _options(**fields: Any) -> AgentOptions:
    from mrptree.errors import ConfigurationError
    from mrptree.net.options import AgentOptions

    try:
        return AgentOptions(**fields)
    except ConfigurationError as e:
        _err(str(e))
        raise typer.Exit(2) from None


def _team_key(key_file: Path | None, no_key: bool) -> bytes | None:
    from mrptree.comm.messages import load_team_key
    from mrptree.errors import MessageError

    if no_key:
        return None
    try:
        key = load_team_key(str(key_file) if key_file else None)
    except (MessageError, OSError) as e:
        _err(f"team key: {e}")
        raise typer.Exit(2) from None
    if key is None:
        typer.echo(
            "warning: no team key ($MRPTREE_TEAM_KEY or --key-file): messages are "
            "not authenticated",
            err=True,
        )
    return key


F = float | None


def agent(
    scenario: Annotated[str, typer.Argument(help="bundled name, .toml/.yaml path, or .json dump")],
    robot: Annotated[int, typer.Option("--robot", help="robot id (scenario index)")],
    out: Annotated[Path, typer.Option("--out", help="directory for this robot's log")],
    transport: Annotated[str, typer.Option("--transport", help="only 'zenoh'")] = "zenoh",
    lockstep: Annotated[
        bool,
        typer.Option(
            "--lockstep/--realtime",
            help="lockstep: wait for every peer each tick; realtime: 10 Hz on the wall clock",
        ),
    ] = True,
    listen: Annotated[
        list[str] | None,
        typer.Option("--listen", help="endpoint to listen on, e.g. tcp/0.0.0.0:7447 (repeatable)"),
    ] = None,
    connect: Annotated[
        list[str] | None, typer.Option("--connect", help="peer endpoint to dial (repeatable)")
    ] = None,
    key_file: Annotated[
        Path | None,
        typer.Option("--key-file", help="team HMAC key file (default: $MRPTREE_TEAM_KEY)"),
    ] = None,
    no_key: Annotated[
        bool, typer.Option("--no-key", help="run unauthenticated (every robot must)")
    ] = False,
    loss: Annotated[float, typer.Option(help="injected loss of own publishes, 0..1")] = 0.0,
    delay: Annotated[float, typer.Option(help="injected delay of own publishes, ms")] = 0.0,
    fault_seed: Annotated[int | None, typer.Option(help="seed of the fault injection")] = None,
    seed: Annotated[int | None, typer.Option(help="override the scenario seed")] = None,
    alpha: Annotated[F, typer.Option(help="correction gain of Eq. 21")] = None,
    max_duration: Annotated[F, typer.Option(help="stop after this mission time, s")] = None,
    peer_timeout: Annotated[float, typer.Option(help="lockstep wait for a peer, s")] = 2.0,
    behind_factor: Annotated[
        float, typer.Option(help="lockstep: wait for a peer heard last tick this many timeouts")
    ] = 1.5,
    alive_period: Annotated[float, typer.Option(help="liveness heartbeat period, s")] = 0.1,
    recover_from_heartbeats: Annotated[
        bool,
        typer.Option(
            "--recover-from-heartbeats/--no-recover-from-heartbeats",
            help="a liveness heartbeat stands in for a lost state message",
        ),
    ] = True,
    max_wait: Annotated[F, typer.Option(help="lockstep cap on waiting for a busy peer, s")] = None,
    dead_after: Annotated[float, typer.Option(help="silence before a peer is removed, s")] = 1.0,
    handshake_timeout: Annotated[float, typer.Option(help="start-up handshake limit, s")] = 60.0,
    handshake_period: Annotated[float, typer.Option(help="start-up heartbeat period, s")] = 0.05,
    start_delay: Annotated[float, typer.Option(help="realtime: start after the team, s")] = 1.0,
    realtime_budget: Annotated[
        str, typer.Option(help="realtime expansion budget: 'time' or 'samples'")
    ] = "time",
    realtime_grace: Annotated[
        float,
        typer.Option(help="realtime: take a tick's messages until this long after its start, s"),
    ] = 0.03,
    realtime_expand_frac: Annotated[
        float, typer.Option(help="realtime time budget: share of the cycle spent expanding")
    ] = 0.6,
    realtime_chunk: Annotated[int, typer.Option(help="realtime: samples per chunk")] = 5,
    realtime_max_samples: Annotated[
        int | None, typer.Option(help="realtime: most samples per cycle (default 4 x the budget)")
    ] = None,
    linger: Annotated[F, typer.Option(help="pause before closing the transport, s")] = None,
    exit_with_parent: Annotated[
        bool,
        typer.Option("--exit-with-parent", hidden=True, help="stop when the parent process ends"),
    ] = False,
    verbose: Annotated[bool, typer.Option("--verbose", "-v", help="log to stderr")] = False,
) -> None:
    """Run one robot's agent (its body, planner and network) as this process."""
    import logging

    if transport != "zenoh":
        _err(f"--transport must be 'zenoh', got {transport!r}")
        raise typer.Exit(2)
    for name, v, ok in (("--loss", loss, 0.0 <= loss <= 1.0), ("--delay", delay, delay >= 0)):
        if not ok:
            _err(f"{name} {v} is out of range")
            raise typer.Exit(2)
    opts = _options(
        mode="lockstep" if lockstep else "realtime",
        seed=seed,
        alpha=alpha,
        max_duration_s=max_duration,
        peer_timeout_s=peer_timeout,
        behind_factor=behind_factor,
        alive_period_s=alive_period,
        recover_from_heartbeats=recover_from_heartbeats,
        max_wait_s=max_wait,
        dead_after_s=dead_after,
        handshake_timeout_s=handshake_timeout,
        handshake_period_s=handshake_period,
        start_delay_s=start_delay,
        realtime_budget=realtime_budget,
        realtime_grace_s=realtime_grace,
        realtime_expand_frac=realtime_expand_frac,
        realtime_chunk=realtime_chunk,
        realtime_max_samples=realtime_max_samples,
        exit_with_parent=exit_with_parent,
        linger_s=linger,
    )
    sc = _load(scenario)
    if not 0 <= robot < len(sc.robots):
        _err(f"--robot {robot}: the scenario has robots 0..{len(sc.robots) - 1}")
        raise typer.Exit(2)
    logging.basicConfig(
        level=logging.INFO if verbose else logging.WARNING,
        format="%(asctime)s %(name)s %(levelname)s %(message)s",
        stream=sys.stderr,
    )
    key = _team_key(key_file, no_key)
    _run_agent(
        sc,
        robot,
        opts,
        key,
        out,
        listen=list(listen or []),
        connect=list(connect or []),
        loss=loss,
        delay_ms=delay,
        fault_seed=fault_seed,
    )


def _run_agent(
    sc: Scenario,
    robot: int,
    opts: AgentOptions,
    key: bytes | None,
    out: Path,
    *,
    listen: list[str],
    connect: list[str],
    loss: float,
    delay_ms: float,
    fault_seed: int | None,
) -> None:
    from mrptree.net.agent_proc import fault_seed_for, make_transport, run_agent

    seed_eff = sc.seed if opts.seed is None else opts.seed
    try:
        tr = make_transport(
            sc.name,
            robot,
            listen=listen,
            connect=connect,
            loss=loss,
            delay_s=delay_ms / 1e3,
            reliable=opts.lockstep,
            fault_seed=fault_seed_for(seed_eff, robot) if fault_seed is None else fault_seed,
        )
    except Exception as e:  # zenoh raises its own error types (port taken, bad endpoint)
        _err(f"cannot open the Zenoh session for robot {robot}: {e}")
        raise typer.Exit(1) from None
    try:
        res = run_agent(
            sc,
            robot,
            transport=tr,
            out_dir=out,
            options=opts,
            key=key,
            install_signal_handlers=True,
        )
    except ValueError as e:
        _err(str(e))
        raise typer.Exit(2) from None
    typer.echo(
        f"robot {robot}: {res.reason} at tick {res.last_tick}"
        + (f"; peers declared dead {res.dead}" if res.dead else ""),
        err=True,
    )
    raise typer.Exit(res.exit_code)


def one_line(s: RunSummary, out: Path) -> str:
    """The line ``mrptree launch`` prints at the end (plain text, no markup)."""
    assert s.launch is not None
    stages = ", ".join(
        f"{st.name} {'not reached' if st.reached_at_s is None else f'{st.reached_at_s} s'}"
        for st in s.stages
    )
    dead = "; ".join(
        f"robot {d['robot']} ({d['name']}) declared dead at {d['removed_at_s']} s"
        for d in s.launch.dead
    )
    status = (
        f"mission complete in {s.completion_time_s} s"
        if s.mission_complete
        else f"mission NOT complete ({s.end_reason} after {s.cycles} cycles)"
    )
    net, c = s.network, s.collisions
    return (
        f"{status} ({stages}); {s.launch.processes} processes, contacts {c.obstacle}, "
        f"G violations {c.inter_robot}, min separation {s.min_separation_m} m, fingerprint "
        f"mismatches {net.fingerprint_mismatches}, disagreeing ticks "
        f"{net.fingerprint_disagreement_ticks}, dropped {net.messages_dropped}, late "
        f"{net.messages_late}, rejected {sum(net.messages_rejected.values())}"
        + (f"; {dead}" if dead else "")
        + f"; wall {s.wall_time_s} s -> {out}"
    )


def launch(
    scenario: Annotated[str, typer.Argument(help="bundled name or path")] = "sar_1uav_4ugv",
    out: Annotated[Path, typer.Option("--out", help="output directory")] = Path("runs/launch"),
    transport: Annotated[str, typer.Option("--transport", help="only 'zenoh'")] = "zenoh",
    loss: Annotated[float, typer.Option(help="probability a publish is lost, 0..1")] = 0.0,
    delay: Annotated[float, typer.Option(help="delay added to every publish, ms")] = 0.0,
    kill: Annotated[
        list[str] | None,
        typer.Option(
            "--kill",
            help="ROBOT@SECONDS: kill that robot's process at that mission time "
            "(robot id or name; repeatable)",
        ),
    ] = None,
    lockstep: Annotated[bool, typer.Option("--lockstep/--realtime")] = True,
    seed: Annotated[int | None, typer.Option(help="override the scenario seed")] = None,
    alpha: Annotated[F, typer.Option(help="correction gain of Eq. 21")] = None,
    noise: Annotated[str | None, typer.Option(help="noise profile: none, default, paper")] = None,
    max_duration: Annotated[F, typer.Option(help="stop after this mission time, s")] = None,
    peer_timeout: Annotated[
        F, typer.Option(help="lockstep wait for a peer, s (default 2 + delay)")
    ] = None,
    dead_after: Annotated[float, typer.Option(help="silence before a peer is removed, s")] = 1.0,
    realtime_budget: Annotated[
        str | None,
        typer.Option(help="realtime expansion budget: 'time' or 'samples' (default: by CPU count)"),
    ] = None,
    timeout: Annotated[F, typer.Option(help="overall wall-clock limit, s")] = None,
    base_port: Annotated[
        int | None, typer.Option(help="robot i listens on BASE_PORT + i (default: free ports)")
    ] = None,
    key: Annotated[bool, typer.Option("--key/--no-key", help="HMAC with a random team key")] = True,
    plots: Annotated[bool, typer.Option(help="write top_view.png and view_3d.png")] = True,
) -> None:
    """Run the mission with one OS process per robot over Zenoh; merge their logs."""
    from mrptree.errors import ConfigurationError

    if transport != "zenoh":
        _err(f"--transport must be 'zenoh', got {transport!r}")
        raise typer.Exit(2)
    sc = _load(scenario, **({"noise": {"profile": noise}} if noise else {}))
    from mrptree.net.launch import LaunchError, launch_options, parse_kill
    from mrptree.net.launch import launch as _launch

    try:
        kills = [parse_kill(k, sc) for k in (kill or [])]
        opts = launch_options(
            len(sc.robots),
            delay_ms=delay,
            lockstep=lockstep,
            seed=seed,
            alpha=alpha,
            max_duration_s=max_duration,
            peer_timeout_s=peer_timeout,
            dead_after_s=dead_after,
            realtime_budget=realtime_budget,
        )
        s = _launch(
            sc,
            out_dir=out,
            options=opts,
            transport=transport,
            loss=loss,
            delay_ms=delay,
            kill=kills,
            key="auto" if key else None,
            base_port=base_port,
            timeout_s=timeout,
        )
    except ConfigurationError as e:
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
    typer.echo(one_line(s, out))
    raise typer.Exit(0 if s.mission_complete else 1)


def _plots(sc: Scenario, out: Path, s: RunSummary) -> None:
    try:
        from mrptree.runlog import load_run
        from mrptree.viz.plots import top_view, view_3d

        log, snaps = load_run(out / "run.npz")
        n = s.launch.processes if s.launch is not None else len(sc.robots)
        title = (
            f"{sc.name} (launch, {n} processes): seed {s.seed}, "
            f"{'complete' if s.mission_complete else 'incomplete'} at "
            f"{s.completion_time_s or s.cycles * sc.timing.cycle_s:.1f} s"
        )
        if snaps:
            top_view(sc, log, snaps[-1], out / "top_view.png", title)
        view_3d(sc, log, out / "view_3d.png", title)
    except Exception as e:  # figures are a convenience; the run itself succeeded
        typer.echo(f"warning: could not draw the figures: {e}", err=True)
