"""Run a whole mission: n agents (or one shared planner), the network, the world.

The lockstep loop, every tick t (time t * Delta T):

1. each robot's measured state is read from the simulated sensors;
2. per-robot planners: every agent publishes (robot id, tick, k^i, measured state,
   fingerprint of its committed tree) on the network, the network delivers, and every
   agent runs Alg. 2 on what it received (prediction for what is missing); the shared
   planner shortcut runs Alg. 2 once for the whole team;
3. each robot's own slice of the references drives its controller in the simulator for
   the next cycle, with wind and sensor noise.

The run stops when every robot is inside the last goal region (mission complete) or at
``max_duration_s``.
"""

from __future__ import annotations

import math
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from mrptree.agent import Agent, CycleResult
from mrptree.net.messages import MessageGuard, TeamMessage, encode
from mrptree.net.transport import MemoryBus
from mrptree.scenario import Scenario
from mrptree.sim.world_sim import WorldSim
from mrptree.team import Team

TIMING_FIELDS = ("mean_cycle_ms", "max_cycle_ms", "wall_time_s", "mean_expand_ms", "mean_plan_ms")


@dataclass
class RunResult:
    summary: dict[str, Any]
    log: dict[str, np.ndarray]
    snapshots: list[dict[str, Any]] = field(default_factory=list)
    agents: list[Agent] = field(default_factory=list)


def _in_region(p: np.ndarray, c: np.ndarray, r: float) -> bool:
    return bool(np.hypot(p[0] - c[0], p[1] - c[1]) <= r)


