"""Mission stages (paper Sec. 5.4): search, then rescue, each with its goal region.

A stage names the groups that move in the tree, its goal disc and its formation mode.
The *search* stage puts only the UAV group in the tree and ends when the executed plan
(the tree's root) brings the UAV formation centre into the UGVs' region; the *rescue*
stage puts the whole team in air-ground formation and ends when the root's centre is in
the base region. The mission is complete when every robot is inside the last region.
Stage decisions read only the tree root (shared by every robot), never local data.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from scipy.optimize import linear_sum_assignment

from mrptree.formation import Formation, build_formation
from mrptree.scenario import Scenario, Stage
from mrptree.team import Team

TURN_RADIUS_FACTOR = 1.5
"""Default radius of a car formation's centre path, in minimum turning radii of its cars:
headroom for the tracking law (pure pursuit lags, and needs steering left to correct)."""


REVERSE_SPEED_FACTOR = 0.8
"""Centre speed limit when backing up, in reverse speed limits of the group's cars
(headroom for the along-track lag of the tracking law)."""


@dataclass(frozen=True)
class StagePlan:
    index: int
    stage: Stage
    activeA: np.ndarray
    """Team-order indices of the UAVs in the tree."""
    activeG: np.ndarray
    formation: Formation
    goal_c: np.ndarray
    goal_r_tree: float
    """Radius within which the formation centre counts as at the goal."""
    goal_r: float
    """Radius of the region every robot must be in."""

    @property
    def active(self) -> np.ndarray:
        return np.concatenate([self.activeA, self.activeG])

    def goal_sample(self) -> np.ndarray:
        g = np.empty(self.formation.dim)
        g[:2] = self.goal_c
        if self.formation.dim == 3:
            g[2] = 0.5 * (self.formation.lo[2] + self.formation.hi[2])
        return g

    def in_goal(self, C: np.ndarray) -> np.ndarray:
        """Whether centres ``C`` (m, D) are inside the goal disc."""
        return np.linalg.norm(np.atleast_2d(C)[:, :2] - self.goal_c, axis=1) <= self.goal_r_tree


def plan_stages(team: Team) -> list[StagePlan]:
    sc: Scenario = team.scenario
    out = []
    for si, st in enumerate(sc.mission.stages):
        groups = [sc.group(g) for g in st.groups]
        activeA: list[int] = []
        activeG: list[int] = []
        uav_groups = []
        ugv_groups = []
        turn_radii: list[float] = []
        reverse_speeds: list[float] = []
        for g in groups:
            members = [t for t, i in enumerate(team.order) if sc.robots[i].group == g.name]
            (activeA if g.type == "uav" else activeG).extend(members)
            if g.type == "uav":
                yaw = sc.robots[team.order[members[0]]].yaw_rad if members else 0.0
                uav_groups.append((len(members), g.radius_m, g.phase_rad, g.altitude_m, yaw))
            else:
                ugv_groups.append((len(members), g.radius_m, g.phase_rad))
                if g.turn_radius_m is not None:
                    r_turn = g.turn_radius_m
                else:
                    r_min = max(team.params[t].min_turning_radius_m for t in members)
                    r_turn = TURN_RADIUS_FACTOR * r_min
                turn_radii.append(r_turn)
                v_rev = min(team.controllers[t].cparams.max_reverse_speed_m_s for t in members)
                reverse_speeds.append(REVERSE_SPEED_FACTOR * v_rev)
        speed = min(g.speed_m_s for g in groups)
        gain = min(g.gain_1_s for g in groups)
        form = build_formation(
            st.formation,
            uav_groups,
            ugv_groups,
            (sc.workspace.size_m[0], sc.workspace.size_m[1], sc.workspace.size_m[2]),
            speed=speed,
            gain=gain,
            sample_altitude=st.sample_altitude_m,
            turn_radius=max(turn_radii, default=0.0),
            reverse_speed=min(reverse_speeds, default=0.0),
        )
        r_tree = max(st.goal.radius_m - form.radius - 0.5, 0.25 * st.goal.radius_m)
        out.append(
            StagePlan(
                index=si,
                stage=st,
                activeA=np.asarray(activeA, dtype=np.int64),
                activeG=np.asarray(activeG, dtype=np.int64),
                formation=form,
                goal_c=np.asarray(st.goal.center_m, dtype=np.float64),
                goal_r_tree=float(r_tree),
                goal_r=float(st.goal.radius_m),
            )
        )
    return out


SLOT_MATCH_M = 0.3
"""A robot this close to its slot (after the assignment) is already in formation."""


def _assign(pos: np.ndarray, slots: np.ndarray) -> np.ndarray:
    """Slot of each robot minimising the sum of squared distances (identity on ties)."""
    n = pos.shape[0]
    ident = np.arange(n)
    if n < 2:
        return ident
    cost = np.sum((pos[:, None, :] - slots[None, :, :]) ** 2, axis=-1)
    _, col = linear_sum_assignment(cost)
    if cost[ident, col].sum() < cost[ident, ident].sum() - 1e-9:
        return np.asarray(col, dtype=np.int64)
    return ident


def fit_slots(
    team: Team, st: StagePlan, team_x: list[np.ndarray], mode: str = "adapt"
) -> StagePlan:
    """The stage's formation fitted to where its robots are when the stage begins.

    ``mode``:

    * ``"fixed"``: robot ``j`` of a type takes the ``j``-th slot of that type (the
      declared order);
    * ``"assign"``: the slots of each type are assigned by a minimum sum of squared
      distances from the robots (``scipy.optimize.linear_sum_assignment``) at the
      formation centre that best fits them, twice (centre, assignment, centre,
      assignment). With squared distances the robots' straight lines to their slots do
      not cross;
    * ``"adapt"``: ``"assign"``, then, when a car is still more than
      :data:`SLOT_MATCH_M` from its slot, the cars keep the shape they stand in
      (their offsets from their centre become the ground slots) provided no pair of
      them violates G (at least rho apart) and the shape is no wider than the declared
      one plus the cars' rho: cars cannot slide sideways into slots, and a ring started
      as two rings would otherwise have to form up in place. A pair standing inside its
      planning margin stays where it is (its floor is relaxed and cannot erode, see
      :func:`mrptree.planning.kernels.reset_floors`) instead of being driven closer.

    Computed from the broadcast states ``team_x`` (shared data), so every robot fits
    alike.
    """
    if mode == "fixed":
        return st
    f = st.formation
    pa = np.array([team_x[t][:3] for t in st.activeA]).reshape(-1, 3)
    pg = np.array([team_x[t][:2] for t in st.activeG]).reshape(-1, 2)
    permA = np.arange(f.nA)
    permG = np.arange(f.nG)
    fitted = f
    for _ in range(2):
        c = fitted.centre_of(pa, pg)
        ra, rg = f.references(c, 0.0)
        permA = _assign(pa, ra[:, :3])
        permG = _assign(pg, rg[:, :2])
        fitted = f.with_slots(permA, permG)
    if mode == "adapt" and f.nG >= 2:
        c = fitted.centre_of(pa, pg)
        _, rg = fitted.references(c, 0.0)
        if float(np.max(np.linalg.norm(pg - rg[:, :2], axis=1))) > SLOT_MATCH_M:
            off = pg - pg.mean(axis=0)
            rho = team.scenario.constraints.ugv_rho_m
            d = np.linalg.norm(pg[:, None, :] - pg[None, :, :], axis=-1)
            iu = np.triu_indices(f.nG, 1)
            wide = float(np.max(np.linalg.norm(off, axis=1)))
            if np.all(d[iu] >= rho) and wide <= f.radius + rho:
                # ground slots: the cars' offsets from their mean (the centre, S = I)
                fitted = replace(f.with_slots(permA, permG, bG=off), radius=max(f.radius, wide))
    if fitted is f:
        return st
    return replace(st, formation=fitted)


def reachability(team: Team, sigmas: np.ndarray | None = None) -> list[dict]:
    """Whether each stage's formation can reach its goal through the free space its
    planning margins leave (sized from ``sigmas`` or the declared ``position_sigma_m``).

    For each stage: the geodesic field of the stage's formation
    (:class:`~mrptree.planning.heuristic.GeodesicHeuristic`, cells free when every slot
    clears its planning radius), evaluated at where the stage starts (the centre of the
    robots' starts when none of them moved in an earlier stage, else the previous goal's
    centre). ``reachable`` False: no free path of grid cells joins start and goal, e.g.
    the margins sized from uncertainty no longer fit a passage.
    """
    from mrptree.planning.heuristic import UNREACHABLE_COST, GeodesicHeuristic

    x0 = team.initial_states()
    out = []
    moved: set[int] = set()
    prev_goal: np.ndarray | None = None
    for st in plan_stages(team):
        tm = team.kernel_tuple(st.activeA, st.activeG, sigmas=sigmas)
        h = GeodesicHeuristic(st.formation, tm, st.goal_c, st.goal_r_tree)
        active = {int(t) for t in st.active}
        if prev_goal is None or not (active & moved):
            pa = np.array([x0[t][:3] for t in st.activeA]).reshape(-1, 3)
            pg = np.array([x0[t][:2] for t in st.activeG]).reshape(-1, 2)
            c = st.formation.centre_of(pa, pg)
        else:
            c = np.empty(st.formation.dim)
            c[:2] = prev_goal
            if st.formation.dim == 3:
                c[2] = 0.5 * (st.formation.lo[2] + st.formation.hi[2])
        cost = float(h(c)[0])
        out.append(
            {
                "stage": st.stage.name,
                "reachable": cost < UNREACHABLE_COST,
                "free_fraction": float(np.mean(h.free)),
                "geodesic_m": cost if cost < UNREACHABLE_COST else None,
            }
        )
        moved |= active
        prev_goal = st.goal_c
    return out
