"""Planner behaviour on layouts nobody tuned for (issue 11): cars backing out of a tight
start, slots assigned and fitted to where the robots are, and constraint floors that
repeated resets from noisy states cannot erode."""

from __future__ import annotations

import math
from importlib import resources

import numpy as np
import pytest
import tomllib

from mrptree.agent import EPS_SAMPLE_M, Agent
from mrptree.mission import SLOT_MATCH_M, fit_slots, plan_stages
from mrptree.planning.kernels import (
    CHECK_CARRY_TOLERANCE_M,
    HARD_PAIR_CLEARANCE_M,
    RATCHET_TOLERANCE_M,
    check_path,
    expand_segment,
    hard_floors,
    reset_floors,
    start_floors,
    team_slack,
)
from mrptree.scenario import parse_scenario
from mrptree.team import Team


def _bundled() -> dict:
    text = (resources.files("mrptree") / "data/scenarios/sar_1uav_4ugv.toml").read_text()
    return tomllib.loads(text)


def _cars(starts, yaw, radius, goal, extra_obstacles=(), noise=None, **planner):
    """A UGV-only, one-stage scenario from the bundled one (same world and settings)."""
    d = _bundled()
    d["name"] = "cars"
    d["groups"] = [dict(g, radius_m=radius) for g in d["groups"] if g["type"] == "ugv"]
    d["workspace"]["obstacles"] += [dict(min_m=list(a), max_m=list(b)) for a, b in extra_obstacles]
    d["robots"] = [
        {"name": f"ugv{i}", "type": "ugv", "group": "ground", "start": list(p), "yaw_rad": yaw}
        for i, p in enumerate(starts)
    ]
    d["mission"] = {
        "stages": [
            {
                "name": "go",
                "groups": ["ground"],
                "formation": "separate",
                "goal": {"center_m": list(goal), "radius_m": 5.0},
            }
        ]
    }
    if noise is not None:
        d["noise"] = noise
    d["planner"].update(planner)
    return parse_scenario(d, "<test>")


def _ring(c, r, n, phase=0.0):
    return [
        (
            c[0] + r * math.cos(phase + 2 * math.pi * i / n),
            c[1] + r * math.sin(phase + 2 * math.pi * i / n),
        )
        for i in range(n)
    ]


# -- tight starts ------------------------------------------------------------------------


@pytest.mark.timeout(300)
def test_cars_facing_a_wall_back_out_toward_a_goal_behind_them():
    """Four cars facing north, the top one 2 m from a wall, the goal to the south: a
    segment toward a sample behind them backs up (heading kept) instead of turning
    through the wall, and the tree grows away from the wall."""
    c = (15.0, 32.0)
    sc = _cars(
        _ring(c, 2.0, 4, math.pi / 2),
        math.pi / 2,
        2.0,
        (6.0, 6.0),
        extra_obstacles=[((10.0, 36.0, 0.0), (20.0, 37.0, 3.0))],
        noise={"profile": "none"},
        initial_samples=0,
    )
    a = Agent(Team(sc), None)
    st = a.stage
    t = a.tree
    c0 = t.C[t.root].copy()
    h0 = float(t.H[t.root])
    x0 = t.X[t.root].copy()
    ra, rg = st.formation.references(c0, h0)
    fl = np.empty(a.nf)
    start_floors(x0, ra, rg, st.activeA.size, st.activeG.size, a.tm, fl)
    s = c0 + np.array([0.0, -4.0])
    m = expand_segment(c0, h0, x0, fl, s, a.ctx.fk, a.tm, EPS_SAMPLE_M, a.ctx.buf)
    assert m > 0
    end = a.ctx.buf.C[m - 1]
    assert np.linalg.norm(end - s) < np.linalg.norm(c0 - s) - 1.0
    dh = np.arctan2(np.sin(a.ctx.buf.H[:m] - h0), np.cos(a.ctx.buf.H[:m] - h0))
    assert np.max(np.abs(dh)) < 0.3  # backed up: the cars still face the wall
    a.expand(1500)
    assert float(np.min(a.tree.C[: a.tree.n, 1])) < c[1] - 3.0


# -- slots --------------------------------------------------------------------------------


def _seg_cross(p1, p2, q1, q2) -> bool:
    def orient(a, b, c):
        return np.sign((b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]))

    return (
        orient(p1, p2, q1) * orient(p1, p2, q2) < 0 and orient(q1, q2, p1) * orient(q1, q2, p2) < 0
    )


