"""``treesway forest scene.toml -o forest.usda``: the flags and the run of the forest sub-command."""

from __future__ import annotations

import sys

__all__ = ["add_forest_arguments", "run_forest", "DEFAULT_OUTPUT"]

DEFAULT_OUTPUT = "forest.usda"


def add_forest_arguments(p, number) -> None:
    """The forest sub-command's flags (``number`` is the command line's checked number type)."""
    p.add_argument("scene", metavar="SCENE-TOML", help="the scene file (docs/forest.md; e.g. samples/forest_small.toml)")
    p.add_argument("--output", "-o", default=DEFAULT_OUTPUT, metavar="USD",
                   help=f"forest stage to write: .usda or .usdc (default {DEFAULT_OUTPUT}); the tree layers go to "
                        "<stem>_trees/ beside it")
    d = p.add_argument_group("distributed bake (dask.distributed: pip install 'treesway[forest]')")
    d.add_argument("--scheduler", metavar="ADDRESS", default=None,
                   help="address of a running Dask scheduler (e.g. tcp://10.0.0.5:8786); default: start a local "
                        "cluster on this machine")
    d.add_argument("--workers", type=number(minimum=1, integer=True, label="count"), default=None, metavar="N",
                   help="workers of the local cluster, one thread each (default: the CPU count)")
    d.add_argument("--processes", action="store_true",
                   help="the local cluster's workers are processes (default: threads of this process, which "
                        "start at once; processes pay a start-up per worker but no shared interpreter lock)")
    d.add_argument("--synchronous", action="store_true",
                   help="bake every tree in this process, one after the other (no Dask; for tests and debugging)")
    d.add_argument("--retries", type=number(minimum=0, integer=True, label="count"), default=None, metavar="N",
                   help="tries after the first for a tree whose task fails (default 2)")


def run_forest(ns, say, *, progress, failed) -> int:
    """Run the sub-command; raises ``failed`` (the command's RunFailed, exit 1) when trees failed."""
    from pathlib import Path

    from treesway.forest.bake import DEFAULT_RETRIES, bake_forest
    from treesway.forest.scene import load_scene
    from treesway.values import UsageError, check_suffix

    if ns.synchronous and (ns.scheduler or ns.workers or ns.processes):
        raise UsageError("--synchronous bakes in this process: give it without --scheduler, --workers or --processes")
    if ns.scheduler and (ns.workers or ns.processes):
        raise UsageError("--workers and --processes are for the local cluster: an existing one (--scheduler) has its own")
    out = Path(ns.output)
    if out.suffix.lower() not in (".usda", ".usdc"):
        check_suffix(out, "usd", name="--output")
        raise UsageError(f"--output {ns.output!r}: a forest stage is .usda or .usdc (its layers stay beside it, so "
                         "it cannot be one .usdz package)")
    scene = load_scene(ns.scene)
    say(f"scene {scene.name or Path(ns.scene).stem}: {scene.count} trees of {len(scene.species)} species on "
        f"{scene.area[0]:g} x {scene.area[1]:g} m, {scene.duration:g} s at {scene.frame_rate:g} fps")
    with progress(ns.quiet, 1, label="baking trees", unit="trees") as bar:
        result = bake_forest(scene, out, scheduler=ns.scheduler, workers=ns.workers, processes=ns.processes,
                             synchronous=ns.synchronous,
                             retries=DEFAULT_RETRIES if ns.retries is None else ns.retries, progress=bar)
    kinds = result.kind_counts()
    say("level of detail: " + ", ".join(f"{n} {k}" for k, n in kinds.items()) +
        f" ({len(result.tasks)} layers: {len(result.baked)} baked, {len(result.skipped)} already there)")
    say(f"baked on {result.scheduler} in {result.seconds.get('bake', 0.0):.1f} s ({result.node_steps:,} node-frames "
        f"simulated); wrote {result.output} and {result.folder}/")
    if result.failures:
        for f in result.failures:
            print(f"treesway forest: failed: {f}", file=sys.stderr)
        trees = sum(max(1, len(f.trees)) for f in result.failures)
        raise failed(f"{len(result.failures)} layer{'s' if len(result.failures) != 1 else ''} failed ({trees} of "
                     f"{len(result.trees)} trees left out of the stage): "
                     + "; ".join(f"{f.name} (index {f.index})" for f in result.failures[:10])
                     + (" ..." if len(result.failures) > 10 else "") + "; the stage holds the rest, and a re-run "
                     "bakes only what is missing")
    return 0
