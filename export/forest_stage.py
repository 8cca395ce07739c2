"""USD of a forest: one layer file per tree, and the forest stage that payloads, references and instances them.

``treesway.forest`` plans the forest (placement, level of detail, the Dask bake) and hands plain
records here, so that pxr stays inside ``export/`` (design.md).

The stage (``write_forest_stage``)::

    /Forest                      Xform, the defaultPrim (kind assembly); customData: the scene
      /Forest/Trees/Tree_0007    Xform: the tree's place (translate, rotateZ = its yaw); customData:
                                 its level of detail and predicted error
        .../Tree_0007/Tree       untyped prim with a payload to tree_0007.usdc (the layer's SkelRoot
                                 comes through, so UsdSkel skins it), or, for a distant tree, a
                                 reference to its prototype's layer with a layer offset (its time
                                 offset), instanceable

The transform sits on the parent Xform, never on the referencing prim: an ``Xform`` type there would
be stronger than the referenced ``SkelRoot`` and switch skinning off (docs/usd-stage.md).
"""

from __future__ import annotations

import json
import math
import numbers
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pxr import Gf, Kind, Sdf, Usd, UsdGeom, Vt

from export.tube import MeshStyle
from export.usd import UpAxis, build_stage
from growth.atomic import atomic_output
from sway.motion import Motion

__all__ = ["ForestTreeRecord", "write_tree_layer", "read_layer_record", "write_forest_stage", "FOREST_ROOT",
           "TREES_PATH"]

FOREST_ROOT = "/Forest"
TREES_PATH = f"{FOREST_ROOT}/Trees"
_RECORD_KEY = "treeswayForest"


@dataclass(frozen=True)
class ForestTreeRecord:
    """One tree of the forest stage.

    Attributes:
        name: its prim name (``Tree_0007``).
        position: [m] (3,) where it stands; yaw: [rad] its turn about Z.
        layer: path of its layer relative to the stage file (``forest_trees/tree_0007.usdc``).
        instanced: True for a prototype instance (a reference, instanceable), False for its own layer
            (a payload).
        time_offset_frames: frames the instance runs ahead of its prototype (instances only).
        record: plain data for the tree's customData (level of detail, predicted error, ...).
    """

    name: str
    position: tuple
    yaw: float
    layer: str
    instanced: bool = False
    time_offset_frames: int = 0
    record: dict = field(default_factory=dict)


def _plain(value):
    """Plain data as values a USD dictionary holds (None left out; lists of one kind as Vt arrays, other
    lists as JSON text)."""
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items() if v is not None}
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, numbers.Integral):
        return int(value)
    if isinstance(value, numbers.Real):
        return float(value)
    if isinstance(value, str):
        return value
    if isinstance(value, (list, tuple, np.ndarray)):
        items = value.tolist() if isinstance(value, np.ndarray) else list(value)
        if not items:
            return Vt.StringArray()
        if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in items):
            return Vt.DoubleArray([float(v) for v in items])
        if all(isinstance(v, str) for v in items):
            return Vt.StringArray(items)
        return json.dumps(items, sort_keys=True, default=str)
    return str(value)


def write_tree_layer(path: str | os.PathLike, motion: Motion, *, metadata: dict, style: MeshStyle | None = None,
                     leaves: bool = True, reduce_tolerance: float | None = None,
                     texture_root: str = "textures") -> Path | None:
    """Write one tree's layer (a SkelRoot at ``/Tree``, the defaultPrim) atomically.

    The textures go to a folder shared by every layer beside it, ``<texture_root>/<leaf shape>-<seed>/``
    (the textures depend on nothing else), written once by whichever layer needs it first, also
    atomically (a temporary folder renamed).

    Returns:
        The texture folder the layer points into (None without materials).
    """
    target = Path(path)
    style = style or MeshStyle()
    shape = motion.node_tree.skeleton.leaf_shape
    shape = getattr(shape, "value", shape)
    texture_dir = f"{texture_root}/{''.join(c if c.isalnum() else '_' for c in str(shape))}-{style.texture_seed}"
    stage = Usd.Stage.CreateInMemory()
    report = build_stage(stage, motion, up_axis=UpAxis.Z, reduce_tolerance=reduce_tolerance, metadata=metadata,
                         leaves=leaves, style=style, texture_dir=texture_dir)
    folder = None
    if report.textures is not None:
        folder = target.parent / texture_dir
        _write_textures_once(folder, report.textures)
    with atomic_output(target) as tmp:
        if not stage.GetRootLayer().Export(str(tmp)):
            raise OSError(f"USD could not write {str(target)!r}")
    return folder


