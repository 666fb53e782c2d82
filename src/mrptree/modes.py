"""Planner modes: today's defaults and a paper-faithful mode, one change at a time.

mrptree plans differently from the paper in four ways that a scenario file can switch
off. ``--mode paper`` switches all four off; the ablation study (``mrptree experiment
ablation``) switches each off on its own, so that its effect on success and stage times
is measured rather than implied:

========================  ====================================  ==========================
change                    mrptree's default                     the paper (Sec. 4)
========================  ====================================  ==========================
``euclidean``             geodesic cost-to-go (a grid field     Euclidean distance of the
                          around the obstacles, for the         formation centre to the
                          formation's slots)                    goal
``no_time_weight``        best path minimises cost-to-go +      cost-to-go only
                          ``path_time_weight`` x time
``no_preplanning``        ``initial_samples`` (200) expanded    the tree starts growing at
                          before tick 0                         tick 0
``strict_margins``        planning margins on top of the        the constraints as written:
                          bodies (obstacle 0.7 m) and rho       bodies and rho, no margin
                          (pair 0.6 m)
========================  ====================================  ==========================

The rest of the planner (the floors of relaxed constraints, the lazy check's carry, the
arrival phase, the local-minimum rule, the UAVs' disturbance observer) stays on in every
mode: they keep the true states safe and have no counterpart in the paper to fall back to.
"""

from __future__ import annotations

from typing import Any

from mrptree.errors import ConfigurationError
from mrptree.scenario import Scenario

CHANGES: dict[str, tuple[str, dict[str, dict[str, Any]]]] = {
    "euclidean": (
        "Euclidean cost-to-go (the paper's) instead of the geodesic field",
        {"planner": {"heuristic": "euclidean"}},
    ),
    "no_time_weight": (
        "no time weight in the best path (cost-to-go only)",
        {"planner": {"path_time_weight": 0.0}},
    ),
    "no_preplanning": (
        "no samples before tick 0 (initial_samples = 0)",
        {"planner": {"initial_samples": 0}},
    ),
    "strict_margins": (
        "no planning margins: obstacles on the bodies, pairs on rho (the paper's G)",
        {"constraints": {"obstacle_margin_m": 0.0, "pair_margin_m": 0.0}},
    ),
}
"""Each departure from the paper that can be switched off: name -> (what it does, the
scenario fields it sets)."""

MODES: dict[str, tuple[str, ...]] = {
    "default": (),
    "paper": tuple(CHANGES),
}
"""``--mode``: the changes each mode applies (``default``: none, the scenario as written)."""


def apply_changes(sc: Scenario, changes: tuple[str, ...] | list[str]) -> Scenario:
    """The scenario with the named :data:`CHANGES` applied (validated like a file)."""
    bad = [c for c in changes if c not in CHANGES]
    if bad:
        raise ConfigurationError(f"unknown planner change(s) {bad}; allowed: {list(CHANGES)}")
    if not changes:
        return sc
    data = sc.model_dump()
    for c in changes:
        for section, fields in CHANGES[c][1].items():
            data[section] = {**data[section], **fields}
    return type(sc).model_validate(data)


def apply_mode(sc: Scenario, mode: str) -> Scenario:
    """The scenario planned in ``mode`` (:data:`MODES`)."""
    if mode not in MODES:
        raise ConfigurationError(f"unknown mode {mode!r}; allowed: {list(MODES)}")
    return apply_changes(sc, MODES[mode])
