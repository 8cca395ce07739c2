"""Full speed-against-accuracy bench (issue 6): charts, CSVs and the printed table.

Usage: python benchmarks/bench_speed_accuracy.py [-o DIR] [--quick] [--preset NAME]

Runs treesway.bench.run_bench and prints its table (the same as `treesway bench`). BLAS is held to
one thread before numpy loads: the models are small per call, and threaded BLAS on a busy 2-core
machine costs more than it gains.
"""

from __future__ import annotations

import argparse
import os
import sys

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("-o", "--output", default="bench-output", help="output folder (default: bench-output)")
    parser.add_argument("--quick", action="store_true", help="small problems (a first look, under a minute)")
    parser.add_argument("--preset", default="broadleaf", help="tree preset of the trajectory study")
    args = parser.parse_args(argv)

    from treesway.bench import run_bench

    result = run_bench(args.output, quick=args.quick, preset=args.preset,
                       progress=lambda line: print(line, file=sys.stderr, flush=True))
    print(result.table)
    for name, path in result.files.items():
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
