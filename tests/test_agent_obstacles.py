"""Agent: obstacles that appear during the mission reach the sampler, the cost-to-go
heuristic and the stored cost-to-go of the tree; the k_team clamp; the public methods."""

from __future__ import annotations

import numpy as np
import pytest

from mrptree.agent import Agent
from mrptree.team import Team

# a wall across most of the search stage's workspace (the goal lies north of it)
WALL = np.array([[8.0, 17.0, 0.0, 30.0, 21.0, 5.0]])
SOUTH = np.array([15.0, 12.0, 2.0])
"""A centre south of the wall: the way to the goal must go around its west end."""


def _agent(scenario, initial_samples: int = 0) -> Agent:
    pl = scenario.planner.model_copy(update={"initial_samples": initial_samples})
    return Agent(Team(scenario.model_copy(update={"planner": pl})), None)


def _inside(p: np.ndarray, box: np.ndarray) -> bool:
    d = p.shape[0]
    return bool(np.all(p >= box[:d]) and np.all(p <= box[3 : 3 + d]))


def test_sampler_rejects_slots_inside_new_obstacles(sar1_quiet):
    a = _agent(sar1_quiet)
    f = a.stage.formation
    assert a.stage.index == 0 and f.nA == 1 and f.nG == 0

    def hits() -> int:
        n = 0
        for k in range(1, 1501):
            ra, _rg = f.references(a.sampler(k), 0.0)
            n += sum(_inside(r[:3], WALL[0]) for r in ra)
        return n

    assert hits() > 0  # the wall covers part of the sample space
    a.set_extra_obstacles(WALL)
    assert hits() == 0
    a.set_extra_obstacles(np.zeros((0, 6)))
    assert hits() > 0


def test_cost_to_go_behind_a_new_wall_grows(sar1_quiet):
    a = _agent(sar1_quiet)
    assert a.team.scenario.planner.heuristic == "geodesic"
    before = float(a.cost_to_go(SOUTH)[0])
    a.set_extra_obstacles(WALL)
    after = float(a.cost_to_go(SOUTH)[0])
    assert after > before + 1.0
    a.set_extra_obstacles(np.zeros((0, 6)))
    assert float(a.cost_to_go(SOUTH)[0]) == before


def test_tree_cost_to_go_is_recomputed_and_fingerprint_kept(sar1_quiet):
    a = _agent(sar1_quiet, initial_samples=150)
    tree = a.tree
    alive = np.flatnonzero(tree.alive[: tree.n])
    assert alive.size > 20
    old = tree.hgoal[alive].copy()
    fp = tree.fingerprint()
    a.set_extra_obstacles(WALL)
    new = tree.hgoal[alive]
    np.testing.assert_array_equal(new, a.cost_to_go(tree.C[alive]))
    assert np.any(new > old + 1.0)  # nodes south of the wall now cost more
    assert tree.fingerprint() == fp  # content (what robots compare) is unchanged


def test_k_team_never_cuts_the_root(sar1_quiet):
    a = _agent(sar1_quiet, initial_samples=100)
    n = a.team.n
    r0 = a.cycle(0, [None] * n, [])
    assert not r0.safety and not r0.k_clamped and a.k_clamps == 0
    root_k = int(a.tree.k[a.tree.root])
    assert root_k > 0
    r1 = a.cycle(1, [None] * n, [0])  # a peer reports a k older than the root
    assert r1.k_clamped and a.k_clamps == 1
    assert r1.k_team >= root_k
    assert a.tree.alive[a.tree.root]


def test_public_methods(sar1_quiet):
    a = _agent(sar1_quiet, initial_samples=50)
    with pytest.raises(AttributeError):
        a.k = 3  # type: ignore[misc]
    with pytest.raises(AttributeError):
        a.budget = 3  # type: ignore[misc]
    a.set_budget(0)
    assert a.budget == 0
    with pytest.raises(ValueError):
        a.set_budget(-1)
    k = a.k
    a.cycle(0, [None] * a.team.n, [])
    assert a.k == k  # budget 0: the cycle expands nothing
    pred = a.predictions()
    assert len(pred) == a.team.n
    st = a.stage
    for t in range(a.team.n):
        assert (pred[t] is not None) == (t in st.active)
    path = a.best_path()
    assert path[0] == a.tree.root
    w = a.team.scenario.planner.path_time_weight * st.formation.speed * a.cycle_s
    assert path[-1] == a.tree.best_node(w)
    a.remove_robots([], {}, 1, k_team=k - 10)
    assert a.k == k - 10


@pytest.mark.parametrize("removed", [[1, 2, 3, 4], [0], [0, 1, 2]])
def test_removing_every_robot_of_a_group_leaves_a_team_that_plans(sar1_quiet, removed):
    """A realtime run whose team removed all four cars crashed (``max()`` of no cars' turning
    radii while the stages were re-planned). Every car (or the UAV, or the UAV and two cars)
    removed in the rescue stage: the survivors re-plan the stages, keep the rescue stage
    (the search stage has no robot left when the UAV is gone) and plan for exactly the
    survivors."""
    team = Team(sar1_quiet)
    a = Agent(team, 0 if 0 not in removed else 3)
    x = [np.array(v, dtype=np.float64) for v in a._x0]
    a.agreed_reset(x, 0, 3, a.k, 1)
    states = {team.order[t]: x[t] for t in range(team.n) if team.order[t] not in removed}
    a.remove_robots(removed, states, 3)
    assert sorted(a.ids) == sorted(states)
    for tick in range(3, 6):
        r = a.cycle(tick, [states[i] for i in a.ids], [a.k] * (len(a.ids) - 1))
    assert a.stage_index == 1
    survivors = [sar1_quiet.robots[i] for i in a.ids]
    assert r.refA.shape[0] == sum(s.type == "uav" for s in survivors)
    assert r.refG.shape[0] == sum(s.type == "ugv" for s in survivors)
    assert np.all(np.isfinite(r.refA)) and np.all(np.isfinite(r.refG))