def _stage(sc, starts):
    team = Team(sc)
    st = plan_stages(team)[0]
    x = team.initial_states()
    return team, st, x


@pytest.mark.timeout(120)
def test_slots_are_assigned_to_the_nearest_robots_not_in_declared_order():
    c = (15.0, 30.0)
    starts = _ring(c, 2.0, 4, math.pi)  # robot i stands on slot i + 2 (mod 4)
    sc = _cars(starts, 0.0, 2.0, (6.0, 6.0))
    team, st, x = _stage(sc, starts)
    pos = np.array([xi[:2] for xi in x])
    for mode, far in (("fixed", True), ("assign", False), ("adapt", False)):
        f = fit_slots(team, st, x, mode).formation
        _, rg = f.references(f.centre_of(np.zeros((0, 3)), pos), 0.0)
        dev = np.linalg.norm(rg[:, :2] - pos, axis=1)
        assert (dev.max() > 3.0) if far else (dev.max() < 1e-6), mode


@pytest.mark.timeout(120)
def test_assigned_paths_to_the_slots_do_not_cross():
    rng = np.random.default_rng(7)
    done = 0
    while done < 20:
        p = rng.uniform([17.0, 27.0], [25.0, 35.0], size=(6, 2))
        d = np.linalg.norm(p[:, None] - p[None], axis=-1) + 9.0 * np.eye(6)
        if d.min() < 1.3:
            continue
        done += 1
        starts = [tuple(q) for q in p]
        sc = _cars(starts, 0.0, 3.0, (6.0, 6.0))
        team, st, x = _stage(sc, starts)
        f = fit_slots(team, st, x, "assign").formation
        pos = np.array([xi[:2] for xi in x])
        _, rg = f.references(f.centre_of(np.zeros((0, 3)), pos), 0.0)
        for i in range(6):
            for j in range(i + 1, 6):
                assert not _seg_cross(pos[i], rg[i, :2], pos[j], rg[j, :2])


@pytest.mark.timeout(120)
def test_cars_started_as_two_rings_keep_their_shape():
    """Nine cars of one 3.2 m circle started on rings of 1.4 m and 3.2 m (as wide as the
    circle): ``adapt`` keeps the shape they stand in, ``assign`` does not."""
    c = (20.0, 32.0)
    starts = _ring(c, 1.4, 3, 0.3) + _ring(c, 3.2, 6)
    sc = _cars(starts, -2.35, 3.2, (6.0, 6.0))
    team, st, x = _stage(sc, starts)
    pos = np.array([xi[:2] for xi in x])
    f = fit_slots(team, st, x, "adapt").formation
    assert not f.morph
    _, rg = f.references(f.centre_of(np.zeros((0, 3)), pos), 0.0)
    assert np.max(np.linalg.norm(rg[:, :2] - pos, axis=1)) < 1e-9
    g = fit_slots(team, st, x, "assign").formation
    _, rg2 = g.references(g.centre_of(np.zeros((0, 3)), pos), 0.0)
    assert np.max(np.linalg.norm(rg2[:, :2] - pos, axis=1)) > SLOT_MATCH_M


@pytest.mark.timeout(120)
@pytest.mark.parametrize("outer", [4.6, 6.0])
def test_cars_started_wider_than_their_formation_get_one_that_morphs(outer):
    """Nine cars of one 3.2 m circle started on rings of 1.4 m and ``outer`` (wider than
    the circle plus rho): the formation gets a morph coordinate; at the centre fitted to
    the cars it is their own shape (lam = 0, references on the cars), at lam = 1 the
    declared circle (assigned); ``assign`` leaves the cars off their slots."""
    c = (20.0, 32.0)
    starts = _ring(c, 1.4, 3, 0.3) + _ring(c, outer, 6)
    sc = _cars(starts, -2.35, 3.2, (6.0, 6.0))
    team, st, x = _stage(sc, starts)
    pos = np.array([xi[:2] for xi in x])
    f = fit_slots(team, st, x, "adapt").formation
    assert f.morph and f.dim == 3
    c0 = f.centre_of(np.zeros((0, 3)), pos)
    assert c0[2] == pytest.approx(0.0, abs=1e-9)
    _, rg = f.references(c0, 0.0)
    assert np.max(np.linalg.norm(rg[:, :2] - pos, axis=1)) < 1e-9
    c1 = c0.copy()
    c1[2] = 1.0
    _, rg1 = f.references(c1, 0.0)
    np.testing.assert_allclose(np.linalg.norm(rg1[:, :2] - c0[:2], axis=1), 3.2, atol=1e-9)
    # Eq. 20's morph block: the slots' total displacement between the two shapes
    assert f.metric_groups[-1][:2] == (2, 3)
    assert f.metric_groups[-1][2] == pytest.approx(np.sum(np.linalg.norm(rg1 - rg, axis=1)[:]))
    g = fit_slots(team, st, x, "assign").formation
    assert not g.morph
    _, rg2 = g.references(g.centre_of(np.zeros((0, 3)), pos), 0.0)
    assert np.max(np.linalg.norm(rg2[:, :2] - pos, axis=1)) > SLOT_MATCH_M


