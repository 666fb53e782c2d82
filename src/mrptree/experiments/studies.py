"""The studies of the paper's Sec. 5.4: Figs. 4-7, and ``all``.

Every study plans its trials (unique ids that carry every setting that changes the
result, so a rerun with other settings never reuses stale rows), runs the missing ones
(:func:`mrptree.experiments.engine.run_trials`), then recomputes everything from the
data file ``trials.jsonl`` and writes its figures and ``report.md``. Rerunning a
finished study only rewrites the figures and the report.
"""

from __future__ import annotations

import json
import math
import os
import platform
from collections.abc import Callable
from concurrent.futures import Executor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mrptree.experiments.engine import (
    DATA_FILE,
    ERROR_FILE,
    ExperimentError,
    RunStats,
    Trial,
    done_rows,
    open_errors,
    run_trials,
)
from mrptree.experiments.stats import (
    QUAD_GAIN_MAX,
    bootstrap_mean_ci,
    linear_suffices,
    mean_std,
    pct_improvement,
    polyfit_r2,
    proportion_ci,
    wilcoxon_p,
)

# -- the paper's numbers (Sec. 5.4) --------------------------------------------------------
PAPER_FIG4: dict[str, float] = {"first_goal_s": 16.5, "second_goal_s": 87.0, "complete_s": 110.8}
PAPER_FIG6: dict[str, Any] = {"trials": 40, "sizes": (2, 10, 20, 50, 100, 150, 200)}
PAPER_FIG7: dict[str, Any] = {
    "pairs": 200,
    "error_improvement_pct": 25.0,
    "error_improved_frac": 0.95,
    "time_improvement_pct": 7.0,
    "time_improved_frac": 0.98,
}
PAPER_PLATFORM = "Matlab R2014a on a Core i5 notebook (4 GB)"

CORRECTION_ALPHA = 0.1
"""alpha of the runs *with* correction (the paper's value); the others use 0."""
CORRECTION_CAP_S = 150.0
"""Default mission time limit of the correction study (paper's mission: 110.8 s)."""
CORRECTION_TARGET_S = 1800.0
"""Wall-time target of ``correction --trials 200`` on 2 workers."""
TIMING_CYCLES = 30
TIMING_WARMUP = 2
"""Cycles dropped at the start of every timing trial."""
TIMING_BUDGET = 20
PANEL_SNAPSHOT_S = 1.0


@dataclass
class StudyOptions:
    trials: int | None = None
    seed: int | None = None
    max_duration_s: float | None = None
    noise: str | None = None
    sizes: list[int] | None = None
    cycles: int | None = None
    budget: int | None = None
    jobs: int | None = None
    executor: str = "local"
    world: str = "sar"
    scenario: str | None = None
    """Override the scenario of figure4/figure5/correction/noise (bundled name or path)."""
    levels: list[float] | None = None
    """noise: position-error levels (m)."""
    alphas: list[float] | None = None
    """noise: correction gains to run."""
    quick: bool = False
    """noise, robustness: the CI-sized study (one level or scenario, one seed, short
    missions)."""
    z: float | None = None
    """noise: the planner's margin_z (None: the scenario's)."""
    level: float | None = None
    """correction: the position-error level (m; None: the scenario's noise)."""
    margins: str = "sized"
    """correction at ``level``: ``fixed`` or ``sized`` margins."""
    families: list[str] | None = None
    """robustness: the scenario families (None: every family)."""
    per_family: int | None = None
    """robustness: scenarios per family (None: 10)."""
    seeds: list[int] | None = None
    """robustness: the seeds every scenario runs with (None: 1, 2, 3)."""
    run_infeasible: bool = True
    """robustness: also run each infeasible scenario once, with a short cap."""
    losses: list[float] | None = None
    """faults: loss probabilities (None: 0, 0.1, 0.2, 0.4)."""
    delays: list[float] | None = None
    """faults: publish delays, ms (None: 0, 100, 200)."""
    modes: list[str] | None = None
    """faults: lockstep and/or realtime (None: both)."""


@dataclass
class StudyResult:
    name: str
    out: Path
    report: Path
    numbers: dict[str, Any] = field(default_factory=dict)
    stats: RunStats | None = None
    errors: list[dict[str, Any]] = field(default_factory=list)
    figures: list[Path] = field(default_factory=list)


# -- formatting ----------------------------------------------------------------------------
def fmt(x: float | None, nd: int = 1) -> str:
    return "—" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{x:.{nd}f}"


def fmt_ms(m: float | None, s: float | None, n: int, total: int | None = None, nd: int = 1) -> str:
    if m is None:
        return f"— (0/{total})" if total is not None else "—"
    cnt = f" ({n}/{total})" if total is not None else ""
    return f"{m:.{nd}f} ± {s:.{nd}f}{cnt}"


def pct(k: int, n: int) -> str:
    return "—" if n == 0 else f"{100.0 * k / n:.1f} % ({k}/{n})"


