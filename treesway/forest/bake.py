"""The forest bake: one task per tree layer, run on Dask (or in this process), resumable, failures kept apart.

:func:`bake_forest` places the trees (:func:`treesway.forest.placement.place_trees`), plans each
tree's level of detail from the camera (:func:`treesway.forest.lod.plan_lod`) and turns the plan
into layer tasks (:class:`LayerTask`): one per simulated or static tree (``tree_0007.usdc``) and one
per prototype (``prototype_<species>_<id>.usdc``, shared by the distant trees). Each task grows its
tree with the scene's growth seed, simulates it through the bake pipeline
(``treesway.pipeline.simulate_settings`` with the tree's settings, the LOD's overrides and the
scene's one wind sampled where the tree stands, ``treesway.forest.wind.tree_wind``) and writes its
layer to ``<output stem>_trees/`` atomically (temporary file + rename).

Resume: every task has a settings hash (sha256 of the canonical JSON of everything its layer depends
on: the package version, the tree's settings, overrides, wind, place, duration, and the bytes of a
rule file); the hash is written into the layer's ``customLayerData``, and a re-run skips a task
whose layer exists with the same hash.

Failures: a task that raises is retried (Dask's ``retries=``), then reported with the tree's name,
index and error; it never costs the other trees: the stage is written with the rest
(:mod:`treesway.forest.stage`) and :class:`ForestResult` lists the failures.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import re
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from treesway import __version__
from treesway.config import BakeSettings, WindSettings
from treesway.forest.lod import LOD_KINDS
from treesway.forest.placement import TreePlacement, place_trees
from treesway.forest.scene import Scene

__all__ = ["LayerTask", "LayerResult", "TreeFailure", "ForestResult", "FailureHook", "bake_forest", "bake_layer",
           "plan_tasks", "settings_hash", "layer_hash", "apply_overrides", "trees_folder",
           "DEFAULT_RETRIES", "LOD_KINDS"]

DEFAULT_RETRIES = 2  # tries after the first, for a task that raises
LAYER_SUFFIX = ".usdc"
_FOREST_KEY = "treeswayForest"  # the layer's customLayerData key of the forest record
# BakeSettings fields a level-of-detail override may not change (the scene owns them).
_NOT_OVERRIDABLE = {"tree", "seed", "wind", "duration", "output", "preview", "gif", "motion", "up_axis"}


def trees_folder(output: str | os.PathLike) -> Path:
    """The folder of the tree layers beside the forest stage: ``<output stem>_trees``."""
    out = Path(output)
    return out.parent / f"{out.stem}_trees"


# --------------------------------------------------------------------------------------------------
# Tasks


@dataclass(frozen=True)
class FailureHook:
    """A test and debugging hook: make chosen tasks raise (by layer name, e.g. ``"tree_0003"``).

    Attributes:
        fail: layers whose task always raises.
        flaky: layers whose task raises on its first try only (a marker file in ``marker_folder``
            remembers the try, so it works across worker processes): a retry then succeeds.
        marker_folder: folder of the flaky markers (default: the trees folder).
    """

    fail: frozenset = frozenset()
    flaky: frozenset = frozenset()
    marker_folder: str | None = None


@dataclass(frozen=True)
class LayerTask:
    """One layer to bake (a tree, or a prototype shared by distant trees).

    Attributes:
        name: the layer's name (``tree_0007``, ``prototype_aspen_1``); the file is ``name + .usdc``.
        kind: ``"full"``, ``"modal"``, ``"prototype"`` or ``"static"``.
        index: the tree's index in the scene (for a prototype: the tree it was grown from).
        species: species name; source: its preset name or rule-file path.
        settings: the tree's :class:`treesway.config.BakeSettings` (overrides applied).
        position: [m] (3,) where its wind is sampled (the tree's root in the scene).
        yaw: [rad] the turn of the tree in the stage (its wind is turned back by it).
        wind: the scene's wind settings.
        layer: path of the layer file.
        settings_hash: sha256 of what the layer depends on (:func:`settings_hash`).
        hook: a :class:`FailureHook` (tests), or None.
    """

    name: str
    kind: str
    index: int
    species: str
    source: str
    settings: BakeSettings
    position: tuple
    yaw: float
    wind: WindSettings
    layer: str
    settings_hash: str
    hook: FailureHook | None = None

    def record(self) -> dict:
        """What the layer records of its task (``customLayerData['treeswayForest']``)."""
        return {"name": self.name, "kind": self.kind, "index": self.index, "species": self.species,
                "position": [float(v) for v in self.position], "yaw": float(self.yaw),
                "settingsHash": self.settings_hash}


@dataclass(frozen=True)
class LayerResult:
    """What one task made.

    Attributes:
        name: the layer's name; ok: the layer was written; message: why not.
        node_count, frame_count: of the motion written; seconds: wall time of the task [s].
        node_steps: nodes times frames simulated (0 for a static tree).
    """

    name: str
    ok: bool
    message: str = ""
    node_count: int = 0
    frame_count: int = 0
    node_steps: int = 0
    seconds: float = 0.0


@dataclass(frozen=True)
class TreeFailure:
    """A tree whose layer could not be made (after its retries).

    Attributes:
        name: the tree's prim name (``Tree_0007``) or the prototype's layer name.
        index: the tree's index (a prototype: the tree it was grown from).
        error: the error, one line.
        layer: the layer's name; trees: indices of the trees left out because of it.
    """

    name: str
    index: int
    error: str
    layer: str = ""
    trees: tuple = ()

    def __str__(self) -> str:
        more = f" (and {len(self.trees) - 1} trees using it)" if len(self.trees) > 1 else ""
        return f"{self.name} (index {self.index}{more}): {self.error}"


@dataclass
class ForestResult:
    """What a forest bake made.

    Attributes:
        output: the forest stage written (None when not written).
        folder: the folder of the layers.
        trees: the :class:`TreePlacement` of every tree; lods: their level of detail (``TreeLod``).
        tasks: every layer task; baked: names of the layers baked by this run; skipped: names of the
            layers already there with the same hash; failures: :class:`TreeFailure` of the rest.
        results: name -> :class:`LayerResult` of the layers baked.
        seconds: wall time of each stage [s] (``plan``, ``bake``, ``stage``, ``total``).
        scheduler: what ran the tasks (``"synchronous"``, ``"local cluster (2 workers, processes)"``, an address).
    """

    output: Path | None
    folder: Path
    trees: list
    lods: list
    tasks: list
    baked: list = field(default_factory=list)
    skipped: list = field(default_factory=list)
    failures: list = field(default_factory=list)
    results: dict = field(default_factory=dict)
    seconds: dict = field(default_factory=dict)
    scheduler: str = ""

    @property
    def ok(self) -> bool:
        return not self.failures

    @property
    def node_steps(self) -> int:
        """Nodes times frames simulated by this run's layers (0 for still trees and skipped layers)."""
        return sum(r.node_steps for r in self.results.values())

    def kind_counts(self) -> dict:
        out = {k: 0 for k in LOD_KINDS}
        for lod in self.lods:
            out[lod.kind] = out.get(lod.kind, 0) + 1
        return out


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_]", "_", text) or "species"


