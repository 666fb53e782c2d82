"""Car formations: the Dubins-like centre, the reverse fallback, the clearance-weighted
geodesic field, and the two bundled missions end to end."""

from __future__ import annotations

import math
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import pytest

from mrptree.agent import EPS_SAMPLE_M, Agent
from mrptree.mission import TURN_RADIUS_FACTOR, plan_stages
from mrptree.planning.heuristic import GeodesicHeuristic, descent_path
from mrptree.planning.kernels import expand_segment, start_floors
from mrptree.scenario import load_scenario
from mrptree.sim.run import MissionRunner
from mrptree.team import Team


def _wrap(a):
    return np.arctan2(np.sin(a), np.cos(a))


def _rescue_agent(scenario):
    """An agent in the rescue stage (whole team, air-ground formation) at the start."""
    sc = scenario.model_copy(
        update={"planner": scenario.planner.model_copy(update={"initial_samples": 0})}
    )
    a = Agent(Team(sc), None)
    a._enter_stage(1, a._x0, 0)
    return a


def _segment(a, sample, c0=None, h0=None, x0=None):
    """Alg. 1 from the root (or from a given centre/heading/team state) toward a sample."""
    st = a.stage
    f = st.formation
    t = a.tree
    c0 = t.C[t.root].copy() if c0 is None else np.asarray(c0, dtype=float)
    h0 = float(t.H[t.root]) if h0 is None else float(h0)
    x0 = t.X[t.root].copy() if x0 is None else x0
    ra, rg = f.references(c0, h0)
    fl = np.empty(a.nf)
    start_floors(x0, ra, rg, st.activeA.size, st.activeG.size, a.tm, fl)
    buf = a.ctx.buf
    m = expand_segment(
        c0, h0, x0, fl, np.asarray(sample, dtype=float), a.ctx.fk, a.tm, EPS_SAMPLE_M, buf
    )
    C = np.vstack([c0[None], buf.C[:m]])
    H = np.concatenate([[h0], buf.H[:m]])
    return m, C, H


def test_default_turn_radius_is_a_multiple_of_the_cars_minimum(sar1):
    team = Team(sar1)
    st = plan_stages(team)
    r_min = team.params[team.nA].min_turning_radius_m
    assert r_min == pytest.approx(3.0, abs=1e-9)
    assert st[0].formation.turn_radius == 0.0  # UAVs only: no heading limit
    assert st[1].formation.turn_radius == pytest.approx(TURN_RADIUS_FACTOR * r_min)
    groups = [
        g.model_copy(update={"turn_radius_m": 7.0}) if g.type == "ugv" else g for g in sar1.groups
    ]
    st2 = plan_stages(Team(sar1.model_copy(update={"groups": groups})))
    assert st2[1].formation.turn_radius == 7.0


def test_centre_path_never_turns_tighter_than_the_turn_radius(sar1_quiet):
    a = _rescue_agent(sar1_quiet)
    f = a.stage.formation
    R = f.turn_radius
    c0 = a.tree.C[a.tree.root]
    h0 = float(a.tree.H[a.tree.root])
    # a sample 90 degrees to the left of the cars' heading, 4 m away
    s = c0 + 4.0 * np.array([math.cos(h0 + math.pi / 2), math.sin(h0 + math.pi / 2)])
    m, C, H = _segment(a, s)
    assert m >= 10
    step = np.linalg.norm(np.diff(C, axis=0), axis=1)
    dh = np.abs(_wrap(np.diff(H)))
    # curvature bound, and the centre moves along its heading (forward)
    assert np.all(dh <= step / R + 1e-12)
    assert dh.max() > 0.5 * step.max() / R  # it does turn, at the limit
    d = np.diff(C, axis=0)
    np.testing.assert_allclose(d[:, 0], step * np.cos(H[1:]), atol=1e-12)
    np.testing.assert_allclose(d[:, 1], step * np.sin(H[1:]), atol=1e-12)
    assert np.all(step <= f.speed * a.cycle_s + 1e-12)
    # without the limit the heading would jump to the sample's bearing at once
    assert abs(_wrap(H[1] - h0)) < 0.2


def _parked_team(a, c0, h0):
    """Team state with every robot at rest on its slot, cars heading ``h0``."""
    st = a.stage
    ra, rg = st.formation.references(c0, h0)
    x0 = a.tree.X[a.tree.root].copy()
    for k in range(st.activeA.size):
        x0[12 * k : 12 * k + 12] = 0.0
        x0[12 * k : 12 * k + 3] = ra[k, :3]
    base = 12 * st.activeA.size
    for k in range(st.activeG.size):
        x0[base + 5 * k : base + 5 * k + 5] = [rg[k, 0], rg[k, 1], 0.0, h0, 0.0]
    return x0