def _table(header: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


def _errors_md(errs: list[dict[str, Any]]) -> str:
    if not errs:
        return ""
    lines = [
        f"\n## Failed trials ({len(errs)})\n",
        f"These trials raised in their worker; the traceback is in `{ERROR_FILE}`. They "
        "are retried on the next run and are left out of every number above.\n",
    ]
    for e in errs[:20]:
        lines.append(f"- `{e['trial']}`: {e.get('type')}: {e.get('message')}")
    if len(errs) > 20:
        lines.append(f"- ... and {len(errs) - 20} more")
    return "\n".join(lines) + "\n"


def _machine() -> str:
    cpu = platform.processor() or platform.machine()
    return f"{cpu}, {os.cpu_count()} CPU(s), Python {platform.python_version()}"


def _load(name: str, noise: str | None):
    from mrptree.errors import ScenarioError
    from mrptree.scenario import load_scenario

    try:
        return load_scenario(name, **({"noise": {"profile": noise}} if noise else {}))
    except ScenarioError as e:
        raise ExperimentError(str(e)) from None


def _subplots(nrows: int = 1, ncols: int = 1, *, figsize: tuple[float, float]) -> Any:
    """``(figure, axes)`` like ``pyplot.subplots``, without pyplot (no backend selected)."""
    from mrptree.viz.plots import new_figure

    fig = new_figure(figsize=figsize)
    return fig, fig.subplots(nrows, ncols)


def _stage_time(row: dict[str, Any], i: int, key: str) -> float | None:
    st = row["result"].get("stages") or []
    return st[i].get(key) if i < len(st) else None


# ==========================================================================================
# Figures 4 and 5
# ==========================================================================================
FIGURES: dict[str, dict[str, Any]] = {
    "figure4": {"scenario": "sar_1uav_4ugv", "layout": "fig4", "ncols": 3, "paper": PAPER_FIG4},
    "figure5": {"scenario": "sar_8uav_16ugv", "layout": "fig5", "ncols": 2, "paper": None},
}

FIG_QUANTITIES = (
    # key, label, paper key, how to read it from a row
    (
        "tree1",
        "tree reaches the first goal (search) (s)",
        "first_goal_s",
        lambda r: _stage_time(r, 0, "tree_reached_at_s"),
    ),
    (
        "stage1",
        "first goal reached: search stage complete, rescue begins (s)",
        "first_goal_s",
        lambda r: _stage_time(r, 0, "reached_at_s"),
    ),
    (
        "tree2",
        "tree reaches the second goal (rescue) (s)",
        "second_goal_s",
        lambda r: _stage_time(r, 1, "tree_reached_at_s"),
    ),
    (
        "complete",
        "mission complete (s)",
        "complete_s",
        lambda r: r["result"].get("completion_time_s"),
    ),
)


def figure_trials(name: str, opts: StudyOptions) -> tuple[Any, list[Trial], dict[str, Any]]:
    spec = FIGURES[name]
    scen = opts.scenario or spec["scenario"]
    sc = _load(scen, opts.noise)
    seed0 = sc.seed if opts.seed is None else int(opts.seed)
    n = opts.trials or 1
    cap = float(opts.max_duration_s or sc.timing.max_duration_s)
    noise = opts.noise or sc.noise.profile
    budget = int(opts.budget or sc.planner.samples_per_cycle)
    trials = []
    for i in range(n):
        seed = seed0 + i
        trials.append(
            Trial(
                id=f"{name}|{sc.name}|seed={seed}|cap={cap:g}|noise={noise}|budget={budget}",
                fn="mission_trial",
                params={
                    "scenario": scen,
                    "seed": seed,
                    "alpha": None,
                    "max_duration_s": cap,
                    "noise": opts.noise,
                    "budget": budget,
                    "panels": spec["layout"] if i == 0 else None,
                    "snapshot_every_s": PANEL_SNAPSHOT_S,
                },
            )
        )
    meta = {
        "scenario": sc.name,
        "seed0": seed0,
        "trials": n,
        "cap_s": cap,
        "noise": noise,
        "budget": budget,
    }
    return sc, trials, meta


def _panel_dir(out: Path, seed: int) -> Path:
    return out / f"panel_run_seed{seed}"


def _panel_ok(out: Path, trial: Trial) -> bool:
    """The saved panel run exists and was made by ``trial`` (same settings)."""
    d = _panel_dir(out, trial.params["seed"])
    try:
        saved = json.loads((d / "summary.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return False
    return saved.get("trial") == trial.id and (d / "run.npz").exists()


def run_figure(name: str, opts: StudyOptions, out: Path, executor: Executor) -> StudyResult:
    sc, trials, meta = figure_trials(name, opts)

    def on_result(t: Trial, result: dict[str, Any]) -> dict[str, Any]:
        art = result.pop("_artifacts", None)
        if art is not None:
            from mrptree.runlog import save_run

            save_run(
                _panel_dir(out, t.params["seed"]),
                {"scenario": result["scenario"], "trial": t.id, **result},
                art["log"],
                art["snapshots"],
            )
        return result

    def is_done(t: Trial, row: dict[str, Any]) -> bool:
        if not t.params.get("panels"):
            return True
        return "panels" in row["result"] and _panel_ok(out, t)

    stats = run_trials(name, trials, out, executor, on_result=on_result, is_done=is_done)
    res = analyse_figure(name, out, sc, trials, meta, opts)
    res.stats = stats
    return res


def analyse_figure(
    name: str, out: Path, sc: Any, trials: list[Trial], meta: dict[str, Any], opts: StudyOptions
) -> StudyResult:
    spec = FIGURES[name]
    paper = spec["paper"]
    rows_by = done_rows(out, trials)
    rows = [rows_by[t.id] for t in trials if t.id in rows_by]
    errs = open_errors(out, trials)
    n_uav = sum(r.type == "uav" for r in sc.robots)
    n_ugv = len(sc.robots) - n_uav
    N = len(trials)
    seed0 = meta["seed0"]
    first = rows_by.get(trials[0].id)
    res = StudyResult(name, out, out / "report.md")
    team = f"{n_uav} UAV{'s' if n_uav > 1 else ''} + {n_ugv} UGVs"
    title = (
        f"{sc.name}: {team}, seed {seed0}, {len(rows)}/{N} trial(s), noise "
        f"{meta['noise']}, shared planner"
    )
    # panels
    panel_png = out / f"{name}_panels.png"
    npz = _panel_dir(out, seed0) / "run.npz"
    if first is not None and _panel_ok(out, trials[0]):
        from mrptree.runlog import load_run
        from mrptree.viz.plots import panels

        log, snaps = load_run(npz)
        panels(
            sc, log, snaps, panel_png, f"Fig. {name[-1]} (mrptree): {title}", ncols=spec["ncols"]
        )
        res.figures.append(panel_png)
    # per-trial quantities
    values: dict[str, list[float | None]] = {
        k: [f(r) for r in rows] for k, _, _, f in FIG_QUANTITIES
    }
    seeds = [r["params"]["seed"] for r in rows]
    # stage-time figure
    fig, ax = _subplots(figsize=(7.5, 4.2))
    markers = {"tree1": "v", "stage1": "o", "tree2": "^", "complete": "s"}
    colors = {
        "tree1": "tab:orange",
        "stage1": "tab:red",
        "tree2": "tab:purple",
        "complete": "tab:blue",
    }
    for key, label, pkey, _ in FIG_QUANTITIES:
        xs = [s for s, v in zip(seeds, values[key], strict=True) if v is not None]
        ys = [v for v in values[key] if v is not None]
        ax.plot(xs, ys, markers[key], color=colors[key], label=f"mrptree: {label}", ms=6)
        if paper is not None and key != "tree1":
            ax.axhline(
                paper[pkey],
                color=colors[key],
                ls="--",
                lw=1,
                label=f"paper: {label.split(':')[0].split(' (')[0]} {paper[pkey]} s",
            )
    ax.axhline(meta["cap_s"], color="k", ls=":", lw=1, label=f"time limit {meta['cap_s']:g} s")
    ax.set_xlabel("seed")
    ax.set_ylabel("time from mission start (s)")
    ax.set_title(f"Stage times: {title}", fontsize=8)
    ax.legend(fontsize=6, loc="center left", bbox_to_anchor=(1.0, 0.5))
    fig.tight_layout()
    times_png = out / f"{name}_stage_times.png"
    fig.savefig(times_png, dpi=110)
    res.figures.append(times_png)
    # numbers
    nums: dict[str, Any] = {"trials_planned": N, "trials_done": len(rows), "failed": len(errs)}
    for key, *_ in FIG_QUANTITIES:
        m, s, k = mean_std(values[key])
        nums[key] = {
            "seed0": values[key][0] if first is not None and rows[0] is first else None,
            "mean": m,
            "std": s,
            "n": k,
        }
    ncomp = sum(bool(r["result"]["mission_complete"]) for r in rows)
    nums["complete"]["count"] = ncomp
    res.numbers = nums
    # report
    r0 = first["result"] if first is not None else None
    lines = [f"# {name}: paper Fig. {name[-1]} — {team} ({sc.name})", ""]
    lines.append(
        f"Settings: {N} trial(s), seeds {seed0}..{seed0 + N - 1} (panels: seed {seed0}); "
        "one shared "
        f"planner for the team (equivalent to one planner per robot); noise profile "
        f"`{meta['noise']}`; time limit {meta['cap_s']:g} s; cycle {sc.timing.cycle_s} s, "
        f"{meta['budget']} samples per cycle, heuristic `{sc.planner.heuristic}`. "
        f"Raw data: `{DATA_FILE}` ({len(rows)} row(s) for these settings); every number below "
        f"is computed from it."
    )
    lines.append("")
    if panel_png in res.figures:
        lines += [f"![panels]({panel_png.name})", ""]
        if r0 is not None and r0.get("panels"):
            lines.append(
                "Panels (label, time, source snapshot): "
                + "; ".join(
                    f"({chr(97 + i)}) {p['label']} at {p['t_s']:.1f} s"
                    for i, p in enumerate(r0["panels"])
                )
            )
            lines.append("")
    lines += [f"![stage times]({times_png.name})", "", "## Paper vs mrptree", ""]
    hdr = ["quantity", "paper", f"mrptree, seed {seed0}", f"mrptree, {N} seed(s): mean ± std (n/N)"]
    trows = []
    for key, label, pkey, _ in FIG_QUANTITIES:
        pv = (
            "—"
            if paper is None
            else (f"{paper[pkey]:.1f}" if key != "tree1" else f"{paper[pkey]:.1f} (same event)")
        )
        v0 = nums[key]["seed0"]
        trows.append(
            [label, pv, fmt(v0), fmt_ms(nums[key]["mean"], nums[key]["std"], nums[key]["n"], N)]
        )
    trows.append(
        [
            "missions complete",
            "1/1" if paper else "1/1 (no time given)",
            ("yes" if r0["mission_complete"] else "no") if r0 else "—",
            f"{ncomp}/{len(rows)}",
        ]
    )
    for label, f, nd in (
        ("obstacle collision steps", lambda r: r["result"]["collisions"]["obstacle"], 0),
        ("inter-robot violation steps", lambda r: r["result"]["collisions"]["inter_robot"], 0),
        ("safety actions (stop commands)", lambda r: r["result"]["safety_actions"], 0),
        ("min separation, same type (m)", lambda r: r["result"]["min_separation_m"], 2),
        ("mean prediction error ‖x̂ − x̃‖ (m)", lambda r: r["result"]["mean_prediction_error_m"], 3),
        ("mean Alg. 2 iteration (ms)", lambda r: r["result"]["mean_cycle_ms"], 2),
        ("wall time of one mission (s)", lambda r: r["wall_s"], 1),
    ):
        vals = [f(r) for r in rows]
        m, s, k = mean_std(vals)
        paper_v = "0 (none reported)" if "collision" in label or "violation" in label else "—"
        trows.append(
            [
                label,
                paper_v,
                fmt(f(first), nd) if first is not None and f(first) is not None else "—",
                fmt_ms(m, s, k, len(rows), nd),
            ]
        )
    lines += [_table(hdr, trows), ""]
    lines += ["## Where and why we differ", ""]
    lines += _figure_discussion(name, nums, meta, sc, paper, len(rows))
    lines.append(_errors_md(errs))
    res.report.write_text("\n".join(lines) + "\n", encoding="utf-8")
    res.errors = errs
    return res


def _figure_discussion(
    name: str,
    nums: dict[str, Any],
    meta: dict[str, Any],
    sc: Any,
    paper: dict[str, float] | None,
    n_rows: int,
) -> list[str]:
    out = []
    t1 = nums["tree1"]["mean"]
    if t1 is not None and t1 <= 0.05:
        out.append(
            f"- **First goal.** mrptree's tree already reaches the search goal at t = {t1:.1f} s: "
            f"the {sc.planner.initial_samples} samples expanded before the robots move cover it. "
            "The paper's 16.5 s is when its mission switched from search to rescue; our matching "
            "event is the second row (every UAV inside the goal region, the stage switches)."
        )
    if paper is not None:
        for key, pkey, what in (
            ("stage1", "first_goal_s", "search stage"),
            ("tree2", "second_goal_s", "tree reaching the base"),
            ("complete", "complete_s", "mission"),
        ):
            m = nums[key]["mean"]
            if m is None:
                out.append(
                    f"- **{what.capitalize()}**: not reached in any trial within "
                    f"{meta['cap_s']:g} s (paper: {paper[pkey]} s)."
                )
                continue
            d = 100.0 * (m - paper[pkey]) / paper[pkey]
            out.append(
                f"- **{what.capitalize()}**: {m:.1f} s on average vs the paper's "
                f"{paper[pkey]} s ({d:+.0f} %), over {nums[key]['n']}/{n_rows} trial(s) "
                "that reached it."
            )
    inc = n_rows - nums["complete"]["count"]
    if inc:
        out.append(
            f"- **Incomplete missions**: {inc}/{n_rows} did not finish within "
            f"{meta['cap_s']:g} s; they count as incomplete, not as the time limit, and "
            "their stage times are left out of the means above."
        )
    noise = sc.noise.resolved()
    out.append(
        f"- **Noise.** Profile `{meta['noise']}`: position random walk "
        f"{noise['position_walk_std_m']} m, attitude {noise['attitude_std_rad']} rad, rate "
        f"{noise['rate_std_rad_s']} rad/s, wind {list(noise['wind_m_s'])} m/s. The paper's walk "
        "is about 5 m (profile `paper`); `default` keeps its IMU noise and wind with an "
        "RTK-GPS-class position error."
    )
    out.append(
        "- **Models and controllers.** Our quadrotor and car models, their gains and the "
        "formation speeds (UAV centre 1.5 m/s, UGV centre 0.8 m/s in the bundled scenarios) are "
        "our own choices; the paper does not give all of its parameters. Its obstacle layout is "
        "only shown in a figure, ours is an approximation of it."
    )
    out.append(
        f"- **Planner.** Cost-to-go heuristic `{sc.planner.heuristic}` (the paper: Euclidean), "
        f"{meta['budget']} samples per 0.1 s cycle (the paper's budget is whatever "
        "fitted its Matlab loop), lazy check, safety action = stop."
    )
    return out


# ==========================================================================================
# Figure 6: timing
# ==========================================================================================
def timing_trials(opts: StudyOptions) -> tuple[list[Trial], dict[str, Any]]:
    sizes = sorted(set(opts.sizes or PAPER_FIG6["sizes"]))
    if min(sizes) < 2:
        raise ExperimentError("team sizes must be >= 2 (one UAV and one UGV at least)")
    n = int(opts.trials or PAPER_FIG6["trials"])
    cycles = int(opts.cycles or TIMING_CYCLES)
    if cycles <= TIMING_WARMUP:
        raise ExperimentError(f"--cycles must exceed the {TIMING_WARMUP} warm-up cycles")
    budget = int(opts.budget or TIMING_BUDGET)
    seed0 = 0 if opts.seed is None else int(opts.seed)
    noise = opts.noise or "default"
    world = opts.world
    trials = []
    for size in sorted(sizes, reverse=True):  # biggest first: better packing on the workers
        for j in range(n):
            for stage in ("search", "rescue"):
                trials.append(
                    Trial(
                        id=f"timing|n={size}|stage={stage}|seed={seed0 + j}|cycles={cycles}|"
                        f"budget={budget}|world={world}|noise={noise}",
                        fn="timing_trial",
                        params={
                            "n": size,
                            "stage": stage,
                            "seed": seed0 + j,
                            "cycles": cycles,
                            "budget": budget,
                            "world": world,
                            "noise": noise,
                        },
                    )
                )
    meta = {
        "sizes": sizes,
        "trials": n,
        "cycles": cycles,
        "budget": budget,
        "seed0": seed0,
        "noise": noise,
        "world": world,
    }
    return trials, meta


def run_timing(opts: StudyOptions, out: Path, executor: Executor) -> StudyResult:
    try:
        import mrptree.teamgen  # noqa: F401
    except ImportError as e:
        raise ExperimentError(
            "the timing study needs mrptree.teamgen.team_scenario(n_robots, seed=, world=) "
            f"(half UAVs, half UGVs): {e}"
        ) from None
    trials, meta = timing_trials(opts)
    stats = run_trials("timing", trials, out, executor)
    res = analyse_timing(out, trials, meta, opts)
    res.stats = stats
    return res


def timing_table(out: Path, trials: list[Trial]) -> dict[str, dict[int, dict[str, Any]]]:
    """Per stage and team size: pooled cycle times (after warm-up) and per-trial means."""
    rows = done_rows(out, trials)
    table: dict[str, dict[int, dict[str, Any]]] = {"search": {}, "rescue": {}}
    for t in trials:
        r = rows.get(t.id)
        if r is None:
            continue
        res = r["result"]
        cyc = res["cycle_ms"][TIMING_WARMUP:]
        if not cyc:
            continue
        cell = table[res["stage"]].setdefault(
            int(res["n"]),
            {
                "pooled": [],
                "trial_means": [],
                "n_uav": res["n_uav"],
                "n_ugv": res["n_ugv"],
                "robots_in_tree": res["robots_in_tree"],
            },
        )
        cell["pooled"].extend(cyc)
        cell["trial_means"].append(float(np.mean(cyc)))
    for st in table.values():
        for cell in st.values():
            p = np.asarray(cell["pooled"], dtype=float)
            cell["mean"] = float(p.mean())
            cell["std"] = float(p.std(ddof=1)) if p.size > 1 else 0.0
            cell["trials"] = len(cell["trial_means"])
    return table


def timing_fits(table: dict[str, dict[int, dict[str, Any]]]) -> dict[str, dict[str, Any]]:
    fits = {}
    for stage, cells in table.items():
        xs = [n for n, c in sorted(cells.items()) for _ in c["trial_means"]]
        ys = [m for _, c in sorted(cells.items()) for m in c["trial_means"]]
        lin = polyfit_r2(xs, ys, 1)
        quad = polyfit_r2(xs, ys, 2)
        share = None
        if quad is not None:
            top = float(max(xs))
            total = float(quad(np.array([top]))[0])
            share = 100.0 * quad.coef[0] * top * top / total if total else None
        fits[stage] = {
            "linear": lin,
            "quadratic": quad,
            "linear_suffices": linear_suffices(lin, quad),
            "points": len(xs),
            "quad_share_pct": share,
        }
    return fits


def analyse_timing(
    out: Path, trials: list[Trial], meta: dict[str, Any], opts: StudyOptions
) -> StudyResult:
    table = timing_table(out, trials)
    fits = timing_fits(table)
    errs = open_errors(out, trials)
    res = StudyResult("timing", out, out / "report.md", errors=errs)
    jobs = opts.jobs or os.cpu_count()
    done = sum(c["trials"] for st in table.values() for c in st.values())
    title = (
        f"Fig. 6 (mrptree): Alg. 2 iteration time, sizes {meta['sizes'][0]}-{meta['sizes'][-1]} "
        f"robots (half UAVs), {meta['trials']} trials/size, seeds {meta['seed0']}.., "
        f"{meta['budget']} samples/cycle, {meta['cycles']} cycles/stage, {jobs} job(s)"
    )
    fig, axes = _subplots(1, 2, figsize=(11, 4.4))
    for ax, stage, col, tag in (
        (axes[0], "search", "tab:red", "(a) search stage: UAVs only"),
        (axes[1], "rescue", "tab:blue", "(b) rescue stage: UAVs + UGVs"),
    ):
        cells = table[stage]
        ns = sorted(cells)
        if ns:
            ax.errorbar(
                ns,
                [cells[n]["mean"] for n in ns],
                yerr=[cells[n]["std"] for n in ns],
                fmt="o-",
                color=col,
                capsize=3,
                label="mean ± std of all iterations",
            )
            xx = np.linspace(0, max(ns), 200)
            f = fits[stage]
            if f["linear"] is not None:
                ax.plot(
                    xx, f["linear"](xx), "k--", lw=1, label=f"linear fit, R² = {f['linear'].r2:.3f}"
                )
            if f["quadratic"] is not None:
                ax.plot(
                    xx,
                    f["quadratic"](xx),
                    "k:",
                    lw=1,
                    label=f"quadratic fit, R² = {f['quadratic'].r2:.3f}",
                )
        ax.set_xlabel("team size n (robots; half UAVs, half UGVs)")
        ax.set_ylabel("time of one Alg. 2 iteration (ms)")
        ax.set_title(tag, fontsize=10)
        ax.set_xlim(left=0)
        ax.set_ylim(bottom=0)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="upper left")
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    png = out / "timing.png"
    fig.savefig(png, dpi=110)
    res.figures.append(png)
    # report
    lines = ["# timing: paper Fig. 6 — time of one robot's Alg. 2 iteration vs team size", ""]
    lines.append(
        f"Settings: team sizes {', '.join(map(str, meta['sizes']))} (half UAVs, half UGVs; "
        f'`mrptree.teamgen.team_scenario(n, world="{meta["world"]}")`), {meta["trials"]} '
        f"trial(s) per size and stage (seeds {meta['seed0']}.."
        f"{meta['seed0'] + meta['trials'] - 1}), "
        f"a fixed budget of {meta['budget']} samples per cycle, each trial capped at "
        f"{meta['cycles']} cycles of its stage (the first {TIMING_WARMUP} dropped as warm-up). "
        "Search stage: the paper's mission from its start, the tree holds the UAVs only. Rescue "
        "stage: the rescue-only mission (every robot starts at the site), the tree holds the "
        "whole team. The time of one iteration is the shared planner's Alg. 2 cycle, which is "
        f"what every robot computes. Noise `{meta['noise']}`. Machine: {_machine()}; trials ran "
        f"on {jobs} parallel worker(s) (`--executor {opts.executor}`), so they share the machine. "
        f"Raw data: `{DATA_FILE}` ({done} trial row(s) for these settings), every iteration time "
        "of every trial; every number below is computed from it."
    )
    lines += ["", f"![timing]({png.name})", "", "## Mean ± std per team size (ms)", ""]
    trows = []
    for n in sorted(set(table["search"]) | set(table["rescue"])):
        s = table["search"].get(n)
        r = table["rescue"].get(n)
        any_c = s or r
        assert any_c is not None
        trows.append(
            [
                str(n),
                str(any_c["n_uav"]),
                str(any_c["n_ugv"]),
                str(s["trials"]) if s else "0",
                fmt_ms(s["mean"], s["std"], 0, None, 2) if s else "—",
                str(r["trials"]) if r else "0",
                fmt_ms(r["mean"], r["std"], 0, None, 2) if r else "—",
            ]
        )
    lines += [
        _table(
            [
                "team size n",
                "UAVs",
                "UGVs",
                "search trials",
                "search (ms)",
                "rescue trials",
                "rescue (ms)",
            ],
            trows,
        ),
        "",
    ]
    lines += ["## Linear and quadratic fits", ""]
    frows = []
    for stage in ("search", "rescue"):
        f = fits[stage]
        lin, quad = f["linear"], f["quadratic"]
        suff = f["linear_suffices"]
        frows.append(
            [
                stage,
                fmt(lin.coef[0], 4) if lin else "—",
                fmt(lin.coef[1], 3) if lin else "—",
                fmt(lin.r2, 4) if lin else "—",
                fmt(quad.coef[0], 6) if quad else "—",
                fmt(quad.r2, 4) if quad else "—",
                fmt(f["quad_share_pct"], 1),
                {True: "yes", False: "no", None: "—"}[suff],
            ]
        )
    lines += [
        _table(
            [
                "stage",
                "linear slope (ms/robot)",
                "linear intercept (ms)",
                "R² linear",
                "quadratic coefficient (ms/robot²)",
                "R² quadratic",
                "quadratic term at the largest n (% of the fit)",
                "linear suffices",
            ],
            frows,
        ),
        "",
    ]
    lines.append(
        f"'Linear suffices' means the quadratic fit adds less than {QUAD_GAIN_MAX} to R² (the "
        "spread between trials lowers both R² alike, so only the gain is judged). The slope is "
        "per robot of the team (in the search stage only half of them, the UAVs, are in the "
        "tree). Both fits are least squares over every trial's mean iteration time."
    )
    lines += ["", "## Paper vs mrptree", ""]
    prow = [
        ["trials per team size", str(PAPER_FIG6["trials"]), str(meta["trials"])],
        ["team sizes", "2 to 200", ", ".join(map(str, meta["sizes"]))],
    ]
    for stage in ("search", "rescue"):
        f = fits[stage]
        lin = f["linear"]
        verdict = {True: "linear", False: "not linear", None: "—"}[f["linear_suffices"]]
        prow.append(
            [
                f"{stage} stage growth with n",
                "approximately linear",
                f"{verdict} (R² linear {fmt(lin.r2, 4) if lin else '—'}, slope "
                f"{fmt(lin.coef[0], 4) if lin else '—'} ms/robot)",
            ]
        )
    big = max(table["rescue"]) if table["rescue"] else None
    prow.append(
        [
            "rescue iteration at the largest team (ms)",
            "—",
            f"{fmt(table['rescue'][big]['mean'], 2)} at n = {big}" if big else "—",
        ]
    )
    prow.append(["platform", PAPER_PLATFORM, f"Python + numba, {_machine()}"])
    lines += [_table(["quantity", "paper", "mrptree"], prow), ""]
    lines += ["## Where and why we differ", ""]
    lines += [
        "- The paper reports only the shape of its curves (approximately linear in n), not "
        "their values, so only the shape is compared. Absolute times depend on the platform "
        "and on the sample budget, which we fix so that team sizes compare (the paper spent the "
        "rest of each 0.1 s cycle expanding).",
        f"- Each trial is capped at {meta['cycles']} cycles per stage instead of a whole mission: "
        "the iteration cost depends on the team and the tree, which the cap keeps comparable; "
        "whole missions of 200 robots would take hours.",
        "- Parallel workers share memory bandwidth and caches; with `--jobs 1` the spread is "
        "smaller.",
    ]
    lines.append(_errors_md(errs))
    res.report.write_text("\n".join(lines) + "\n", encoding="utf-8")
    res.numbers = {
        "table": {
            st: {n: {k: c[k] for k in ("mean", "std", "trials")} for n, c in cells.items()}
            for st, cells in table.items()
        },
        "fits": {
            st: {
                "linear_r2": f["linear"].r2 if f["linear"] else None,
                "slope_ms_per_robot": f["linear"].coef[0] if f["linear"] else None,
                "quadratic_r2": f["quadratic"].r2 if f["quadratic"] else None,
                "linear_suffices": f["linear_suffices"],
            }
            for st, f in fits.items()
        },
        "trials_done": done,
        "failed": len(errs),
    }
    return res


# ==========================================================================================
# Figure 7: correction
# ==========================================================================================
def correction_trials(opts: StudyOptions) -> tuple[Any, list[Trial], dict[str, Any]]:
    scen = opts.scenario or "sar_1uav_4ugv"
    sc = _load(scen, opts.noise)
    n = int(opts.trials or PAPER_FIG7["pairs"])
    seed0 = sc.seed if opts.seed is None else int(opts.seed)
    cap = float(opts.max_duration_s or CORRECTION_CAP_S)
    noise = opts.noise or sc.noise.profile
    budget = int(opts.budget or sc.planner.samples_per_cycle)
    level = opts.level
    if level is not None and opts.margins not in ("fixed", "sized"):
        raise ExperimentError(f"--margins {opts.margins!r}; allowed: fixed, sized")
    at = "" if level is None else f"|L={level:g}|margins={opts.margins}"
    trials = []
    for i in range(n):
        for alpha in (CORRECTION_ALPHA, 0.0):
            trials.append(
                Trial(
                    id=f"correction|{sc.name}|seed={seed0 + i}|alpha={alpha:g}|cap={cap:g}|"
                    f"noise={noise}|budget={budget}{at}",
                    fn="mission_trial",
                    params={
                        "scenario": scen,
                        "seed": seed0 + i,
                        "alpha": alpha,
                        "max_duration_s": cap,
                        "noise": opts.noise,
                        "budget": budget,
                        "position_error_m": level,
                        "margins": opts.margins if level is not None else None,
                    },
                )
            )
    meta = {
        "scenario": sc.name,
        "level": level,
        "margins": opts.margins if level is not None else None,
        "pairs": n,
        "seed0": seed0,
        "cap_s": cap,
        "noise": noise,
        "budget": budget,
    }
    return sc, trials, meta


def run_plain(
    name: str,
    make: Callable[[StudyOptions], tuple[Any, list[Trial], dict[str, Any]]],
    analyse: Callable[[Path, Any, list[Trial], dict[str, Any]], StudyResult],
    opts: StudyOptions,
    out: Path,
    executor: Executor,
) -> StudyResult:
    """A study that is its trials then its report: ``make`` the trials, run them (resuming),
    ``analyse`` the rows."""
    sc, trials, meta = make(opts)
    stats = run_trials(name, trials, out, executor)
    res = analyse(out, sc, trials, meta)
    res.stats = stats
    return res


def run_correction(opts: StudyOptions, out: Path, executor: Executor) -> StudyResult:
    return run_plain(
        "correction",
        correction_trials,
        lambda o, sc, t, m: analyse_correction(o, sc, t, m, opts),
        opts,
        out,
        executor,
    )


def correction_pairs(out: Path, trials: list[Trial]) -> list[dict[str, Any]]:
    """One record per seed with both runs: errors, times and the improvements (%)."""
    rows = done_rows(out, trials)
    by_seed: dict[int, dict[str, dict[str, Any]]] = {}
    for t in trials:
        r = rows.get(t.id)
        if r is not None:
            key = "with" if t.params["alpha"] > 0 else "without"
            by_seed.setdefault(int(t.params["seed"]), {})[key] = r
    pairs = []
    for seed in sorted(by_seed):
        p = by_seed[seed]
        if "with" not in p or "without" not in p:
            continue
        w, wo = p["with"]["result"], p["without"]["result"]
        tw = w["completion_time_s"] if w["mission_complete"] else None
        two = wo["completion_time_s"] if wo["mission_complete"] else None
        pairs.append(
            {
                "seed": seed,
                "err_with": w["mean_prediction_error_m"],
                "err_without": wo["mean_prediction_error_m"],
                "err_true_with": w.get("mean_prediction_error_true_m"),
                "err_true_without": wo.get("mean_prediction_error_true_m"),
                "err_imp": pct_improvement(
                    wo["mean_prediction_error_m"], w["mean_prediction_error_m"]
                ),
                "err_true_imp": pct_improvement(
                    wo.get("mean_prediction_error_true_m"), w.get("mean_prediction_error_true_m")
                ),
                "complete_with": bool(w["mission_complete"]),
                "complete_without": bool(wo["mission_complete"]),
                "time_with": tw,
                "time_without": two,
                "time_imp": pct_improvement(two, tw)
                if tw is not None and two is not None
                else None,
                "wall_pair_s": (p["with"].get("wall_s") or 0.0)
                + (p["without"].get("wall_s") or 0.0),
                "cpu_pair_s": None
                if p["with"].get("cpu_s") is None or p["without"].get("cpu_s") is None
                else p["with"]["cpu_s"] + p["without"]["cpu_s"],
                "collisions_with": sum(w["collisions"].values()),
                "collisions_without": sum(wo["collisions"].values()),
            }
        )
    return pairs


def correction_numbers(pairs: list[dict[str, Any]]) -> dict[str, Any]:
    err = [p["err_imp"] for p in pairs if p["err_imp"] is not None]
    err_t = [p["err_true_imp"] for p in pairs if p["err_true_imp"] is not None]
    tim = [p["time_imp"] for p in pairs if p["time_imp"] is not None]
    walls = [p["wall_pair_s"] for p in pairs]
    cpus = [p["cpu_pair_s"] for p in pairs if p["cpu_pair_s"] is not None]
    return {
        "pairs": len(pairs),
        "err_n": len(err),
        "err_improved": sum(x > 0 for x in err),
        "err_worse": sum(x < 0 for x in err),
        "err_mean": float(np.mean(err)) if err else None,
        "err_median": float(np.median(err)) if err else None,
        "err_true_n": len(err_t),
        "err_true_improved": sum(x > 0 for x in err_t),
        "err_true_mean": float(np.mean(err_t)) if err_t else None,
        "both_complete": len(tim),
        "time_improved": sum(x > 0 for x in tim),
        "time_equal": sum(x == 0 for x in tim),
        "time_mean": float(np.mean(tim)) if tim else None,
        "time_median": float(np.median(tim)) if tim else None,
        "complete_with": sum(p["complete_with"] for p in pairs),
        "complete_without": sum(p["complete_without"] for p in pairs),
        "only_with": sum(p["complete_with"] and not p["complete_without"] for p in pairs),
        "only_without": sum(p["complete_without"] and not p["complete_with"] for p in pairs),
        "neither": sum(not p["complete_with"] and not p["complete_without"] for p in pairs),
        "wall_pair_mean_s": float(np.mean(walls)) if walls else None,
        "cpu_pair_mean_s": float(np.mean(cpus)) if cpus else None,
        "err_improved_ci": proportion_ci(sum(x > 0 for x in err), len(err)),
        "err_mean_ci": bootstrap_mean_ci(err),
        "err_wilcoxon_p": wilcoxon_p(
            [p["err_without"] for p in pairs if p["err_imp"] is not None],
            [p["err_with"] for p in pairs if p["err_imp"] is not None],
        ),
        "time_improved_ci": proportion_ci(sum(x > 0 for x in tim), len(tim)),
        "time_mean_ci": bootstrap_mean_ci(tim),
        "time_wilcoxon_p": wilcoxon_p(
            [p["time_without"] for p in pairs if p["time_imp"] is not None],
            [p["time_with"] for p in pairs if p["time_imp"] is not None],
        ),
    }


def _ci_pct(ci: tuple[float, float] | None, scale: float) -> str:
    return "—" if ci is None else f"{scale * ci[0]:.1f} to {scale * ci[1]:.1f}"


def _p(p: float | None) -> str:
    return "—" if p is None else f"{p:.3g}"


def _hist(ax, data: list[float], color: str, xlabel: str, title: str, paper_mean: float) -> None:
    if data:
        lo, hi = min(min(data), -paper_mean, 0.0), max(max(data), paper_mean, 0.0)
        pad = 0.05 * (hi - lo or 1.0)
        bins = np.linspace(lo - pad, hi + pad, max(5, min(40, int(math.sqrt(len(data))) * 3)))
        ax.hist(
            data,
            bins=bins,
            color=color,
            alpha=0.75,
            edgecolor="k",
            lw=0.4,
            label=f"mrptree pairs (n = {len(data)})",
        )
        ax.axvline(
            float(np.mean(data)), color="k", lw=1.5, label=f"mrptree mean {np.mean(data):.1f} %"
        )
    else:
        ax.text(0.5, 0.5, "no pairs to show", transform=ax.transAxes, ha="center")
    ax.axvline(
        paper_mean, color="tab:green", ls="--", lw=1.5, label=f"paper mean {paper_mean:.0f} %"
    )
    ax.axvline(0.0, color="0.5", ls=":", lw=1, label="no change")
    ax.set_xlabel(xlabel)
    ax.set_ylabel("pairs (count)")
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=7)


def analyse_correction(
    out: Path, sc: Any, trials: list[Trial], meta: dict[str, Any], opts: StudyOptions
) -> StudyResult:
    pairs = correction_pairs(out, trials)
    nums = correction_numbers(pairs)
    errs = open_errors(out, trials)
    jobs = opts.jobs or os.cpu_count() or 1
    res = StudyResult("correction", out, out / "report.md", errors=errs)
    n_uav = sum(r.type == "uav" for r in sc.robots)
    team = f"{n_uav} UAV + {len(sc.robots) - n_uav} UGVs"
    title = (
        f"{sc.name} ({team}): {nums['pairs']}/{meta['pairs']} pairs, seeds {meta['seed0']}.., "
        f"alpha {CORRECTION_ALPHA} vs 0, limit {meta['cap_s']:g} s, noise {meta['noise']}"
        + (
            ""
            if meta.get("level") is None
            else f", position error L = {meta['level']:g} m, {meta['margins']} margins"
        )
    )
    fig, axes = _subplots(1, 2, figsize=(11, 4.2))
    _hist(
        axes[0],
        [p["err_imp"] for p in pairs if p["err_imp"] is not None],
        "tab:orange",
        "error improvement (without − with) / without (%)",
        "(a) mean prediction error ‖x̂ − x̃‖",
        PAPER_FIG7["error_improvement_pct"],
    )
    _hist(
        axes[1],
        [p["time_imp"] for p in pairs if p["time_imp"] is not None],
        "tab:blue",
        "completion time improvement (without − with) / without (%)",
        "(b) mission completion time (pairs where both complete)",
        PAPER_FIG7["time_improvement_pct"],
    )
    fig.suptitle(f"Fig. 7 (mrptree): {title}", fontsize=9)
    fig.tight_layout()
    png = out / "correction.png"
    fig.savefig(png, dpi=110)
    res.figures.append(png)
    n = nums["pairs"]
    pairs_paper = PAPER_FIG7["pairs"]
    proj = (
        None if nums["wall_pair_mean_s"] is None else pairs_paper * nums["wall_pair_mean_s"] / jobs
    )
    proj_cpu = (
        None if nums["cpu_pair_mean_s"] is None else pairs_paper * nums["cpu_pair_mean_s"] / jobs
    )
    lines = [f"# correction: paper Fig. 7 — the correction h of Eq. 21 ({team}, {sc.name})", ""]
    lines.append(
        f"Settings: {meta['pairs']} pairs, seeds {meta['seed0']}.."
        f"{meta['seed0'] + meta['pairs'] - 1}; each seed runs once with alpha = "
        f"{CORRECTION_ALPHA} and once with alpha = 0 (same initial "
        f"configuration, same noise and sample sequence); shared planner, {meta['budget']} "
        f"samples per cycle; noise `{meta['noise']}`; "
        f"missions stopped at {meta['cap_s']:g} s (the paper's took 110.8 s) and counted as "
        "incomplete. Error: the mean over the mission of ‖x̂ − x̃‖ between the tree's prediction "
        "and the measured state of every robot in the tree. Improvement = (without − with) / "
        "without, in percent: positive means the correction helps. "
        f"Raw data: `{DATA_FILE}` (one row per mission); every number below is computed from it."
    )
    lines += ["", f"![histograms]({png.name})", "", "## Paper vs mrptree", ""]
    rows = [
        ["pairs", str(PAPER_FIG7["pairs"]), f"{n}/{meta['pairs']}"],
        ["error improved (fraction of pairs)", "> 95 %", pct(nums["err_improved"], nums["err_n"])],
        ["mean error improvement (%)", "25 (error −25 %)", fmt(nums["err_mean"])],
        ["median error improvement (%)", "—", fmt(nums["err_median"])],
        [
            "error vs true state improved (fraction of pairs)",
            "—",
            pct(nums["err_true_improved"], nums["err_true_n"]),
        ],
        ["mean error vs true state improvement (%)", "—", fmt(nums["err_true_mean"])],
        [
            "pairs with both missions complete",
            "all (none reported incomplete)",
            f"{nums['both_complete']}/{n}",
        ],
        [
            "time improved (fraction of both-complete pairs)",
            "> 98 %",
            pct(nums["time_improved"], nums["both_complete"]),
        ],
        ["mean completion time improvement (%)", "7 (time −7 %)", fmt(nums["time_mean"])],
        ["median completion time improvement (%)", "—", fmt(nums["time_median"])],
        ["missions complete with correction", "—", f"{nums['complete_with']}/{n}"],
        ["missions complete without correction", "—", f"{nums['complete_without']}/{n}"],
        ["pairs where only the corrected mission completes", "—", str(nums["only_with"])],
        ["pairs where only the uncorrected mission completes", "—", str(nums["only_without"])],
        ["pairs where neither completes", "—", str(nums["neither"])],
        [
            "error improved: Wilson 95 % CI of the fraction",
            "—",
            _ci_pct(nums["err_improved_ci"], 100.0),
        ],
        [
            "mean error improvement: bootstrap 95 % CI (%)",
            "—",
            _ci_pct(nums["err_mean_ci"], 1.0),
        ],
        ["error with vs without: Wilcoxon signed-rank p", "—", _p(nums["err_wilcoxon_p"])],
        [
            "time improved: Wilson 95 % CI of the fraction",
            "—",
            _ci_pct(nums["time_improved_ci"], 100.0),
        ],
        [
            "mean completion time improvement: bootstrap 95 % CI (%)",
            "—",
            _ci_pct(nums["time_mean_ci"], 1.0),
        ],
        ["time with vs without: Wilcoxon signed-rank p", "—", _p(nums["time_wilcoxon_p"])],
        ["mean wall time of one pair (s)", "—", fmt(nums["wall_pair_mean_s"], 2)],
        ["mean CPU time of one pair (s)", "—", fmt(nums["cpu_pair_mean_s"], 2)],
        [
            f"projected wall time of {pairs_paper} pairs on {jobs} worker(s) (min)",
            "—",
            fmt(None if proj is None else proj / 60.0, 1),
        ],
        [
            f"projected wall time of {pairs_paper} pairs on {jobs} free core(s), "
            "from CPU time (min)",
            "—",
            fmt(None if proj_cpu is None else proj_cpu / 60.0, 1),
        ],
    ]
    lines += [_table(["quantity", "paper", "mrptree"], rows), ""]
    lines += ["## Where and why we differ", ""]
    lines += _correction_discussion(nums, meta, sc)
    if proj is not None and proj_cpu is not None:
        target = CORRECTION_TARGET_S / 60.0
        verdict = "within" if max(proj, proj_cpu) <= CORRECTION_TARGET_S else "**over**"
        lines.append(
            f"- Cost: one pair took {nums['wall_pair_mean_s']:.1f} s of wall time "
            f"({nums['cpu_pair_mean_s']:.1f} s of CPU time) in its worker on average, so "
            f"{pairs_paper} pairs on {jobs} worker(s) project to {proj / 60.0:.1f} min as measured "
            f"and {proj_cpu / 60.0:.1f} min on {jobs} otherwise idle core(s): {verdict} the "
            f"{target:.0f}-minute target. Wall times include any other load on the machine; a "
            "lower `--max-duration` or `--budget` makes trials cheaper."
        )
    lines.append(_errors_md(errs))
    res.report.write_text("\n".join(lines) + "\n", encoding="utf-8")
    res.numbers = {
        **nums,
        "projected_200_pairs_s": proj,
        "projected_200_pairs_cpu_s": proj_cpu,
        "jobs": jobs,
    }
    return res


def _correction_discussion(nums: dict[str, Any], meta: dict[str, Any], sc: Any) -> list[str]:
    out = []
    if nums["err_mean"] is not None:
        if nums["err_mean"] > 0:
            out.append(
                f"- The correction lowers the mean prediction error by {nums['err_mean']:.1f} % "
                f"on average (paper: 25 %) and in {pct(nums['err_improved'], nums['err_n'])} "
                "of the pairs (paper: > 95 %)."
            )
        else:
            out.append(
                f"- Unlike the paper, the correction does **not** lower the mean prediction "
                f"error on average here ({nums['err_mean']:+.1f} %; improved in "
                f"{pct(nums['err_improved'], nums['err_n'])} of the pairs). Our controllers "
                "already track the references closely and the error is dominated by the "
                "measurement noise, which h feeds back into the references; and a pair's "
                "two missions differ in length, so the error is averaged over different "
                "phases."
            )
    if nums["both_complete"] == 0:
        out.append(
            f"- No pair has both missions complete within {meta['cap_s']:g} s, so the "
            "completion-time histogram is empty."
        )
    elif nums["time_mean"] is not None:
        out.append(
            f"- Completion time: {nums['time_mean']:+.1f} % on average over the "
            f"{nums['both_complete']} pair(s) where both missions complete (paper: 7 %), "
            f"shorter with the correction in {pct(nums['time_improved'], nums['both_complete'])} "
            f"(paper: > 98 %); {nums['time_equal']} pair(s) take exactly the same time."
        )
    out.append(
        f"- Incomplete missions within {meta['cap_s']:g} s: "
        f"{nums['pairs'] - nums['complete_with']} "
        f"with correction, {nums['pairs'] - nums['complete_without']} without. They are "
        "excluded from the time comparison and listed in the rows above, not given the "
        "time limit as a completion time."
    )
    noise = sc.noise.resolved()
    if meta.get("level") is None:
        walk = f"position walk {noise['position_walk_std_m']} m"
    else:
        walk = (
            f"position walk (`ou`) of stationary std L = {meta['level']:g} m per axis, velocity "
            f"walk L/10, {meta['margins']} margins (every robot declares `position_sigma_m` = L "
            "when sized), the level picked from the noise sweep"
        )
    out.append(
        f"- Noise profile `{meta['noise']}` ({walk}, wind {list(noise['wind_m_s'])} m/s); the "
        "paper's walk is about 5 m (`--noise paper`). The benefit of h depends on how far the "
        "robots drift from the plan, so on the noise, the wind, the controller gains and the "
        "models, which are ours."
    )
    return out


# ==========================================================================================
# all
# ==========================================================================================
def run_study(name: str, opts: StudyOptions, out: Path, executor: Executor) -> StudyResult:
    if name in FIGURES:
        return run_figure(name, opts, out, executor)
    if name == "timing":
        return run_timing(opts, out, executor)
    if name == "correction":
        return run_correction(opts, out, executor)
    if name == "ablation":
        from mrptree.experiments.ablation import run_ablation

        return run_ablation(opts, out, executor)
    if name == "noise":
        from mrptree.experiments.noise import run_noise

        return run_noise(opts, out, executor)
    if name == "robustness":
        from mrptree.experiments.robustness import run_robustness

        return run_robustness(opts, out, executor)
    if name == "faults":
        from mrptree.experiments.faults import run_faults

        return run_faults(opts, out, executor)
    if name == "all":
        return run_all(opts, out, executor)
    raise ExperimentError(
        f"unknown study {name!r}; allowed: figure4, figure5, timing, correction, ablation, noise, "
        "robustness, faults, all"
    )


def run_all(opts: StudyOptions, out: Path, executor: Executor) -> StudyResult:
    """Every study at the paper's sizes (``--trials`` overrides timing and correction)."""
    subs: list[StudyResult] = []
    for name in ("figure4", "figure5", "timing", "correction"):
        sub = StudyOptions(**{**opts.__dict__})
        if name in FIGURES:
            sub.trials = 1 if opts.trials is None else opts.trials
        subs.append(run_study(name, sub, out / name, executor))
    res = StudyResult("all", out, out / "report.md")
    lines = [
        "# mrptree vs the paper's Sec. 5.4 (Figs. 4-7)",
        "",
        "Each study has its own report, data file and figures; the lines below are read from "
        "their results.",
        "",
    ]
    for s in subs:
        lines.append(f"## [{s.name}]({s.name}/report.md)")
        lines.append("")
        for fpath in s.figures:
            lines.append(f"![{fpath.stem}]({s.name}/{fpath.name})")
        lines.append("")
        nm = s.numbers
        if s.name in FIGURES:
            c = nm["complete"]
            pp = FIGURES[s.name]["paper"]

            def ref(key: str, pp: dict[str, float] | None = pp) -> str:
                return f"paper: {pp[key]} s" if pp else "paper: not reported"

            lines.append(
                f"- missions complete: {c['count']}/{nm['trials_done']}; mission time "
                f"{fmt(c['mean'])} s ({ref('complete_s')}); search stage complete at "
                f"{fmt(nm['stage1']['mean'])} s ({ref('first_goal_s')}); tree reaches the base "
                f"at {fmt(nm['tree2']['mean'])} s ({ref('second_goal_s')})"
            )
        elif s.name == "timing":
            for st, f in nm["fits"].items():
                lines.append(
                    f"- {st}: linear R² {fmt(f['linear_r2'], 4)}, slope "
                    f"{fmt(f['slope_ms_per_robot'], 4)} ms/robot, linear suffices: "
                    f"{ {True: 'yes', False: 'no', None: '—'}[f['linear_suffices']] } "
                    "(paper: approximately linear)"
                )
        elif s.name == "correction":
            lines.append(
                f"- error improved in {pct(nm['err_improved'], nm['err_n'])} of pairs, mean "
                f"{fmt(nm['err_mean'])} % (paper: > 95 %, 25 %); time improved in "
                f"{pct(nm['time_improved'], nm['both_complete'])} of both-complete pairs, "
                f"mean {fmt(nm['time_mean'])} % (paper: > 98 %, 7 %)"
            )
        if s.errors:
            lines.append(f"- **{len(s.errors)} failed trial(s)**, see {s.name}/{ERROR_FILE}")
        lines.append("")
    res.report.write_text("\n".join(lines) + "\n", encoding="utf-8")
    res.numbers = {s.name: s.numbers for s in subs}
    res.errors = [e for s in subs for e in s.errors]
    res.figures = [s.out / f.name for s in subs for f in s.figures]
    stats = RunStats()
    for s in subs:
        if s.stats:
            stats.executed += s.stats.executed
            stats.reused += s.stats.reused
            stats.failed += s.stats.failed
            stats.wall_s += s.stats.wall_s
    res.stats = stats
    return res
