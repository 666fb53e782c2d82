"""Performance benchmarks of mrptree (``mrptree bench [--quick] --out FILE.json``).

Every benchmark lives in this package (the scripts in the repository's ``benchmarks/``
folder are thin wrappers around it); nothing is loaded from the repository by path.

Every measurement is its own function, callable alone, returning a JSON-ready dict:

* :func:`bench_rollout` — closed-loop team rollout throughput (robot x integration step
  per second) of the compiled :func:`~mrptree.planning.kernels.team_cycle` (without and
  with the feasibility check) and of the NumPy reference
  (:mod:`mrptree.planning.numpy_ref`) in the same process, their ratio, and whether the
  two agree bit for bit;
* :func:`bench_expansion` — time per Alg. 1 expansion (``Agent.expand(1)``), median
  per sample, the whole team in the tree;
* :func:`bench_cycle` — time per Alg. 2 cycle without the expansion (``plan_ms`` of
  :meth:`Agent.cycle`: communication update, best path, lazy check, re-rooting);
* :func:`bench_nn` — nearest-neighbour queries at 10^3..10^5 nodes
  (:func:`mrptree.bench.nnindex.bench_nn_query`);
* :func:`bytes_per_node` — storage of one tree node for a team;
* :func:`bench_mission` — a mission of the shared planner in a subprocess: wall time
  per cycle against the cycle period (real time) and peak memory (``ru_maxrss``);
* :func:`bench_compile` — first run with a fresh ``NUMBA_CACHE_DIR`` (import, set-up,
  first cycle) and the same again with the cache warm (recompilations counted);
* :func:`bench_startup` — ``mrptree --help`` wall time and time to the first cycle.

:func:`run_bench` runs them all pinned to one CPU core and writes the JSON (with a
machine description); :func:`format_table` renders the summary. Timings are wall clock
(``time.perf_counter``); the tests only check the structure, never a time.

Teams come from :func:`mrptree.teamgen.team_scenario` (half UAVs, half UGVs). The
scaling benchmarks use its ``rescue`` mission, where the whole team is in the tree;
the mission benchmark uses the full search-and-rescue mission. This module imports
nothing heavy at import time (numba and the planner load inside the functions).
"""

from __future__ import annotations

import contextlib
import json
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator, Sequence
from functools import lru_cache
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

from mrptree.errors import BenchmarkError

if TYPE_CHECKING:  # annotations only: nothing heavy at import time
    from rich.table import Table

    from mrptree.agent import CycleResult
    from mrptree.planning.kdata import TeamKernel
    from mrptree.team import Team

SIZES = (2, 10, 50, 200, 1000)
RATIO_SIZES = (100, 1000)
"""Expansion time ratio time(1000) / time(100) (a linear cost gives 10)."""
NN_SIZES = (10**3, 10**4, 10**5)
MISSION_N = 200
CYCLE_S = 0.1

TARGETS = {
    "rollout_robot_steps_per_s_min": 3.0e6,
    "rollout_speedup_vs_numpy_at_10_min": 10.0,
    "expansion_ratio_1000_over_100_max": 11.0,
    "alg2_overhead_ms_at_200_max": 2.0,
    "nn_query_us_at_1e5_max": 100.0,
    "help_s_max": 1.0,
}

# settings of the full run and of --quick
PROFILES: dict[str, dict[str, Any]] = {
    "full": dict(
        rollout_time_s=1.0,
        rollout_repeats=5,
        expansion_samples=21,
        expansion_warm=3,
        ratio_samples=41,
        cycle_cycles=30,
        cycle_initial=100,
        cycle_budget=5,
        nn_queries=2000,
        mission_s=300.0,
        mission_wall_limit_s=900.0,
        startup_repeats=5,
    ),
    "quick": dict(
        rollout_time_s=0.15,
        rollout_repeats=3,
        expansion_samples=9,
        expansion_warm=1,
        ratio_samples=15,
        cycle_cycles=6,
        cycle_initial=10,
        cycle_budget=1,
        nn_queries=300,
        mission_s=5.0,
        mission_wall_limit_s=120.0,
        startup_repeats=3,
    ),
}