def apply_overrides(settings: BakeSettings, overrides: dict) -> BakeSettings:
    """``settings`` with a level of detail's ``settings_overrides``: BakeSettings fields (``integrator``,
    ``integrator_options``, ``frame_rate``, ``placement`` as a dict) and ``growth.nodes.NodePlacement``
    fields (``max_segment_length``, ``node_budget``, ...) by name.

    A new ``integrator`` without ``integrator_options`` starts from no options (the old ones were the
    old integrator's).

    Raises:
        ValueError: an override that is no such field, or one the scene owns (tree, seed, wind, duration).
    """
    from growth.nodes import NodePlacement

    fields = {f.name for f in dataclasses.fields(BakeSettings)}
    placement_fields = {f.name for f in dataclasses.fields(NodePlacement)}
    changes: dict = {}
    placement: dict = {}
    for key, value in (overrides or {}).items():
        name = key.replace("-", "_")
        if name in placement_fields:
            placement[name] = value
        elif name == "placement":
            placement.update({k.replace("-", "_"): v for k, v in dict(value).items()})
        elif name in _NOT_OVERRIDABLE:
            raise ValueError(f"a level of detail cannot override {key!r} (the scene sets it)")
        elif name in fields:
            changes[name] = dict(value) if name == "integrator_options" else value
        else:
            raise ValueError(f"unknown level-of-detail override {key!r}: not a BakeSettings or NodePlacement field")
    if "integrator" in changes and "integrator_options" not in changes and changes["integrator"] != settings.integrator:
        changes["integrator_options"] = {}
    if placement:
        changes["placement"] = dataclasses.replace(settings.placement, **placement)
    return dataclasses.replace(settings, **changes)


