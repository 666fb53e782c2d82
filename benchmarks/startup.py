"""First-run compile time (fresh numba cache), warm start-up and ``mrptree --help``.

python benchmarks/startup.py
"""

from __future__ import annotations

from _common import emit

from mrptree import bench


def main() -> None:
    with bench.one_core():
        emit(
            {
                "machine": bench.machine_info(),
                "compile": bench.bench_compile(),
                "startup": bench.bench_startup(),
            }
        )


if __name__ == "__main__":
    main()