# -- environment ------------------------------------------------------------------------------
def machine_info() -> dict[str, Any]:
    """CPU model, core counts, OS and library versions."""
    import numpy

    cpu = ""
    flags = ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name") and not cpu:
                cpu = line.split(":", 1)[1].strip()
            elif line.startswith("flags") and not flags:
                flags = line
    except OSError:  # pragma: no cover - not Linux
        pass
    cpu = cpu or platform.processor() or platform.machine()
    try:
        import numba

        numba_version = numba.__version__
    except ImportError:  # pragma: no cover
        numba_version = None
    try:
        affinity = sorted(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        affinity = None
    return {
        "cpu_model": cpu,
        "cpu_avx512": "avx512f" in flags,
        "cpu_avx2": "avx2" in flags,
        "logical_cores": os.cpu_count(),
        "affinity": affinity,
        "load_average_1_5_15": list(os.getloadavg()) if hasattr(os, "getloadavg") else None,
        "platform": platform.platform(),
        "python": platform.python_version(),
        "numpy": numpy.__version__,
        "numba": numba_version,
    }


@contextlib.contextmanager
def one_core(enabled: bool = True) -> Iterator[int | None]:
    """Pin this process (and the subprocesses it starts) to one CPU core."""
    if not enabled or not hasattr(os, "sched_setaffinity"):
        yield None
        return
    before = os.sched_getaffinity(0)
    core = max(before)  # the last core: core 0 tends to get the interrupts
    os.sched_setaffinity(0, {core})
    try:
        yield core
    finally:
        os.sched_setaffinity(0, before)


@lru_cache(maxsize=16)
def _team(n: int, mission: Literal["search-rescue", "rescue"] = "rescue", **kw: Any) -> Team:
    from mrptree.team import Team
    from mrptree.teamgen import team_scenario

    sc = team_scenario(n, mission=mission, **kw)
    return Team(sc)


def _median(xs: Sequence[float]) -> float:
    return float(statistics.median(xs))


# -- rollout ----------------------------------------------------------------------------------
def _rollout_setup(n: int) -> tuple[Team, TeamKernel, Any, Any, Any]:
    import numpy as np

    team = _team(n, "rescue", initial_samples=0)
    nA, nG = team.nA, team.nG
    tm = team.kernel_tuple(np.arange(nA), np.arange(nA, nA + nG))
    x0 = np.concatenate(team.initial_states())
    xa = x0[: 12 * nA].reshape(nA, 12)
    xg = x0[12 * nA :].reshape(nG, 5)
    # hold every robot near its start: a common offset keeps every pair's separation
    refA = np.column_stack([xa[:, 0] + 0.3, xa[:, 1] + 0.3, xa[:, 2] + 0.5, xa[:, 8]])
    refG = np.column_stack([xg[:, 0] + 0.3, xg[:, 1] + 0.3, xg[:, 3]])
    return team, tm, x0, refA, refG


def bench_rollout(
    n: int, *, time_s: float = 0.5, repeats: int = 3, check_cycles: int = 50
) -> dict[str, Any]:
    """Rollout throughput at team size ``n`` (robot-steps per second, warm).

    Each repeat propagates the team over enough planner cycles to take about
    ``time_s / repeats`` seconds; rates come from the fastest repeat (the least disturbed
    by other processes, as ``timeit`` does), ``*_median`` from the median one.
    ``kernel``: the compiled ``team_cycle`` without the feasibility check (what the NumPy
    reference computes);
    ``kernel_checked``: with it (as in every expansion); ``numpy``: the vectorised NumPy
    reference (``exact=False``). ``bit_identical``: the kernel and the NumPy reference with
    ``exact=True`` agree bit for bit over ``check_cycles`` cycles (``max_abs_diff``).
    """
    import numpy as np

    from mrptree.planning import numpy_ref
    from mrptree.planning.kernels import team_cycle

    team, tm, x0, refA, refG = _rollout_setup(n)
    nA, nG = team.nA, team.nG
    sub = int(tm.substeps)
    wind = np.zeros(3)
    posA = np.empty((nA, 3))
    posG = np.empty((nG, 2))
    floor = np.full(nA + nG + 3, -np.inf)

    def kernel(check: bool, cycles: int) -> tuple[float, bool]:
        x = x0.copy()
        out = np.empty_like(x)
        ok = True
        t0 = time.perf_counter()
        for _ in range(cycles):
            ok &= bool(
                team_cycle(x, refA, refG, nA, nG, tm, wind, check, posA, posG, floor.copy(), out)
            )
            x, out = out, x
        return time.perf_counter() - t0, ok

    def numpy_run(cycles: int) -> float:
        x = x0.copy()
        t0 = time.perf_counter()
        for _ in range(cycles):
            x = numpy_ref.team_cycle_np(x, refA, refG, nA, nG, tm, wind, exact=False)
        return time.perf_counter() - t0

    def measure(fn, per_call_guess: float) -> tuple[float, float, int, bool]:
        # size the repeat from a short trial; best (least disturbed) and median repeat
        t_try, ok = fn(2)
        per = max(t_try / 2, per_call_guess)
        cycles = max(2, int((time_s / max(repeats, 1)) / per))
        times = []
        for _ in range(repeats):
            t, ok_r = fn(cycles)
            times.append(t)
            ok = ok and ok_r
        return min(times), _median(times), cycles, ok

    kernel(True, 1)  # compile or load the cache
    t_k, m_k, c_k, _ = measure(lambda c: kernel(False, c), 1e-7)
    t_c, m_c, c_c, feasible = measure(lambda c: kernel(True, c), 1e-7)
    t_n, m_n, c_n, _ = measure(lambda c: (numpy_run(c), True), 1e-6)
    steps = n * sub
    k_rate = steps * c_k / t_k
    c_rate = steps * c_c / t_c
    n_rate = steps * c_n / t_n
    # agreement: NumPy reference (exact) against the kernel, cycle by cycle
    x = x0.copy()
    xr = x0.copy()
    out = np.empty_like(x)
    identical = True
    max_diff = 0.0
    for _ in range(check_cycles):
        team_cycle(x, refA, refG, nA, nG, tm, wind, False, posA, posG, floor, out)
        x, out = out, x
        xr = numpy_ref.team_cycle_np(xr, refA, refG, nA, nG, tm, wind, exact=True)
        identical &= bool(np.array_equal(x, xr))
        max_diff = max(max_diff, float(np.max(np.abs(x - xr))))
    return {
        "n": n,
        "n_uav": nA,
        "n_ugv": nG,
        "substeps_per_cycle": sub,
        "kernel_robot_steps_per_s": k_rate,
        "kernel_robot_steps_per_s_median": steps * c_k / m_k,
        "kernel_checked_robot_steps_per_s": c_rate,
        "kernel_checked_robot_steps_per_s_median": steps * c_c / m_c,
        "kernel_checked_feasible": feasible,
        "numpy_robot_steps_per_s": n_rate,
        "numpy_robot_steps_per_s_median": steps * c_n / m_n,
        "speedup_vs_numpy": k_rate / n_rate,
        "kernel_cycles_timed": c_k,
        "numpy_cycles_timed": c_n,
        "numpy_variant": "vectorised (exact=False)",
        "numpy_bit_identical": identical,
        "numpy_max_abs_diff": max_diff,
        "agreement_cycles": check_cycles,
    }


# -- Alg. 1 -------------------------------------------------------------------------------------
def bench_expansion(n: int, *, samples: int = 11, warm: int = 2) -> dict[str, Any]:
    """Time per Alg. 1 expansion at team size ``n`` (whole team in the tree).

    An :class:`~mrptree.agent.Agent` of the ``rescue`` mission (no initial samples) expands
    ``warm`` samples, then ``samples`` timed ``expand(1)`` calls; the tree grows as it
    would. Reports the median and mean ms per sample and per node added.
    """
    import numpy as np

    from mrptree.agent import Agent

    team = _team(n, "rescue", initial_samples=0)
    t0 = time.perf_counter()
    agent = Agent(team, None, budget=0)
    setup = time.perf_counter() - t0
    agent.expand(warm)
    times = []
    nodes = []
    for _ in range(samples):
        before = agent.tree.n
        t0 = time.perf_counter()
        agent.expand(1)
        times.append(time.perf_counter() - t0)
        nodes.append(agent.tree.n - before)
    tot_nodes = int(sum(nodes))
    return {
        "n": n,
        "samples": samples,
        "expand_ms_median": 1e3 * _median(times),
        "expand_ms_mean": 1e3 * float(np.mean(times)),
        "nodes_per_sample_mean": tot_nodes / samples,
        "ms_per_node": 1e3 * float(np.sum(times)) / tot_nodes if tot_nodes else None,
        "agent_setup_s": setup,
        "tree_nodes": int(agent.tree.n_alive),
    }


def bench_expansion_ratio(
    sizes: Sequence[int] = RATIO_SIZES, *, samples: int = 11, warm: int = 2
) -> dict[str, Any]:
    """Alg. 1 time ratio between two team sizes, measured interleaved.

    One Agent per size (as in :func:`bench_expansion`); their timed ``expand(1)`` calls
    alternate, so a disturbance from other processes hits both sizes alike. Returns the
    median ms per sample of each size and ``ratio`` = large / small of the medians (10 for
    a cost linear in n between 100 and 1000), of the means (``ratio_mean``) and per node
    added (``ratio_per_node``). The samples of the two sizes are different (the worlds
    differ), so a segment's length and its safe-stop retries differ too: the per-node
    ratio is the steadier measure of the scaling.
    """
    import numpy as np

    from mrptree.agent import Agent

    small, large = (int(s) for s in sizes)
    agents = {
        n: Agent(_team(n, "rescue", initial_samples=0), None, budget=0) for n in (small, large)
    }
    times: dict[int, list[float]] = {small: [], large: []}
    nodes: dict[int, int] = {small: 0, large: 0}
    for a in agents.values():
        a.expand(warm)
    for _ in range(samples):
        for n, a in agents.items():
            before = a.tree.n
            t0 = time.perf_counter()
            a.expand(1)
            times[n].append(time.perf_counter() - t0)
            nodes[n] += a.tree.n - before
    med = {n: 1e3 * _median(t) for n, t in times.items()}
    mean = {n: 1e3 * float(np.mean(t)) for n, t in times.items()}
    per_node = {n: 1e3 * float(np.sum(times[n])) / nodes[n] if nodes[n] else None for n in times}
    pn_s, pn_l = per_node[small], per_node[large]
    return {
        "sizes": [small, large],
        "samples": samples,
        "expand_ms_median": {str(n): v for n, v in med.items()},
        "ms_per_node": {str(n): v for n, v in per_node.items()},
        "expand_ms_mean": {str(n): v for n, v in mean.items()},
        "ratio": med[large] / med[small],
        "ratio_mean": mean[large] / mean[small],
        "ratio_per_node": pn_l / pn_s if pn_s and pn_l else None,
        "linear_ratio": large / small,
    }


# -- Alg. 2 -------------------------------------------------------------------------------------
def _predicted(agent) -> list:
    """The tree root's team state split per robot (team order; None outside the tree)."""
    st = agent.stage
    x = agent.tree.X[agent.tree.root]
    out: list = [None] * agent.team.n
    o = 0
    for t in st.activeA:
        out[int(t)] = x[o : o + 12].copy()
        o += 12
    for t in st.activeG:
        out[int(t)] = x[o : o + 5].copy()
        o += 5
    return out


def bench_cycle(n: int, *, cycles: int = 20, initial: int = 50, budget: int = 5) -> dict[str, Any]:
    """Time per Alg. 2 cycle without the expansion, at team size ``n``.

    An Agent of the ``rescue`` mission (``initial`` samples before tick 0, ``budget``
    per cycle) runs ``cycles`` cycles fed with its own predictions as measurements (a
    noise-free world), after one untimed cycle. ``plan_ms`` is the cycle before the
    expansion: communication update, stage check, best path, lazy check, correction,
    re-rooting and pruning.
    """
    import numpy as np

    from mrptree.agent import Agent

    team = _team(n, "rescue", initial_samples=0)
    agent = Agent(team, None, budget=budget)
    agent.expand(initial)
    plan = []
    expand = []
    safety = 0
    for tick in range(cycles + 1):
        meas = _predicted(agent)
        res = agent.cycle(tick, meas, [])
        if tick == 0:  # the first cycle loads the remaining kernels from the cache
            continue
        plan.append(res.plan_ms)
        expand.append(res.expand_ms)
        safety += int(res.safety)
    return {
        "n": n,
        "cycles": cycles,
        "budget": budget,
        "initial_samples": initial,
        "plan_ms_median": _median(plan),
        "plan_ms_mean": float(np.mean(plan)),
        "plan_ms_max": float(np.max(plan)),
        "expand_ms_median": _median(expand),
        "lazy_check_cycles": agent.lazy_nodes,
        "safety_actions": safety,
        "tree_nodes_end": int(agent.tree.n_alive),
    }


# -- nearest neighbour ------------------------------------------------------------------------
def bench_nn(
    sizes: Sequence[int] = NN_SIZES, *, n_queries: int = 2000, dim: int = 3
) -> dict[str, Any]:
    """Single nearest-neighbour query time on ``sizes`` nodes (:func:`.nnindex.bench_nn_query`)."""
    from mrptree.bench.nnindex import bench_nn_query

    rows = [bench_nn_query(int(s), dim=dim, n_queries=n_queries) for s in sizes]
    return {"available": True, "dim": dim, "rows": rows}


# -- memory -----------------------------------------------------------------------------------
def _array_bytes(obj: Any) -> int:
    import numpy as np

    return int(sum(v.nbytes for v in vars(obj).values() if isinstance(v, np.ndarray)))


def bytes_per_node(n: int) -> dict[str, Any]:
    """Bytes per tree node for a team of ``n`` (whole-team stage, and UAV-only search).

    ``tree``: :attr:`Tree.nbytes_per_node` (centre, heading, team state, bookkeeping);
    ``index_estimate``: the nearest-neighbour index's arrays per slot of capacity.
    """
    from mrptree.planning.tree import Tree
    from mrptree.teamgen import split_team

    nA, nG = split_team(n)
    whole = Tree(2, 12 * nA + 5 * nG, [(0, 2, float(n))], capacity=1024, max_nodes=100)
    search = Tree(3, 12 * nA, [(0, 3, float(nA))], capacity=1024, max_nodes=100)
    cap = max(1, whole.index.capacity)
    return {
        "n": n,
        "state_doubles": 12 * nA + 5 * nG,
        "tree_bytes_per_node": whole.nbytes_per_node,
        "search_stage_bytes_per_node": search.nbytes_per_node,
        "index_bytes_per_node_estimate": _array_bytes(whole.index) / cap,
    }


def _run_child(
    code: str, env: dict[str, str] | None = None, timeout: float = 3600.0
) -> dict[str, Any]:
    """Run ``python -c code`` and parse the last stdout line as JSON."""
    t0 = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        env=env,
        timeout=timeout,
        check=False,
    )
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise BenchmarkError(
            f"benchmark subprocess failed ({proc.returncode}):\n{proc.stderr[-4000:]}"
        )
    lines = [ln for ln in proc.stdout.splitlines() if ln.strip()]
    out = json.loads(lines[-1])
    out["process_wall_s"] = wall
    return out