def test_cars_back_up_when_driving_forward_is_blocked(sar1_quiet):
    """Cars parked nose to the central tower (south face at y = 22): toward a sample
    ahead no node fits, so the segment backs up instead, along its heading, at the
    reverse speed limit, turning no tighter than the turn radius."""
    a = _rescue_agent(sar1_quiet)
    f = a.stage.formation
    R = f.turn_radius
    h0 = math.pi / 2
    # the north slot (centre + 2 m) sits 0.02 m outside its planning margin
    c0 = np.array([13.5, 22.0 - 0.35 - 0.7 - 0.02 - 2.0])
    x0 = _parked_team(a, c0, h0)
    m, C, H = _segment(a, c0 + np.array([0.5, 6.0]), c0, h0, x0)
    assert m > 0
    d = np.diff(C, axis=0)
    step = np.linalg.norm(d, axis=1)
    heading = np.stack([np.cos(H[1:]), np.sin(H[1:])], axis=1)
    np.testing.assert_allclose(d, -step[:, None] * heading, atol=1e-12)  # backwards
    assert np.all(step <= f.reverse_speed * a.cycle_s + 1e-12)
    assert np.all(np.abs(_wrap(np.diff(H))) <= step / R + 1e-12)
    assert f.reverse_speed == pytest.approx(0.8 * 0.5)
    # with room ahead the same sample is reached driving forward
    c1 = c0 - np.array([0.0, 3.0])
    m1, C1, H1 = _segment(a, c1 + np.array([0.5, 2.0]), c1, h0, _parked_team(a, c1, h0))
    d1 = np.diff(C1, axis=0)
    assert m1 > 0 and np.all(
        np.einsum("ij,ij->i", d1, np.stack([np.cos(H1[1:]), np.sin(H1[1:])], 1)) > 0
    )


def test_geodesic_field_prefers_a_wide_detour_to_a_keyhole():
    """Two ways around a wall: a gap the 4-car ring fits with almost no slack, and a
    wide one further away. The plain shortest-path field goes through the keyhole; the
    clearance-weighted one (the default) takes the wide way."""
    # a wall across the world at y = 20 with a keyhole near x = 10 and a wide gap at x = 25
    ring = 2.0 + 0.35 + 0.7  # slot radius + body + margin: half-width the ring needs
    key_lo, key_hi = 10.0 - ring - 0.05, 10.0 + ring + 0.05
    obstacles = [
        {"min_m": [0.0, 19.0, 0.0], "max_m": [key_lo, 21.0, 5.0]},
        {"min_m": [key_hi, 19.0, 0.0], "max_m": [21.0, 21.0, 5.0]},
    ]
    sc = load_scenario(
        "sar_1uav_4ugv", workspace={"size_m": [30.0, 40.0, 5.0], "obstacles": obstacles}
    )
    team = Team(sc)
    st = plan_stages(team)[1]
    tm = team.kernel_tuple(st.activeA, st.activeG)
    start = np.array([10.0, 30.0])
    plain = GeodesicHeuristic(st.formation, tm, st.goal_c, st.goal_r_tree)
    pl = sc.planner
    weighted = GeodesicHeuristic(
        st.formation, tm, st.goal_c, st.goal_r_tree,
        clearance_m=pl.heuristic_clearance_m, clearance_weight=pl.heuristic_clearance_weight,
        narrow_m=pl.heuristic_narrow_m, narrow_cost=pl.heuristic_narrow_cost,
    )  # fmt: skip
    # the keyhole is free but has less slack than the narrow threshold
    i = int(round((10.0 - plain.origin[0]) / plain.res))
    j = int(round((20.0 - plain.origin[1]) / plain.res))
    assert plain.free[i, j] and plain.slack[i, j] < pl.heuristic_narrow_m
    crossing = []
    for h in (plain, weighted):
        p = descent_path(h, start)
        assert np.isclose(h.dist.flat[np.argmin(h.dist)], 0.0)
        k = np.argmin(np.abs(p[:, 1] - 20.0))
        crossing.append(p[k, 0])
    assert abs(crossing[0] - 10.0) < 1.0  # plain: through the keyhole
    assert crossing[1] > 21.0 + ring  # weighted: through the wide gap east of the wall
    # with the penalties off the two fields are the same
    off = GeodesicHeuristic(st.formation, tm, st.goal_c, st.goal_r_tree, narrow_m=0.0)
    np.testing.assert_array_equal(off.dist, plain.dist)


def _clean_run(seed: int) -> tuple[int, bool, int, int]:
    s = MissionRunner(load_scenario("sar_1uav_4ugv"), seed=seed, planners="shared").run().summary
    c = s.collisions
    return seed, bool(s.mission_complete), int(c.obstacle), int(c.inter_robot)


@pytest.mark.slow
def test_fig4_mission_19_of_20_seeds_complete_without_collisions():
    """Issue target: with the scenario's noise and wind, >= 19 of 20 seeds complete with
    zero collisions and zero G violations on true states (seeds 0-19, as in the README)."""
    with ProcessPoolExecutor(2) as ex:
        rows = list(ex.map(_clean_run, range(20)))
    clean = [r for r in rows if r[1] and r[2] == 0 and r[3] == 0]
    assert len(clean) >= 19, rows


@pytest.mark.slow
def test_24_robot_mission_completes_without_collisions():
    s = MissionRunner(load_scenario("sar_8uav_16ugv"), planners="shared").run().summary
    assert s.mission_complete
    assert (s.collisions.obstacle, s.collisions.inter_robot) == (0, 0)
    assert s.min_separation_m >= 1.0