def _file_digest(source: str) -> str | None:
    p = Path(source)
    if p.is_file():
        return hashlib.sha256(p.read_bytes()).hexdigest()
    return None


def settings_hash(record: dict) -> str:
    """sha256 (hex) of the canonical JSON (sorted keys, no spaces) of ``record`` with the package version."""
    data = {"treeswayVersion": __version__, **record}
    text = json.dumps(data, sort_keys=True, separators=(",", ":"), ensure_ascii=True, default=_json_default)
    return hashlib.sha256(text.encode("ascii")).hexdigest()


def _json_default(value):
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, (tuple, set, frozenset)):
        return list(value)
    if dataclasses.is_dataclass(value):
        return dataclasses.asdict(value)
    return str(value)


def _task_hash(kind: str, settings: BakeSettings, position, yaw: float, wind: WindSettings) -> str:
    data = settings.to_dict()
    for k in ("output", "preview", "gif", "motion"):
        data.pop(k, None)
    digest = _file_digest(settings.tree)
    if digest is not None:  # a rule file counts by its bytes, not by where it lies (a moved project resumes)
        data["tree"] = Path(settings.tree).name
    record = {"kind": kind, "settings": data, "position": [float(v) for v in position], "yaw": float(yaw),
              "wind": {"kind": wind.kind, "options": wind.options}, "ruleDigest": digest}
    return settings_hash(record)


def _tree_settings(scene: Scene, source: str, growth_seed: int, duration: float, layer: Path) -> BakeSettings:
    return dataclasses.replace(scene.bake, tree=source, seed=int(growth_seed), wind=scene.wind,
                               duration=float(duration), frame_rate=float(scene.frame_rate), output=str(layer),
                               preview=None, gif=None, motion=None)


def _plan_lod(trees: list[TreePlacement], scene: Scene, camera) -> list:
    """The level of detail of every tree (``treesway.forest.lod.plan_lod``), checked."""
    from treesway.forest.lod import plan_lod

    lods = plan_lod(trees, camera, tolerance_px=scene.pixel_tolerance, duration=scene.duration,
                    frame_rate=scene.frame_rate, wind_settings=scene.wind, settings=scene.bake,
                    prototype_count=scene.prototype_count, seed=scene.seed)
    _check_lods(trees, lods)
    return lods


def _check_lods(trees: list[TreePlacement], lods: list) -> None:
    if len(lods) != len(trees):
        raise RuntimeError(f"plan_lod gave {len(lods)} levels of detail for {len(trees)} trees")
    for tree, lod in zip(trees, lods):
        if lod.kind not in LOD_KINDS:
            raise RuntimeError(f"plan_lod gave tree {getattr(tree, 'index', '?')} the kind {lod.kind!r}; valid: "
                               f"{', '.join(LOD_KINDS)}")
        if lod.kind == "prototype" and lod.prototype is None:
            raise RuntimeError(f"plan_lod made tree {getattr(tree, 'index', '?')} a prototype instance without a "
                               "prototype id")