class _WallLimit(Exception):
    """Raised from the progress callback to stop a mission at the wall-time limit."""


def _child_mission(
    n: int, duration_s: float, budget: int | None, wall_limit_s: float | None = None
) -> None:
    """Subprocess body of :func:`bench_mission` (prints one JSON line)."""
    import resource

    import numpy as np

    from mrptree.sim.run import MissionRunner
    from mrptree.teamgen import team_scenario

    kw: dict[str, Any] = {} if budget is None else {"samples_per_cycle": int(budget)}
    sc = team_scenario(n, max_duration_s=duration_s, **kw)
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    t0 = time.perf_counter()
    runner = MissionRunner(sc, planners="shared")
    setup = time.perf_counter() - t0
    agent = runner.agents[0]
    inner = agent.cycle
    planner_ms: list[float] = []
    plan_ms: list[float] = []
    nodes: list[int] = []

    def timed(*args: Any, **kwargs: Any) -> CycleResult:
        r = inner(*args, **kwargs)
        planner_ms.append(r.plan_ms + r.expand_ms)
        plan_ms.append(r.plan_ms)
        nodes.append(int(agent.tree.n_alive))
        return r

    agent.cycle = timed  # type: ignore[method-assign]
    t_run = time.perf_counter()

    def progress(_done: int, _total: int) -> None:
        if wall_limit_s is not None and time.perf_counter() - t_run > wall_limit_s:
            raise _WallLimit

    stopped = False
    summary: dict[str, Any] = {}
    try:
        summary = runner.run(progress=progress).summary.to_dict()
    except _WallLimit:
        stopped = True
    wall = time.perf_counter() - t_run
    cycles = len(planner_ms)
    rss1 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    stages = [st["name"] for st in summary.get("stages", []) if st["reached_at_s"] is not None]
    pm = np.asarray(planner_ms) if planner_ms else np.zeros(1)
    print(
        json.dumps(
            {
                "n": n,
                "mission_s_limit": duration_s,
                "wall_limit_s": wall_limit_s,
                "stopped_by_wall_limit": stopped,
                "samples_per_cycle": sc.planner.samples_per_cycle,
                "cycles": cycles,
                "simulated_s": cycles * sc.timing.cycle_s,
                "mission_complete": bool(summary.get("mission_complete", False)),
                "stages_reached": stages,
                "stage_at_end": int(agent.stage_index),
                "setup_s": setup,
                "run_wall_s": wall,
                "wall_ms_per_cycle": 1e3 * wall / max(1, cycles),
                "planner_ms_per_cycle_mean": float(pm.mean()),
                "planner_ms_per_cycle_median": float(np.median(pm)),
                "planner_ms_per_cycle_p95": float(np.percentile(pm, 95)),
                "planner_ms_per_cycle_max": float(pm.max()),
                "plan_ms_no_expansion_median": float(np.median(plan_ms)) if plan_ms else None,
                "tree_nodes_max": max(nodes) if nodes else 0,
                "peak_rss_mb": rss1 / 1024.0,
                "rss_before_mission_mb": rss0 / 1024.0,
                "safety_actions": int(agent.safety_count),
            }
        )
    )


