"""How the forest bake's schedulers compare: synchronous, a local cluster of threads, of processes.

    PYTHONPATH=. python benchmarks/bench_forest_dask.py [scene.toml] [--workers 1,2] [--repeat 1]

Bakes the scene (default samples/forest_small.toml) once per scheduler into a fresh folder and prints
the wall time of the layer bake (the level-of-detail plan is made once, by the first run, and copied
to the others, so only the layers' bake differs), the layers baked, and the ratio to the synchronous
run. Every run must write the same bytes (checked). Figures on a shared machine are noisy: run it
alone, and compare only figures of one run.
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def _files(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def main() -> int:
    from treesway.forest.bake import PLAN_FILE, bake_forest, trees_folder
    from treesway.forest.scene import load_scene

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scene", nargs="?", default=str(ROOT / "samples" / "forest_small.toml"))
    ap.add_argument("--workers", default="1,2", help="worker counts of the local clusters (default 1,2)")
    ap.add_argument("--repeat", type=int, default=1, help="runs of each scheduler (the best is shown)")
    args = ap.parse_args()
    scene = load_scene(args.scene)
    workers = [int(w) for w in args.workers.split(",") if w]
    runs = [("synchronous", dict(synchronous=True))]
    for n in workers:
        runs.append((f"threads x{n}", dict(workers=n, processes=False)))
    for n in workers:
        runs.append((f"processes x{n}", dict(workers=n, processes=True)))
    base = Path(tempfile.mkdtemp(prefix="bench_forest_"))
    plan = None
    reference = None
    rows = []
    print(f"{scene.count} trees, {scene.duration:g} s at {scene.frame_rate:g} fps; {os.cpu_count()} CPUs; "
          f"load average {os.getloadavg()[0]:.1f}", flush=True)
    try:
        for name, kw in runs:
            best = None
            for r in range(args.repeat):
                folder = base / f"{name.replace(' ', '_')}_{r}"
                folder.mkdir()
                out = folder / "forest.usda"
                if plan is not None:
                    trees_folder(out).mkdir()
                    shutil.copy(plan, trees_folder(out) / PLAN_FILE)
                t0 = time.perf_counter()
                result = bake_forest(scene, out, **kw)
                wall = time.perf_counter() - t0
                if plan is None:
                    plan = base / PLAN_FILE
                    shutil.copy(trees_folder(out) / PLAN_FILE, plan)
                files = _files(folder)
                if reference is None:
                    reference = files
                same = files == reference
                bake = result.seconds["bake"]
                if best is None or bake < best[0]:
                    best = (bake, wall, len(result.baked), len(result.failures), same)
                print(f"  {name} run {r + 1}: bake {bake:.2f} s (total {wall:.2f} s, plan "
                      f"{result.seconds['plan']:.2f} s), {len(result.baked)} layers, same bytes: {same}", flush=True)
            rows.append((name, *best))
    finally:
        shutil.rmtree(base, ignore_errors=True)
    sync = rows[0][1]
    print(f"\n{'scheduler':<16} {'bake [s]':>9} {'total [s]':>10} {'layers':>7} {'vs sync':>8} {'same bytes':>11}")
    for name, bake, wall, layers, failures, same in rows:
        print(f"{name:<16} {bake:>9.2f} {wall:>10.2f} {layers:>7d} {bake / sync:>7.2f}x {str(same):>11}")
    print(f"load average after: {os.getloadavg()[0]:.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