PLAN_FILE = "lod_plan.json"  # the level-of-detail plan kept beside the layers (a re-run reuses it)


def _plan_key(scene: Scene, trees: list[TreePlacement]) -> str:
    """What a plan depends on: the scene, the placements, the bytes of the rule files, the package version."""
    return settings_hash({"scene": scene.to_dict(), "trees": [t.to_dict() for t in trees],
                          "rules": sorted({s.source: _file_digest(s.source) for s in scene.species}.items())})


def _load_plan(path: Path, key: str, count: int) -> list | None:
    """The plan kept at ``path`` when it was made for ``key`` (else None: plan again)."""
    from treesway.forest.lod import TreeLod

    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        if data.get("key") != key or len(data.get("lods", ())) != count:
            return None
        lods = [TreeLod(**d) for d in data["lods"]]
        _check_lods([None] * count, lods)
        return lods
    except (OSError, ValueError, TypeError, AttributeError, RuntimeError):
        return None


def _save_plan(path: Path, key: str, lods: list) -> None:
    from growth.atomic import write_text_atomic

    data = {"key": key, "treeswayVersion": __version__, "lods": [dataclasses.asdict(lod) for lod in lods]}
    write_text_atomic(path, json.dumps(data, sort_keys=True, indent=1, default=_json_default) + "\n")


def plan_tasks(scene: Scene, output: str | os.PathLike, *, trees: list[TreePlacement] | None = None,
               hook: FailureHook | None = None, reuse_plan: bool = True) -> tuple[list, list, list, dict]:
    """Trees, their levels of detail, the layer tasks, and which layer each tree uses.

    The level of detail (:func:`treesway.forest.lod.plan_lod`, which runs each species' trials) is kept
    in ``<output stem>_trees/lod_plan.json`` with a hash of what it depends on; a re-run of the same
    scene reuses it (``reuse_plan``), so it is not planned again. The folder must exist to keep it.

    Returns:
        ``(trees, lods, tasks, layer_of)``: ``layer_of[index]`` is the name of the layer tree
        ``index`` payloads (its own) or references (its prototype's).
    """
    folder = trees_folder(output)
    trees = place_trees(scene) if trees is None else trees
    plan_path = folder / PLAN_FILE
    key = _plan_key(scene, trees)
    lods = _load_plan(plan_path, key, len(trees)) if reuse_plan else None
    if lods is None:
        lods = _plan_lod(trees, scene, scene.camera.build())
        if folder.is_dir():
            _save_plan(plan_path, key, lods)
    tasks: list[LayerTask] = []
    layer_of: dict[int, str] = {}
    prototypes: dict[tuple[str, int], list[int]] = {}
    for tree, lod in zip(trees, lods):
        if lod.kind == "prototype":
            prototypes.setdefault((tree.species, int(lod.prototype)), []).append(tree.index)
            continue
        name = f"tree_{tree.index:04d}"
        layer = folder / f"{name}{LAYER_SUFFIX}"
        settings = _tree_settings(scene, tree.source, tree.growth_seed, scene.duration, layer)
        settings = apply_overrides(settings, lod.settings_overrides)
        yaw = tree.yaw
        tasks.append(LayerTask(name=name, kind=lod.kind, index=tree.index, species=tree.species, source=tree.source,
                               settings=settings, position=tuple(float(v) for v in tree.position), yaw=yaw,
                               wind=scene.wind, layer=str(layer),
                               settings_hash=_task_hash(lod.kind, settings, tree.position, yaw, scene.wind), hook=hook))
        layer_of[tree.index] = name
    for (species, proto), members in sorted(prototypes.items()):
        first = trees[members[0]]
        lod = lods[members[0]]
        name = f"prototype_{_slug(species)}_{proto}"
        layer = folder / f"{name}{LAYER_SUFFIX}"
        # the prototype runs long enough for every instance's time offset (held at its end otherwise)
        longest = max(_offset_frames(lods[i].time_offset, scene.frame_rate) for i in members) / scene.frame_rate
        duration = scene.duration + longest
        settings = apply_overrides(_tree_settings(scene, first.source, first.growth_seed, duration, layer),
                                   lod.settings_overrides)
        if not math.isclose(settings.frame_rate, scene.frame_rate):
            settings = dataclasses.replace(settings, frame_rate=scene.frame_rate)  # offsets are in stage frames
        tasks.append(LayerTask(name=name, kind="prototype", index=first.index, species=species, source=first.source,
                               settings=settings, position=tuple(float(v) for v in first.position), yaw=0.0,
                               wind=scene.wind, layer=str(layer),
                               settings_hash=_task_hash("prototype", settings, first.position, 0.0, scene.wind),
                               hook=hook))
        for i in members:
            layer_of[i] = name
    return trees, lods, tasks, layer_of