def bench_mission(
    n: int = MISSION_N,
    duration_s: float = 300.0,
    budget: int | None = None,
    wall_limit_s: float | None = None,
) -> dict[str, Any]:
    """A shared-planner mission of ``n`` robots in a subprocess (default noise).

    Reports wall time per cycle (planner, world simulation and logging) against the
    cycle period, the planner's own time per cycle (Alg. 2 with and without the
    expansion), the largest tree, and the peak resident memory of the process
    (``ru_maxrss``) with its value before the mission. ``budget``: samples per cycle
    (default: the scenario's). The run stops at ``duration_s`` of simulated time, when
    complete, or (``stopped_by_wall_limit``) after ``wall_limit_s`` of wall time.
    """
    code = (
        f"from mrptree.bench import _child_mission; "
        f"_child_mission({int(n)}, {float(duration_s)!r}, {budget!r}, {wall_limit_s!r})"
    )
    out = _run_child(code)
    out["cycle_s"] = CYCLE_S
    out["real_time"] = out["wall_ms_per_cycle"] <= 1e3 * CYCLE_S
    out["planner_real_time"] = out["planner_ms_per_cycle_mean"] <= 1e3 * CYCLE_S
    out["real_time_budget_estimate"] = int(
        out["samples_per_cycle"] * 1e3 * CYCLE_S / out["wall_ms_per_cycle"]
    )
    return out


