"""Benchmark of sway's integrators: time per step, node-steps per second, a 10 s bake, rest drift.

Run: ``python benchmarks/bench_sway.py`` (``--quick`` for a fast run, ``--profile`` to print where
the time of one explicit step goes). Prints figures; asserts nothing (speed is not a unit test).
"""

from __future__ import annotations

import argparse
import cProfile
import io
import pstats
import sys
import time
from collections import Counter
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
    return tree_from_arrays(*synthetic_arrays(node_count, rng=rng))


def synthetic_arrays(node_count: int, *, rng: int = 0):
    """The positions, parents and pipe-model radii of :func:`synthetic_tree`'s random tree, in O(n) (a multiset of tips)."""
    gen = np.random.default_rng(rng)
    parent = np.empty(node_count, dtype=np.int64)
    direction = np.empty((node_count, 3))
    pos = np.empty((node_count, 3))
    parent[0] = -1
    pos[0] = 0.0
    direction[0] = (0.0, 0.0, 1.0)
    tips = [0]
    count = Counter(tips)
    for i in range(1, node_count):
        if gen.random() < 0.08 and i > 3:
            p = int(gen.integers(1, i))
        else:
            k = int(gen.integers(len(tips)))
            p = tips[k]
            tips[k] = i
            count[p] -= 1
            count[i] += 1
        if count[p] <= 0 and p != 0:
            tips.append(i)
            count[i] += 1
        d = direction[p] + 0.35 * gen.standard_normal(3)
        d[2] = abs(d[2]) + 0.2
        d /= np.linalg.norm(d)
        direction[i] = d
        parent[i] = p
        pos[i] = pos[p] + 0.1 * d
    below = np.ones(node_count)
    for i in range(node_count - 1, 0, -1):
        below[parent[i]] += below[i]
    return pos, parent, 0.003 * np.sqrt(below)


