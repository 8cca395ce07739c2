"""Benchmark of the implicit integrator: CPU seconds per simulated second, this tree against commit 21639a4.

At 2 000 nodes (the broadleaf preset, fine placement, the default model: physical axial springs,
torsion), 1/24 s steps, the default turbulent wind, the default ``IntegratorImplicit`` (BDF2). Each
code runs in its own subprocess (the baseline from a checkout of 21639a4, ``--base``, by
``PYTHONPATH``), on the very same NodeTree, alternately, ``--repeat`` times; the figures are CPU
seconds (``time.process_time``) of the stepping only (model built and the first step taken before
the clock starts). Prints per code: CPU s per simulated s, factorisations per step, split steps,
the share of time per part (stiffness + velocity Jacobian assembly, LU factorisation, solves, wind,
force evaluations, the rest), and the ratio; and how far the two trajectories end apart. Also runs
this tree with ``reuse_factorization=False`` (refactor every step) for the split of the gain.

Run: ``python benchmarks/bench_implicit.py`` (``--steps 48 --repeat 2 --base /work/wt/_base21639a4``).
Asserts nothing (speed is not a unit test).
"""

from __future__ import annotations

import argparse
import json
import os
import pickle
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_BASE = "/work/wt/_base21639a4"

_WORKER = r'''
import json, pickle, sys, time
import numpy as np
from sway.model import build_model
from sway.integrate import IntegratorImplicit
from sway.wind import WindTurbulent

args = json.loads(sys.argv[1])
tree = pickle.load(open(args["tree"], "rb"))
model = build_model(tree)
wind = WindTurbulent(seed=1)
integ = IntegratorImplicit(model, **args["options"])
parts = {"assembly": 0.0, "factor": 0.0, "solve": 0.0, "wind": 0.0, "forces": 0.0}
clock = time.process_time

def timed(obj, name, part):
    inner = getattr(obj, name)
    def wrapper(*a, **k):
        t = clock()
        try:
            return inner(*a, **k)
        finally:
            parts[part] += clock() - t
    object.__setattr__(obj, name, wrapper)  # the model is a frozen dataclass

timed(integ, "_update_jacobian", "assembly")
timed(integ, "_factor", "factor")
timed(integ, "_solve", "solve")
timed(model, "internal_force", "forces")
timed(integ, "_velocity_force", "forces")
h = 1.0 / 24.0
a = model.rest_state()
b = a.copy()
integ.reset(a)
integ.step(a, b, wind, h)  # warm-up: compile (cached), first factorisation
a, b = b, a
for k in parts:
    parts[k] = 0.0
f0, s0 = integ.factorizations, integ.split_steps

class Timed:  # the wind sampled through a wrapper (a frozen dataclass cannot take attributes)
    def __init__(self, w):
        self.w = w
    def velocity(self, t, x):
        t0 = clock()
        try:
            return self.w.velocity(t, x)
        finally:
            parts["wind"] += clock() - t0
    def __getattr__(self, name):
        return getattr(self.w, name)

tw = Timed(wind)
steps = int(args["steps"])
start = clock()
wall = time.perf_counter()
for _ in range(steps):
    integ.step(a, b, tw, h)
    a, b = b, a
cpu = clock() - start
wall = time.perf_counter() - wall
np.save(args["out"], a.position)
print(json.dumps({"cpu": cpu, "wall": wall, "steps": steps, "sim": steps * h,
                  "factorizations": integ.factorizations - f0, "splits": integ.split_steps - s0,
                  "parts": parts, "node_count": int(model.node_count)}))
'''


def _tree(node_count: int):
    sys.path.insert(0, str(ROOT / "benchmarks"))
    from bench_sway import preset_tree, synthetic_tree

    tree, origin = preset_tree(node_count)
    if tree is None:
        tree, origin = synthetic_tree(node_count), f"synthetic {node_count}-node tree ({origin})"
    return tree, origin


def _run(path: str, worker: str, args: dict) -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = path
    done = subprocess.run([sys.executable, worker, json.dumps(args)], env=env, cwd=path, capture_output=True,
                          text=True)
    if done.returncode != 0:
        raise SystemExit(f"worker in {path} failed:\n{done.stderr[-4000:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--nodes", type=int, default=2000)
    parser.add_argument("--steps", type=int, default=48, help="timed steps of 1/24 s (default 48: 2 s)")
    parser.add_argument("--repeat", type=int, default=1, help="alternating runs of each code")
    parser.add_argument("--base", default=DEFAULT_BASE, help="checkout of the baseline commit (21639a4)")
    parser.add_argument("--no-refactor-run", action="store_true", help="skip this tree's refactor-every-step run")
    args = parser.parse_args(argv)
    import numpy as np

    t0 = time.perf_counter()
    tree, origin = _tree(args.nodes)
    print(f"implicit benchmark: {origin}, {tree.node_count} nodes, dt 1/24 s, WindTurbulent(seed=1) "
          f"(7 m/s, 128 modes), {args.steps} steps, BDF2; tree built in {time.perf_counter() - t0:.1f} s")
    with tempfile.TemporaryDirectory() as tmp:
        tree_file = str(Path(tmp) / "tree.pkl")
        with open(tree_file, "wb") as fh:
            pickle.dump(tree, fh)
        worker = str(Path(tmp) / "worker.py")
        Path(worker).write_text(_WORKER)
        codes = [("21639a4 (base)", args.base, {}), ("this tree", str(ROOT), {})]
        if not args.no_refactor_run:
            codes.append(("this tree, refactor every step", str(ROOT), {"reuse_factorization": False}))
        results: dict[str, list] = {label: [] for label, _, _ in codes}
        for r in range(args.repeat):
            for i, (label, path, options) in enumerate(codes):
                out = str(Path(tmp) / f"x{i}.npy")
                res = _run(path, worker, {"tree": tree_file, "options": options, "steps": args.steps, "out": out})
                res["x"] = np.load(out)
                results[label].append(res)
        print(f"{'code':<34} {'CPU s / sim s':>14} {'wall s / sim s':>15} {'fact/step':>10} {'splits':>7}   "
              f"split of the CPU time")
        best = {}
        for label, runs in results.items():
            run = min(runs, key=lambda d: d["cpu"])
            best[label] = run
            parts = dict(run["parts"])
            parts["other"] = run["cpu"] - sum(parts.values())
            split = ", ".join(f"{k} {100 * v / run['cpu']:.0f} %" for k, v in parts.items())
            print(f"{label:<34} {run['cpu'] / run['sim']:>14.3f} {run['wall'] / run['sim']:>15.3f} "
                  f"{run['factorizations'] / run['steps']:>10.2f} {run['splits']:>7d}   {split}")
        base = best[codes[0][0]]
        new = best[codes[1][0]]
        ratio = base["cpu"] / new["cpu"]
        print(f"ratio (base CPU / this tree's CPU, best of {args.repeat}): {ratio:.2f}x (target >= 5x)")
        if len(codes) > 2:
            ref = best[codes[2][0]]
            print(f"  of which refactor-every-step this tree vs base: {base['cpu'] / ref['cpu']:.2f}x; reuse vs "
                  f"refactor: {ref['cpu'] / new['cpu']:.2f}x")
        rest = np.abs(base["x"] - tree.node_position).max()
        for label, run in best.items():
            if run is base:
                continue
            print(f"  {label}: end positions differ from the base's by {np.abs(run['x'] - base['x']).max():.3g} m "
                  f"(largest displacement {rest:.3g} m)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
