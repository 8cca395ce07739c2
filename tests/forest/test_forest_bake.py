"""The forest bake: a 20-tree scene on the synchronous scheduler and on a local Dask cluster, the stage it
writes (opens, every payload and reference resolves, UsdSkel skins every tree), the same stage twice,
resume by settings hash, and failures that are retried, reported and never cost the other trees."""

from __future__ import annotations

import contextlib
import shutil
import warnings
from pathlib import Path

import pytest

from tests.forest.conftest import write_scene
from treesway.forest.bake import FailureHook, bake_forest, layer_hash, plan_tasks, trees_folder
from treesway.forest.scene import load_scene

pxr = pytest.importorskip("pxr")
from pxr import Sdf, Usd, UsdGeom, UsdSkel  # noqa: E402


@contextlib.contextmanager
def _port_taken_is_fine():
    """The scheduler's HTTP server takes another port when 8787 is in use (other jobs on the machine)."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=r"Port \d+ is already in use")
        yield


def _files(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def baked(tmp_path_factory):
    """The scene baked once in this process (synchronous) and once on a local cluster (2 thread workers)."""
    root = tmp_path_factory.mktemp("forest")
    scene = load_scene(write_scene(root))
    (root / "sync").mkdir()
    (root / "dask").mkdir()
    sync = bake_forest(scene, root / "sync" / "forest.usda", synchronous=True)
    dask_run = bake_forest(scene, root / "dask" / "forest.usda", workers=2, processes=False)
    return scene, root, sync, dask_run


def test_every_layer_baked_on_both_schedulers(baked):
    scene, root, sync, dask_run = baked
    for result in (sync, dask_run):
        assert result.ok, result.failures
        assert len(result.trees) == 20 and len(result.lods) == 20
        assert result.baked == sorted(t.name for t in result.tasks) and not result.skipped
        assert sum(result.kind_counts().values()) == 20
    assert sync.scheduler == "synchronous" and "local cluster (2 workers, threads)" == dask_run.scheduler


def test_the_same_scene_bakes_the_same_files(baked):
    _, root, _, _ = baked
    a, b = _files(root / "sync"), _files(root / "dask")
    assert a.keys() == b.keys() and "forest.usda" in a
    assert [k for k in a if a[k] != b[k]] == []


def test_stage_opens_and_every_tree_composes(baked):
    scene, root, sync, _ = baked
    stage = Usd.Stage.Open(str(root / "sync" / "forest.usda"), Usd.Stage.LoadAll)
    if hasattr(stage, "GetCompositionErrors"):
        assert list(stage.GetCompositionErrors()) == []
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.z and UsdGeom.GetStageMetersPerUnit(stage) == 1.0
    assert stage.GetTimeCodesPerSecond() == 12.0 and stage.GetFramesPerSecond() == 12.0
    assert stage.GetStartTimeCode() == 0.0 and stage.GetEndTimeCode() == 6.0
    assert stage.GetDefaultPrim().GetPath() == Sdf.Path("/Forest")
    meta = stage.GetRootLayer().customLayerData["treeswayForest"]
    assert meta["treeCount"] == 20 and meta["scene"]["seed"] == 2
    kinds = {}
    cache = UsdSkel.Cache()
    for tree, lod in zip(sync.trees, sync.lods):
        holder = stage.GetPrimAtPath(f"/Forest/Trees/{tree.name}")
        assert holder.IsValid() and holder.GetTypeName() == "Xform"
        record = holder.GetCustomDataByKey("treeswayForest")
        assert record["kind"] == lod.kind and record["index"] == tree.index
        assert record["predictedErrorPx"] == pytest.approx(lod.predicted_error_px)
        placed = UsdGeom.Xformable(holder).ComputeLocalToWorldTransform(0).ExtractTranslation()
        assert tuple(placed) == pytest.approx(tuple(tree.position))
        prim = holder.GetChild("Tree")
        assert prim.IsA(UsdSkel.Root), f"{prim.GetPath()} lost its SkelRoot"
        assert prim.IsInstance() == (lod.kind == "prototype")
        root_skel = UsdSkel.Root(prim)
        cache.Populate(root_skel, Usd.TraverseInstanceProxies())
        bindings = cache.ComputeSkelBindings(root_skel, Usd.TraverseInstanceProxies())
        assert len(bindings) == 1 and bindings[0].GetSkinningTargets(), f"{prim.GetPath()} is not skinned"
        query = cache.GetSkelQuery(bindings[0].GetSkeleton())
        assert query.GetAnimQuery(), f"{prim.GetPath()} has no animation"
        kinds[lod.kind] = kinds.get(lod.kind, 0) + 1
    assert sum(kinds.values()) == 20
    # the scene is made to give every kind of layer: simulated (payload), still (payload), instanced
    assert kinds.get("static", 0) and kinds.get("prototype", 0) and kinds.get("full", 0) + kinds.get("modal", 0)
    assert len(stage.GetPrototypes()) >= 1


def _validation_errors(stage) -> list:
    """Every error of USD's own validators (UsdValidation, all registered ones) on the composed stage."""
    UsdValidation = pytest.importorskip("pxr.UsdValidation")
    import pxr.UsdGeom  # noqa: F401  (the schema libraries register their validators on import)
    import pxr.UsdShade  # noqa: F401
    import pxr.UsdSkel  # noqa: F401

    registry = UsdValidation.ValidationRegistry()
    validators = [registry.GetOrLoadValidatorByName(m.name) for m in registry.GetAllValidatorMetadata()]
    return [f"{e.GetName()}: {e.GetMessage()}" for e in UsdValidation.ValidationContext(validators).Validate(stage)]


