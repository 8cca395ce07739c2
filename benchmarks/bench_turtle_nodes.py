"""Benchmark: turtle interpretation (modules/s) and node placement (points/s) on large words.

Run: ``python benchmarks/bench_turtle_nodes.py [--steps 17]``. Prints figures; asserts nothing.
"""

from __future__ import annotations

import argparse
import dataclasses
import time

from growth.lsystem import derive
from growth.nodes import NodePlacement, place_nodes
from growth.presets import load_preset
from growth.skeleton import WidthMode
from growth.turtle import interpret

__all__ = ["main"]


def _timed(fn, *args, repeat: int = 1):
    best = float("inf")
    out = None
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn(*args)
        best = min(best, time.perf_counter() - t)
    return out, best


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=17, help="Honda 2.6a derivation steps (17: ~0.9 M modules)")
    args = parser.parse_args(argv)

    ls = load_preset("honda_2_6a")
    word = derive(ls, steps=args.steps, max_modules=50_000_000)
    n = len(word)
    print(f"word: honda_2_6a, {args.steps} steps, {n:,} modules")
    for label, settings in (
        ("explicit widths", ls.turtle),
        ("pipe model", dataclasses.replace(ls.turtle, width_mode=WidthMode.PIPE)),
        ("tropism on", dataclasses.replace(ls.turtle, elasticity=0.2)),
    ):
        sk, dt = _timed(interpret, word, settings, repeat=2)
        print(f"interpret ({label:15s}): {dt:6.2f} s  {n / dt:12,.0f} modules/s  {sk.point_count:,} points")
    for label, placement in (
        ("default", NodePlacement()),
        ("no twigs", NodePlacement(twig_radius_cutoff=0.0, twig_length_cutoff=0.0)),
        ("budget 2000", NodePlacement(node_budget=2000, twig_radius_cutoff=0.0, twig_length_cutoff=0.0)),
    ):
        tree, dt = _timed(place_nodes, sk, placement)
        print(f"place_nodes ({label:11s}): {dt:6.2f} s  {sk.point_count / dt:12,.0f} points/s  {tree.node_count:,} nodes")
    for name in ("poplar", "broadleaf", "conifer"):
        lsp = load_preset(name)
        t = time.perf_counter()
        w = derive(lsp)
        t1 = time.perf_counter()
        skp = interpret(w, lsp.turtle)
        t2 = time.perf_counter()
        tree = place_nodes(skp)
        t3 = time.perf_counter()
        print(f"{name:9s}: {len(w):6,} modules {skp.point_count:5,} points {tree.node_count:4} nodes | "
              f"derive {t1 - t:.3f} s, interpret {t2 - t1:.3f} s, place {t3 - t2:.3f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