# -- compile and start-up ----------------------------------------------------------------------
_FIRST_CYCLE = r"""
import time
t0 = time.perf_counter()
import json, sys
from mrptree.scenario import load_scenario
from mrptree.sim.run import MissionRunner
t1 = time.perf_counter()
sc = load_scenario("sar_1uav_4ugv")
runner = MissionRunner(sc, planners="shared", max_duration_s=sc.timing.cycle_s)
t2 = time.perf_counter()
runner.run()
t3 = time.perf_counter()
from numba.core.registry import CPUDispatcher
hits = misses = loaded = 0
for name, mod in list(sys.modules.items()):
    if not name.startswith("mrptree"):
        continue
    for v in list(vars(mod).values()):
        if isinstance(v, CPUDispatcher):
            hits += sum(v.stats.cache_hits.values())
            misses += sum(v.stats.cache_misses.values())
            loaded += len(v.signatures)
import mrptree
print(json.dumps({"import_s": t1 - t0, "setup_s": t2 - t1, "first_cycle_s": t3 - t2,
                  "package": mrptree.__file__,
                  "to_first_cycle_s": t3 - t0, "cache_hits": hits, "compiled": misses,
                  "signatures": loaded}))
"""


def _snapshot_package(dest: Path) -> Path:
    """Copy the mrptree sources (no caches) under ``dest``; returns the folder for PYTHONPATH.

    The compile benchmark imports this frozen copy, so an edit to the working tree during
    the measurement cannot invalidate numba's cache between the cold and the warm run.
    """
    src = Path(__file__).resolve().parents[1]  # the mrptree package (this is mrptree/bench)
    root = dest / "src"
    shutil.copytree(
        src,
        root / "mrptree",
        ignore=shutil.ignore_patterns("__pycache__", "*.nbi", "*.nbc", "*.pyc"),
    )
    return root


