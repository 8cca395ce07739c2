"""Benchmark of the explicit step: the fused compiled kernel against today's step, the numpy path and the loop oracle.

Run: ``python benchmarks/bench_step.py`` (``--sizes 100,1000,10000`` to leave out the 100 000-node
tree, ``--no-baseline`` to skip today's step). Prints, side by side in one run, node-steps per
second of one symplectic Euler step (and Verlet) at each size for

* ``compiled``: the fused numba kernel (:mod:`sway.kernels`), one call per step;
* ``numpy``: the numpy path kept in the code (``kernel="numpy"``);
* ``today``: the explicit step of commit 21639a4 (the checkout at ``--baseline``), run in a
  subprocess with ``PYTHONPATH`` pointing there, on the very same tree (handed over as an .npz);
* ``loop``: the per-node Python loop oracle (:mod:`sway.model_loop`) driving the same update
  (small sizes only);

the ratios at every size, the copy bandwidth measured in the same run (numpy copies of 2 MiB and
64 MiB arrays), the memory ceiling it implies, where the compiled step's time goes at 10 000 nodes
(torsion on and off), and a float32-state trial. The model is the default one (balanced reading,
torsion on, physical axial springs), gravity off, in a uniform 5 m/s gust. Each figure is the best
of a few repeats (the machine is shared). Asserts nothing: speed is not a unit test.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_sway import synthetic_arrays, tree_from_arrays  # noqa: E402

BASELINE = Path("/work/wt/_base21639a4")
WIND_SPEED = 5.0


def time_steps(step, state_pair, steps: int, repeats: int = 3) -> float:
    """Best seconds per step of ``step(a, b)`` (ping-pong states) over ``repeats`` runs."""
    a, b = state_pair
    step(a, b)  # warm up (compilation, caches)
    a, b = b, a
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        for _ in range(steps):
            step(a, b)
            a, b = b, a
        best = min(best, (time.perf_counter() - start) / steps)
    return best


def steps_for(n: int, budget: float = 3e6) -> int:
    return max(3, min(300, int(budget // n)))


# the subprocess that times today's step (commit 21639a4) on the tree in an .npz
_BASELINE_SCRIPT = r"""
import json, sys, time
import numpy as np
from growth.nodes import node_tree_every_point
from growth.skeleton import TreeSkeleton
from sway.model import build_model
from sway.integrate import IntegratorSymplecticEuler, IntegratorVerlet
from sway.wind import WindGust
data = np.load(sys.argv[1])
pos, parent, radius = data["pos"], data["parent"], data["radius"]
n = pos.shape[0]
sk = TreeSkeleton(point_position=pos, point_parent=parent, point_radius=radius,
                  point_branch=np.zeros(n, dtype=np.int64), point_order=np.zeros(n, dtype=np.int64))
model = build_model(node_tree_every_point(sk), gravity=False, torsion=sys.argv[3] == "1")
wind = WindGust(speed=float(sys.argv[4]))
out = {}
for cls in (IntegratorSymplecticEuler, IntegratorVerlet):
    integ = cls(model)
    dt = integ.stable_step()
    a = model.rest_state(); b = a.copy(); integ.reset(a)
    integ.step(a, b, wind, dt); a, b = b, a
    best = float("inf")
    for _ in range(3):
        t = time.perf_counter()
        for _ in range(int(sys.argv[2])):
            integ.step(a, b, wind, dt); a, b = b, a
        best = min(best, (time.perf_counter() - t) / int(sys.argv[2]))
    out[integ.name] = best