def _write_textures_once(folder: Path, textures) -> None:
    if folder.is_dir():
        return
    import shutil
    import tempfile

    folder.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{folder.name}.", dir=folder.parent))
    try:
        textures.write(tmp)
        os.chmod(tmp, 0o755)
        try:
            os.rename(tmp, folder)
        except OSError:
            if not folder.is_dir():  # another layer's rename won the race; its textures are the same
                raise
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)


def read_layer_record(path: str | os.PathLike, key: str = _RECORD_KEY) -> dict | None:
    """``customLayerData[key]`` of a layer file (metadata only is read), or None when there is no file,
    it cannot be read, or it has no such record."""
    p = Path(path)
    if not p.is_file():
        return None
    try:
        layer = Sdf.Layer.OpenAsAnonymous(str(p), True)
    except Exception:  # noqa: BLE001  (pxr raises Tf errors for a damaged file: a layer to bake again)
        return None
    if layer is None:
        return None
    record = dict(layer.customLayerData).get(key)
    return dict(record) if isinstance(record, dict) else None


def _prim(layer, path: str, type_name: str = "", kind: str | None = None):
    spec = Sdf.CreatePrimInLayer(layer, path)
    spec.specifier = Sdf.SpecifierDef
    if type_name:
        spec.typeName = type_name
    if kind:
        spec.kind = kind
    return spec


def write_forest_stage(path: str | os.PathLike, trees: list[ForestTreeRecord], *, frame_rate: float,
                       duration: float, metadata: dict | None = None) -> Path:
    """Write the forest stage (``.usda`` or ``.usdc``) atomically.

    The layer is authored with Sdf (no stage is composed while writing: a forest of many trees is written
    in one pass, and nothing is resolved before the layers sit beside it).

    Args:
        path: the stage file.
        trees: one :class:`ForestTreeRecord` per tree written (in stage order).
        frame_rate: [1/s] the stage's time codes and frames per second.
        duration: [s] the stage's time range is 0 .. duration * frame_rate.
        metadata: plain data for the root layer's customLayerData (the scene's settings, ...).
    """
    target = Path(path)
    layer = Sdf.Layer.CreateAnonymous(target.suffix.lower() or ".usda")
    layer.pseudoRoot.SetInfo(UsdGeom.Tokens.upAxis, UsdGeom.Tokens.z)
    layer.pseudoRoot.SetInfo(UsdGeom.Tokens.metersPerUnit, 1.0)
    layer.timeCodesPerSecond = float(frame_rate)
    layer.framesPerSecond = float(frame_rate)
    layer.startTimeCode = 0.0
    layer.endTimeCode = float(math.floor(duration * frame_rate + 1e-9))
    _prim(layer, FOREST_ROOT, "Xform", Kind.Tokens.assembly)
    layer.defaultPrim = FOREST_ROOT.lstrip("/")
    _prim(layer, TREES_PATH, "Xform", Kind.Tokens.group)
    order = Vt.TokenArray(["xformOp:translate", "xformOp:rotateZ"])
    for tree in trees:
        xf = _prim(layer, f"{TREES_PATH}/{tree.name}", "Xform", Kind.Tokens.group)
        t = Sdf.AttributeSpec(xf, "xformOp:translate", Sdf.ValueTypeNames.Double3)
        t.default = Gf.Vec3d(*(float(v) for v in tree.position))
        r = Sdf.AttributeSpec(xf, "xformOp:rotateZ", Sdf.ValueTypeNames.Double)
        r.default = float(math.degrees(tree.yaw))
        o = Sdf.AttributeSpec(xf, "xformOpOrder", Sdf.ValueTypeNames.TokenArray, variability=Sdf.VariabilityUniform)
        o.default = order
        if tree.record:
            xf.customData = {_RECORD_KEY: _plain(tree.record)}
        prim = _prim(layer, f"{TREES_PATH}/{tree.name}/Tree")  # untyped: the layer's SkelRoot comes through
        asset = tree.layer if tree.layer.startswith(("./", "../", "/")) else f"./{tree.layer}"
        if tree.instanced:
            # stage time = layer time + offset: the instance shows its prototype `frames` later
            offset = Sdf.LayerOffset(-float(tree.time_offset_frames), 1.0)
            prim.referenceList.prependedItems.append(Sdf.Reference(asset, Sdf.Path(), offset))
            prim.instanceable = True
        else:
            prim.payloadList.prependedItems.append(Sdf.Payload(asset))
    layer.customLayerData = _plain(metadata or {})
    with atomic_output(target) as tmp:
        if not layer.Export(str(tmp)):
            raise OSError(f"USD could not write {str(target)!r}")
    return target