def bench_compile(attempts: int = 2) -> dict[str, Any]:
    """First run with an empty numba cache, then the same run with the cache warm.

    Each is a subprocess that imports mrptree, builds the bundled ``sar_1uav_4ugv``
    mission (200 initial samples) and runs its first cycle; ``compiled`` counts the
    numba signatures compiled (cache misses), which must be 0 the second time. Both runs
    import a snapshot of the package (see :func:`_snapshot_package`) with a fresh
    ``NUMBA_CACHE_DIR``; a failed pair (e.g. a half-written file copied) is tried again,
    up to ``attempts`` times.
    """
    err: Exception | None = None
    for attempt in range(1, attempts + 1):
        with tempfile.TemporaryDirectory(prefix="mrptree-compile-") as tmp:
            path = _snapshot_package(Path(tmp))
            env = dict(
                os.environ,
                NUMBA_CACHE_DIR=str(Path(tmp) / "numba-cache"),
                PYTHONPATH=os.pathsep.join(
                    [str(path), *filter(None, [os.environ.get("PYTHONPATH")])]
                ),
            )
            try:
                cold = _run_child(_FIRST_CYCLE, env=env)
                warm = _run_child(_FIRST_CYCLE, env=env)
            except BenchmarkError as e:
                err = e
                continue
        return {
            "cold": cold,
            "warm": warm,
            "compile_s_estimate": cold["to_first_cycle_s"] - warm["to_first_cycle_s"],
            "recompiled_with_warm_cache": warm["compiled"],
            "no_recompile": warm["compiled"] == 0,
            "snapshot_of_sources": True,
            "imported_from_snapshot": cold["package"].startswith(str(path)),
            "attempts": attempt,
        }
    raise BenchmarkError(f"compile benchmark failed {attempts} times") from err


def _help_command() -> list[str]:
    exe = Path(sys.executable).with_name("mrptree")
    if exe.is_file():
        return [str(exe), "--help"]
    found = shutil.which("mrptree")
    if found:
        return [found, "--help"]
    return [sys.executable, "-c", "from mrptree.cli import main; main()", "--help"]


def bench_startup(repeats: int = 3) -> dict[str, Any]:
    """``mrptree --help`` wall time (median of ``repeats``) and, with the default (warm)
    numba cache, the time from interpreter start to the end of a run's first cycle."""
    cmd = _help_command()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        subprocess.run(cmd, capture_output=True, check=True)
        times.append(time.perf_counter() - t0)
    first = _run_child(_FIRST_CYCLE)  # warm up the default cache, then measure
    first = _run_child(_FIRST_CYCLE)
    return {
        "help_command": " ".join(Path(c).name if i == 0 else c for i, c in enumerate(cmd)),
        "help_s_median": _median(times),
        "help_s_all": times,
        "first_cycle": first,
    }


# -- the whole suite --------------------------------------------------------------------------
def evaluate_targets(res: dict[str, Any]) -> dict[str, Any]:
    """Which targets the results meet (None where a measurement is missing)."""
    out: dict[str, Any] = {}
    roll = {r["n"]: r for r in res.get("rollout", [])}
    big = [r for n, r in roll.items() if n >= 10]
    if big:
        worst = min(r["kernel_robot_steps_per_s"] for r in big)
        out["rollout_3e6_robot_steps_per_s_n_ge_10"] = {
            "met": worst >= TARGETS["rollout_robot_steps_per_s_min"],
            "worst": worst,
        }
    if 10 in roll:
        sp = roll[10]["speedup_vs_numpy"]
        need = TARGETS["rollout_speedup_vs_numpy_at_10_min"]
        out["rollout_10x_numpy_at_10"] = {"met": sp >= need, "speedup": sp}
    ratio = res.get("expansion_ratio_1000_over_100")
    if ratio is not None:
        need = TARGETS["expansion_ratio_1000_over_100_max"]
        out["expansion_ratio_le_11"] = {"met": ratio <= need, "ratio": ratio}
    cyc = {r["n"]: r for r in res.get("cycle", [])}
    if 200 in cyc:
        v = cyc[200]["plan_ms_median"]
        out["alg2_overhead_le_2ms_at_200"] = {
            "met": v <= TARGETS["alg2_overhead_ms_at_200_max"],
            "plan_ms": v,
        }
    nn = res.get("nn", {})
    rows = {r["n_nodes"]: r for r in nn.get("rows", [])}
    if 10**5 in rows:
        v = rows[10**5]["query_median_us"]
        out["nn_le_100us_at_1e5"] = {"met": v <= TARGETS["nn_query_us_at_1e5_max"], "us": v}
    m = res.get("mission")
    if m:
        out["real_time_at_200"] = {
            "met": bool(m["real_time"]),
            "wall_ms_per_cycle": m["wall_ms_per_cycle"],
            "samples_per_cycle": m["samples_per_cycle"],
        }
    st = res.get("startup")
    if st:
        out["help_lt_1s"] = {
            "met": st["help_s_median"] < TARGETS["help_s_max"],
            "s": st["help_s_median"],
        }
    comp = res.get("compile")
    if comp:
        out["no_recompile_warm_cache"] = {
            "met": bool(comp["no_recompile"]),
            "recompiled": comp["recompiled_with_warm_cache"],
        }
    return out