@pytest.mark.timeout(120)
def test_cars_on_their_slots_get_no_morph(sar1):
    team = Team(sar1)
    st = plan_stages(team)[1]
    f = fit_slots(team, st, team.initial_states(), "adapt").formation
    assert not f.morph and f is st.formation


# -- floors --------------------------------------------------------------------------------


def _floors_case(sep):
    c = (15.0, 30.0)
    starts = [(c[0] - sep / 2, c[1]), (c[0] + sep / 2, c[1])]
    sc = _cars(starts, 0.0, sep / 2, (6.0, 6.0), noise={"profile": "none"}, initial_samples=0)
    return Agent(Team(sc), None)


@pytest.mark.timeout(120)
def test_reset_floors_never_below_the_floors_they_carry():
    """reset_floors >= the carried floor where the state still meets it, and = the slack
    (only move away) where the state is below it; the hard floor is never crossed."""
    rng = np.random.default_rng(3)
    a = _floors_case(1.5)  # rho + pair margin = 1.8 m: the pair is relaxed
    st = a.stage
    nA, nG = st.activeA.size, st.activeG.size
    x_root = a.tree.X[a.tree.root].copy()
    ra, rg = a.node_refs(a.tree.root)
    prev = a.tree.F[a.tree.root].copy()
    nS = nA + nG + 3
    posA, posG = np.empty((nA, 3)), np.empty((nG, 2))
    hard = np.empty_like(prev)
    hard_floors(nA, nG, a.tm, hard)
    for _ in range(200):
        x = x_root.copy()
        x[[0, 1, 5, 6]] += rng.normal(0.0, 0.1, 4)
        out = np.empty_like(prev)
        reset_floors(x, ra, rg, nA, nG, a.tm, prev, out)
        cur = np.empty(nS)
        team_slack(x, nA, nG, a.tm, posA, posG, cur)
        for i in range(nS):
            if cur[i] >= prev[i]:
                assert out[i] >= prev[i]
            else:
                assert out[i] == max(cur[i], min(hard[i], prev[i]))
        prev = out


@pytest.mark.timeout(120)
@pytest.mark.parametrize("noise_m", [0.0, 0.05, 0.1])
def test_repeated_noisy_resets_do_not_walk_a_pair_floor_down(noise_m):
    """A pair started inside its margin (1.65 m, rho + pair margin 1.8 m), reset 300
    times; before each reset the pair is put where the floors let a plan take it (its
    floor, the worst case) and measured with noise. The separation plans may reach never
    falls more than the ratchet tolerance plus the noise below where it started, nor below
    the hard floor rho + 0.3 m (with the floors of a fresh start at every reset it walks
    down to the hard floor)."""
    a = _floors_case(1.65)
    rng = np.random.default_rng(11)
    st = a.stage
    need = a.team.scenario.constraints.ugv_rho_m + a.team.scenario.constraints.pair_margin_m
    q = st.activeA.size + st.activeG.size + 1  # the UGV-pair slack
    x0 = [x.copy() for x in a._x0]
    mid = 0.5 * (x0[0][:2] + x0[1][:2])
    lowest = np.inf
    for tick in range(1, 301):
        floor = a.tree.F[a.tree.root][q]  # what plans from the root are held to
        sep = need + floor  # the closest a plan from this root may bring the pair
        lowest = min(lowest, sep)
        meas = [x.copy() for x in x0]
        meas[0][:2] = mid - np.array([sep / 2, 0.0]) + rng.normal(0.0, noise_m, 2)
        meas[1][:2] = mid + np.array([sep / 2, 0.0]) + rng.normal(0.0, noise_m, 2)
        a._reset_root(meas, tick, prev_floors=a.tree.F[a.tree.root].copy())
    # never below the hard floor, which sits above the G boundary rho
    assert lowest >= a.team.scenario.constraints.ugv_rho_m + HARD_PAIR_CLEARANCE_M - 1e-9
    if noise_m == 0.0:
        assert lowest >= 1.65 - RATCHET_TOLERANCE_M - 1e-9


