"""Benchmark of sway's integrators: time per step, node-steps per second, a 10 s bake, rest drift.

Run: ``python benchmarks/bench_sway.py`` (``--quick`` for a fast run, ``--profile`` to print where
the time of one explicit step goes). Prints figures; asserts nothing (speed is not a unit test).
"""

from __future__ import annotations

import argparse
import cProfile
import io
import math
import pstats
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from growth.nodes import node_tree_every_point  # noqa: E402
from growth.skeleton import TreeSkeleton  # noqa: E402
from sway.integrate import (  # noqa: E402
    IntegratorImplicit,
    IntegratorSymplecticEuler,
    IntegratorVerlet,
    simulate,
)
from sway.model import build_model  # noqa: E402
from sway.wind import WindCalm, WindGust, WindTurbulent  # noqa: E402


def synthetic_tree(node_count: int, *, rng: int = 0):
    """A random branching tree of ``node_count`` nodes (parents first), 0.1 m segments, pipe-model radii."""
    gen = np.random.default_rng(rng)
    parent = np.empty(node_count, dtype=np.int64)
    direction = np.empty((node_count, 3))
    pos = np.empty((node_count, 3))
    parent[0] = -1
    pos[0] = 0.0
    direction[0] = (0.0, 0.0, 1.0)
    tips = [0]
    for i in range(1, node_count):
        # extend a random tip; now and then branch from an inner node instead
        if gen.random() < 0.08 and i > 3:
            p = int(gen.integers(1, i))
        else:
            k = int(gen.integers(len(tips)))
            p = tips[k]
            tips[k] = i
        if p not in tips and p != 0:
            tips.append(i)
        d = direction[p] + 0.35 * gen.standard_normal(3)
        d[2] = abs(d[2]) + 0.2
        d /= np.linalg.norm(d)
        direction[i] = d
        parent[i] = p
        pos[i] = pos[p] + 0.1 * d
    count = np.ones(node_count)
    for i in range(node_count - 1, 0, -1):
        count[parent[i]] += count[i]
    radius = 0.003 * np.sqrt(count)
    skeleton = TreeSkeleton(point_position=pos, point_parent=parent, point_radius=radius,
                            point_branch=np.zeros(node_count, dtype=np.int64),
                            point_order=np.zeros(node_count, dtype=np.int64))
    return node_tree_every_point(skeleton)


def preset_tree(node_budget: int):
    """A preset tree with about ``node_budget`` nodes, or None (with the reason) if growth lacks them."""
    try:
        from growth.lsystem import derive
        from growth.nodes import NodePlacement, place_nodes
        from growth.presets import load_preset, preset_names
        from growth.turtle import interpret
    except ImportError as exc:  # growth not finished: fall back
        return None, f"growth presets unavailable ({exc})"
    for name in ("broadleaf", "poplar", "conifer", *preset_names()):
        try:
            lsys = load_preset(name)
            word = derive(lsys)
            skeleton = interpret(word, lsys.turtle)
            tree = place_nodes(skeleton, NodePlacement(node_budget=node_budget))
            return tree, f"preset {name!r} ({skeleton.point_count} skeleton points -> {tree.node_count} nodes)"
        except Exception as exc:  # noqa: BLE001 - try the next preset, report why at the end
            last = f"{name}: {exc}"
    return None, f"no preset could be placed ({last})"


