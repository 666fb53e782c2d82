"""Cars that have not moved stay parked, and a stage with no free path for its formation
ends the run at once, before anything moves (issue 12: metres of position error)."""

from __future__ import annotations

import numpy as np
import pytest

from mrptree.experiments.trials import noise_scenario
from mrptree.modes import apply_changes
from mrptree.sim.run import MissionRunner
from mrptree.sim.world_sim import WorldSim
from mrptree.team import Team


def _sim(sc, seed=3):
    team = Team(sc)
    sim = WorldSim(team, sc.noise.resolved(), seed)
    x0 = team.initial_states()
    refA = np.array([Team.safety_reference(x) for x in x0[: team.nA]]).reshape(team.nA, 4)
    refG = np.array([Team.safety_reference(x) for x in x0[team.nA :]]).reshape(team.nG, 3)
    return sim, refA, refG


def _ugv_xy(sim):
    return sim.xG[:, :2].copy()


@pytest.mark.timeout(120)
def test_a_parked_car_stays_put_under_metres_of_position_error(sar1):
    sc = noise_scenario(sar1, 1.0, "fixed")
    sim, refA, refG = _sim(sc)
    start = _ugv_xy(sim)
    assert sim.parked.all()
    for _ in range(300):  # 30 s of holding the exact start
        sim.run_cycle(refA, refG)
    assert sim.parked.all()
    assert np.array_equal(_ugv_xy(sim), start)
    # the same hold by position feedback follows the measurement error: the cars move
    sim2, refA, refG = _sim(sc)
    sim2.parked[:] = False
    for _ in range(300):
        sim2.run_cycle(refA, refG)
    assert np.max(np.linalg.norm(_ugv_xy(sim2) - start, axis=1)) > 0.3


@pytest.mark.timeout(120)
def test_a_moving_reference_releases_only_its_car_and_a_hold_releases_none(sar1):
    sc = noise_scenario(sar1, 0.5, "fixed")
    sim, refA, refG = _sim(sc)
    start = _ugv_xy(sim)
    sim.run_cycle(refA, refG)
    moved = refG.copy()
    moved[0, 0] += 2.0
    moved[1, 1] += 0.5
    sim.run_cycle(refA, moved, hold=True)  # the safety action: every car stays parked
    assert sim.parked.all()
    moved[1] = refG[1]
    for _ in range(30):
        sim.run_cycle(refA, moved)
    assert sim.parked.tolist() == [False, True, True, True]
    after = _ugv_xy(sim)
    assert np.hypot(*(after[0] - start[0])) > 0.5  # it drives toward its new reference
    assert np.array_equal(after[1:], start[1:])
    # released for good: back at its first reference it is tracked, not parked
    for _ in range(5):
        sim.run_cycle(refA, refG)
    assert not sim.parked[0]


@pytest.mark.timeout(120)
def test_parking_changes_nothing_without_noise(sar1_quiet):
    a, refA, refG = _sim(sar1_quiet)
    b, _, _ = _sim(sar1_quiet)
    b.parked[:] = False
    for _ in range(50):
        a.run_cycle(refA, refG)
        b.run_cycle(refA, refG)
    assert np.array_equal(a.xG, b.xG) and np.array_equal(a.xA, b.xA)


@pytest.mark.timeout(300)
def test_a_stage_without_a_free_path_ends_the_run_before_anything_moves(sar1):
    # 1 m of declared error, z = 2: 2.7 m of obstacle margin does not fit the 5 m tall
    # world for the UAV (floor and ceiling are walls): the search stage has no free path
    sc = noise_scenario(sar1, 1.0, "sized")
    runner = MissionRunner(sc, planners="shared", seed=1)
    assert runner.agents[0].blocked is not None
    res = runner.run()
    s = res.summary.to_dict()
    assert s["end_reason"] == "stalled" and not s["mission_complete"]
    assert "no free path" in s["failure_reason"] and "'search'" in s["failure_reason"]
    assert "t=0.0 s" in s["failure_reason"]
    assert len(res.log["t"]) == 1  # its references were not applied
    x0 = Team(sc).initial_states()
    assert np.array_equal(runner.sim.xG, np.array(x0[1:]))
    assert np.array_equal(runner.sim.xA[0], x0[0])
    # the bundled margins leave a way; the Euclidean cost-to-go has no field to tell
    assert MissionRunner(sar1, planners="shared").agents[0].blocked is None
    eu = apply_changes(sc, ["euclidean"])
    assert MissionRunner(eu, planners="shared", seed=1).agents[0].blocked is None