def _offset_frames(time_offset: float, frame_rate: float) -> int:
    """A time offset [s] in whole stage frames (instances with the same offset share one USD prototype)."""
    return max(0, int(round(float(time_offset) * frame_rate)))


# --------------------------------------------------------------------------------------------------
# One task (runs on a worker)


def layer_hash(path: str | os.PathLike) -> str | None:
    """The settings hash written into a layer file, or None (no file, not readable, no record)."""
    from export.forest_stage import read_layer_record

    value = (read_layer_record(path, _FOREST_KEY) or {}).get("settingsHash")
    return str(value) if value else None


def _run_hook(task: LayerTask) -> None:
    hook = task.hook
    if hook is None:
        return
    if task.name in hook.fail:
        raise RuntimeError(f"forced failure of {task.name} (test hook)")
    if task.name in hook.flaky:
        folder = Path(hook.marker_folder or Path(task.layer).parent)
        marker = folder / f".{task.name}.tried"
        if not marker.exists():
            marker.write_text("1")
            raise RuntimeError(f"forced first-try failure of {task.name} (test hook)")


def _rest_motion(tree, frame_rate: float):
    """A still tree: one frame, the grown shape (the shape at rest under gravity)."""
    from sway.motion import Motion

    return Motion(node_tree=tree, frame_time=np.zeros(1), frame_position=tree.node_position[None, :, :],
                  frame_rate=float(frame_rate), settings={"integrator": "static", "static": True})


def _tree_wind(task: LayerTask):
    """The scene's one wind as this tree feels it (where it stands, in its frame turned by its yaw)."""
    from treesway.forest.wind import scene_wind, tree_wind

    return tree_wind(scene_wind(task.wind), np.asarray(task.position, dtype=np.float64), yaw=task.yaw)


def bake_layer(task: LayerTask) -> LayerResult:
    """Grow, simulate and write one layer (a worker runs this); raises on an error (Dask retries it).

    A motion that diverges is not an error to retry (it would diverge again): the result says
    ``ok=False`` and nothing is written.
    """
    t0 = time.perf_counter()
    _run_hook(task)
    from export.usd import written_settings
    from treesway.pipeline import (check_frame_count, grow_tree_report, simulate_settings, tree_material,
                                   usd_metadata)

    s = task.settings
    grow = grow_tree_report(s.tree, placement=s.placement, steps=s.steps, seed=s.seed)
    s = dataclasses.replace(s, material=tree_material(grow.material, s.material))
    if task.kind == "static":
        motion = _rest_motion(grow.tree, s.frame_rate)
        node_steps = 0
    else:
        check_frame_count(s.duration, s.frame_rate, node_count=grow.node_count)
        motion = simulate_settings(grow.tree, dataclasses.replace(s, wind=_tree_wind(task)))
        if not motion.ok:
            return LayerResult(task.name, False, f"the simulation diverged: {motion.message}",
                               node_count=grow.node_count, seconds=time.perf_counter() - t0)
        node_steps = grow.node_count * (motion.frame_count - 1)
    motion = dataclasses.replace(motion, settings={**written_settings(motion.settings), "tree": grow.name})
    # the layer records its own name, not the folder it was baked in: the same scene gives the same bytes
    metadata = usd_metadata(dataclasses.replace(s, output=Path(task.layer).name), grow, motion)
    metadata[_FOREST_KEY] = task.record()
    _write_layer(Path(task.layer), motion, s, metadata, grow.bark)
    return LayerResult(task.name, True, node_count=grow.node_count, frame_count=motion.frame_count,
                       node_steps=node_steps, seconds=time.perf_counter() - t0)


