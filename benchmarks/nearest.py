"""Nearest-neighbour query time at 10^3, 10^4 and 10^5 nodes (JSON).

python benchmarks/nearest.py [--queries 2000]
"""

from __future__ import annotations

import argparse

from _common import emit

from mrptree import bench


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--queries", type=int, default=2000)
    a = p.parse_args()
    with bench.one_core():
        emit({"machine": bench.machine_info(), "nn": bench.bench_nn(n_queries=a.queries)})


if __name__ == "__main__":
    main()
