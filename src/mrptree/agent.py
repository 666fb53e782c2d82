"""Algorithm 2: one robot's MRPT loop, run every cycle Delta T.

Each :class:`Agent` owns a tree of the *whole* team and plans for everyone; it talks to
the others only through messages (robot id, tick, k^i, measured state, fingerprint).
One cycle (:meth:`Agent.cycle`):

1. communication update: ``k_team = min_j k^j``; the tree is cut to nodes with
   ``k <= k_team`` (determinism rule 2); the team state is the broadcast measured
   states, with the prediction x ~ x_hat for robots whose message is missing;
2. stage update from the tree root (shared data only);
3. best path P (Euclidean cost-to-go heuristic; ties: earliest tick, then key);
4. lazy check: the measured team is propagated along P; the first infeasible node and
   its subtree are removed and P is chosen again;
5. P empty -> safety action (UAVs hover, UGVs brake, at the point where the safety
   action began) and a tree reset to the state the safety action leads to, computed
   from broadcast states, so every robot resets alike;
6. otherwise ``r_t = r|P + h(x_hat_t - x_t)`` with ``h = alpha * P(.)`` (Eq. 21), with
   the correction dropped for any robot whose corrected reference leaves W_free; the
   root moves to the first node of P and the rest of the tree is pruned;
7. expansion (Alg. 1) of ``budget`` samples k_team+1 .. k_team+budget.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from mrptree.mission import StagePlan, plan_stages
from mrptree.planning.heuristic import EuclideanHeuristic, GeodesicHeuristic
from mrptree.planning.kernels import (
    check_path,
    expand_segment,
    formation_refs,
    refs_free,
    refs_free_mask,
    start_floors,
    team_cycle,
)
from mrptree.planning.tree import Tree
from mrptree.sampling import Sampler
from mrptree.team import Team

EPS_SAMPLE_M = 0.05


@dataclass
class CycleResult:
    tick: int
    refA: np.ndarray
    """References of every UAV (team order, (nA, 4))."""
    refG: np.ndarray
    safety: bool
    k_team: int
    stage: int
    arrived: bool
    prediction: list[np.ndarray | None]
    """x_hat_t of each robot (team order), None if not in the tree."""
    plan_ms: float = 0.0
    expand_ms: float = 0.0
    events: list[str] = field(default_factory=list)


class Agent:
    """Alg. 2 for one robot (``robot`` is a team-order index; None plans for the team).

    Parameters
    ----------
    team : Team
    robot : int or None
        Team-order index of the robot this agent controls (None in shared mode).
    budget : int, optional
        Samples expanded per cycle (default: the robot's or the planner's setting).
    alpha : float, optional
        Correction gain (default: the scenario's).
    seed : int, optional
        Team seed of S(k) (default: the scenario's).
    """

    def __init__(
        self,
        team: Team,
        robot: int | None = None,
        *,
        budget: int | None = None,
        alpha: float | None = None,
        seed: int | None = None,
    ) -> None:
        self.team = team
        sc = team.scenario
        self._original_scenario = sc
        self.robot = robot
        pl = sc.planner
        if budget is None:
            budget = pl.samples_per_cycle
            if robot is not None:
                own = sc.robots[team.order[robot]].samples_per_cycle
                budget = own if own is not None else budget
        self.budget = int(budget)
        self.alpha = float(pl.alpha if alpha is None else alpha)
        self.seed = int(sc.seed if seed is None else seed)
        self.cycle_s = sc.timing.cycle_s
        self.horizon_nodes = max(1, int(round(pl.horizon_s / self.cycle_s)))
        self.lazy_nodes = int(round(pl.lazy_check_s / self.cycle_s))
        self.stages = plan_stages(team)
        self.stage_index = 0
        self.arrived = False
        self.k = 0
        self.safety_count = 0
        self.tick = 0
        self.events: list[tuple[int, str]] = []
        self.tree_reached: dict[int, int] = {}
        self.stage_reached: dict[int, int] = {}
        self.committed_fp = 0
        self.fp_history: dict[int, int] = {}
        self._safety_refs: tuple[np.ndarray, np.ndarray] | None = None
        self._resync_at: int | None = None
        self._corr_cache: tuple | None = None
        self.resyncs = 0
        self.extra_obstacles = np.zeros((0, 6))
        self.ids: list[int] = list(team.order)
        """Robot ids (scenario indices of the original team) in the current team order."""
        self.removed: list[int] = []
        self._x0 = team.initial_states()
        self._hold = [Team.safety_reference(x) for x in self._x0]
        self._enter_stage(0, self._x0, tick=0)
        self.expand(pl.initial_samples)
        self.committed_fp = self.tree.fingerprint()

    # -- stage set-up ---------------------------------------------------------------------
    @property
    def stage(self) -> StagePlan:
        return self.stages[self.stage_index]

    def _enter_stage(self, si: int, team_x: list[np.ndarray], tick: int) -> None:
        self.stage_index = si
        self._safety_refs = None
        st = self.stages[si]
        f = st.formation
        self.tm = self._kernel_tuple(st)
        nx = 12 * st.activeA.size + 5 * st.activeG.size
        self.nf = 2 * st.active.size + 3
        self.tree = Tree(
            f.dim, nx, f.metric_groups, max_nodes=self.team.scenario.planner.max_nodes, nf=self.nf
        )
        self._bufC = np.empty((self.horizon_nodes, f.dim))
        self._bufH = np.empty(self.horizon_nodes)
        self._bufX = np.empty((self.horizon_nodes, nx))
        self._bufF = np.empty((self.horizon_nodes, self.nf))
        tmA = self.tm
        sc = self.team.scenario

        bufA = np.empty((f.nA, 4))
        bufG = np.empty((f.nG, 3))

        def free(c: np.ndarray) -> bool:
            formation_refs(c, 0.0, f.SA, f.bA, f.yawA, f.SG, f.bG, bufA, bufG)
            return bool(refs_free(bufA, bufG, tmA))

        self.sampler = Sampler(
            self.seed + 7919 * si,
            f.lo,
            f.hi,
            free,
            mode=sc.planner.sampler,
            goal=st.goal_sample(),
            goal_bias=sc.planner.goal_bias,
        )
        self.cost_to_go: EuclideanHeuristic
        if sc.planner.heuristic == "geodesic":
            self.cost_to_go = GeodesicHeuristic(
                f,
                self.tm,
                st.goal_c,
                st.goal_r_tree,
                clearance_m=sc.planner.heuristic_clearance_m,
                clearance_weight=sc.planner.heuristic_clearance_weight,
                narrow_m=sc.planner.heuristic_narrow_m,
                narrow_cost=sc.planner.heuristic_narrow_cost,
            )
        else:
            self.cost_to_go = EuclideanHeuristic(st.goal_c, st.goal_r_tree)
        self._reset_root(team_x, tick)

    def remove_robots(
        self,
        robot_ids: list[int],
        states_by_id: dict[int, np.ndarray],
        tick: int,
        k_team: int | None = None,
    ) -> None:
        """Remove failed robots from the team (a rule every survivor applies identically).

        ``robot_ids`` are original robot ids (scenario indices); ``states_by_id`` holds the
        broadcast state of every survivor at ``tick``. The team model, the stages and the
        formations are rebuilt without them and the tree is reset from those states, so
        survivors that agree on who failed and on the states agree on the new tree.
        """
        dead = {int(i) for i in robot_ids} - set(self.removed)
        if not dead:
            return
        if k_team is not None:
            self.k = min(self.k, int(k_team))
        self.removed = sorted(set(self.removed) | dead)
        sc0 = self._original_scenario
        keep = [i for i in range(len(sc0.robots)) if i not in self.removed]
        if self.robot is not None and self.ids[self.robot] in dead:
            raise ValueError("an agent cannot remove its own robot")
        own = None if self.robot is None else self.ids[self.robot]
        sc = sc0.model_copy(update={"robots": [sc0.robots[i] for i in keep]})
        team = Team(sc)
        self.team = team
        self.ids = [keep[i] for i in team.order]
        self.robot = None if own is None else self.ids.index(own)
        self.stages = plan_stages(team)
        x0_all = Team(sc0).initial_states()
        order0 = Team(sc0).order
        self._x0 = [x0_all[order0.index(i)] for i in self.ids]
        self._hold = [Team.safety_reference(x) for x in self._x0]
        team_x = [
            np.asarray(states_by_id.get(i, self._x0[t]), dtype=np.float64)
            for t, i in enumerate(self.ids)
        ]
        si = self.stage_index
        while si < len(self.stages) - 1 and self.stages[si].active.size == 0:
            si += 1
        self._enter_stage(si, team_x, tick)
        self.expand(sc.planner.initial_samples)
        self.committed_fp = self.tree.fingerprint()

    def request_resync(self, tick: int) -> None:
        """Reset the tree from the broadcast states of ``tick`` (when that cycle runs).

        Called by every robot that detects a fingerprint mismatch; since all of them see
        the mismatch in the same tick and reset from the same broadcast states, their
        trees agree again afterwards.
        """
        if self._resync_at is None or tick < self._resync_at:
            self._resync_at = int(tick)

    def set_extra_obstacles(self, boxes: np.ndarray) -> None:
        """Obstacles that appear (or vanish) during the mission, (m, 6) boxes.

        Every agent must be given the same boxes at the same tick (they are shared
        knowledge, like the map); the lazy check then removes the parts of the tree that
        run into them.
        """
        self.extra_obstacles = np.asarray(boxes, dtype=np.float64).reshape(-1, 6)
        self.tm = self._kernel_tuple(self.stage)

    def _kernel_tuple(self, st: StagePlan) -> tuple:
        tm = self.team.kernel_tuple(st.activeA, st.activeG)
        if self.extra_obstacles.shape[0]:
            w = self.team.world
            b3 = np.ascontiguousarray(np.vstack([tm[7], self.extra_obstacles]))
            ground = self.extra_obstacles[self.extra_obstacles[:, 2] < w.ground_clearance_m]
            b2 = np.ascontiguousarray(np.vstack([tm[8], ground]))
            tm = (*tm[:7], b3, b2, *tm[9:])
        return tm

    def _pack(self, team_x: list[np.ndarray]) -> np.ndarray:
        st = self.stage
        return np.concatenate([team_x[t] for t in st.active]) if st.active.size else np.zeros(0)

    def _unpack(self, flat: np.ndarray) -> list[np.ndarray | None]:
        out: list[np.ndarray | None] = [None] * self.team.n
        st = self.stage
        o = 0
        for t in st.activeA:
            out[t] = flat[o : o + 12]
            o += 12
        for t in st.activeG:
            out[t] = flat[o : o + 5]
            o += 5
        return out

    def _free_centre(self, c: np.ndarray, search_m: float = 1.5) -> np.ndarray:
        """The least-squares centre, or the nearest centre within ``search_m`` whose slots
        are all in W_free (on a 0.25 m lattice, deterministic), so that a reset root does
        not start with references inside obstacles."""
        f = self.stage.formation
        ra, rg = f.references(c, 0.0)
        if refs_free(ra, rg, self.tm):
            return c
        step = 0.25
        n = int(search_m / step)
        offs = sorted(
            ((i * step, j * step) for i in range(-n, n + 1) for j in range(-n, n + 1)),
            key=lambda o: (o[0] ** 2 + o[1] ** 2, o[0], o[1]),
        )
        for dx, dy in offs[1:]:
            q = c.copy()
            q[0] += dx
            q[1] += dy
            ra, rg = f.references(q, 0.0)
            if refs_free(ra, rg, self.tm):
                return q
        return c

    def _reset_root(self, team_x: list[np.ndarray], tick: int) -> None:
        st = self.stage
        x = self._pack(team_x)
        pa = np.array([team_x[t][:3] for t in st.activeA]).reshape(-1, 3)
        pg = np.array([team_x[t][:2] for t in st.activeG]).reshape(-1, 2)
        c = self._free_centre(st.formation.centre_of(pa, pg))
        h = float(team_x[st.activeG[0]][3]) if st.activeG.size else 0.0
        ra, rg = st.formation.references(c, h)
        fl = np.empty(self.nf)
        start_floors(x, ra, rg, st.activeA.size, st.activeG.size, self.tm, fl)
        self.tree.set_root(c, h, x, tick, self.k, float(self.cost_to_go(c)[0]), f=fl)

    # -- Alg. 1 ---------------------------------------------------------------------------
    def expand(self, n_samples: int) -> None:
        """Alg. 1 for samples k+1 .. k+n_samples; k advances even when the tree is full."""
        st = self.stage
        f = st.formation
        tree = self.tree
        for _ in range(n_samples):
            self.k += 1
            if tree.full:
                continue
            s = self.sampler(self.k)
            near = tree.nearest(s)
            m = expand_segment(
                tree.C[near],
                float(tree.H[near]),
                tree.X[near],
                tree.F[near],
                s,
                st.goal_c,
                st.goal_r_tree,
                f.SA,
                f.bA,
                f.yawA,
                f.SG,
                f.bG,
                self.tm,
                self.horizon_nodes,
                f.gain,
                f.speed,
                f.turn_radius,
                f.reverse_speed,
                EPS_SAMPLE_M,
                self._bufC,
                self._bufH,
                self._bufX,
                self._bufF,
            )
            if m:
                C = self._bufC[:m]
                slots = tree.add_nodes(
                    near,
                    C,
                    self._bufH[:m],
                    self._bufX[:m],
                    self.k,
                    0,
                    self.cost_to_go(C),
                    F=self._bufF[:m],
                )
                if self.stage_index not in self.tree_reached and tree.hgoal[slots[-1]] == 0.0:
                    self.tree_reached[self.stage_index] = self.tick

    # -- Alg. 2 ---------------------------------------------------------------------------
    def node_refs(self, slot: int) -> tuple[np.ndarray, np.ndarray]:
        return self.stage.formation.references(self.tree.C[slot], float(self.tree.H[slot]))

    def cycle(
        self, tick: int, team_meas: list[np.ndarray | None], k_others: list[int]
    ) -> CycleResult:
        """One iteration of Alg. 2 at ``tick`` (team-order measured states, None = missing)."""
        t0 = time.perf_counter()
        self.tick = tick
        self._corr_cache = None
        events: list[str] = []
        k_team = min([self.k, *k_others])
        tree = self.tree
        tree.cut_to_k(k_team)
        self.k = k_team
        if not self.arrived and tree.tick[tree.root] != tick:
            raise RuntimeError(f"tree root at tick {tree.tick[tree.root]}, cycle at {tick}")
        pred = self._unpack(tree.X[tree.root].copy())
        team_x: list[np.ndarray] = []
        for t in range(self.team.n):
            m = team_meas[t]
            if m is None:
                p = pred[t]
                m = p if p is not None else self._x0[t]
            team_x.append(np.asarray(m, dtype=np.float64))
        st = self.stage
        if self._resync_at == tick:
            # determinism rule 4: a team reset from this tick's broadcast states, done by
            # every robot that saw the mismatch, identically
            self._resync_at = None
            self.resyncs += 1
            events.append("resync")
            self._safety_refs = None
            self._reset_root(team_x, tick)
            self.expand(self.team.scenario.planner.initial_samples)
            k_team = self.k
            tree = self.tree
            pred = self._unpack(tree.X[tree.root].copy())
        # -- stage switch on the root (shared data) --
        if not self.arrived and tree.hgoal[tree.root] == 0.0:
            self.stage_reached[st.index] = tick
            events.append(f"stage {st.stage.name} reached")
            if st.index + 1 < len(self.stages):
                self._enter_stage(st.index + 1, team_x, tick)
                events.append(f"stage {self.stage.stage.name} begins")
                self.expand(self.team.scenario.planner.initial_samples)
                k_team = self.k
                tree = self.tree
                st = self.stage
                pred = self._unpack(tree.X[tree.root].copy())
            else:
                self.arrived = True
                events.append("final goal reached by the plan")
        refA = np.array([h for h in self._hold[: self.team.nA]]).reshape(self.team.nA, 4)
        refG = np.array([h for h in self._hold[self.team.nA :]]).reshape(self.team.nG, 3)
        safety = False
        if self.arrived:
            pred = [None] * self.team.n  # the plan has ended: nothing left to predict
            ra, rg = self.node_refs(tree.root)
            refA[st.activeA] = ra
            refG[st.activeG - self.team.nA] = rg
        else:
            x_meas = self._pack(team_x)
            path = self._checked_path(x_meas, team_x, pred)
            if len(path) < 2:
                safety = True
                self.safety_count += 1
                events.append("safety action")
                if self._safety_refs is None:
                    # latch the stop point: hovering/braking at a fixed point, not at the
                    # latest (noisy, wind-blown) measurement, which would make the team drift
                    # UAVs hover at the planned position (the wind offset of the measured
                    # one would otherwise be latched in and doubled); UGVs brake where they are
                    self._safety_refs = (
                        np.array(
                            [
                                Team.safety_reference(pred[t] if pred[t] is not None else team_x[t])
                                for t in st.activeA
                            ]
                        ).reshape(-1, 4),
                        np.array([Team.safety_reference(team_x[t]) for t in st.activeG]).reshape(
                            -1, 3
                        ),
                    )
                ra, rg = self._safety_refs
                refA[st.activeA] = ra
                refG[st.activeG - self.team.nA] = rg
                xn = np.empty_like(x_meas)
                posA = np.empty((st.activeA.size, 3))
                posG = np.empty((st.activeG.size, 2))
                floor = np.zeros(st.active.size + 3)
                x_from = x_meas
                if self.team.scenario.planner.reset_from == "predicted":
                    x_from = self._pack(
                        [p if p is not None else m for p, m in zip(pred, team_x, strict=True)]
                    )
                team_cycle(
                    x_from,
                    ra,
                    rg,
                    st.activeA.size,
                    st.activeG.size,
                    self.tm,
                    np.zeros(3),
                    False,
                    posA,
                    posG,
                    floor,
                    xn,
                )
                after = list(team_x)
                for t, xs in zip(st.active, self._split(xn), strict=True):
                    after[t] = xs
                self._reset_root(after, tick + 1)
            else:
                self._safety_refs = None
                ra, rg = self._corrected_refs(path[1], team_x, pred)
                refA[st.activeA] = ra
                refG[st.activeG - self.team.nA] = rg
                tree.prune_to_subtree(path[1])
        self.committed_fp = self.tree.fingerprint()
        self.fp_history[tick] = self.committed_fp
        t1 = time.perf_counter()
        if not self.arrived:
            self.expand(self.budget)
        t2 = time.perf_counter()
        for e in events:
            self.events.append((tick, e))
        return CycleResult(
            tick=tick,
            refA=refA,
            refG=refG,
            safety=safety,
            k_team=k_team,
            stage=st.index,
            arrived=self.arrived,
            prediction=pred,
            plan_ms=1e3 * (t1 - t0),
            expand_ms=1e3 * (t2 - t1),
            events=events,
        )

    def _split(self, flat: np.ndarray) -> list[np.ndarray]:
        """Copies of the active robots' states (stage order) from a packed team state."""
        views = self._unpack(flat)
        return [np.array(views[t]) for t in self.stage.active]

    def _correction(self, team_x, pred) -> tuple[np.ndarray, np.ndarray]:
        """h of Eq. 21: alpha * P(x_hat - x) for the UAVs and UGVs in the tree."""
        st = self.stage
        a = self.alpha

        def error(ids: np.ndarray, width: int) -> np.ndarray:
            if not ids.size:
                return np.zeros((0, width))
            X = np.array([team_x[t] for t in ids])
            P = np.array([pred[t] for t in ids])
            return Team.project(P) - Team.project(X)

        ca = error(st.activeA, 4)
        cg = error(st.activeG, 3)
        for c in (ca, cg):
            c[:, -1] = np.arctan2(np.sin(c[:, -1]), np.cos(c[:, -1]))
        return a * ca, a * cg

    def _corrected_refs(self, slot: int, team_x, pred) -> tuple[np.ndarray, np.ndarray]:
        ra, rg = self.node_refs(slot)
        if self.alpha == 0.0:
            return ra, rg
        if self._corr_cache is not None and self._corr_cache[0] == (self.tick, slot):
            return self._corr_cache[1], self._corr_cache[2]
        ca, cg = self._correction(team_x, pred)
        ra2 = ra + ca
        rg2 = rg + cg
        # Alg. 2 lines 10-11: drop the correction of a robot whose reference leaves W_free
        mA = np.empty(ra2.shape[0], dtype=np.bool_)
        mG = np.empty(rg2.shape[0], dtype=np.bool_)
        refs_free_mask(ra2, rg2, self.tm, mA, mG)
        ra2[~mA] = ra[~mA]
        rg2[~mG] = rg[~mG]
        self._corr_cache = ((self.tick, slot), ra2, rg2)
        return ra2, rg2

    def _checked_path(self, x_meas: np.ndarray, team_x, pred) -> list[int]:
        """Best path after the lazy check (may remove infeasible subtrees)."""
        tree = self.tree
        st = self.stage
        w = self.team.scenario.planner.path_time_weight * st.formation.speed * self.cycle_s
        for _ in range(16):
            best = tree.best_node(w)
            path = tree.path_to(best)
            if len(path) < 2 or self.lazy_nodes == 0:
                return path
            steps = path[1 : 1 + self.lazy_nodes]
            L = len(steps)
            refsA = np.empty((L, st.activeA.size, 4))
            refsG = np.empty((L, st.activeG.size, 3))
            for j, s in enumerate(steps):
                if j == 0:
                    refsA[0], refsG[0] = self._corrected_refs(s, team_x, pred)
                else:
                    refsA[j], refsG[j] = self.node_refs(s)
            out = np.empty((L, x_meas.size))
            r0A, r0G = self.node_refs(tree.root)
            bad = check_path(
                x_meas, r0A, r0G, refsA, refsG, st.activeA.size, st.activeG.size, self.tm, L, out
            )
            if bad >= L:
                return path
            tree.remove_subtree(steps[bad])
        return [tree.root]

    # -- temporary (replaced by the Agent reshaping) --
    def best_path(self) -> list[int]:
        w = self.team.scenario.planner.path_time_weight * self.stage.formation.speed * self.cycle_s
        best = self.tree.best_node(w)
        return self.tree.path_to(best) if best >= 0 else []

    def predictions(self) -> list[np.ndarray | None]:
        return self._unpack(self.tree.X[self.tree.root].copy())

    def set_budget(self, n: int) -> None:
        self.budget = int(n)

    k_clamps = 0