def _write_layer(path: Path, motion, settings: BakeSettings, metadata: dict, bark: dict) -> None:
    """The layer file, atomically, with the bake's mesh style (``export.forest_stage.write_tree_layer``)."""
    from export.forest_stage import write_tree_layer
    from export.tube import MeshStyle

    bark = bark or {}
    style = MeshStyle(sides=settings.mesh_sides, lobes=int(bark.get("lobes", 0) or 0),
                      lobe_depth=float(bark.get("lobe_depth", 0.0) or 0.0))
    write_tree_layer(path, motion, metadata=metadata, style=style, leaves=settings.leaves,
                     reduce_tolerance=settings.reduce_tolerance)


def _error_line(exc: BaseException) -> str:
    text = " ".join((str(exc) or type(exc).__name__).split())
    return f"{type(exc).__name__}: {text[:500]}"


# --------------------------------------------------------------------------------------------------
# Running the tasks


def _run_synchronous(tasks: list[LayerTask], retries: int, done: Callable) -> None:
    """Every task in this process, one after the other, each tried ``1 + retries`` times."""
    for task in tasks:
        error = None
        for _ in range(retries + 1):
            try:
                result = bake_layer(task)
                error = None
                break
            except Exception as exc:  # noqa: BLE001  (a tree's error never costs the others)
                error = exc
        done(task, None if error is not None else result, error)


def _run_dask(tasks: list[LayerTask], retries: int, done: Callable, *, scheduler: str | None, workers: int | None,
              processes: bool) -> str:
    """The tasks on Dask: a local cluster (``workers`` workers, one thread each) or the scheduler at ``scheduler``."""
    try:
        from dask.distributed import Client, LocalCluster, as_completed
    except ImportError:
        raise RuntimeError("the forest bake runs on dask.distributed: pip install 'treesway[forest]' "
                           "(or give --synchronous to bake in this process)") from None
    import logging
    import uuid

    cluster = None
    if scheduler:
        client = Client(scheduler, timeout="20s")
        what = f"scheduler {scheduler}"
    else:
        import warnings

        n = max(1, min(workers or os.cpu_count() or 1, len(tasks) or 1))
        with warnings.catch_warnings():  # the scheduler's HTTP server takes another port when 8787 is taken
            warnings.filterwarnings("ignore", message=r"Port \d+ is already in use")
            cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=processes, dashboard_address=None,
                                   silence_logs=logging.ERROR)
        client = Client(cluster)
        what = f"local cluster ({n} worker{'s' if n != 1 else ''}, {'processes' if processes else 'threads'})"
    run = uuid.uuid4().hex[:8]  # keys of this run only (a long-lived scheduler may hold an earlier run's)
    try:
        futures = {}
        for task in tasks:
            f = client.submit(bake_layer, task, key=f"treesway-{task.name}-{run}", retries=retries, pure=False)
            futures[f] = task
        for f in as_completed(list(futures)):
            task = futures.pop(f)
            if f.status == "error":
                done(task, None, f.exception())
            else:
                done(task, f.result(), None)
            f.release()
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    return what


