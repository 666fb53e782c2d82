"""mrptree: the Multi-agent Rapidly-exploring Pseudo-random Tree (MRPT).

Decentralized planning and control for heterogeneous teams of quadrotors (UAVs) and
car-like ground robots (UGVs). Every robot runs the same closed-loop RRT over the whole
team, fed by the same deterministic sample sequence S(k).
"""

from __future__ import annotations

__version__ = "0.1.0"

from mrptree.errors import MessageError, MrptreeError, PlannerError, ScenarioError

__all__ = ["MessageError", "MrptreeError", "PlannerError", "ScenarioError", "__version__"]
