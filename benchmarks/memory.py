"""Bytes per tree node, and a shared-planner mission's peak memory and real-time factor.

python benchmarks/memory.py [--n 200] [--duration 300] [--budget 20]
"""

from __future__ import annotations

import argparse

from _common import emit

from mrptree import bench


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--n", type=int, default=bench.MISSION_N, help="team size of the mission")
    p.add_argument("--duration", type=float, default=300.0, help="mission time limit (s)")
    p.add_argument("--budget", type=int, default=None, help="samples per cycle (scenario's)")
    a = p.parse_args()
    with bench.one_core():
        emit(
            {
                "machine": bench.machine_info(),
                "bytes_per_node": [bench.bytes_per_node(n) for n in bench.SIZES],
                "mission": bench.bench_mission(a.n, a.duration, a.budget),
            }
        )


if __name__ == "__main__":
    main()