def time_steps(integ, model, wind, dt, steps):
    a = model.rest_state()
    b = a.copy()
    integ.reset(a)
    integ.step(a, b, wind, dt)  # warm up (caches, first factorisation)
    a, b = b, a
    start = time.perf_counter()
    for _ in range(steps):
        integ.step(a, b, wind, dt)
        a, b = b, a
    return (time.perf_counter() - start) / steps


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="small trees and few steps")
    parser.add_argument("--profile", action="store_true", help="profile explicit steps on the 10 000-node tree")
    args = parser.parse_args(argv)

    sizes = [100, 1000, 10_000] if args.quick else [100, 1000, 10_000, 100_000]
    print("sway integrator benchmark (one process, numpy/scipy as installed; wind: uniform gust 5 m/s)")
    print(f"{'nodes':>8} {'integrator':>18} {'dt [s]':>10} {'us/step':>12} {'node-steps/s':>14}")
    wind = WindGust(speed=5.0)
    for n in sizes:
        tree = synthetic_tree(n)
        t0 = time.perf_counter()
        model = build_model(tree, gravity=False)
        build = time.perf_counter() - t0
        for cls, opts in ((IntegratorSymplecticEuler, {}), (IntegratorVerlet, {}), (IntegratorImplicit, {}),
                          (IntegratorImplicit, {"newton_iterations": 1})):
            integ = cls(model, **opts)
            if integ.explicit:
                dt = integ.stable_step()
                steps = max(3, min(300, int(3e6 // n))) if not args.quick else max(3, min(50, int(3e5 // n)))
            else:
                dt = 1.0 / 24.0
                steps = max(2, min(20, int(2e5 // n))) if not args.quick else 2
            per = time_steps(integ, model, wind, dt, steps)
            label = integ.name + ("" if not opts else "/1 newton")
            print(f"{n:>8} {label:>18} {dt:>10.3g} {per * 1e6:>12.1f} {n / per:>14.3g}")
        print(f"{n:>8} {'(build_model)':>18} {'':>10} {build * 1e6:>12.0f}")

    # turbulent wind cost
    tree = synthetic_tree(10_000)
    model = build_model(tree, gravity=False)
    for modes in (64, 128):
        turb = WindTurbulent(rng=0, mode_count=modes)
        x = model.rest_position
        t0 = time.perf_counter()
        for _ in range(5):
            turb.velocity(1.0, x)
        print(f"WindTurbulent, {modes} modes, 10 000 points: {(time.perf_counter() - t0) / 5 * 1e3:.2f} ms per evaluation")

    if args.profile:
        integ = IntegratorSymplecticEuler(model)
        prof = cProfile.Profile()
        prof.enable()
        time_steps(integ, model, wind, integ.stable_step(), 100)
        prof.disable()
        out = io.StringIO()
        pstats.Stats(prof, stream=out).sort_stats("tottime").print_stats(12)
        print(out.getvalue())

    # bake: 10 s at 24 fps of a 2000-node tree
    tree, origin = preset_tree(2000)
    if tree is None:
        print(f"bake: {origin}; using a synthetic 2000-node tree")
        tree, origin = synthetic_tree(2000), "synthetic 2000-node tree"
    duration = 2.0 if args.quick else 10.0
    t0 = time.perf_counter()
    model = build_model(tree)
    build = time.perf_counter() - t0
    for name in ("implicit", "symplectic-euler"):
        t0 = time.perf_counter()
        motion = simulate(model, WindTurbulent(rng=1, mean_speed=6.0, mode_count=64), integrator=name,
                          duration=duration, frame_rate=24.0)
        wall = time.perf_counter() - t0
        print(f"bake {duration:g} s at 24 fps, {origin}, gravity on, turbulent wind, {name}: {wall:.2f} s "
              f"(build_model {build:.2f} s; dt {motion.settings['dt']:.3g} s, {motion.settings['substeps_per_frame']} "
              f"substeps/frame; status {motion.status.value}; max stretch {motion.max_stretch:.2e})")

    # rest drift, 10^5 steps each (no wind, no gravity)
    steps = 10_000 if args.quick else 100_000
    from growth.nodes import cantilever

    model = build_model(cantilever(segment_count=5), gravity=False)
    for cls, opts in ((IntegratorSymplecticEuler, {}), (IntegratorVerlet, {}),
                      (IntegratorImplicit, {"jacobian_update": 10**9})):
        integ = cls(model, **opts)
        dt = min(integ.stable_step(), 1e-3)
        a = model.rest_state()
        b = a.copy()
        t0 = time.perf_counter()
        for _ in range(steps):
            integ.step(a, b, WindCalm(), dt)
            a, b = b, a
        drift = np.abs(a.position - model.rest_position).max()
        print(f"rest drift, {cls.name}, {steps} steps of {dt:.3g} s: {drift:.2e} m ({time.perf_counter() - t0:.1f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