def bake_forest(scene: Scene, output: str | os.PathLike, *, scheduler: str | None = None, workers: int | None = None,
                processes: bool = False, synchronous: bool = False, retries: int = DEFAULT_RETRIES,
                progress: Callable | None = None, hook: FailureHook | None = None,
                trees: list[TreePlacement] | None = None) -> ForestResult:
    """Bake a forest: a layer per simulated or static tree and per prototype, then the forest stage.

    Args:
        scene: the :class:`~treesway.forest.scene.Scene` (``load_scene``).
        output: the forest stage (``.usda`` or ``.usdc``); the layers go to ``<stem>_trees/`` beside it.
        scheduler: address of a running Dask scheduler (``tcp://host:8786``); None starts a local cluster.
        workers: workers of the local cluster (default: the CPU count, at most one per task).
        processes: the local cluster's workers are processes (True) or threads of this process (False, the
            default: measured faster for small trees on a 2-core machine, docs/forest.md).
        synchronous: run every task in this process, one after the other (tests, debugging; no Dask).
        retries: tries after the first for a task that raises.
        progress: called as ``progress(trees_done, tree_count)`` as layers finish (skipped ones first).
        hook: a :class:`FailureHook` (tests), or None.
        trees: the placements to use instead of :func:`place_trees`'s (e.g. a subset).

    Returns:
        A :class:`ForestResult`; ``failures`` lists the trees left out (the stage holds the rest).

    Raises:
        ValueError: a bad output suffix or folder, or a scene the placement cannot fill.
    """
    from treesway.forest.stage import write_forest_stage
    from treesway.values import check_folder

    t_start = time.perf_counter()
    out = Path(output)
    if out.suffix.lower() not in (".usda", ".usdc"):
        from treesway.values import BadValueError

        raise BadValueError(f"forest stage {str(out)!r}: give a .usda or .usdc file (a forest's layers stay "
                            "beside it, so it cannot be one .usdz package)")
    check_folder(out, name="output")
    if retries < 0:
        raise ValueError(f"retries must be >= 0, got {retries}")
    folder = trees_folder(out)
    folder.mkdir(exist_ok=True)
    # absolute layer paths: a worker of another process (or machine, on a shared file system) may run elsewhere
    trees, lods, tasks, layer_of = plan_tasks(scene, out.resolve(), trees=trees, hook=hook)
    seconds = {"plan": time.perf_counter() - t_start}
    result = ForestResult(output=None, folder=folder, trees=trees, lods=lods, tasks=tasks)
    todo = []
    for task in tasks:
        if layer_hash(task.layer) == task.settings_hash:
            result.skipped.append(task.name)
        else:
            todo.append(task)
    total = max(1, len(tasks))
    count = [len(result.skipped)]
    if progress is not None:
        progress(count[0], total)
    failed_layers: dict[str, str] = {}

    def done(task: LayerTask, res: LayerResult | None, error: BaseException | None) -> None:
        if error is not None:
            failed_layers[task.name] = _error_line(error)
        elif not res.ok:
            failed_layers[task.name] = res.message
        else:
            result.baked.append(task.name)
            result.results[task.name] = res
        count[0] += 1
        if progress is not None:
            progress(count[0], total)

    t0 = time.perf_counter()
    if synchronous:
        _run_synchronous(todo, retries, done)
        result.scheduler = "synchronous"
    elif todo:
        result.scheduler = _run_dask(todo, retries, done, scheduler=scheduler, workers=workers, processes=processes)
    else:
        result.scheduler = "nothing to bake"
    seconds["bake"] = time.perf_counter() - t0
    by_name = {t.name: t for t in tasks}
    for name in sorted(failed_layers):
        task = by_name[name]
        users = tuple(sorted(i for i, n in layer_of.items() if n == name))
        shown = trees[task.index].name if task.kind != "prototype" else name
        result.failures.append(TreeFailure(name=shown, index=task.index, error=failed_layers[name], layer=name,
                                           trees=users))
    result.baked.sort()
    t0 = time.perf_counter()
    write_forest_stage(out, scene, trees, lods, tasks, layer_of, failed=set(failed_layers))
    seconds["stage"] = time.perf_counter() - t0
    seconds["total"] = time.perf_counter() - t_start
    result.output = out
    result.seconds = seconds
    return result