@pytest.mark.timeout(120)
def test_a_morphing_formation_reaches_the_goal_only_in_a_shape_that_fits_it():
    """The cost-to-go of a morphing formation: that of its centre for the declared shape
    (lam = 1), positive at the goal centre for a start shape wider than the goal region,
    and the agent uses it."""
    from mrptree.agent import ShapeCostToGo
    from mrptree.planning.heuristic import EuclideanHeuristic

    c = (20.0, 32.0)
    starts = _ring(c, 1.4, 3, 0.3) + _ring(c, 6.0, 6)
    sc = _cars(starts, -2.35, 3.2, (6.0, 6.0), initial_samples=0)
    team, st, x = _stage(sc, starts)
    f = fit_slots(team, st, x, "adapt").formation
    assert f.morph
    base = EuclideanHeuristic(st.goal_c, st.goal_r_tree)
    h = ShapeCostToGo(base, f, st.goal_r)
    g = np.array([*st.goal_c, 1.0])
    assert h(g)[0] == 0.0
    far = np.array([15.0, 20.0, 1.0])
    assert h(far)[0] == pytest.approx(base(far)[0])
    wide = np.array([*st.goal_c, 0.0])  # the start shape, 6 m wide, in a 5 m goal region
    assert h(wide)[0] == pytest.approx(6.0 - (st.goal_r - 0.3), abs=1e-6)
    a = Agent(Team(sc), None)
    assert isinstance(a.cost_to_go, ShapeCostToGo)


@pytest.mark.timeout(120)
def test_a_pair_below_the_hard_floor_may_only_move_away():
    """Floors of a pair measured closer than rho + HARD_PAIR_CLEARANCE_M: its slack
    exactly (no tolerance to slip), and the hard floor itself lies above rho."""
    a = _floors_case(1.25)
    st = a.stage
    nA, nG = st.activeA.size, st.activeG.size
    q = nA + nG + 1  # the UGV-pair slack
    x = a._pack(a._x0)
    ra, rg = a.node_refs(a.tree.root)
    fl = np.empty(a.nf)
    start_floors(x, ra, rg, nA, nG, a.tm, fl)
    cur = np.empty(nA + nG + 3)
    team_slack(x, nA, nG, a.tm, np.empty((nA, 3)), np.empty((nG, 2)), cur)
    assert fl[q] == cur[q]
    hard = np.empty(a.nf)
    hard_floors(nA, nG, a.tm, hard)
    c = a.team.scenario.constraints
    need = c.ugv_rho_m + c.pair_margin_m
    assert need + hard[q] == pytest.approx(c.ugv_rho_m + HARD_PAIR_CLEARANCE_M)


@pytest.mark.timeout(120)
@pytest.mark.parametrize("carry_on", [True, False])
def test_lazy_checks_hold_a_closing_pair_to_where_it_was(carry_on):
    """Two parked cars 1.65 m apart (inside their 1.8 m margin) measured 1 cm closer every
    cycle, references where they stand: no single check sees the pair close (the cars
    are parked), but once below the hard floor (rho + 0.3 m) the floors the checks
    carry fail it within the carry tolerance; checks that start afresh from each
    measurement (the mutation) pass it all the way down, through rho."""
    a = _floors_case(1.65)
    st = a.stage
    nA, nG = st.activeA.size, st.activeG.size
    c = a.team.scenario.constraints
    hard_sep = c.ugv_rho_m + HARD_PAIR_CLEARANCE_M
    x0 = [x.copy() for x in a._x0]
    mid = 0.5 * (x0[0][:2] + x0[1][:2])
    carry = np.full(nA + nG + 3, -np.inf)
    failed_at = None
    for step in range(60):
        sep = 1.65 - 0.01 * step
        meas = [x.copy() for x in x0]
        meas[0][:2] = mid - np.array([sep / 2, 0.0])
        meas[1][:2] = mid + np.array([sep / 2, 0.0])
        x = a._pack(meas)
        rg = np.array([Team.safety_reference(m) for m in meas])
        ra = np.zeros((0, 4))
        L = 10
        refsA = np.zeros((L, 0, 4))
        refsG = np.ascontiguousarray(np.broadcast_to(rg, (L, *rg.shape)))
        out = np.empty((L, x.size))
        if not carry_on:
            carry = np.full(nA + nG + 3, -np.inf)
        if check_path(x, ra, rg, refsA, refsG, nA, nG, a.tm, L, out, carry) < L:
            failed_at = sep
            break
    if carry_on:
        assert failed_at is not None
        assert hard_sep - CHECK_CARRY_TOLERANCE_M - 0.021 <= failed_at < hard_sep
    else:
        assert failed_at is None  # down to 1.06 m < rho = 1.2 m


