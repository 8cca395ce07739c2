"""The forest stage from the plan: one prim per tree (payload or instanced prototype), the scene in its metadata.

The USD itself is written by :func:`export.forest_stage.write_forest_stage` (pxr stays in ``export/``);
this module turns the trees, their levels of detail and layer tasks into its records.
"""

from __future__ import annotations

import os
from pathlib import Path

from treesway import __version__
from treesway.forest.scene import Scene

__all__ = ["write_forest_stage", "tree_record"]


def tree_record(tree, lod, task, *, frame_rate: float) -> dict:
    """The customData of one tree's prim: where it stands, its level of detail and predicted error, its layer."""
    from treesway.forest.bake import _offset_frames

    lod_data = lod.to_dict() if hasattr(lod, "to_dict") else {}
    record = {
        "index": tree.index,
        "species": tree.species,
        "growthSeed": tree.growth_seed,
        "kind": lod.kind,
        "prototype": lod.prototype,
        "timeOffset": float(lod.time_offset),
        "predictedErrorPx": float(lod.predicted_error_px),
        "distance": float(lod.distance),
        "layer": task.name,
        "settingsHash": task.settings_hash,
        "lod": lod_data,
    }
    if lod.kind == "prototype":
        record["timeOffsetFrames"] = _offset_frames(lod.time_offset, frame_rate)
    return record


def write_forest_stage(path: str | os.PathLike, scene: Scene, trees: list, lods: list, tasks: list,
                       layer_of: dict, *, failed: set) -> Path:
    """Write the forest stage: every tree whose layer exists (not in ``failed``), and the scene's record.

    The stage's customLayerData holds ``treeswayVersion``, ``treeswayForest`` (the scene's settings,
    the tree count, the count of each level of detail, the trees left out with their layer) like a
    single tree's bake; each tree's prim holds its own record (:func:`tree_record`).
    """
    from export.forest_stage import ForestTreeRecord
    from export.forest_stage import write_forest_stage as write_usd_stage
    from treesway.forest.bake import _offset_frames, trees_folder

    out = Path(path)
    folder = trees_folder(out).name
    by_name = {t.name: t for t in tasks}
    records = []
    left_out = []
    kinds: dict = {}
    for tree, lod in zip(trees, lods):
        name = layer_of[tree.index]
        if name in failed:
            left_out.append({"index": tree.index, "name": tree.name, "layer": name})
            continue
        kinds[lod.kind] = kinds.get(lod.kind, 0) + 1
        instanced = lod.kind == "prototype"
        records.append(ForestTreeRecord(
            name=tree.name, position=tuple(float(v) for v in tree.position), yaw=float(tree.yaw),
            layer=f"{folder}/{name}.usdc", instanced=instanced,
            time_offset_frames=_offset_frames(lod.time_offset, scene.frame_rate) if instanced else 0,
            record=tree_record(tree, lod, by_name[name], frame_rate=scene.frame_rate)))
    metadata = {
        "treeswayVersion": __version__,
        "treeswayForest": {
            "scene": scene.to_dict(),
            "treeCount": len(trees),
            "writtenTreeCount": len(records),
            "kindCounts": kinds,
            "layerCount": len(tasks),
            "leftOut": [f"{d['name']} (layer {d['layer']})" for d in left_out],
        },
    }
    return write_usd_stage(out, records, frame_rate=scene.frame_rate, duration=scene.duration, metadata=metadata)