def run_bench(
    quick: bool = False,
    sizes: Sequence[int] = SIZES,
    out: Path | None = None,
    *,
    progress: Any = None,
    pin: bool = True,
) -> dict[str, Any]:
    """Run every benchmark on one core; write JSON to ``out`` (if given) and return it.

    ``quick`` uses short timings, a 5 s mission and few samples (about two minutes on a
    2-core machine); the full run uses a 5-minute mission at n = 200, stopped after 15
    minutes of wall time if it runs slower than a third of real time (the JSON says so).
    ``progress``: optional callable(str) told what runs next.
    """
    prof = PROFILES["quick" if quick else "full"]
    sizes = tuple(int(s) for s in sizes)
    exp_sizes = tuple(sorted(set(sizes) | set(RATIO_SIZES)))
    say = progress or (lambda _msg: None)
    t_start = time.perf_counter()
    res: dict[str, Any] = {
        "mrptree_bench": 1,
        "quick": bool(quick),
        "settings": dict(prof),
        "sizes": list(sizes),
        "expansion_sizes": list(exp_sizes),
        "timing_unit": "wall clock, one process pinned to one core",
    }
    with one_core(pin) as core:
        res["machine"] = machine_info()
        res["machine"]["pinned_core"] = core
        say("rollout")
        res["rollout"] = [
            bench_rollout(n, time_s=prof["rollout_time_s"], repeats=prof["rollout_repeats"])
            for n in sizes
        ]
        say("expansion")
        res["expansion"] = [
            bench_expansion(n, samples=prof["expansion_samples"], warm=prof["expansion_warm"])
            for n in exp_sizes
        ]
        say("expansion ratio (interleaved)")
        ratio = bench_expansion_ratio(
            RATIO_SIZES, samples=prof["ratio_samples"], warm=prof["expansion_warm"]
        )
        res["expansion_ratio"] = ratio
        res["expansion_ratio_sizes"] = ratio["sizes"]
        res["expansion_ratio_1000_over_100"] = ratio["ratio"]
        res["expansion_per_node_ratio_1000_over_100"] = ratio["ratio_per_node"]
        say("alg. 2 cycle")
        res["cycle"] = [
            bench_cycle(
                n,
                cycles=prof["cycle_cycles"],
                initial=prof["cycle_initial"],
                budget=prof["cycle_budget"],
            )
            for n in sizes
        ]
        say("nearest neighbour")
        res["nn"] = bench_nn(NN_SIZES, n_queries=prof["nn_queries"])
        res["bytes_per_node"] = [bytes_per_node(n) for n in sizes]
        say(f"mission n={MISSION_N} ({prof['mission_s']:g} s)")
        res["mission"] = bench_mission(
            MISSION_N, prof["mission_s"], wall_limit_s=prof.get("mission_wall_limit_s")
        )
        res["mission"]["note"] = (
            "quick mode: a short mission, not the 5-minute one"
            if quick
            else "5-minute mission limit (stops earlier if complete)"
        )
        say("compile (fresh numba cache)")
        res["compile"] = bench_compile()
        say("start-up")
        res["startup"] = bench_startup(prof["startup_repeats"])
    res["load_average_end"] = list(os.getloadavg()) if hasattr(os, "getloadavg") else None
    res["targets"] = evaluate_targets(res)
    res["total_s"] = time.perf_counter() - t_start
    if out is not None:
        out = Path(out)
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(res, indent=2) + "\n", encoding="utf-8")
    return res


def _fmt(v: Any, spec: str = ".3g") -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, (int, float)):
        return format(v, spec)
    return str(v)