# -- after the plan has ended ------------------------------------------------------------


def _arrived(starts, radius, goal):
    """Two cars (declared slot order, no noise) whose plan has ended with the formation
    centred at (11, 7): the agent and the cars' states."""
    sc = _cars(
        starts,
        0.0,
        radius,
        goal,
        noise={"profile": "none"},
        initial_samples=0,
        slot_assignment="fixed",
    )
    a = Agent(Team(sc), None)
    x = [xx.copy() for xx in a._x0]
    a.tree.set_root(np.array([11.0, 7.0]), 0.0, a._pack(x), 0, 0, 0.0, f=a.tree.F[a.tree.root])
    a.arrived = True
    return a, x


@pytest.mark.timeout(120)
def test_after_the_plan_ends_cars_do_not_drive_through_each_other():
    """The plan ends with its slots swapped against where the cars stand (car 0 at
    x = 10 with its slot at 14, car 1 at 12 with its slot at 8): driving straight to them
    the cars meet head on. The arrival phase finds that with its check and re-assigns the
    slots (each car to the near one); when no candidate passes, the safety action."""
    a, x = _arrived([(10.0, 7.0), (12.0, 7.0)], 3.0, (11.0, 7.0))
    _, rg = a.node_refs(a.tree.root)
    assert rg[0, 0] == pytest.approx(14.0) and rg[1, 0] == pytest.approx(8.0)
    events: list[str] = []
    _, got, safety = a._arrival_refs(a._pack(x), x, events)
    assert not safety
    assert got[0, 0] == pytest.approx(8.0) and got[1, 0] == pytest.approx(14.0)
    # slots 1 m apart (a formation narrower than its pair margin) for cars parked 1.3 m
    # apart outside the goal region: every candidate brings the pair closer, below where
    # it stands (under its hard floor it may only move away): the safety action
    b, x2 = _arrived([(10.35, 7.0), (11.65, 7.0)], 0.5, (18.0, 7.0))
    _, rg2, safety2 = b._arrival_refs(b._pack(x2), x2, events)
    assert safety2
    np.testing.assert_allclose(rg2[:, :2], np.array([[10.35, 7.0], [11.65, 7.0]]))
    assert "safety action (closing on the final slots)" in events


# -- UAVs near the floor and in the wind --------------------------------------------------


def _uav_pair():
    """Two UAVs only, one stage, the bundled towers, both starting 1 m above the ground
    (inside their obstacle margin of the floor), in the default noise and 5 m/s wind."""
    d = _bundled()
    d["groups"] = [g for g in d["groups"] if g["type"] == "uav"]
    d["robots"] = [
        {"name": "uav0", "type": "uav", "group": "air", "start": [6.0, 4.0, 1.0]},
        {"name": "uav1", "type": "uav", "group": "air", "start": [6.0, 7.0, 1.0]},
    ]
    d["mission"] = {
        "stages": [
            {
                "name": "search",
                "groups": ["air"],
                "formation": "separate",
                "sample_altitude_m": [1.5, 4.0],
                "goal": {"center_m": [21.0, 33.0], "radius_m": 5.0},
            }
        ]
    }
    return parse_scenario(d, "<test>")


@pytest.mark.timeout(300)
@pytest.mark.parametrize("seed", [2, 3])
def test_uavs_starting_near_the_floor_climb_out_and_fly(seed):
    """The issue's case (seeds 2 and 3 never left the start area, about 3000 safety actions
    each, the pair drifting downwind while 'hovering'): the pair climbs out of the floor's
    margin and flies the 35 m in well under a minute, with few safety actions and no
    contact."""
    from mrptree.sim.run import MissionRunner

    res = MissionRunner(
        _uav_pair().model_copy(update={"seed": seed}), planners="shared", max_duration_s=90.0
    ).run()
    s = res.summary
    assert s.mission_complete and s.completion_time_s < 45.0
    assert s.safety_actions <= 10
    assert (s.collisions.obstacle, s.collisions.inter_robot) == (0, 0)
    z = res.log["true_uav"][:, :, 2]
    t = res.log["t"]
    assert z[t > 5.0].min() > 1.0  # out of the start height within 5 s and never back down
