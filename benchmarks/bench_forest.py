"""Benchmark: a 1 000-tree forest scene — plan, level-of-detail shares, node-steps saved, bake speed on 1 and 2 workers.

    PYTHONPATH=. python benchmarks/bench_forest.py                 # 1 000 saplings, 4 s at 24 fps
    PYTHONPATH=. python benchmarks/bench_forest.py --sample 60     # bake a 60-layer sample per run
    PYTHONPATH=. python benchmarks/bench_forest.py --count 200 --full-bake --picture docs/img/forest.png

What it does (and prints):

1. The scene (``scene_text``): ``--count`` trees of samples/sapling.rules (43 nodes, 1.8 m) over a
   plot in front of a 1920 x 1080 camera, turbulent wind 7 m/s, ``--duration`` s at 24 fps.
2. Placement and the level-of-detail plan (``treesway.forest.bake.plan_tasks``, which runs the
   species trials of ``treesway.forest.lod.plan_lod``): wall time, the share of trees in each class,
   and the simulated node-steps (nodes x integrator steps) of the planned bake against every tree
   at full detail (the reference configuration: the species' finest placement, implicit at a
   quarter of the frame step) and against every tree at the first option a near tree may take.
3. The bake on a local Dask cluster with 1 and then 2 worker processes (``bake_layer`` of every
   task, or of a sample of ``--sample`` tasks drawn with a seed, in proportion to the classes): wall
   time, layers per second and the speed-up. With ``--full-bake`` also ``bake_forest`` end to end
   (stage included) on 2 workers.
4. From the measured per-layer costs by class: the whole scene's bake time on 1 and 2 workers, and
   an estimate for 10^5 trees on a 100-worker cluster.

The box this runs on is shared (2 cores, other jobs): run the 1- and 2-worker bakes in one call and
compare their ratio, not absolute times across runs.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

# one thread per worker process: with threaded BLAS, one worker would use both cores and the 1 -> 2
# worker comparison would compare 2 cores with 2 cores
for _name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(_name, "1")

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SAPLING = (ROOT / "samples" / "sapling.rules").as_posix()

SCENE = """\
name = "bench_forest"
seed = 11
count = {count}
area = [{width}, {depth}]
center = [0.0, {centre_y}]
duration = {duration}
frame-rate = 24.0
pixel-tolerance = 0.5
prototype-count = 3

[[species]]
tree = "{sapling}"
weight = 1.0
spacing = 1.5

[camera]
position = [0.0, -8.0, 4.0]
target = [0.0, 60.0, 0.0]
vertical-fov = 40.0
width = 1920
height = 1080

[wind]
kind = "turbulent"
speed = 7.0
intensity = 0.2
"""


def scene_text(count: int, duration: float) -> str:
    # a long plot seen from one end: 8 trees per 1000 m^2, 7.5 times deeper than wide (1 000 trees:
    # 130 x 970 m), so the far end is far enough for prototypes
    area = count / 0.008
    width = math.sqrt(area / 7.5)
    depth = 7.5 * width
    return SCENE.format(count=count, width=f"{width:.1f}", depth=f"{depth:.1f}", centre_y=f"{0.5 * depth:.1f}",
                        duration=duration, sapling=SAPLING)


def _steps(overrides: dict, duration: float, frame_rate: float) -> int:
    dt = overrides.get("dt")
    rate = overrides.get("frame_rate", frame_rate)
    step = dt if (overrides.get("integrator") != "modal" and dt) else 1.0 / rate
    return int(math.ceil(duration / step - 1e-9))


def _warm_up(tasks) -> int:
    """Bake one layer of each kind in a scratch folder: imports, compiled kernels' caches, pxr loaded."""
    import dataclasses
    import tempfile

    from treesway.forest.bake import bake_layer

    with tempfile.TemporaryDirectory() as tmp:
        for t in tasks:
            bake_layer(dataclasses.replace(t, layer=str(Path(tmp) / Path(t.layer).name)))
    return len(tasks)


def _timed_bake(task):
    """``bake_layer`` with the worker's CPU time of the task [s] (to see how much CPU the box gave)."""
    from treesway.forest.bake import bake_layer

    c0 = time.process_time()
    r = bake_layer(task)
    return r, time.process_time() - c0


def _bake_tasks(tasks, workers: int, warm) -> tuple[float, list]:
    from dask.distributed import Client, LocalCluster

    from treesway.forest.bake import bake_layer

    with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=":0") as cluster, \
            Client(cluster) as client:
        client.run(_warm_up, warm)  # every worker warm before the clock starts
        t0 = time.perf_counter()
        futures = client.map(_timed_bake, tasks, pure=False)
        results = client.gather(futures)
        return time.perf_counter() - t0, results