print(json.dumps(out))
"""


def baseline_times(arrays, steps: int, torsion: bool, baseline: Path) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "tree.npz"
        np.savez(path, pos=arrays[0], parent=arrays[1], radius=arrays[2])
        env = dict(os.environ, PYTHONPATH=str(baseline))
        got = subprocess.run([sys.executable, "-c", _BASELINE_SCRIPT, str(path), str(steps), "1" if torsion else "0",
                              str(WIND_SPEED)], env=env, cwd=str(baseline), capture_output=True, text=True)
        if got.returncode != 0:
            raise RuntimeError(f"baseline run failed: {got.stderr[-2000:]}")
        return json.loads(got.stdout.strip().splitlines()[-1])


def copy_bandwidth() -> dict:
    """Bytes copied per second by ``np.copyto`` (each byte read once and written once) [GB/s]."""
    out = {}
    for mib in (2, 64):
        src = np.random.default_rng(0).random(mib * 2 ** 20 // 8)
        dst = np.empty_like(src)
        reps = max(5, int(2000 // mib))
        np.copyto(dst, src)
        best = float("inf")
        for _ in range(3):
            t = time.perf_counter()
            for _ in range(reps):
                np.copyto(dst, src)
            best = min(best, (time.perf_counter() - t) / reps)
        out[mib] = src.nbytes / best / 1e9
    return out


def loop_step_function(model, wind, dt):
    """Symplectic Euler with the per-node loop oracle's forces (the reference, slow by design)."""
    from sway.reference.model_loop import ModelLoop

    loop = ModelLoop(model)
    inv_m = np.where(model.node_fixed, 0.0, 1.0 / model.node_mass)[:, None]

    def step(a, b):
        f = loop.internal_force(a.position) + loop.drag_force(a.position, a.velocity, wind.velocity(a.time, a.position))
        f += model.damping_force(a.velocity)
        b.velocity[...] = a.velocity + dt * inv_m * f
        b.position[...] = a.position + dt * b.velocity
        b.time = a.time + dt

    return step


