"""The ``mrptree`` command line.

Scenario problems exit with code 2 and a message naming the file, the field and what is
allowed (no traceback). Heavy modules are imported inside the commands so that
``mrptree --help`` starts fast.
"""

from __future__ import annotations

import json
import sys
from enum import Enum
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    help="mrptree: decentralized MRPT planning and control for UAV/UGV teams.",
    pretty_exceptions_enable=False,
)
console = Console()
err = Console(stderr=True)


class Planners(str, Enum):
    auto = "auto"
    per_robot = "per-robot"
    shared = "shared"


def _load(scenario: str, **overrides):
    from mrptree.errors import ScenarioError
    from mrptree.scenario import load_scenario

    try:
        return load_scenario(scenario, **overrides)
    except ScenarioError as e:
        err.print(f"[bold red]error:[/] {e}", highlight=False, markup=True)
        raise typer.Exit(2) from None


def _progress(total_label: str):
    from rich.progress import (
        BarColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    return Progress(
        TextColumn(total_label),
        BarColumn(),
        TextColumn("{task.completed}/{task.total} cycles"),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
        console=err,
        transient=True,
        disable=not err.is_terminal,
    )


@app.command()
def scenarios() -> None:
    """List the scenarios bundled with mrptree."""
    from mrptree.scenario import bundled_scenarios, load_scenario

    for name, path in bundled_scenarios().items():
        sc = load_scenario(path)
        console.print(f"[bold]{name}[/]  {sc.description}  ({path})", highlight=False)


@app.command()
def check(
    scenario: Annotated[str, typer.Argument(help="bundled name or path to a .toml/.yaml")],
) -> None:
    """Validate a scenario and print a short description."""
    sc = _load(scenario)
    console.print(sc.describe(), highlight=False)
    from mrptree.team import Team

    for f in Team(sc).formation_fit():
        if not f["fits"]:
            console.print(
                f"[yellow]warning:[/] group {f['group']!r}: formation slots {f['spacing_m']:.2f} m "
                f"apart, but its pairs need {f['needed_m']:.2f} m (rho + pair margin, sized "
                "from position_sigma_m): every plan starts inside the pair margin",
                highlight=False,
            )
    from mrptree.mission import reachability

    for r in reachability(Team(sc)):
        if not r["reachable"]:
            console.print(
                f"[yellow]warning:[/] stage {r['stage']!r}: the goal cannot be reached through "
                f"the free space the planning margins leave ({100 * r['free_fraction']:.0f} % "
                "of the formation's centre grid is free)",
                highlight=False,
            )
    console.print("[green]ok[/]")


@app.command()
def simulate(
    scenario: Annotated[str, typer.Argument(help="bundled name or path")],
    out: Annotated[Path, typer.Option("--out", help="output directory")],
    seed: Annotated[int | None, typer.Option(help="override the scenario seed")] = None,
) -> None:
    """Run the simulator with a scripted reference (no planner): summary, log, top view."""
    sc = _load(scenario)
    from mrptree.runlog import save_run
    from mrptree.sim.scripted import run_scripted
    from mrptree.viz.plots import top_view

    res = run_scripted(sc, seed=seed)
    js, npz = save_run(out, res["summary"], res["log"], res["snapshots"])
    s = res["summary"]
    png = top_view(
        sc,
        res["log"],
        res["snapshots"][0],
        out / "top_view.png",
        f"{sc.name}: scripted reference, seed {s['seed']}",
        path_label="scripted reference path",
    )
    console.print(
        f"simulated {s['duration_s']} s: goal reached {s['goal_reached']}, collisions "
        f"{s['collisions']}, mean tracking error {s['mean_tracking_error_m']} m "
        f"-> {js}, {npz}, {png}",
        highlight=False,
    )


@app.command()
def run(
    scenario: Annotated[str, typer.Argument(help="bundled name or path")] = "sar_1uav_4ugv",
    out: Annotated[Path, typer.Option("--out", help="output directory")] = Path("runs/latest"),
    seed: Annotated[int | None, typer.Option(help="override the scenario seed")] = None,
    alpha: Annotated[float | None, typer.Option(help="correction gain of Eq. 21 (0 = off)")] = None,
    planners: Annotated[
        Planners,
        typer.Option(
            help="one planner per robot, one shared planner for the team, or auto: shared "
            "when every robot has the same sample budget (then both give the same run, "
            "tested over whole missions), else per-robot"
        ),
    ] = Planners.auto,
    noise: Annotated[str | None, typer.Option(help="noise profile: none, default, paper")] = None,
    max_duration: Annotated[float | None, typer.Option(help="stop after this many seconds")] = None,
    plots: Annotated[bool, typer.Option(help="write top_view.png and view_3d.png")] = True,
) -> None:
    """Run the whole mission with MRPT and write summary.json, run.npz and figures."""
    overrides = {"noise": {"profile": noise}} if noise else {}
    if alpha is not None and alpha < 0:
        err.print("[bold red]error:[/] --alpha must be >= 0")
        raise typer.Exit(2)
    sc = _load(scenario, **overrides)
    from mrptree.runlog import save_run
    from mrptree.sim.run import MissionRunner, shared_is_exact

    mode = planners.value
    if mode == "auto":
        mode = "shared" if shared_is_exact(sc) else "per-robot"
        err.print(
            f"planners: {mode} ("
            + (
                "a perfect in-memory network and equal budgets: one shared planner gives "
                "every robot's tree; --planners per-robot runs one Alg. 2 per robot)"
                if mode == "shared"
                else "the robots' sample budgets differ: one Alg. 2 per robot)"
            ),
            highlight=False,
        )
    runner = MissionRunner(sc, seed=seed, alpha=alpha, planners=mode, max_duration_s=max_duration)
    with _progress(f"{sc.name} ({mode})") as prog:
        task = prog.add_task("run", total=runner.max_ticks)
        res = runner.run(progress=lambda k, n: prog.update(task, completed=k))
    s = res.summary
    save_run(out, s.to_dict(), res.log, res.snapshots)
    if plots:
        from mrptree.viz.plots import top_view, view_3d

        title = (
            f"{sc.name}: {runner.team.nA} UAV + {runner.team.nG} UGV, seed {s.seed}, "
            f"alpha {s.alpha}, {'complete' if s.mission_complete else 'incomplete'} "
            f"at {s.completion_time_s or s.cycles * sc.timing.cycle_s:.1f} s"
        )
        top_view(sc, res.log, res.snapshots[-1], out / "top_view.png", title)
        view_3d(sc, res.log, out / "view_3d.png", title)
    console.print(one_line_result(s, str(out)), highlight=False)
    raise typer.Exit(0 if s.mission_complete else 1)


def one_line_result(s, where: str) -> str:
    """The line ``mrptree run`` and ``mrptree launch`` print at the end of a run."""
    stages = ", ".join(
        f"{st.name} {'not reached' if st.reached_at_s is None else f'{st.reached_at_s} s'}"
        for st in s.stages
    )
    status = (
        f"[green]mission complete[/] in {s.completion_time_s} s"
        if s.mission_complete
        else f"[red]mission NOT complete[/] ({s.end_reason} after {s.cycles} cycles)"
    )
    c = s.collisions
    return (
        f"{status} ({stages}); contacts {c.obstacle}, G violations {c.inter_robot}, "
        f"min separation {s.min_separation_m} m, safety actions {s.safety_actions}, "
        f"prediction error {s.mean_prediction_error_m} m, fingerprint mismatches "
        f"{s.network.fingerprint_mismatches} -> {where}"
    )


def _register_optional_commands() -> None:
    """Commands whose modules keep their heavy imports inside the functions."""
    from mrptree.experiments.cli import experiment
    from mrptree.net.netcli import agent, launch

    app.command(help="Reproduce the paper's experiments (Figs. 4-7) with a report.")(experiment)
    app.command(help="Run one robot as its own process over Zenoh.")(agent)
    app.command(help="Start one agent process per robot over Zenoh and record the run.")(launch)


@app.command()
def bench(
    quick: Annotated[
        bool, typer.Option(help="small sizes and short runs (about 2 minutes)")
    ] = False,
    out: Annotated[Path | None, typer.Option(help="write the results as JSON here")] = None,
) -> None:
    """Benchmark the compiled kernels, the planner and start-up (see the README)."""
    from mrptree.bench import main as bench_main

    bench_main(quick=quick, out=out)


_register_optional_commands()


def main() -> None:
    try:
        app()
    except KeyboardInterrupt:
        err.print("interrupted")
        sys.exit(130)


if __name__ == "__main__":
    main()


__all__ = ["app", "json", "main"]