def _fresh(tasks, folder: Path):
    import dataclasses

    folder.mkdir(parents=True, exist_ok=True)
    return [dataclasses.replace(t, layer=str(folder / Path(t.layer).name)) for t in tasks]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--count", type=int, default=1000)
    ap.add_argument("--duration", type=float, default=4.0)
    ap.add_argument("--sample", type=int, default=0, help="bake this many layers per run (0: every layer)")
    ap.add_argument("--workers", default="1,2")
    ap.add_argument("--full-bake", action="store_true", help="also bake_forest end to end on the largest worker count")
    ap.add_argument("--picture", default=None, help="write the scene from its camera to this PNG")
    ap.add_argument("--seed", type=int, default=3)
    args = ap.parse_args(argv)

    from treesway.forest.bake import plan_tasks
    from treesway.forest.lod import _TRIALS_MEMO
    from treesway.forest.scene import scene_from_mapping

    import tomllib

    text = scene_text(args.count, args.duration)
    scene = scene_from_mapping(tomllib.loads(text), source="bench_forest", text=text, folder=ROOT)
    work = Path(tempfile.mkdtemp(prefix="bench_forest_"))
    out = work / "forest.usda"
    print(f"scene: {args.count} saplings ({SAPLING.rsplit('/', 1)[-1]}), {scene.area[0]:.0f} x {scene.area[1]:.0f} m, "
          f"{scene.duration:g} s at {scene.frame_rate:g} fps, tolerance {scene.pixel_tolerance:g} px, camera "
          f"{scene.camera.width}x{scene.camera.height}; machine: {os.cpu_count()} CPUs, load "
          f"{os.getloadavg()[0]:.1f}")

    from treesway.forest.placement import place_trees

    t0 = time.perf_counter()
    trees = place_trees(scene)
    t_place = time.perf_counter() - t0
    t0 = time.perf_counter()
    trees, lods, tasks, layer_of = plan_tasks(scene, out, trees=trees, reuse_plan=False)
    t_plan = time.perf_counter() - t0
    (sp,) = _TRIALS_MEMO.values() if len(_TRIALS_MEMO) == 1 else (list(_TRIALS_MEMO.values())[-1],)
    t0 = time.perf_counter()
    plan_tasks(scene, out, trees=trees, reuse_plan=False)  # again: the species trials are memoised, this is the per-tree part
    t_plan_again = time.perf_counter() - t0
    print(f"placement: {t_place:.2f} s; plan (species trials + per-tree classes): {t_plan:.1f} s; the per-tree part "
          f"alone (trials memoised): {t_plan_again:.2f} s = {1e3 * t_plan_again / len(trees):.2f} ms per tree")
    counts = Counter(l.kind for l in lods)
    print("level of detail: " + ", ".join(f"{k} {counts.get(k, 0)} ({100.0 * counts.get(k, 0) / len(lods):.1f} %)"
                                           for k in ("full", "modal", "static", "prototype")))
    print(f"layers to bake: {len(tasks)} ({Counter(t.kind for t in tasks)})")
    worst = max(l.predicted_error_px for l in lods)
    print(f"largest recorded bound: {worst:.3f} px (tolerance {scene.pixel_tolerance:g} px)")

    # node-steps: the plan against every tree at full detail
    ref = sp.options[-1]
    full_each = ref.node_count * _steps(ref.settings_overrides, scene.duration, scene.frame_rate)
    lod_steps = 0
    for t in tasks:
        if t.kind == "static":
            continue
        lod = lods[t.index]
        ov = lod.settings_overrides
        nodes = next((o.node_count for o in sp.options if o.settings_overrides == ov), ref.node_count)
        lod_steps += nodes * _steps(ov, t.settings.duration, scene.frame_rate)
    all_full = full_each * len(trees)
    print(f"simulated node-steps: with LOD {lod_steps:,}; every tree at full detail ({ref.label}) {all_full:,}: "
          f"{all_full / max(lod_steps, 1):.1f}x fewer")
    print("species options (work-ranked): " + "; ".join(f"{o.label}: {o.error * 1e3:.2g} mm" for o in sp.options))

    # the bake: 1 and 2 workers on the same tasks (a seeded sample in proportion to the kinds)
    rng = np.random.default_rng(args.seed)
    chosen = list(range(len(tasks)))
    if args.sample and args.sample < len(tasks):
        by_kind: dict = {}
        for i, t in enumerate(tasks):
            by_kind.setdefault(t.kind, []).append(i)
        chosen = []
        for kind, idx in sorted(by_kind.items()):
            k = max(1, int(round(args.sample * len(idx) / len(tasks))))
            chosen += sorted(rng.choice(idx, size=min(k, len(idx)), replace=False).tolist())
    sample = [tasks[i] for i in chosen]
    per_kind_seconds: dict = {}
    per_kind_cpu: dict = {}
    walls = {}
    # warm-up layers: the cheapest of each kind but "full" (a short modal and a static do the imports)
    warm = []
    for kind in ("modal", "static", "prototype"):
        pick = [t for t in tasks if t.kind == kind]
        if pick:
            import dataclasses

            warm.append(dataclasses.replace(pick[0], settings=dataclasses.replace(pick[0].settings, duration=0.25)))
    for w in [int(x) for x in args.workers.split(",")]:
        wall, timed = _bake_tasks(_fresh(sample, work / f"w{w}"), w, warm)
        results = [r for r, _ in timed]
        cpu = sum(c for _, c in timed)
        bad = [r for r in results if not r.ok]
        walls[w] = wall
        print(f"bake on {w} worker(s): {len(sample)} layers in {wall:.1f} s = {len(sample) / wall:.2f} layers/s; "
              f"task CPU {cpu:.1f} s, so the workers got {cpu / wall:.2f} cores (load {os.getloadavg()[0]:.1f})"
              + (f"; {len(bad)} not ok: {bad[0].message}" if bad else ""))
        if w == 1:
            for t, (r, c) in zip(sample, timed):
                per_kind_seconds.setdefault(t.kind, []).append(r.seconds)
                per_kind_cpu.setdefault(t.kind, []).append(c)
    if 1 in walls and 2 in walls:
        print(f"speed-up 1 -> 2 workers: {walls[1] / walls[2]:.2f}x")
    mean = {k: float(np.mean(v)) for k, v in per_kind_seconds.items()}
    print("mean task time on 1 worker by kind: " + ", ".join(f"{k} {v:.2f} s" for k, v in sorted(mean.items())))
    kinds = Counter(t.kind for t in tasks)
    total_1 = sum(mean.get(k, 0.0) * n for k, n in kinds.items())
    print(f"the whole scene's {len(tasks)} layers: {total_1:.0f} s of task time = {total_1 / 60:.1f} min on 1 worker"
          + (f", {total_1 / (walls[1] / walls[2]) / 60:.1f} min on 2 (at the measured speed-up)" if 2 in walls else ""))
    if args.full_bake:
        from treesway.forest.bake import bake_forest

        w = max(int(x) for x in args.workers.split(","))
        (work / "full").mkdir()
        r = bake_forest(scene, work / "full" / "forest.usda", workers=w, trees=trees)
        print(f"bake_forest end to end on {w} workers: {r.seconds} ({len(r.baked)} layers, "
              f"{len(trees) / r.seconds['total']:.2f} trees/s), failures {len(r.failures)}")

    # 10^5 trees on 100 workers: the same shares of kinds (a larger scene has more far trees: this
    # over-counts), task CPU time per kind as measured on 1 worker, each worker a core of its own; the
    # plan's per-tree part scales with the trees, its species trials do not
    cpu_mean = {k: float(np.mean(v)) for k, v in per_kind_cpu.items()}
    print("mean task CPU time by kind: " + ", ".join(f"{k} {v:.2f} s" for k, v in sorted(cpu_mean.items())))
    n = 100_000
    scale = n / len(trees)
    tasks_big = {k: v * scale for k, v in kinds.items()}
    tasks_big["prototype"] = kinds.get("prototype", 0)  # a few per species, whatever the count
    task_s = sum(cpu_mean.get(k, 0.0) * v for k, v in tasks_big.items())
    trials_s = t_plan - t_plan_again
    plan_s = trials_s + t_plan_again * scale
    bake_s = task_s / 100
    print(f"estimate for 10^5 trees on 100 workers (same class shares, a core per worker): plan {plan_s / 60:.1f} min "
          f"in one process (species trials {trials_s:.0f} s + {1e3 * t_plan_again / len(trees):.2f} ms per tree) + "
          f"layers {task_s / 3600:.1f} h of task CPU / 100 workers = {bake_s / 60:.1f} min; about "
          f"{(plan_s + bake_s) / 60:.0f} min, plus the stage (measured below for 1 000 trees, if --full-bake)")
    if args.picture:
        from treesway.forest.picture import render_forest

        t0 = time.perf_counter()
        render_forest(trees, lods, scene.camera.build(), args.picture)
        print(f"picture: {args.picture} in {time.perf_counter() - t0:.1f} s")
    print(f"(work folder {work})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
