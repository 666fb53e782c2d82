"""Benchmark of :class:`mrptree.planning.nnindex.NearestIndex` (query and insert timings).

python benchmarks/bench_nnindex.py

A thin wrapper: the benchmark is :mod:`mrptree.bench.nnindex`.
"""

from __future__ import annotations

from mrptree.bench.nnindex import bench_nn_query, main

__all__ = ["bench_nn_query", "main"]

if __name__ == "__main__":
    main()
