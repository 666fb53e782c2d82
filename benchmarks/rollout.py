"""Closed-loop rollout throughput: compiled team_cycle vs the NumPy reference.

python benchmarks/rollout.py [--sizes 2 10 50 200 1000] [--time 1.0]
"""

from __future__ import annotations

import argparse

from _common import emit, sizes_arg

from mrptree import bench


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    sizes_arg(p, bench.SIZES)
    p.add_argument("--time", type=float, default=1.0, help="seconds per measurement")
    p.add_argument("--repeats", type=int, default=5)
    a = p.parse_args()
    with bench.one_core():
        rows = [bench.bench_rollout(n, time_s=a.time, repeats=a.repeats) for n in a.sizes]
        emit({"machine": bench.machine_info(), "rollout": rows})


if __name__ == "__main__":
    main()