class MissionRunner:
    """Lockstep mission runner (see module docstring)."""

    def __init__(
        self,
        scenario: Scenario,
        *,
        seed: int | None = None,
        alpha: float | None = None,
        planners: str = "per-robot",
        noise: dict[str, Any] | None = None,
        loss: float = 0.0,
        delay_s: float = 0.0,
        reorder: bool = False,
        key: bytes | None = None,
        max_duration_s: float | None = None,
        budgets: dict[int, int] | None = None,
        snapshot_every_s: float = 0.0,
        tamper: Callable[[int, int, int, np.ndarray], np.ndarray] | None = None,
        events: dict[int, Callable[[MissionRunner], None]] | None = None,
        resync: bool = True,
    ) -> None:
        if seed is not None:
            scenario = scenario.model_copy(update={"seed": int(seed)})
        self.scenario = scenario
        self.team = Team(scenario)
        self.seed = scenario.seed
        self.noise = noise or scenario.noise.resolved()
        self.cycle_s = scenario.timing.cycle_s
        self.max_ticks = int(
            round((max_duration_s or scenario.timing.max_duration_s) / self.cycle_s)
        )
        if planners not in ("per-robot", "shared"):
            raise ValueError("planners must be 'per-robot' or 'shared'")
        if planners == "shared" and (loss > 0 or delay_s > 0 or reorder):
            raise ValueError(
                "the shared planner shortcut assumes a perfect network (no loss/delay)"
            )
        self.planners = planners
        team = self.team
        budgets = budgets or {}
        if planners == "shared":
            per = [self._budget(t, budgets) for t in range(team.n)]
            self.agents = [Agent(team, None, budget=min(per), alpha=alpha)]
        else:
            self.agents = [
                Agent(team, t, budget=self._budget(t, budgets), alpha=alpha) for t in range(team.n)
            ]
        self.sim = WorldSim(team, self.noise, self.seed)
        self.team_id = scenario.name[:32]
        self.key = key
        self.bus = MemoryBus(loss=loss, delay_s=delay_s, reorder=reorder, seed=self.seed + 1)
        self.endpoints = (
            [self.bus.endpoint(team.order[t]) for t in range(len(self.agents))]
            if planners == "per-robot"
            else []
        )
        self.guards = [
            MessageGuard(self.team_id, key, team.state_sizes, team.order[t])
            for t in range(len(self.endpoints))
        ]
        self.snapshot_every = int(round(snapshot_every_s / self.cycle_s)) if snapshot_every_s else 0
        self.messages = 0
        self.message_bytes = 0
        self.fp_mismatches = 0
        self.late: Counter = Counter()
        self.missing: Counter = Counter()
        self.tamper = tamper
        self.resync = resync
        self.scheduled = dict(events or {})

    def set_extra_obstacles(self, boxes: np.ndarray) -> None:
        """Make obstacles appear for every agent and in the simulated world."""
        for a in self.agents:
            a.set_extra_obstacles(boxes)
        self.sim.set_extra_obstacles(boxes)

    def _budget(self, t: int, budgets: dict[int, int]) -> int:
        sc = self.scenario
        if t in budgets:
            return budgets[t]
        own = sc.robots[self.team.order[t]].samples_per_cycle
        return own if own is not None else sc.planner.samples_per_cycle

    # -- one tick -------------------------------------------------------------------------
    def _exchange(self, tick: int, meas: list[np.ndarray]) -> list[CycleResult]:
        team = self.team
        if self.planners == "shared":
            return [self.agents[0].cycle(tick, list(meas), [])]
        now = tick * self.cycle_s
        self.bus.advance(now)
        for t, (agent, ep) in enumerate(zip(self.agents, self.endpoints, strict=True)):
            msg = TeamMessage(
                team_id=self.team_id,
                robot_id=team.order[t],
                tick=tick,
                k=agent.k,
                state=meas[t],
                fingerprint=agent.committed_fp,
                send_time=now,
            )
            data = encode(msg, self.key)
            self.messages += 1
            self.message_bytes += len(data)
            ep.publish(data)
        self.bus.advance(now)
        results = []
        for t, (agent, ep, guard) in enumerate(
            zip(self.agents, self.endpoints, self.guards, strict=True)
        ):
            team_meas: list[np.ndarray | None] = [None] * team.n
            team_meas[t] = meas[t]
            ks = []
            for raw in ep.receive():
                m = guard.accept(raw)
                if m is None or m.kind != "state":
                    continue
                j = team.team_index(m.robot_id)
                if m.tick != tick:
                    self.late[t] += 1
                    continue
                st_j = np.asarray(m.state)
                if self.tamper is not None:
                    st_j = self.tamper(tick, t, j, st_j)
                team_meas[j] = st_j
                ks.append(m.k)
                prev = agent.fp_history.get(tick - 1)
                if prev is not None and m.fingerprint != prev:
                    self.fp_mismatches += 1
                    if self.resync:
                        agent.request_resync(tick)
            self.missing[t] += sum(x is None for x in team_meas)
            results.append(agent.cycle(tick, team_meas, ks))
        return results

    def run(self, progress: Callable[[int, int], None] | None = None) -> RunResult:
        team = self.team
        sc = self.scenario
        nA, nG = team.nA, team.nG
        last = sc.mission.stages[-1]
        goal_c = np.asarray(last.goal.center_m)
        goal_r = last.goal.radius_m
        T = self.max_ticks
        logs: dict[str, list] = {
            k: []
            for k in (
                "t",
                "true_uav",
                "true_ugv",
                "meas_uav",
                "meas_ugv",
                "ref_uav",
                "ref_ugv",
                "pred_uav",
                "pred_ugv",
                "stage",
                "safety",
                "tree_nodes",
                "k_team",
                "cycle_ms",
            )
        }
        snapshots: list[dict[str, Any]] = []
        pred_err: list[float] = []
        pred_err_true: list[float] = []
        track_err: list[float] = []
        complete_tick: int | None = None
        t_wall = time.perf_counter()
        lead = self.agents[0]
        self._snap(snapshots, lead, 0, "initial configuration", None)
        last_stage = 0
        for tick in range(T):
            if tick in self.scheduled:
                self.scheduled[tick](self)
            meas = self.sim.measured()
            true = self.sim.true_states()
            c0 = time.perf_counter()
            results = self._exchange(tick, meas)
            cyc_ms = 1e3 * (time.perf_counter() - c0) / len(results)
            refA = np.zeros((nA, 4))
            refG = np.zeros((nG, 3))
            if self.planners == "shared":
                refA[:] = results[0].refA
                refG[:] = results[0].refG
            else:
                for t, r in enumerate(results):
                    if t < nA:
                        refA[t] = r.refA[t]
                    else:
                        refG[t - nA] = r.refG[t - nA]
            r0 = results[0]
            if r0.stage != last_stage:
                self._snap(
                    snapshots, lead, tick, f"{sc.mission.stages[r0.stage].name} begins", None
                )
                last_stage = r0.stage
            for i_st in lead.tree_reached:
                lbl = f"tree reaches goal of {sc.mission.stages[i_st].name}"
                if not any(s["label"] == lbl for s in snapshots):
                    self._snap(snapshots, lead, tick, lbl, None)
            if self.snapshot_every and tick % self.snapshot_every == 0 and tick:
                self._snap(snapshots, lead, tick, f"t = {tick * self.cycle_s:.1f} s", None)
            # prediction error over robots in the tree
            for t, p in enumerate(r0.prediction):
                if p is None:
                    continue
                d = 3 if t < nA else 2
                pred_err.append(float(np.linalg.norm(p[:d] - meas[t][:d])))
                pred_err_true.append(float(np.linalg.norm(p[:d] - true[t][:d])))
            for t in range(team.n):
                ref = refA[t] if t < nA else refG[t - nA]
                d = 3 if t < nA else 2
                track_err.append(float(np.linalg.norm(ref[:d] - true[t][:d])))
            logs["t"].append(tick * self.cycle_s)
            logs["true_uav"].append(np.array(true[:nA]).reshape(nA, 12))
            logs["true_ugv"].append(np.array(true[nA:]).reshape(nG, 5))
            logs["meas_uav"].append(np.array(meas[:nA]).reshape(nA, 12))
            logs["meas_ugv"].append(np.array(meas[nA:]).reshape(nG, 5))
            logs["ref_uav"].append(refA.copy())
            logs["ref_ugv"].append(refG.copy())
            pu = np.full((nA, 12), np.nan)
            pg = np.full((nG, 5), np.nan)
            for t, p in enumerate(r0.prediction):
                if p is not None:
                    if t < nA:
                        pu[t] = p
                    else:
                        pg[t - nA] = p
            logs["pred_uav"].append(pu)
            logs["pred_ugv"].append(pg)
            logs["stage"].append(r0.stage)
            logs["safety"].append(any(r.safety for r in results))
            logs["tree_nodes"].append(lead.tree.n_alive)
            logs["k_team"].append(r0.k_team)
            logs["cycle_ms"].append(cyc_ms)
            if r0.arrived and all(_in_region(m, goal_c, goal_r) for m in meas):
                complete_tick = tick
                break
            self.sim.run_cycle(refA, refG)
            if progress is not None:
                progress(tick + 1, T)
        wall = time.perf_counter() - t_wall
        self._snap(
            snapshots,
            lead,
            len(logs["t"]) - 1,
            "mission complete" if complete_tick is not None else "end of run",
            None,
        )
        log = {k: np.asarray(v) for k, v in logs.items()}
        summary = self._summary(log, complete_tick, pred_err, pred_err_true, track_err, wall)
        return RunResult(summary=summary, log=log, snapshots=snapshots, agents=self.agents)

    def _snap(self, snaps: list, agent: Agent, tick: int, label: str, _unused: Any) -> None:
        tree = agent.tree
        snap = tree.snapshot()
        best = tree.best_node(
            agent.team.scenario.planner.path_time_weight
            * agent.stage.formation.speed
            * agent.cycle_s
        )
        path = tree.path_to(best) if best >= 0 else []
        snaps.append(
            {
                "tick": int(tick),
                "t_s": tick * self.cycle_s,
                "label": label,
                "stage": agent.stage_index,
                "centres": snap["centres"],
                "parents": snap["parents"],
                "path": tree.C[path].copy() if path else np.zeros((0, tree.dim)),
            }
        )

    def _summary(
        self, log, complete_tick, pred_err, pred_err_true, track_err, wall
    ) -> dict[str, Any]:
        sc = self.scenario
        lead = self.agents[0]
        stages = []
        for i, st in enumerate(sc.mission.stages):
            reached = lead.stage_reached.get(i)
            tr = lead.tree_reached.get(i)
            stages.append(
                {
                    "name": st.name,
                    "tree_reached_at_s": None if tr is None else round(tr * self.cycle_s, 3),
                    "reached_at_s": None if reached is None else round(reached * self.cycle_s, 3),
                }
            )
        sim = self.sim
        minsep = min(sim.min_sep_uav, sim.min_sep_ugv)
        mism = self.fp_mismatches
        fps = {a.committed_fp for a in self.agents}
        guards_rej: Counter = Counter()
        for g in self.guards:
            guards_rej.update(g.rejected)
        cyc = np.asarray(log["cycle_ms"]) if len(log["cycle_ms"]) else np.zeros(1)
        return {
            "scenario": sc.name,
            "seed": sc.seed,
            "planners": self.planners,
            "alpha": lead.alpha,
            "noise_profile": sc.noise.profile,
            "mission_complete": complete_tick is not None,
            "completion_time_s": None
            if complete_tick is None
            else round(complete_tick * self.cycle_s, 3),
            "stages": stages,
            "collisions": {
                "obstacle": int(sim.obstacle_collisions),
                "inter_robot": int(sim.inter_robot_violations),
            },
            "collision_unit": (
                "control steps with at least one collision / G violation, on true states"
            ),
            "min_separation_m": None if math.isinf(minsep) else round(minsep, 4),
            "min_separation_uav_m": None
            if math.isinf(sim.min_sep_uav)
            else round(sim.min_sep_uav, 4),
            "min_separation_ugv_m": None
            if math.isinf(sim.min_sep_ugv)
            else round(sim.min_sep_ugv, 4),
            "mean_prediction_error_m": round(float(np.mean(pred_err)), 5) if pred_err else None,
            "mean_prediction_error_true_m": round(float(np.mean(pred_err_true)), 5)
            if pred_err_true
            else None,
            "mean_tracking_error_m": round(float(np.mean(track_err)), 5) if track_err else None,
            "safety_actions": int(sum(a.safety_count for a in self.agents[:1])),
            "tree_nodes": int(lead.tree.n_alive),
            "cycles": len(log["t"]),
            "k_final": int(lead.k),
            "messages": self.messages,
            "message_bytes": self.message_bytes,
            "messages_dropped": int(self.bus.stats.get("dropped", 0)),
            "messages_late": int(sum(self.late.values())),
            "messages_rejected": dict(guards_rej),
            "fingerprint_mismatches": mism,
            "resyncs": int(max(a.resyncs for a in self.agents)),
            "agents_agree": len(fps) == 1,
            "tree_fingerprint": f"{lead.committed_fp:016x}",
            "mean_cycle_ms": round(float(cyc.mean()), 3),
            "max_cycle_ms": round(float(cyc.max()), 3),
            "mean_expand_ms": None,
            "mean_plan_ms": None,
            "wall_time_s": round(wall, 3),
        }


def run_mission(scenario: Scenario, **kwargs: Any) -> RunResult:
    progress = kwargs.pop("progress", None)
    return MissionRunner(scenario, **kwargs).run(progress=progress)