def test_usd_validators_report_no_errors(baked, tmp_path):
    _, root, _, _ = baked
    stage = Usd.Stage.Open(str(root / "sync" / "forest.usda"), Usd.Stage.LoadAll)
    assert _validation_errors(stage) == []
    # the check can fail: a stage without its metadata and with a payload to nothing
    bad = Usd.Stage.CreateNew(str(tmp_path / "bad.usda"))
    bad.DefinePrim("/Forest/Tree").GetPayloads().AddPayload("./missing.usdc")
    assert _validation_errors(bad)


def test_instances_run_offset_in_time(baked):
    _, root, sync, _ = baked
    layer = Sdf.Layer.FindOrOpen(str(root / "sync" / "forest.usda"))
    for tree, lod in zip(sync.trees, sync.lods):
        spec = layer.GetPrimAtPath(f"/Forest/Trees/{tree.name}/Tree")
        if lod.kind == "prototype":
            (ref,) = spec.referenceList.prependedItems
            assert spec.instanceable and ref.assetPath.startswith("./forest_trees/prototype_")
            assert -ref.layerOffset.offset == round(lod.time_offset * 12.0)
        else:
            (payload,) = spec.payloadList.prependedItems
            assert payload.assetPath == f"./forest_trees/tree_{tree.index:04d}.usdc"


def test_layers_hold_their_settings_hash(baked):
    scene, root, sync, _ = baked
    for task in sync.tasks:
        assert layer_hash(task.layer) == task.settings_hash and len(task.settings_hash) == 64
    # a re-run of the same scene reads the plan kept beside the layers: the same tasks, the same hashes
    assert (trees_folder(root / "sync" / "forest.usda") / "lod_plan.json").is_file()
    _, lods, again, _ = plan_tasks(scene, root / "sync" / "forest.usda")
    assert [t.settings_hash for t in again] == [t.settings_hash for t in sync.tasks]
    assert [lod.to_dict() for lod in lods] == [lod.to_dict() for lod in sync.lods]
    # another wind, another place or another growth seed is another hash
    import dataclasses

    from treesway.config import WindSettings
    from treesway.forest.bake import _task_hash

    t = sync.tasks[0]
    same = _task_hash(t.kind, t.settings, t.position, t.yaw, t.wind)
    assert same == t.settings_hash
    windier = WindSettings(kind="turbulent", options={**t.wind.options, "speed": 9.0})
    assert _task_hash(t.kind, t.settings, t.position, t.yaw, windier) != same
    assert _task_hash(t.kind, t.settings, (t.position[0] + 0.01, *t.position[1:]), t.yaw, t.wind) != same
    assert _task_hash(t.kind, dataclasses.replace(t.settings, seed=t.settings.seed + 1), t.position, t.yaw,
                      t.wind) != same


def test_resume_bakes_only_the_missing_layers(baked, tmp_path):
    scene, root, sync, _ = baked
    shutil.copytree(root / "sync", tmp_path / "run")
    out = tmp_path / "run" / "forest.usda"
    gone = sorted(t.name for t in sync.tasks)[::5]
    for name in gone:
        (trees_folder(out) / f"{name}.usdc").unlink()
    counted = []
    again = bake_forest(scene, out, synchronous=True, progress=lambda done, total: counted.append((done, total)))
    assert again.ok and again.baked == gone and len(again.skipped) == len(sync.tasks) - len(gone)
    assert counted[0] == (len(again.skipped), len(sync.tasks)) and counted[-1] == (len(sync.tasks),) * 2
    assert _files(tmp_path / "run") == _files(root / "sync")