def tree_from_arrays(pos, parent, radius):
    """A NodeTree with a node on every point of the tree given by its arrays."""
    n = pos.shape[0]
    skeleton = TreeSkeleton(point_position=pos, point_parent=parent, point_radius=radius,
                            point_branch=np.zeros(n, dtype=np.int64), point_order=np.zeros(n, dtype=np.int64))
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
    last = "no presets"
    for name in ("broadleaf", "conifer", "poplar", *preset_names()):
        try:
            lsys = load_preset(name)
            word = derive(lsys)
            skeleton = interpret(word, lsys.turtle)
            size = float(np.linalg.norm(skeleton.point_position - skeleton.point_position[0], axis=1).max())
            # fine placement (every twig carries nodes) up to the budget
            tree = place_nodes(skeleton, NodePlacement(max_segment_length=size / 100, twig_radius_cutoff=1e-9,
                                                       twig_length_cutoff=1e-9, node_budget=node_budget))
            if tree.node_count < 0.9 * node_budget:
                last = f"{name}: only {tree.node_count} nodes"
                continue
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
    parser.add_argument("--sections", default="steps,breakdown,bake,drift",
                        help="comma-separated subset of steps,breakdown,bake,drift (default all)")
    args = parser.parse_args(argv)
    sections = set(args.sections.split(","))
    bad = sections - {"steps", "breakdown", "bake", "drift"}
    if bad:
        parser.error(f"unknown --sections {sorted(bad)}")

    sizes = [100, 1000, 10_000] if args.quick else [100, 1000, 10_000, 100_000]
    if "steps" not in sections:
        sizes = []
    print("sway integrator benchmark (one process, numpy/scipy as installed; wind: uniform gust 5 m/s)")
    print(f"{'nodes':>8} {'integrator':>18} {'dt [s]':>10} {'us/step':>12} {'node-steps/s':>14}")
    wind = WindGust(speed=5.0)
    for n in sizes:
        tree = synthetic_tree(n)
        t0 = time.perf_counter()
        model = build_model(tree, gravity=False)
        build = time.perf_counter() - t0
        for cls, opts in ((IntegratorSymplecticEuler, {}), (IntegratorVerlet, {}), (IntegratorImplicit, {})):
            integ = cls(model, **opts)
            if integ.explicit:
                dt = integ.stable_step()
                steps = max(3, min(300, int(3e6 // n))) if not args.quick else max(3, min(50, int(3e5 // n)))
            else:
                dt = 1.0 / 24.0
                steps = max(2, min(20, int(2e5 // n))) if not args.quick else 2
            per = time_steps(integ, model, wind, dt, steps)
            label = integ.name
            print(f"{n:>8} {label:>18} {dt:>10.3g} {per * 1e6:>12.1f} {n / per:>14.3g}")
        print(f"{n:>8} {'(build_model)':>18} {'':>10} {build * 1e6:>12.0f}")

    # turbulent wind cost
    if sections & {"breakdown"} or args.profile:
        breakdown(args, wind)
    if "bake" in sections:
        bake(args)
    if "drift" in sections:
        drift(args)
    return 0


def breakdown(args, wind) -> None:
    tree = synthetic_tree(10_000)
    model = build_model(tree, gravity=False)
    for modes in (64, 128):
        turb = WindTurbulent(rng=0, mode_count=modes)
        x = model.rest_position
        t0 = time.perf_counter()
        for _ in range(5):
            turb.velocity(1.0, x)
        print(f"WindTurbulent, {modes} modes, 10 000 points: {(time.perf_counter() - t0) / 5 * 1e3:.2f} ms per evaluation")

    # where the time of one step goes (10 000 nodes)
    x = model.rest_position
    v = np.zeros_like(x)
    wv = np.asarray(wind.velocity(0.0, x))
    integ = IntegratorImplicit(model)
    integ._update_jacobian(x, v, wv)
    work = model.new_workspace()  # the benchmark's own scratch, as an integrator holds one
    model.internal_force(x, work=work)
    parts = {
        "model.internal_force": lambda: model.internal_force(x, work=work),
        "model.drag_force": lambda: model.drag_force(x, v, wv, work=work),
        "model.damping_force": lambda: model.damping_force(v),
        "model.velocity_force (reused links)": lambda: model.velocity_force(x, v, wv, reuse_links=True, work=work),
        "wind.velocity (gust)": lambda: wind.velocity(0.0, x),
        "model.stiffness_matrix": lambda: model.stiffness_matrix(x, work=work),
        "implicit: assemble + splu": lambda: (integ._lu.clear(), integ._factor(1.0 / 24.0)),
        "implicit: triangular solves": lambda: integ._solve(integ._factor(1.0 / 24.0), v),
    }
    print("where the time goes, 10 000 nodes (ms per call):")
    for label, fn in parts.items():
        fn()
        reps = 3 if "stiffness" in label or "splu" in label else 20
        t0 = time.perf_counter()
        for _ in range(reps):
            fn()
        print(f"    {label:<36} {(time.perf_counter() - t0) / reps * 1e3:9.2f}")

    if args.profile:
        integ = IntegratorSymplecticEuler(model)
        prof = cProfile.Profile()
        prof.enable()
        time_steps(integ, model, wind, integ.stable_step(), 100)
        prof.disable()
        out = io.StringIO()
        pstats.Stats(prof, stream=out).sort_stats("tottime").print_stats(12)
        print(out.getvalue())


def bake(args) -> None:
    """10 s at 24 fps of a 2000-node tree (a preset if growth has them)."""
    tree, origin = preset_tree(2000)
    if tree is None:
        print(f"bake: {origin}; using a synthetic 2000-node tree")
        tree, origin = synthetic_tree(2000), "synthetic 2000-node tree"
    duration = 2.0 if args.quick else 10.0
    t0 = time.perf_counter()
    model = build_model(tree)
    build = time.perf_counter() - t0
    for name, sampling in (("implicit", "step"), ("symplectic-euler", "frame")):
        t0 = time.perf_counter()
        motion = simulate(model, WindTurbulent(rng=1, mean_speed=6.0, mode_count=64), integrator=name,
                          duration=duration, frame_rate=24.0, wind_sampling=sampling)
        wall = time.perf_counter() - t0
        print(f"bake {duration:g} s at 24 fps, {origin}, gravity on, turbulent wind, {name}: {wall:.2f} s "
              f"(build_model {build:.2f} s; dt {motion.settings['dt']:.3g} s, {motion.settings['substeps_per_frame']} "
              f"substeps/frame; wind sampled per {sampling}; status {motion.status.value}; "
              f"max stretch {motion.max_stretch:.2e})")


def drift(args) -> None:
    """Rest drift over 10^5 steps per integrator (no wind, no gravity)."""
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
        err = np.abs(a.position - model.rest_position).max()
        print(f"rest drift, {cls.name}, {steps} steps of {dt:.3g} s: {err:.2e} m ({time.perf_counter() - t0:.1f} s)")


if __name__ == "__main__":
    raise SystemExit(main())