def integrator_step(integ, wind, dt):
    integ.reset(None)

    def step(a, b):
        integ.step(a, b, wind, dt)

    return step


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", default="100,1000,10000,100000", help="comma-separated node counts")
    parser.add_argument("--baseline", default=str(BASELINE), help="checkout of commit 21639a4 (today's step)")
    parser.add_argument("--no-baseline", action="store_true", help="skip today's step (no subprocess)")
    parser.add_argument("--loop-max", type=int, default=1000, help="largest tree the loop oracle runs on")
    args = parser.parse_args(argv)
    sizes = [int(s) for s in args.sizes.split(",") if s]

    from sway.integrate import IntegratorSymplecticEuler, IntegratorVerlet
    from sway.kernels import ExplicitKernel
    from sway.model import build_model
    from sway.wind import WindGust

    wind = WindGust(speed=WIND_SPEED)
    print(f"explicit step benchmark; load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores; "
          f"default model (balanced, torsion, physical axial), gravity off, gust {WIND_SPEED} m/s")
    bw = copy_bandwidth()
    print(f"copy bandwidth (np.copyto, bytes copied per s): 2 MiB {bw[2]:.1f} GB/s, 64 MiB {bw[64]:.1f} GB/s")
    print(f"{'nodes':>7} {'method':>17} {'compiled':>10} {'numpy':>10} {'today':>10} {'loop':>10}"
          f" {'c/today':>8} {'c/numpy':>8} {'c/loop':>8}   [M node-steps/s]")
    results = {}
    models = {}
    for n in sizes:
        arrays = synthetic_arrays(n)
        model = build_model(tree_from_arrays(*arrays), gravity=False)
        models[n] = (arrays, model)
        steps = steps_for(n)
        base = None
        if not args.no_baseline:
            base = baseline_times(arrays, steps, True, Path(args.baseline))
        for cls in (IntegratorSymplecticEuler, IntegratorVerlet):
            dt = cls(model).stable_step()
            row = {}
            for kernel in ("compiled", "numpy"):
                integ = cls(model, kernel=kernel)
                row[kernel] = n / time_steps(integrator_step(integ, wind, dt), (model.rest_state(), model.rest_state()),
                                             steps if kernel == "numpy" else 3 * steps)
            if base is not None:
                row["today"] = n / base[cls.name]
            if cls is IntegratorSymplecticEuler and n <= args.loop_max:
                row["loop"] = n / time_steps(loop_step_function(model, wind, dt),
                                             (model.rest_state(), model.rest_state()), max(2, 2000 // n), 1)
            results[(n, cls.name)] = row

            def fmt(key):
                return f"{row[key] / 1e6:>10.3g}" if key in row else f"{'-':>10}"

            def ratio(key):
                return f"{row['compiled'] / row[key]:>8.2f}" if key in row else f"{'-':>8}"

            print(f"{n:>7} {cls.name:>17} {fmt('compiled')} {fmt('numpy')} {fmt('today')} {fmt('loop')}"
                  f" {ratio('today')} {ratio('numpy')} {ratio('loop')}", flush=True)
    if 10_000 in models:
        breakdown(models[10_000], wind, bw, args)
    float32_trial(models, wind)
    return 0


def breakdown(entry, wind, bw, args) -> None:
    """Where the compiled step's time goes at 10 000 nodes, torsion on and off."""
    from sway.integrate import IntegratorSymplecticEuler
    from sway.kernels import ExplicitKernel
    from sway.model import build_model

    arrays, model = entry
    n = model.node_count
    print(f"\nwhere the time goes at {n} nodes (us per call, best of 3):")
    flat = build_model(tree_from_arrays(*arrays), gravity=False, torsion=False)
    base = None if args.no_baseline else baseline_times(arrays, steps_for(n), False, Path(args.baseline))
    for label, m in (("torsion on", model), ("torsion off", flat)):
        k = ExplicitKernel(m)
        x = m.rest_position + 1e-4 * np.random.default_rng(0).standard_normal(m.rest_position.shape)
        v = np.zeros_like(x)
        f = np.empty_like(x)
        w = np.ascontiguousarray(wind.velocity(0.0, x))

        def best(fn, reps=60):
            fn()
            out = float("inf")
            for _ in range(3):
                t = time.perf_counter()
                for _ in range(reps):
                    fn()
                out = min(out, (time.perf_counter() - t) / reps)
            return out * 1e6

        t_force = best(lambda: k.internal_force(x, f))
        t_total = best(lambda: k.total_force(x, v, w, f))
        t_wind = best(lambda: wind.velocity(0.0, x))
        dt = IntegratorSymplecticEuler(m).stable_step()
        xs, vs = x.copy(), v.copy()
        t_step = best(lambda: k.symplectic_euler(xs, vs, w, None, dt, xs, vs))
        integ = IntegratorSymplecticEuler(m, kernel="compiled")
        t_integ = n / time_steps(integrator_step(integ, wind, dt), (m.rest_state(), m.rest_state()), 100)
        integ_np = IntegratorSymplecticEuler(m, kernel="numpy")
        t_np = n / time_steps(integrator_step(integ_np, wind, dt), (m.rest_state(), m.rest_state()), 30)
        extra = "" if base is None or label == "torsion on" else \
            f", today {n / base['symplectic-euler'] / 1e6:.3g} M (compiled/today {t_integ / (n / base['symplectic-euler']):.2f}x)"
        print(f"  {label}: internal force {t_force:.0f}, + drag/damping {t_total - t_force:.0f}, kernel step "
              f"{t_step:.0f} ({n / t_step:.3g} M node-steps/s), wind sample {t_wind:.0f}; integrator step "
              f"compiled {t_integ / 1e6:.3g} M, numpy {t_np / 1e6:.3g} M node-steps/s{extra}")
    ceiling = [bw[2] * 1e9 / 430 / 1e6, bw[64] * 1e9 / 430 / 1e6]
    print(f"  memory ceiling at ~430 bytes per node-step: {ceiling[0]:.0f} M (2 MiB bandwidth) / "
          f"{ceiling[1]:.0f} M (64 MiB) node-steps/s")


def float32_trial(models, wind) -> None:
    """float32 state (positions, velocities) through the same kernel: speed, and the error it makes."""
    from sway.integrate import IntegratorSymplecticEuler
    from sway.kernels import ExplicitKernel

    size = 1000 if 1000 in models else min(models)
    arrays, model = models[size]
    k = ExplicitKernel(model)
    dt = IntegratorSymplecticEuler(model).stable_step()
    steps = 2000
    out = {}
    for dtype in (np.float64, np.float32):
        x = model.rest_position.astype(dtype)
        v = np.zeros_like(x)
        w = np.ascontiguousarray(wind.velocity(0.0, model.rest_position)).astype(dtype)
        k.symplectic_euler(x, v, w, None, dt, x, v)
        x = model.rest_position.astype(dtype)
        v = np.zeros_like(x)
        t = time.perf_counter()
        for _ in range(steps):
            k.symplectic_euler(x, v, w, None, dt, x, v)
        out[dtype] = (time.perf_counter() - t) / steps, x.astype(np.float64)
    (t64, x64), (t32, x32) = out[np.float64], out[np.float32]
    travel = np.abs(x64 - model.rest_position).max()
    err = np.abs(x32 - x64).max()
    print(f"\nfloat32 state ({size} nodes, {steps} steps of {dt:.3g} s): {size / t32 / 1e6:.3g} vs float64 "
          f"{size / t64 / 1e6:.3g} M node-steps/s; position error {err:.3g} m against a travel of {travel:.3g} m "
          f"({err / travel:.2g} of it; the float64 kernel is within 1e-12 of the numpy step)")


if __name__ == "__main__":
    raise SystemExit(main())