def test_a_bake_stopped_half_way_resumes_with_the_rest(baked, tmp_path):
    scene, root, sync, _ = baked
    shutil.copytree(root / "sync", tmp_path / "run")
    out = tmp_path / "run" / "forest.usda"
    for task in sync.tasks:
        (trees_folder(out) / f"{task.name}.usdc").unlink()
    out.unlink()

    def interrupt(done, total):  # Ctrl-C once three layers are written
        if done == 3:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        bake_forest(scene, out, synchronous=True, progress=interrupt)
    written = sorted(p.stem for p in trees_folder(out).glob("*.usdc"))
    assert len(written) == 3 and not out.exists()
    assert not [p for p in trees_folder(out).iterdir() if p.name.startswith(".")]  # no half-written file
    again = bake_forest(scene, out, synchronous=True)
    assert sorted(again.skipped) == written and again.baked == sorted(set(t.name for t in sync.tasks) - set(written))
    assert _files(tmp_path / "run") == _files(root / "sync")


def test_a_failing_tree_is_reported_and_the_rest_are_written(baked, tmp_path):
    scene, root, sync, _ = baked
    shutil.copytree(root / "sync", tmp_path / "run")
    out = tmp_path / "run" / "forest.usda"
    own = [t for t in sync.tasks if t.kind != "prototype"]
    proto = next(t for t in sync.tasks if t.kind == "prototype")
    broken, other = own[0], own[1]
    for task in (broken, other, proto):
        (trees_folder(out) / f"{task.name}.usdc").unlink()
    hook = FailureHook(fail=frozenset({broken.name, proto.name}))
    result = bake_forest(scene, out, synchronous=True, retries=1, hook=hook)
    assert not result.ok and result.baked == [other.name]
    by_layer = {f.layer: f for f in result.failures}
    assert sorted(by_layer) == sorted([broken.name, proto.name])
    failure = by_layer[broken.name]
    assert failure.index == broken.index and failure.name == f"Tree_{broken.index:04d}"
    assert failure.trees == (broken.index,)
    assert "forced failure" in failure.error and "RuntimeError" in failure.error
    instances = [t.index for t, lod in zip(sync.trees, sync.lods)
                 if lod.kind == "prototype" and f"prototype_{t.species}_{lod.prototype}" == proto.name]
    assert by_layer[proto.name].trees == tuple(instances) and instances
    stage = Usd.Stage.Open(str(out), Usd.Stage.LoadAll)
    if hasattr(stage, "GetCompositionErrors"):
        assert list(stage.GetCompositionErrors()) == []
    left_out = {failure.index, *instances}
    for t in sync.trees:
        assert stage.GetPrimAtPath(f"/Forest/Trees/{t.name}").IsValid() == (t.index not in left_out)
    written = stage.GetPrimAtPath("/Forest/Trees").GetChildren()
    assert len(written) == 20 - len(left_out) and all(p.GetChild("Tree").IsA(UsdSkel.Root) for p in written)
    assert len(stage.GetRootLayer().customLayerData["treeswayForest"]["leftOut"]) == len(left_out)


def test_dask_retries_a_flaky_tree_on_an_existing_cluster(baked, tmp_path):
    scene, root, sync, _ = baked
    shutil.copytree(root / "sync", tmp_path / "run")
    out = tmp_path / "run" / "forest.usda"
    own = [t for t in sync.tasks if t.kind != "prototype"]
    flaky, broken = own[2], own[3]
    for task in (flaky, broken):
        (trees_folder(out) / f"{task.name}.usdc").unlink()
    hook = FailureHook(fail=frozenset({broken.name}), flaky=frozenset({flaky.name}), marker_folder=str(tmp_path))
    from dask.distributed import LocalCluster

    # an existing cluster, reached by its address (`--scheduler ADDRESS`)
    with _port_taken_is_fine(), \
            LocalCluster(n_workers=2, threads_per_worker=1, processes=False, dashboard_address=None) as cluster:
        result = bake_forest(scene, out, scheduler=cluster.scheduler_address, retries=1, hook=hook)
    assert result.scheduler == f"scheduler {cluster.scheduler_address}"
    assert result.baked == [flaky.name] and (tmp_path / f".{flaky.name}.tried").exists()
    assert [f.index for f in result.failures] == [broken.index]
    assert _files(tmp_path / "run")["forest_trees/" + flaky.name + ".usdc"] == _files(root / "sync")[
        "forest_trees/" + flaky.name + ".usdc"]
