"""Modal against implicit on the 2 000-node broadleaf: a bake at the frame step, the modal set-up counted.

Usage: python benchmarks/bench_modal.py [--duration 10] [--ref-dt 0.0041667] [--ref-duration S] [--quick] [--profile]

In one process, side by side (BLAS held to one thread, as the other benches):

1. the tree: preset ``broadleaf`` placed with a 2 000-node budget, 5 cm spacing and a 5 cm twig
   cutoff (the finest placement of ``treesway bench``), ``build_model`` (timed, counted for neither);
2. the wind of ``treesway bench`` (turbulent, 6 m/s mean, seed 7);
3. modal, Nyquist cutoff of 24 fps (``IntegratorModal(model, frame_rate=24)``): its set-up with a
   **cold** cache (an empty temporary cache folder: the eigen-solve runs and its result is stored)
   and with a **warm** one (the same folder: the modes are loaded), then ``simulate`` one step per
   frame; the bake's time is set-up + run;
4. implicit at the frame step (``simulate(..., integrator="implicit", dt=1/24)``, its construction
   included in the run's wall time);
5. the error of each against a fine reference (implicit at ``--ref-dt``, default 1/240 s): the RMS
   distance of every skeleton point over the run, relative to the reference's RMS sway
   (:func:`treesway.lod.trajectory_error`, as ``treesway bench`` measures it).

Branch contact is off in every run (``contact=False``, ``crossing_report=False``): the modal method
takes no contact force, so with contact on the two runs would not simulate the same thing.
Prints the figures and the ratios; asserts nothing (speed is not a unit test).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from growth.nodes import NodePlacement  # noqa: E402
from sway.integrate import simulate  # noqa: E402
from sway.modal import IntegratorModal  # noqa: E402
from sway.model import build_model  # noqa: E402
from sway.wind import WindTurbulent  # noqa: E402
from treesway.lod import point_displacement, trajectory_error  # noqa: E402
from treesway.pipeline import grow_tree_report  # noqa: E402

FRAME_RATE = 24.0


def _run(model, wind, duration: float, **kw):
    t0 = time.perf_counter()
    motion = simulate(model, wind, duration=duration, frame_rate=FRAME_RATE, contact=False, crossing_report=False, **kw)
    wall = time.perf_counter() - t0
    motion.raise_for_status()
    return motion, wall


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=10.0, help="simulated seconds of the bake (default 10)")
    parser.add_argument("--ref-dt", type=float, default=1 / 240, help="step of the implicit reference [s] (default 1/240)")
    parser.add_argument("--ref-duration", type=float, default=None,
                        help="simulated seconds of the reference; the errors are measured over these first "
                             "seconds of the runs (default: the whole bake)")
    parser.add_argument("--nodes", type=int, default=2000, help="node budget of the placement (default 2000)")
    parser.add_argument("--quick", action="store_true", help="a 2 s bake, reference at 1/96 s (a first look)")
    parser.add_argument("--profile", action="store_true", help="also print where the cold set-up's time goes")
    args = parser.parse_args(argv)
    duration = 2.0 if args.quick else args.duration
    ref_dt = 1 / 96 if args.quick else args.ref_dt

    t0 = time.perf_counter()
    rep = grow_tree_report("broadleaf", placement=NodePlacement(node_budget=args.nodes, max_segment_length=0.05,
                                                                twig_length_cutoff=0.05))
    grow = time.perf_counter() - t0
    t0 = time.perf_counter()
    model = build_model(rep.tree)
    build = time.perf_counter() - t0
    tree = rep.tree
    print(f"tree: broadleaf, {tree.node_count} nodes (grow {grow:.1f} s, build_model {build:.1f} s; "
          f"torsion {bool(getattr(model, 'torsion', False))}); bake {duration:g} s at {FRAME_RATE:g} fps; "
          f"BLAS threads {os.environ.get('OPENBLAS_NUM_THREADS')}; load average {os.getloadavg()[0]:.1f}")
    wind = WindTurbulent(mean_speed=6.0, intensity=0.25, length_scale=8.0, seed=7, ramp=0.5)

    # warm-up: compiled kernels and first-call costs, for neither method's account
    _run(model, wind, 2 / FRAME_RATE, integrator="implicit", dt=1 / FRAME_RATE)

    with tempfile.TemporaryDirectory(prefix="treesway-bench-cache-") as folder:
        os.environ["TREESWAY_CACHE_DIR"] = folder
        os.environ.pop("TREESWAY_NO_CACHE", None)
        prof = None
        if args.profile:
            import cProfile

            prof = cProfile.Profile()
            prof.enable()
        t0 = time.perf_counter()
        cold = IntegratorModal(model, frame_rate=FRAME_RATE)
        setup_cold = time.perf_counter() - t0
        if prof is not None:
            prof.disable()
        stored = sorted(Path(folder).rglob("*.npz"))
        t0 = time.perf_counter()
        warm = IntegratorModal(model, frame_rate=FRAME_RATE)
        setup_warm = time.perf_counter() - t0
        same = bool(np.array_equal(cold.modes.node_shape, warm.modes.node_shape)
                    and np.array_equal(cold.modes.frequency, warm.modes.frequency))
        os.environ["TREESWAY_NO_CACHE"] = "1"
        t0 = time.perf_counter()
        IntegratorModal(model, frame_rate=FRAME_RATE)
        setup_off = time.perf_counter() - t0
        os.environ.pop("TREESWAY_NO_CACHE", None)
        file_note = f"cache file {stored[0].stat().st_size / 1e6:.1f} MB" if stored else "NO cache file written"
        print(f"modal set-up: cold cache {setup_cold:.3f} s (eigen-solve + store), warm cache {setup_warm:.3f} s, "
              f"cache off {setup_off:.3f} s; {warm.modes.mode_count} modes <= {warm.cutoff_frequency:g} Hz; "
              f"{file_note}; warm modes identical to cold: {same}")
        if prof is not None:
            import io
            import pstats

            out = io.StringIO()
            pstats.Stats(prof, stream=out).sort_stats("cumulative").print_stats(18)
            print(out.getvalue())

    modal, modal_run = _run(model, wind, duration, integrator=warm)
    implicit, implicit_run = _run(model, wind, duration, integrator="implicit", dt=1 / FRAME_RATE)
    ref_duration = duration if args.ref_duration is None else min(args.ref_duration, duration)
    ref, ref_run = _run(model, wind, ref_duration, integrator="implicit", dt=ref_dt)
    ref_disp = point_displacement(tree, ref.frame_position)
    frames_ref = ref.frame_position.shape[0]

    def error(motion) -> float:
        rms, _, amp = trajectory_error(point_displacement(tree, motion.frame_position[:frames_ref]), ref_disp)
        return rms / amp

    _, _, amp = trajectory_error(ref_disp, ref_disp)
    err_modal, err_implicit = error(modal), error(implicit)
    frames = int(round(duration * FRAME_RATE))
    print(f"reference: implicit dt {ref_dt:.4g} s over {ref_duration:g} s ({ref_run:.1f} s wall); errors over those "
          f"{frames_ref} frames; RMS sway of the skeleton points {100 * amp:.2f} cm")
    print()
    print(f"{'run':<34} {'wall [s]':>9} {'per frame [ms]':>15} {'error':>8} {'vs implicit':>12}")
    rows = [
        ("implicit, dt 1/24 (its set-up incl.)", implicit_run, err_implicit),
        ("modal stepping only", modal_run, err_modal),
        ("modal + set-up, warm cache", modal_run + setup_warm, err_modal),
        ("modal + set-up, cold cache", modal_run + setup_cold, err_modal),
        ("modal + set-up, cache off", modal_run + setup_off, err_modal),
    ]
    for name, wall, err in rows:
        print(f"{name:<34} {wall:9.3f} {1e3 * wall / frames:15.2f} {100 * err:7.2f}% {implicit_run / wall:11.1f}x")
    print()
    target = implicit_run / (modal_run + setup_warm)
    print(f"target (>= 10x counting the set-up, < 5 % error): warm cache {target:.1f}x, cold cache "
          f"{implicit_run / (modal_run + setup_cold):.1f}x, modal error {100 * err_modal:.2f} % -> "
          f"{'met' if target >= 10 and err_modal < 0.05 else 'missed'} (warm)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