def format_table(results: dict[str, Any]) -> Table:
    """The results as one rich Table: per team size, single measurements, targets."""
    from rich import box
    from rich.table import Table

    roll = {r["n"]: r for r in results.get("rollout", [])}
    exp = {r["n"]: r for r in results.get("expansion", [])}
    cyc = {r["n"]: r for r in results.get("cycle", [])}
    mem = {r["n"]: r for r in results.get("bytes_per_node", [])}
    ns = sorted(set(roll) | set(exp) | set(cyc) | set(mem))
    m = results.get("machine", {})
    per = Table(title="per team size (half UAVs, half UGVs)", box=box.SIMPLE_HEAD)
    for col in (
        "n",
        "kernel steps/s",
        "+check steps/s",
        "numpy steps/s",
        "speedup",
        "Alg.1 ms/sample",
        "Alg.2 ms (no exp.)",
        "bytes/node",
    ):
        per.add_column(col, justify="right")
    for n in ns:
        r, e, c, b = roll.get(n, {}), exp.get(n, {}), cyc.get(n, {}), mem.get(n, {})
        per.add_row(
            str(n),
            _fmt(r.get("kernel_robot_steps_per_s")),
            _fmt(r.get("kernel_checked_robot_steps_per_s")),
            _fmt(r.get("numpy_robot_steps_per_s")),
            _fmt(r.get("speedup_vs_numpy"), ".1f"),
            _fmt(e.get("expand_ms_median")),
            _fmt(c.get("plan_ms_median")),
            _fmt(b.get("tree_bytes_per_node"), "d"),
        )
    single = Table(title="single measurements", box=box.SIMPLE_HEAD)
    single.add_column("measurement")
    single.add_column("value", justify="right")
    if "expansion_ratio_1000_over_100" in results:
        lo, hi = results.get("expansion_ratio_sizes", RATIO_SIZES)
        er = results.get("expansion_ratio", {})
        single.add_row(
            f"Alg. 1 time n={hi} / n={lo}: medians (means, per node)",
            f"{results['expansion_ratio_1000_over_100']:.2f} "
            f"({_fmt(er.get('ratio_mean'), '.2f')}, "
            f"{_fmt(results.get('expansion_per_node_ratio_1000_over_100'), '.2f')})",
        )
    for row in results.get("nn", {}).get("rows", []):
        single.add_row(
            f"NN query, {row['n_nodes']:,} nodes: median us (bulk-built)",
            f"{row['query_median_us']:.2f} ({row['bulk_query_median_us']:.2f})",
        )
    mi = results.get("mission")
    if mi:
        single.add_row(
            f"mission n={mi['n']}, {mi['samples_per_cycle']} samples/cycle, "
            f"{mi['cycles']} cycles: wall ms/cycle (real time?)",
            f"{mi['wall_ms_per_cycle']:.1f} ({_fmt(mi['real_time'])})",
        )
        if "real_time_budget_estimate" in mi:
            single.add_row(
                f"mission n={mi['n']}: samples/cycle that would fit real time (est.)",
                str(mi["real_time_budget_estimate"]),
            )
        if mi.get("plan_ms_no_expansion_median") is not None:
            single.add_row(
                f"mission n={mi['n']}: Alg. 2 ms without expansion (median)",
                f"{mi['plan_ms_no_expansion_median']:.2f}",
            )
        single.add_row(
            f"mission n={mi['n']}: peak RSS MB (tree nodes max)",
            f"{mi['peak_rss_mb']:.0f} ({mi.get('tree_nodes_max', '?')})",
        )
    co = results.get("compile")
    if co:
        single.add_row(
            "fresh numba cache: s to first cycle (signatures compiled)",
            f"{co['cold']['to_first_cycle_s']:.2f} ({co['cold']['compiled']})",
        )
        single.add_row(
            "warm cache: s to first cycle (recompiled)",
            f"{co['warm']['to_first_cycle_s']:.2f} ({co['warm']['compiled']})",
        )
    su = results.get("startup")
    if su:
        single.add_row("mrptree --help s", _fmt(su["help_s_median"], ".3f"))
        fc = su.get("first_cycle") or {}
        if "to_first_cycle_s" in fc:
            single.add_row(
                "default cache: s to first cycle of a run", f"{fc['to_first_cycle_s']:.2f}"
            )
    tgt = Table(title="targets", box=box.SIMPLE_HEAD)
    tgt.add_column("target")
    tgt.add_column("value", justify="right")
    tgt.add_column("met")
    for k, v in results.get("targets", {}).items():
        val = next((x for key, x in v.items() if key != "met"), None)
        tgt.add_row(k, _fmt(val), "yes" if v["met"] else "[bold red]NO[/]")
    title = "mrptree bench" + (" (quick)" if results.get("quick") else "")
    outer = Table(
        title=title,
        show_header=False,
        box=None,
        caption=f"{m.get('cpu_model', '?')}, one core; python {m.get('python', '?')}, "
        f"numpy {m.get('numpy', '?')}, numba {m.get('numba', '?')}; load average "
        f"{_fmt((m.get('load_average_1_5_15') or [None])[0], '.2f')}",
    )
    outer.add_column()
    outer.add_row(per)
    outer.add_row(single)
    if results.get("targets"):
        outer.add_row(tgt)
    return outer


def main(
    quick: bool = False,
    out: Path | None = None,
) -> dict[str, Any]:
    """Entry point for ``mrptree bench [--quick] --out FILE.json``: run, print the table.

    The lead can wire it as ``app.command("bench")(main)`` (typer reads the defaults:
    ``--quick/--no-quick`` and ``--out PATH``).
    """
    from rich.console import Console

    err = Console(stderr=True)
    res = run_bench(quick=quick, out=out, progress=lambda m: err.print(f"[dim]bench: {m}[/]"))
    con = Console()
    if not con.is_terminal:
        con = Console(width=120)
    con.print(format_table(res))
    if out is not None:
        err.print(f"wrote {out}")
    return res


if __name__ == "__main__":  # pragma: no cover
    import typer

    typer.run(main)
