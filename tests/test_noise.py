"""Sensor noise, random walks, filters and their keyed generators (paper Sec. 5.4)."""

from __future__ import annotations

import numpy as np
import pytest

from mrptree.scenario import NOISE_PROFILES, load_scenario
from mrptree.sim.world_sim import WorldSim
from mrptree.team import Team


def _hold_refs(team):
    x0 = team.initial_states()
    refA = np.array([Team.safety_reference(x) for x in x0[: team.nA]]).reshape(team.nA, 4)
    refG = np.array([Team.safety_reference(x) for x in x0[team.nA :]]).reshape(team.nG, 3)
    return refA, refG


def _record(noise, seconds, seed=5):
    sc = load_scenario("sar_1uav_4ugv")
    team = Team(sc)
    sim = WorldSim(team, noise, seed)
    refA, refG = _hold_refs(team)
    err_att, err_rate, err_pos = [], [], []
    for _ in range(int(seconds / sc.timing.cycle_s)):
        sim.run_cycle(refA, refG)
        err_att.append(sim.mA[:, 6:9] - sim.xA[:, 6:9])
        err_rate.append(sim.mA[:, 9:12] - sim.xA[:, 9:12])
        err_pos.append(
            np.concatenate([sim.mA[:, :2] - sim.xA[:, :2], sim.mG[:, :2] - sim.xG[:, :2]])
        )
    return np.array(err_att), np.array(err_rate), np.array(err_pos)


def test_white_noise_has_configured_std_without_filter():
    noise = dict(
        NOISE_PROFILES["paper"],
        filter_time_constant_s=0.0,
        position_walk_std_m=0.0,
        velocity_walk_std_m_s=0.0,
        walk_model="ou",
        wind_m_s=(0.0, 0.0, 0.0),
    )
    att, rate, _ = _record(noise, 120.0)
    assert att.std() == pytest.approx(0.07, rel=0.05)
    assert rate.std() == pytest.approx(0.28, rel=0.05)
    assert abs(att.mean()) < 0.01


def test_filter_reduces_white_noise_as_first_order_low_pass():
    noise = dict(
        NOISE_PROFILES["paper"],
        position_walk_std_m=0.0,
        velocity_walk_std_m_s=0.0,
        walk_model="ou",
        wind_m_s=(0.0, 0.0, 0.0),
    )
    att, _, _ = _record(noise, 120.0)
    dt, tau = 0.02, noise["filter_time_constant_s"]
    beta = dt / (tau + dt)
    expected = 0.07 * np.sqrt(beta / (2 - beta))  # stationary std of an EMA of white noise
    assert att.std() == pytest.approx(expected, rel=0.1)


def test_position_random_walk_is_bounded_with_configured_std():
    noise = dict(NOISE_PROFILES["none"], position_walk_std_m=0.5, walk_time_constant_s=2.0)
    _, _, pos = _record(noise, 400.0)
    assert pos.std() == pytest.approx(0.5, rel=0.1)
    assert np.abs(pos).max() < 6 * 0.5  # drift stays bounded (Ornstein-Uhlenbeck)
    # strongly correlated from one control step to the next
    e = pos[:, 0, 0]
    assert np.corrcoef(e[:-1], e[1:])[0, 1] > 0.9


def test_noise_free_profile_measures_the_truth():
    _, _, pos = _record(NOISE_PROFILES["none"], 5.0)
    assert np.all(pos == 0.0)


def test_draws_are_keyed_by_seed_robot_purpose():
    sc = load_scenario("sar_1uav_4ugv")
    team = Team(sc)
    a = WorldSim(team, NOISE_PROFILES["paper"], 9)
    b = WorldSim(team, NOISE_PROFILES["paper"], 9)
    c = WorldSim(team, NOISE_PROFILES["paper"], 10)
    np.testing.assert_array_equal(a.mA, b.mA)
    assert not np.array_equal(a.mA, c.mA)
    # a robot's noise does not depend on the other robots of the team
    assert not np.array_equal(a._nzG["attitude"][:, 0], a._nzG["attitude"][:, 1])
    g = np.random.default_rng([9, team.order[team.nA], 3])
    np.testing.assert_array_equal(a._nz["attitude"][team.nA], g.standard_normal((250, 1)))


def test_wind_pushes_only_uavs():
    noise = dict(NOISE_PROFILES["none"], wind_m_s=(5.0, 0.0, 0.0))
    sc = load_scenario("sar_1uav_4ugv")
    team = Team(sc)
    sim = WorldSim(team, noise, 0)
    sim._obs[:, 0] = 0.0  # the disturbance observer off: the bare law of Eq. 11
    refA, refG = _hold_refs(team)
    xg0 = sim.xG.copy()
    for _ in range(100):
        sim.run_cycle(refA, refG)
    assert sim.xA[0, 0] - refA[0, 0] > 0.3  # blown downwind (along +X), 0.33 m
    np.testing.assert_array_equal(sim.xG, xg0)


@pytest.mark.timeout(60)
def test_a_hovering_uav_holds_its_position_in_wind():
    """With the onboard disturbance observer a UAV hovering in a 5 m/s wind converges on
    its reference (the bare law settles 0.33 m downwind), and the observer's estimate is
    the wind's drag acceleration, c_d w^2 / m."""
    noise = dict(NOISE_PROFILES["none"], wind_m_s=(5.0, 0.0, 0.0))
    team = Team(load_scenario("sar_1uav_4ugv"))
    sim = WorldSim(team, noise, 0)
    refA, refG = _hold_refs(team)
    err = []
    for _ in range(100):
        sim.run_cycle(refA, refG)
        err.append(float(np.linalg.norm(sim.xA[0, :3] - refA[0, :3])))
    assert max(err) < 0.3  # never pushed as far as the bare law's steady offset
    assert max(err[-20:]) < 0.01  # after 8 s: on its reference
    P = team.params[0]
    drag = P.array[7] * 5.0**2 / P.array[0]
    assert sim.dA[0, 0] == pytest.approx(drag, rel=0.02)
    assert abs(sim.dA[0, 1]) < 1e-3 and abs(sim.dA[0, 2]) < 1e-2
