"""Benchmark: L-system derivation and turtle interpretation throughput (modules per second).

Run: ``python benchmarks/bench_lsystem.py [--min-modules 1000000] [--repeat 3]``

For each workload the derivation length is raised until the final word holds at least
``--min-modules`` modules; the script then times ``growth.lsystem.derive`` (best of ``--repeat``)
and ``growth.turtle.interpret`` on that word (skipped with a note if the turtle is not there yet).
Figures printed: final word length, seconds, and modules/s (final word length / time), plus the
derivation's total output rate (modules written over all steps / time).
"""

from __future__ import annotations

import argparse
import importlib
import platform
import time

from growth.lsystem import derive, parse_rules
from growth.presets import load_preset

# name -> (LSystem factory, description)
WORKLOADS = {
    "honda_2_6a": (lambda: load_preset("honda_2_6a"), "parametric, 3 rules with 2-parameter expressions"),
    "abop_1_24d": (lambda: load_preset("abop_1_24d"), "non-parametric node rewriting (X, F -> FF)"),
    "stochastic": (
        lambda: parse_rules(
            "seed: 1\nangle: 25\naxiom: A(1)\n"
            "A(l) -> (0.5) F(l)[+A(l*0.8)][-A(l*0.7)]A(l*0.9)\n"
            "A(l) -> (0.5) F(l)[/(137.5)+A(l*0.8)]A(l*0.9)\n",
            source="bench-stochastic",
        ),
        "stochastic parametric branching",
    ),
    "context": (
        lambda: parse_rules(
            "ignore: + - F\naxiom: b a\n"
            "b < a -> b F [+a] a\n"
            "a -> F [+a] [-a] a\n",
            source="bench-context",
        ),
        "context-sensitive signal with ignore set and branches",
    ),
}


def steps_for(lsystem, min_modules: int, max_steps: int = 60) -> tuple[int, int]:
    """Smallest derivation length whose word holds >= min_modules (and that length)."""
    for n in range(max_steps + 1):
        length = len(derive(lsystem, steps=n, max_modules=50 * min_modules))
        if length >= min_modules:
            return n, length
    raise RuntimeError(f"word never reached {min_modules} modules in {max_steps} steps")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--min-modules", type=int, default=1_000_000)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--no-interpret", action="store_true", help="skip the turtle interpretation timing")
    args = parser.parse_args(argv)
    try:
        turtle = importlib.import_module("growth.turtle")
        interpret = turtle.interpret
    except (ImportError, AttributeError):
        interpret = None
    print(f"python {platform.python_version()} on {platform.machine()}, {platform.processor() or 'cpu'}")
    print(f"{'workload':12s} {'steps':>5s} {'modules':>9s} {'derive s':>9s} {'derive Mmod/s':>13s} "
          f"{'all-steps Mmod/s':>16s} {'interp s':>9s} {'interp Mmod/s':>13s}")
    for name, (factory, description) in WORKLOADS.items():
        ls = factory()
        n, length = steps_for(ls, args.min_modules)
        # total modules written over all steps (work done by the rewriter)
        written = sum(len(derive(ls, steps=k, max_modules=50 * args.min_modules)) for k in range(1, n + 1))
        best = float("inf")
        word = None
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            word = derive(ls, steps=n, max_modules=50 * args.min_modules)
            best = min(best, time.perf_counter() - t0)
        assert len(word) == length
        interp_s = float("nan")
        if interpret is not None and not args.no_interpret:
            t0 = time.perf_counter()
            skeleton = interpret(word, ls.turtle)
            interp_s = time.perf_counter() - t0
            del skeleton
        interp_rate = f"{length / interp_s / 1e6:13.2f}" if interp_s == interp_s else f"{'-':>13s}"
        interp_col = f"{interp_s:9.3f}" if interp_s == interp_s else f"{'-':>9s}"
        print(f"{name:12s} {n:5d} {length:9d} {best:9.3f} {length / best / 1e6:13.2f} "
              f"{written / best / 1e6:16.2f} {interp_col} {interp_rate}   ({description})")
    if interpret is None:
        print("note: growth.turtle.interpret is not available yet; interpretation throughput skipped")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
