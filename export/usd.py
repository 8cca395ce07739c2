"""Bake a NodeTree's Motion to time-sampled USD: UsdSkel skeleton + animation, skinned tube, BasisCurves.

Stage layout (``/Tree`` is the default ``root_path`` and the defaultPrim of the first tree)::

    /Tree                 SkelRoot, kind=component; time-sampled extent of all animated geometry
    /Tree/Skeleton        Skeleton, one joint per node (paths parents-first, leaf names n0042),
                          SkelBindingAPI with skel:animationSource -> Animation
    /Tree/Skeleton/Animation  SkelAnimation: translations, rotations, scales at every kept sample
    /Tree/Branches        Mesh, skinned (SkelBindingAPI, elementSize-2 joint influences)
    /Tree/Leaves          Mesh of leaf quads, rigidly skinned to their nodes (when the tree has leaves)
    /Tree/Curves          BasisCurves (linear, nonperiodic), one curve per branch chain of nodes,
                          time-sampled points = node positions, widths = 2 x radius
    /Tree/StillCurves     (reduction only) the chains that never leave their rest pose by more
                          than the tolerance, written once at rest

Joints, rest frames and skinning follow :mod:`export.skinning` (joint n at node n, +Y along the
segment that ends at n, minimal rotations composed down the hierarchy). Bind transforms (world)
and rest transforms (joint-local) are the rest pose; the geometry is authored in the rest pose with
an identity ``geomBindTransform``.

Time: frame ``k`` of the Motion is written at time code ``frame_time[k] * frame_rate`` (so
``timeCodesPerSecond == framesPerSecond == frame_rate`` and time codes are seconds x fps).

Joint-local transforms are computed against the parent's world transform *as USD will compose it
from the stored float values*, so rounding does not accumulate down deep chains.

Time-sample reduction ("model no more than a scene needs"), on when ``reduce_tolerance`` is given:

1. *Still joints leave the animation.* A SkelAnimation may animate a subset of the skeleton's
   joints; the others take their rest transforms. Walking down the tree, a joint is left out when
   its rest local transform, composed on its parent as USD will compose it, keeps the joint within
   half the tolerance of its simulated position (and half ``reduce_angle`` of its rotation) at every
   frame. Joints still animated are re-targeted exactly, so errors do not run down the tree.
2. *Interpolable frames are dropped.* UsdSkel stores one array of all animated joints per time
   sample, so whole samples are dropped: starting from the first and last frame, the frame of worst
   error in each interval is kept (Douglas-Peucker in time) until every original frame is reproduced
   by USD's own interpolation (lerp of translations, slerp of rotations, composed down the tree)
   within ``reduce_tolerance`` metres at every joint and curve point (and ``reduce_angle`` degrees
   of joint rotation when given).
3. *Still branches are not sampled.* Curve chains whose nodes stay within the tolerance of rest at
   every frame go to ``/Tree/StillCurves`` without time samples.

:func:`read_motion` reads a bake back into a Motion (for previews of a baked file).

Several trees in one stage: :func:`build_stage` (and :func:`write_usd`) take ``root_path=`` (the
SkelRoot's path, default ``/Tree``) and ``transform=`` (a 4x4 placement in metres, on the SkelRoot);
a tree is never written over an existing prim. :func:`list_trees` lists the trees of a file or
stage and ``read_motion(path, prim_path=...)`` reads one. Each tree's own record (its Motion's
status and ``settings``) is kept on its SkelRoot's ``customData``, so it reads back with the tree.

Assembling bakes into one stage that stays skinned (docs/usd-stage.md): reference each baked file from an
*untyped* prim (``stage.DefinePrim("/Forest/Oak")``) or a ``UsdSkel.Root.Define``-d one, never from
``UsdGeom.Xform.Define`` (that retypes the SkelRoot as an Xform and UsdSkel stops skinning it), and
place it with an xform op on that prim::

    prim = stage.DefinePrim("/Forest/Oak")              # untyped: the SkelRoot type comes through
    prim.GetReferences().AddReference("oak.usdc")       # the bake's defaultPrim
    UsdGeom.Xformable(prim).AddTransformOp().Set(Gf.Matrix4d(...))
"""

from __future__ import annotations

import dataclasses
import enum
import math
import numbers
import os
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pxr import Gf, Kind, Sdf, Usd, UsdGeom, UsdShade, UsdSkel, UsdUtils, Vt

from export.skinning import (
    joint_delta_rotation,
    joint_rest_rotation,
    node_levels,
    quat_angle,
    quat_conjugate,
    quat_matrix,
    quat_multiply,
    quat_rotate,
    quat_slerp,
    skin_points,
)
from export.material import bind_material, define_tree_materials
from export.texture import BARK_COLOR, LEAF_COLOR, TextureSet, tree_textures
from export.tube import MeshStyle, branch_chains
from export.bundle import atomic_output_with_folder
from growth.atomic import atomic_output
from growth.nodes import NodeTree, node_tree_every_point
from growth.skeleton import TreeSkeleton
from sway.motion import Motion, SwayStatus

__all__ = ["UpAxis", "UsdWriteReport", "USD_SUFFIXES", "ROOT_PATH", "UNWRITTEN_SETTINGS", "write_usd", "build_stage",
           "read_motion", "list_trees", "written_settings"]

USD_SUFFIXES = (".usda", ".usdc", ".usdz")
ROOT_PATH = "/Tree"
CURVES_PATH = f"{ROOT_PATH}/Curves"  # (below the default root path; other roots: <root>/Curves)
STILL_CURVES_PATH = f"{ROOT_PATH}/StillCurves"
_TREE_RECORD = "treeswayTree"  # key of a tree's own record in its SkelRoot's customData
# Motion.settings entries not written to files: the run's wall-clock time differs between identical
# runs, and the same settings must give the same bytes.
UNWRITTEN_SETTINGS = ("wall_time",)
TUBE_SIDES = 8  # vertices per ring of the skinned branch mesh
_FRAME_CHUNK = 16  # frames skinned at once when bounding the animated mesh (memory bound)
_BARK_COLOR = BARK_COLOR
_LEAF_COLOR = LEAF_COLOR


class UpAxis(str, enum.Enum):
    """Up axis of the written stage. Y rotates the data by -90 degrees about X (Z-up -> Y-up)."""

    Z = "Z"
    Y = "Y"


@dataclass(frozen=True)
class UsdWriteReport:
    """What a USD export wrote.

    Attributes:
        path: the file written (None for a stage filled in memory).
        frame_count: frames in the Motion.
        sample_count: time samples written per animated attribute.
        dropped_sample_count: frames left to interpolation (0 without reduction).
        joint_count: joints in the skeleton (= nodes).
        animated_joint_count: joints in the SkelAnimation (the rest take their rest transforms).
        point_count: vertices of the skinned branch mesh (0 when not written).
        curve_vertex_count: vertices of the BasisCurves, still ones included (0 when not written).
        leaf_count: leaf quads written.
        bytes_written: size of the file (0 in memory).
        bytes_saved: value bytes the reduction did not write (estimate of the file-size saving).
        max_error: [m], largest joint/curve-point error of the written animation at any original
            frame, as USD interpolates it (0 up to rounding without reduction).
        textures: the material textures the stage's asset paths point to (None without materials).
    """

    path: Path | None
    frame_count: int
    sample_count: int
    dropped_sample_count: int
    joint_count: int
    animated_joint_count: int
    point_count: int
    curve_vertex_count: int
    leaf_count: int
    bytes_written: int
    bytes_saved: int
    max_error: float
    textures: TextureSet | None = None


# -- public entry points ---------------------------------------------------------------------------


def write_usd(
    path: str | os.PathLike,
    motion: Motion,
    *,
    up_axis: UpAxis | str = UpAxis.Z,
    reduce_tolerance: float | None = None,
    reduce_angle: float | None = None,
    metadata: dict | None = None,
    mesh: bool = True,
    curves: bool = True,
    leaves: bool = True,
    progress: Callable[[int, int], None] | None = None,
    root_path: str = ROOT_PATH,
    transform=None,
    style: MeshStyle | None = None,
    materials: bool = True,
    texture_folder: str | None = None,
    texture_path: str | os.PathLike | None = None,
) -> UsdWriteReport:
    """Write ``motion`` to a USD file (.usda, .usdc or .usdz by suffix), atomically.

    With ``materials`` (the default, when a mesh is written), the procedural textures go into a
    folder ``<stem>_textures/`` beside the file (inside the package for ``.usdz``), referenced by
    relative asset paths. The file and its texture folder are replaced together: when either
    cannot be written, neither changes.

    Args:
        path: target file; an existing file is replaced only when the whole write succeeds.
        motion: the Motion (its ``node_tree`` gives the tree).
        up_axis: ``UpAxis.Z`` (default) or ``UpAxis.Y`` (data rotated, not only the flag).
        reduce_tolerance: [m] or None; drop time samples that interpolation reproduces within this.
        reduce_angle: [deg] or None; also bound joint rotation errors (needs ``reduce_tolerance``).
        metadata: plain data for the root layer's customLayerData (settings, toolkit version).
        mesh: write the skinned branch mesh.
        curves: write the BasisCurves.
        leaves: write the leaf cards (when the skeleton has leaves).
        progress: called as ``progress(samples_done, samples_total)`` while samples are written.
        root_path: path of the tree's SkelRoot prim (default ``/Tree``; it is the defaultPrim).
        transform: placement of the tree, a 4x4 matrix in metres (numpy convention: ``p' = M @ p``,
            translation in the last column), or a ``Gf.Matrix4d``; None for none.
        style: how tubes and leaf cards are built (:class:`export.tube.MeshStyle`; None = defaults).
        materials: write UsdPreviewSurface materials with textures (and bind them).
        texture_folder: name of the texture folder beside the file (default ``<stem>_textures``;
            give the final file's when ``path`` is a staging name that is renamed later).
        texture_path: an existing, empty folder to write the textures into instead (a caller that
            stages its outputs moves it to ``texture_folder`` beside the final file itself).

    Returns:
        A :class:`UsdWriteReport`.

    Raises:
        ValueError: unknown suffix (the message lists the valid ones) or a bad option.
        OSError: the folder does not exist or is not writable, or USD could not write the file.
    """
    target = Path(path)
    suffix = target.suffix.lower()
    if suffix not in USD_SUFFIXES:
        raise ValueError(f"USD file {str(target)!r}: unknown suffix {target.suffix!r}; valid: {', '.join(USD_SUFFIXES)}")
    stage = Usd.Stage.CreateInMemory()
    texture_dir = texture_folder_name(target) if texture_folder is None else str(texture_folder)
    report = build_stage(
        stage,
        motion,
        up_axis=up_axis,
        reduce_tolerance=reduce_tolerance,
        reduce_angle=reduce_angle,
        metadata=metadata,
        mesh=mesh,
        curves=curves,
        leaves=leaves,
        progress=progress,
        root_path=root_path,
        transform=transform,
        style=style,
        materials=materials,
        texture_dir=texture_dir,
    )
    textures = report.textures
    if suffix == ".usdz":
        with atomic_output(target) as tmp:
            with tempfile.TemporaryDirectory(prefix=".usdz.", dir=target.parent) as folder:
                # the package's layer is named after the final file (``path`` may be a staging name)
                inner = Path(folder) / f"{texture_dir.removesuffix('_textures') or 'tree'}.usdc"
                if textures is not None:
                    (Path(folder) / texture_dir).mkdir()
                    textures.write(Path(folder) / texture_dir)
                _export_layer(stage, inner)
                if not UsdUtils.CreateNewUsdzPackage(Sdf.AssetPath(str(inner)), str(tmp)):
                    raise OSError(f"cannot write {str(target)!r}: USD could not package the usdz")
    elif texture_path is not None:  # the caller commits the folder with the file
        with atomic_output(target) as tmp:
            if textures is not None:
                textures.write(texture_path)
            _export_layer(stage, tmp)
    else:
        with atomic_output_with_folder(target, texture_dir if textures is not None else None) as (tmp, folder):
            if textures is not None:
                textures.write(folder)
            _export_layer(stage, tmp)
    return dataclasses.replace(report, path=target, bytes_written=target.stat().st_size)


def texture_folder_name(path: str | os.PathLike) -> str:
    """Name of the texture folder written beside a file: ``<stem>_textures``."""
    return f"{Path(path).stem or 'tree'}_textures"


def build_stage(
    stage: Usd.Stage,
    motion: Motion,
    *,
    up_axis: UpAxis | str = UpAxis.Z,
    reduce_tolerance: float | None = None,
    reduce_angle: float | None = None,
    metadata: dict | None = None,
    mesh: bool = True,
    curves: bool = True,
    leaves: bool = True,
    progress: Callable[[int, int], None] | None = None,
    root_path: str = ROOT_PATH,
    transform=None,
    style: MeshStyle | None = None,
    materials: bool = True,
    texture_dir: str = "tree_textures",
) -> UsdWriteReport:
    """Fill a stage (e.g. ``Usd.Stage.CreateInMemory()``) with a tree and its motion, at ``root_path``.

    Arguments as :func:`write_usd`. Call it once per tree to put several trees in one stage, each at
    its own ``root_path`` and ``transform``. The first tree sets the stage's metadata (up axis,
    metres per unit, time codes, default prim, ``customLayerData`` with ``metadata``); a later one
    must have the same frame rate and up axis and widens the time range. Each tree's Motion record
    (status, message, settings) goes on its SkelRoot's ``customData`` (:func:`read_motion` reads it).

    Raises:
        ValueError: ``root_path`` is not an absolute prim path, or a prim already exists there or a
            tree above it (a tree is never written over another), or the stage's frame rate / up
            axis differ from an earlier tree's; a bad ``transform``; a bad option.

    ``texture_dir`` is the folder (relative to the file the stage will be saved as) the material
    asset paths point into; the textures themselves are returned in the report
    (``report.textures``) for the caller to write there.
    """
    if not isinstance(stage, Usd.Stage):
        raise TypeError(f"stage must be a pxr.Usd.Stage, got {type(stage).__name__}")
    if not isinstance(motion, Motion):
        raise TypeError(f"motion must be a sway.motion.Motion, got {type(motion).__name__}")
    if motion.frame_count < 1:
        raise ValueError("motion has no frames to export")
    try:
        up = UpAxis(up_axis.value if isinstance(up_axis, UpAxis) else str(up_axis).upper())
    except ValueError:
        raise ValueError(f"up_axis must be one of {[a.value for a in UpAxis]}, got {up_axis!r}") from None
    tol = _positive_or_none("reduce_tolerance", reduce_tolerance)
    angle_deg = _positive_or_none("reduce_angle", reduce_angle)
    if angle_deg is not None and tol is None:
        raise ValueError("reduce_angle needs reduce_tolerance (the reduction is on when reduce_tolerance is given)")
    angle_tol = None if angle_deg is None else math.radians(angle_deg)
    if metadata is not None and not isinstance(metadata, dict):
        raise TypeError(f"metadata must be a dict or None, got {type(metadata).__name__}")
    if progress is not None and not callable(progress):
        raise TypeError("progress must be callable or None")
    if style is None:
        style = MeshStyle()
    elif not isinstance(style, MeshStyle):
        raise TypeError(f"style must be an export.tube.MeshStyle or None, got {type(style).__name__}")
    root_path = _check_root_path(stage, root_path)
    placement = _placement_matrix(transform)
    first_tree = not list_trees(stage)
    if not first_tree:
        _check_same_clock(stage, up, float(motion.frame_rate), root_path)

    tree, frames = _to_up_axis(motion.node_tree, motion.frame_position, up)
    fps = float(motion.frame_rate)
    time_code = motion.frame_time * fps
    whole = np.round(time_code)
    time_code = np.where(np.abs(time_code - whole) < 1e-6, whole, time_code)  # k/fps*fps -> k exactly
    anim = _joint_animation(tree, frames, tol, angle_tol, time_code)
    if not (np.all(np.isfinite(anim.local_rotation)) and np.all(np.isfinite(anim.local_translation))):
        raise ValueError("motion gives non-finite joint transforms; nothing written")

    _stage_metadata(stage, up, fps, time_code, metadata, motion, first=first_tree)
    root = UsdSkel.Root.Define(stage, root_path)
    Usd.ModelAPI(root.GetPrim()).SetKind(Kind.Tokens.component)
    if not stage.GetDefaultPrim():
        top = Sdf.Path(root_path).GetPrefixes()[0]
        stage.SetDefaultPrim(stage.GetPrimAtPath(top))
    if placement is not None:
        root.AddTransformOp().Set(placement)
    root.GetPrim().SetCustomDataByKey(_TREE_RECORD, _tree_record(motion))

    skel = _write_skeleton(stage, tree, anim, root_path)
    geo_point_count = 0
    frame_box_parts = []
    kept = anim.kept
    textures = None
    material = {}
    has_leaves = bool(leaves and np.any(tree.skeleton.leaf_area > 0))
    if materials and (mesh or has_leaves):
        textures = tree_textures(tree.skeleton.leaf_shape, seed=style.texture_seed)
        material = define_tree_materials(
            stage, root_path, {k: f"./{texture_dir}/{v}" for k, v in textures.names.items()}
        )
    if mesh:
        tube = style.tube(tree)
        prim = _write_skinned_mesh(
            stage, f"{root_path}/Branches", skel, tube.point, tube.face.reshape(-1), np.full(tube.face.shape[0], 3),
            tube.joint_index, tube.joint_weight, _BARK_COLOR, double_sided=False,
            normal=tube.normal, uv=tube.uv,
            primvars={"branchId": tube.branch_id, "branchOrder": tube.branch_order, "rootDistance": tube.root_distance},
        )
        if "bark" in material:
            bind_material(prim.GetPrim(), material["bark"])
        geo_point_count = tube.point.shape[0]
        # bound the tube by its skinned ring centres grown by the ring radius (a blend of rotations
        # never lengthens a ring's offset), 1/sides of the work of skinning every vertex
        _, ring = np.unique(tube.vertex_ring, return_index=True)
        frame_box_parts.append(
            _skinned_box(
                tree, anim.position, anim.delta, tree.skeleton.point_position[tube.ring_point[ring]],
                tube.joint_index[ring], tube.joint_weight[ring], tube.ring_radius[ring],
            )
        )
    leaf_count = 0
    if has_leaves:
        leaf = style.leaves(tree)
        leaf_count = leaf.leaf_count
        if leaf_count:
            idx = leaf.joint_index[:, None]
            w = np.ones_like(idx, dtype=np.float64)
            prim = _write_skinned_mesh(
                stage, f"{root_path}/Leaves", skel, leaf.point, leaf.face.reshape(-1),
                np.full(leaf.face.shape[0], 3), idx, w, _LEAF_COLOR, double_sided=True,
                normal=leaf.normal, uv=leaf.uv,
                primvars={"branchId": leaf.branch_id, "branchOrder": leaf.branch_order,
                          "rootDistance": leaf.root_distance,
                          "leafRandom": np.repeat(leaf.leaf_random, leaf.leaf_vertex_count)},
            )
            _write_leaf_records(prim.GetPrim(), tree, leaf)
            if "leaf" in material:
                bind_material(prim.GetPrim(), material["leaf"])
            # leaves are rigid on their joints: bound each by its skinned centre grown by its reach
            # (a rotation keeps distances), one point a leaf instead of every card vertex
            per = leaf.point.reshape(leaf_count, leaf.leaf_vertex_count, 3)
            centre = per.mean(axis=1)
            reach = np.linalg.norm(per - centre[:, None], axis=-1).max(axis=1)
            first = idx[:: leaf.leaf_vertex_count]
            frame_box_parts.append(_skinned_box(tree, anim.position, anim.delta, centre, first,
                                                np.ones_like(first, dtype=np.float64), reach))
    curve_attr = None
    curve_vertex = np.zeros(0, dtype=np.int64)  # vertices of the time-sampled curves
    curve_vertex_total = 0
    if curves:
        chains = branch_chains(tree.node_parent, tree.skeleton.point_branch[tree.node_point])
        curve_vertex_total = int(chains.vertex.shape[0])
        still_chain = np.zeros(chains.count.shape[0], dtype=bool)
        if tol is not None:
            # with reduction, chains that never leave their rest pose by more than the tolerance
            # are written once, unanimated
            drift = np.linalg.norm(frames - tree.node_position[None], axis=-1).max(axis=0)
            still_chain = np.maximum.reduceat(drift[chains.vertex], chains.start) <= tol
        still_vertex = np.repeat(still_chain, chains.count)
        if np.any(still_chain):
            still = _define_curves(stage, f"{root_path}/StillCurves", tree, chains.vertex[still_vertex], chains.count[still_chain])
            rest_pts = tree.node_position[chains.vertex[still_vertex]]
            still.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(rest_pts.astype(np.float32)))
            pad = float(tree.node_radius[chains.vertex[still_vertex]].max())
            box = np.stack([rest_pts.min(axis=0) - pad, rest_pts.max(axis=0) + pad])
            still.CreateExtentAttr(Vt.Vec3fArray.FromNumpy(box.astype(np.float32)))
            frame_box_parts.append(np.broadcast_to(box, (frames.shape[0], 2, 3)))
        if not np.all(still_chain):
            curve_vertex = chains.vertex[~still_vertex]
            curve = _define_curves(stage, f"{root_path}/Curves", tree, curve_vertex, chains.count[~still_chain])
            curve_points = frames[:, curve_vertex, :]
            pad = float(tree.node_radius[curve_vertex].max())
            curve_box = np.stack([curve_points.min(axis=1) - pad, curve_points.max(axis=1) + pad], axis=1)
            frame_box_parts.append(curve_box)
            curve_attr = (curve.CreatePointsAttr(), curve.CreateExtentAttr())
    # SkelRoot extent: at each kept sample, the union of the geometry over the frames it spans
    root_box = None
    if frame_box_parts:
        box = np.stack(
            [np.min([p[:, 0] for p in frame_box_parts], axis=0), np.max([p[:, 1] for p in frame_box_parts], axis=0)],
            axis=1,
        )
        root_box = _span_box(box, kept)
    root_extent = root.CreateExtentAttr()

    anim_prim = anim.prim
    t_attr = anim_prim.CreateTranslationsAttr()
    r_attr = anim_prim.CreateRotationsAttr()
    s_attr = anim_prim.CreateScalesAttr()
    scale = Vt.Vec3hArray.FromNumpy(np.ones((anim.animated.shape[0], 3), dtype=np.float16))
    translation = anim.local_translation[:, anim.animated]
    rotation = anim.local_rotation[:, anim.animated]
    total = kept.shape[0]
    for i, k in enumerate(kept):  # one Set per attribute per sample; each value one array call
        tc = Usd.TimeCode(float(time_code[k]))
        t_attr.Set(Vt.Vec3fArray.FromNumpy(translation[k]), tc)
        r_attr.Set(Vt.QuatfArray.FromNumpy(rotation[k]), tc)
        s_attr.Set(scale, tc)
        if curve_attr is not None:
            curve_attr[0].Set(Vt.Vec3fArray.FromNumpy(curve_points[k].astype(np.float32)), tc)
            curve_attr[1].Set(Vt.Vec3fArray.FromNumpy(curve_box[k].astype(np.float32)), tc)
        if root_box is not None:
            root_extent.Set(Vt.Vec3fArray.FromNumpy(root_box[i].astype(np.float32)), tc)
        if progress is not None:
            progress(i + 1, total)

    dropped = motion.frame_count - total
    per_sample = anim.animated.shape[0] * (12 + 16 + 6) + curve_vertex.shape[0] * 12 + 2 * 24 * (1 + bool(curves))
    still = tree.node_count - anim.animated.shape[0]
    bytes_saved = dropped * per_sample + total * (still * (12 + 16 + 6) + (curve_vertex_total - curve_vertex.shape[0]) * 12)
    return UsdWriteReport(
        path=None,
        frame_count=motion.frame_count,
        sample_count=int(total),
        dropped_sample_count=int(dropped),
        joint_count=tree.node_count,
        animated_joint_count=int(anim.animated.shape[0]),
        point_count=int(geo_point_count),
        curve_vertex_count=curve_vertex_total,
        leaf_count=int(leaf_count),
        bytes_written=0,
        bytes_saved=int(bytes_saved) if tol is not None else 0,
        max_error=float(anim.max_error),
        textures=textures,
    )


def read_motion(path, *, prim_path: str | None = None) -> Motion:
    """Read the node motion of one tree back from a USD file (or stage) written by :func:`write_usd`.

    Args:
        path: the file, or a ``Usd.Stage``.
        prim_path: the tree's SkelRoot path (:func:`list_trees` lists them); None: the default
            prim's tree, or the only tree of the file.

    The positions are in the tree's own frame (its placement ``transform`` is not applied), so a
    tree reads back as it was simulated; ``settings`` are the Motion's settings as written (all but
    ``wall_time``, see :func:`written_settings`).

    The node positions of every frame are the skeleton's joint world positions as UsdSkel computes
    them (interpolated where samples were reduced), sampled at every whole time code from the start
    to the end time code (the frames as written). The file holds the nodes, not the fine skeleton,
    so the returned NodeTree has one skeleton point per node (rider twigs are not in the file), with
    radii from the curves' widths, branches from the curves and leaves from the leaf quads. Data of
    a Y-up file is turned back to Z-up.

    Raises:
        FileNotFoundError: no such file.
        ValueError: the file is not a treesway bake (message names the file and what is missing).
    """
    stage, p = _open_stage(path)
    trees = list_trees(stage)
    if prim_path is None:
        default = stage.GetDefaultPrim()
        if default and str(default.GetPath()) in trees:
            prim_path = str(default.GetPath())
        elif len(trees) == 1:
            prim_path = trees[0]
        elif not trees:
            raise ValueError(f"{p}: not a treesway bake (no SkelRoot with a Skeleton)")
        else:
            raise ValueError(f"{p} holds {len(trees)} trees: give prim_path, one of {', '.join(trees)}")
    elif str(prim_path) not in trees:
        raise ValueError(f"{p}: no tree at {prim_path!r}; its trees: {', '.join(trees) or 'none'}")
    root_path = str(prim_path)
    root = UsdSkel.Root(stage.GetPrimAtPath(root_path))
    skel = UsdSkel.Skeleton(stage.GetPrimAtPath(f"{root_path}/Skeleton"))
    cache = UsdSkel.Cache()
    cache.Populate(root, Usd.TraverseInstanceProxies())
    query = cache.GetSkelQuery(skel)
    parent = np.array(query.GetTopology().GetParentIndices(), dtype=np.int64)
    n = parent.shape[0]
    if n < 2 or parent[0] != -1 or np.any(parent[1:] < 0) or np.any(parent[1:] >= np.arange(1, n)):
        raise ValueError(f"{p}: skeleton joints are not one parents-first tree")
    fps = float(stage.GetTimeCodesPerSecond())
    start, end = float(stage.GetStartTimeCode()), float(stage.GetEndTimeCode())
    time_code = np.arange(start, end + 0.5, 1.0)
    frames = np.empty((time_code.shape[0], n, 3))
    for k, tc in enumerate(time_code):  # one UsdSkel call per frame; skeleton space: the placement left out
        frames[k] = np.array(query.ComputeJointSkelTransforms(Usd.TimeCode(float(tc))))[:, 3, :3]
    rest = np.array(skel.GetBindTransformsAttr().Get())[:, 3, :3]
    turn = UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.y
    back = _Y_UP.T  # Y-up -> Z-up
    if turn:
        frames = frames @ back.T
        rest = rest @ back.T

    radius = np.full(n, 1e-3)
    branch = np.zeros(n, dtype=np.int64)
    order = np.zeros(n, dtype=np.int64)
    node_parts, width_parts, count_parts = [], [], []
    for curve_path, reference in ((f"{root_path}/Curves", frames[0]), (f"{root_path}/StillCurves", rest)):
        curves = UsdGeom.BasisCurves(stage.GetPrimAtPath(curve_path))
        if not curves:
            continue
        pts = np.array(curves.GetPointsAttr().Get(Usd.TimeCode(start)), dtype=np.float64)
        if turn:
            pts = pts @ back.T
        node_parts.append(_nearest(pts, reference))  # moving curves: this frame's nodes; still: rest
        width_parts.append(np.array(curves.GetWidthsAttr().Get(), dtype=np.float64))
        count_parts.append(np.array(curves.GetCurveVertexCountsAttr().Get(), dtype=np.int64))
    if node_parts:
        node = np.concatenate(node_parts)
        widths = np.concatenate(width_parts)
        counts = np.concatenate(count_parts)
        if widths.shape[0] == node.shape[0]:
            radius[node] = 0.5 * widths
        chain = np.repeat(np.arange(counts.shape[0]), counts)
        first = np.concatenate([[0], np.cumsum(counts)[:-1]])
        own = np.ones(node.shape[0], dtype=bool)
        own[first] = False  # a chain's first vertex belongs to its parent's chain ...
        from_root = np.flatnonzero(node[first] == 0)
        if from_root.size:  # ... but for the trunk's (the first chain from the root)
            own[first[from_root[0]]] = True
        branch[node[own]] = chain[own]
        base_chain = branch[node[first]]
        chain_order = np.zeros(counts.shape[0], dtype=np.int64)
        root_chain = base_chain == np.arange(counts.shape[0])
        while True:  # nesting depth of each chain, one vector step per level
            new = np.where(root_chain, 0, chain_order[base_chain] + 1)
            if np.array_equal(new, chain_order):
                break
            chain_order = new
        order = chain_order[branch]
    leaf = {}
    leaves = UsdGeom.Mesh(stage.GetPrimAtPath(f"{root_path}/Leaves"))
    if leaves:
        leaf = _read_leaf_records(leaves.GetPrim(), turn, back)
    skeleton = TreeSkeleton(
        point_position=rest, point_parent=parent, point_radius=radius, point_branch=branch, point_order=order, **leaf
    )
    record = root.GetPrim().GetCustomDataByKey(_TREE_RECORD)
    if isinstance(record, dict):  # this tree's own record
        import json

        info = _from_vt(dict(record))
        try:
            data = json.loads(info.get("settings", "{}"))
        except ValueError:
            raise ValueError(f"{p}: the settings of the tree at {root_path} are not readable JSON") from None
    else:  # a file from before the per-tree record: the layer's metadata
        data = _from_vt(dict(stage.GetRootLayer().customLayerData))
        info = data.pop("treeswayMotion", {}) if isinstance(data.get("treeswayMotion"), dict) else {}
    status = info.get("status", "ok")
    return Motion(
        node_tree=node_tree_every_point(skeleton),
        frame_time=time_code / fps,
        frame_position=frames,
        frame_rate=fps,
        status=SwayStatus(status) if status in {s.value for s in SwayStatus} else SwayStatus.OK,
        message=str(info.get("message", "")),
        max_stretch=float(info.get("maxStretch", 0.0)),
        settings=data,
    )


def _nearest(point: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Index of the nearest ``target`` row for every ``point`` row."""
    from scipy.spatial import cKDTree

    return cKDTree(target).query(point)[1].astype(np.int64)


def _from_vt(value):
    """customLayerData back to plain Python (Vt arrays to lists)."""
    if isinstance(value, dict):
        return {k: _from_vt(v) for k, v in value.items()}
    if isinstance(value, (str, bool, int, float)):
        return value
    try:
        return [_from_vt(v) for v in value]
    except TypeError:
        return str(value)


# -- joints and their samples ----------------------------------------------------------------------


@dataclass
class _JointAnimation:
    rest_rotation: np.ndarray  # (n, 4) world
    rest_local_rotation: np.ndarray  # (n, 4)
    rest_local_translation: np.ndarray  # (n, 3)
    delta: np.ndarray  # (F, n, 4) rotation from rest, as USD shows it at every original frame
    position: np.ndarray  # (F, n, 3) joint world positions, as USD shows them at every frame
    local_rotation: np.ndarray  # (F, n, 4) float32, sign-continuous in time
    local_translation: np.ndarray  # (F, n, 3) float32
    animated: np.ndarray  # joints in the SkelAnimation, skeleton order
    kept: np.ndarray  # frame indices written
    max_error: float
    prim: UsdSkel.Animation | None = None


def _joint_animation(
    tree: NodeTree, frames: np.ndarray, tol: float | None, angle_tol: float | None, time_code: np.ndarray
) -> _JointAnimation:
    parent = tree.node_parent
    levels = node_levels(parent)
    q_rest = joint_rest_rotation(tree)
    x_rest = tree.node_position
    rest_lr = q_rest.copy()
    rest_lt = x_rest.copy()
    nz = np.arange(1, tree.node_count)
    qpc = quat_conjugate(q_rest[parent[nz]])
    rest_lr[nz] = quat_multiply(qpc, q_rest[nz])
    rest_lt[nz] = quat_rotate(qpc, x_rest[nz] - x_rest[parent[nz]])

    delta = joint_delta_rotation(tree, frames)
    q_target = quat_multiply(delta, q_rest[None])
    f, n = frames.shape[:2]
    lrot = np.empty((f, n, 4))
    ltr = np.empty((f, n, 3))
    w_q = np.empty((f, n, 4))
    x_q = np.empty((f, n, 3))
    still = np.zeros(n, dtype=bool)
    s_tol = None if tol is None else 0.5 * tol
    s_ang = None if angle_tol is None else 0.5 * angle_tol
    for depth, nodes in enumerate(levels):  # one vector step per tree level
        if depth == 0:
            wp = np.broadcast_to(np.array([0.0, 0.0, 0.0, 1.0]), (f, nodes.size, 4))
            xp = np.zeros((f, nodes.size, 3))
        else:
            wp = w_q[:, parent[nodes]]
            xp = x_q[:, parent[nodes]]
        cand = np.zeros(nodes.size, dtype=bool)
        if s_tol is not None and depth > 0:
            ws = quat_multiply(wp, rest_lr[nodes][None])
            xs = xp + quat_rotate(wp, rest_lt[nodes][None])
            ok = np.linalg.norm(xs - frames[:, nodes], axis=-1).max(axis=0) <= s_tol
            if s_ang is not None:
                ok &= quat_angle(ws, q_target[:, nodes]).max(axis=0) <= s_ang
            cand = ok
        wpc = quat_conjugate(wp)
        lr = quat_multiply(wpc, q_target[:, nodes])
        lr = lr / np.linalg.norm(lr, axis=-1, keepdims=True)
        lr = _sign_continuous(lr).astype(np.float32).astype(np.float64)
        lt = quat_rotate(wpc, frames[:, nodes] - xp).astype(np.float32).astype(np.float64)
        lr[:, cand] = rest_lr[nodes[cand]]
        lt[:, cand] = rest_lt[nodes[cand]]
        still[nodes] = cand
        lrot[:, nodes] = lr
        ltr[:, nodes] = lt
        w_q[:, nodes] = quat_multiply(wp, lr)
        x_q[:, nodes] = xp + quat_rotate(wp, lt)
    animated = np.flatnonzero(~still)
    all_frames = np.arange(f)
    kept = all_frames
    if tol is None or f <= 2:
        err = _frame_error(levels, parent, lrot, ltr, kept, time_code, frames, q_target, angle_tol, all_frames)
    else:
        # first with a cheap proxy (world positions and rotations interpolated directly), then with
        # the exact error of USD's interpolation of the joint-local samples composed down the tree
        def proxy(kept, frame):
            i = np.clip(np.searchsorted(kept, frame, side="right") - 1, 0, kept.shape[0] - 2)
            a, b = kept[i], kept[i + 1]
            s = (time_code[frame] - time_code[a]) / (time_code[b] - time_code[a])
            pos = frames[a] + s[:, None, None] * (frames[b] - frames[a])
            e_pos = np.linalg.norm(pos - frames[frame], axis=-1).max(axis=1)
            if angle_tol is None:
                return e_pos, np.zeros(frame.shape[0])
            rot = quat_slerp(q_target[a], q_target[b], np.broadcast_to(s[:, None], (frame.shape[0], n)))
            return e_pos, quat_angle(rot, q_target[frame]).max(axis=1)

        def exact(kept, frame):
            return _frame_error(levels, parent, lrot, ltr, kept, time_code, frames, q_target, angle_tol, frame)

        kept = np.array([0, f - 1])
        kept, _ = _reduce_samples(proxy, kept, f, tol * 0.9, None if angle_tol is None else angle_tol * 0.9)
        kept, err = _reduce_samples(exact, kept, f, tol, angle_tol)
        err[0][kept], err[1][kept] = exact(kept, kept)  # rounding at the samples themselves
    shown_delta, shown_position = delta, frames
    if kept.shape[0] < f:  # what USD shows between the kept samples (bounds the skinned geometry)
        w, shown_position, _, _, _ = _interpolated_world(levels, parent, lrot, ltr, kept, time_code, all_frames)
        shown_delta = quat_multiply(w, quat_conjugate(q_rest)[None])
    return _JointAnimation(
        rest_rotation=q_rest,
        rest_local_rotation=rest_lr,
        rest_local_translation=rest_lt,
        delta=shown_delta,
        position=shown_position,
        local_rotation=lrot.astype(np.float32),
        local_translation=ltr.astype(np.float32),
        animated=animated,
        kept=kept,
        max_error=float(err[0].max()),
    )


def _reduce_samples(error, kept, f, tol, angle_tol):
    """Douglas-Peucker in time: keep the worst frame of every interval whose error is too large.

    Args:
        error: ``error(kept, frames) -> (position error, angle error)`` at the given frames.
        kept: sorted frame indices kept so far (first and last at least).
        f: frame count.
        tol: [m]; angle_tol: [rad] or None.

    Returns:
        (kept frames, (position error, angle error) at every frame).
    """
    all_frames = np.arange(f)
    err_pos = np.zeros(f)
    err_ang = np.zeros(f)
    dirty = all_frames  # frames whose bracketing samples changed since their error was found
    while True:
        e_pos, e_ang = error(kept, dirty)
        err_pos[dirty] = e_pos
        err_ang[dirty] = e_ang
        err_pos[kept] = 0.0  # samples are exact up to float rounding (measured by the caller)
        err_ang[kept] = 0.0
        score = err_pos / tol
        if angle_tol is not None:
            score = np.maximum(score, err_ang / angle_tol)
        bad = score > 0.98
        if not np.any(bad):
            return kept, (err_pos, err_ang)
        interval = np.searchsorted(kept, all_frames, side="right") - 1
        masked = np.where(bad, score, -1.0)
        worst = np.full(kept.shape[0], -1.0)
        np.maximum.at(worst, interval, masked)
        pick = (masked == worst[interval]) & bad
        split, first = np.unique(interval[pick], return_index=True)  # one frame per violated interval
        kept = np.union1d(kept, np.flatnonzero(pick)[first])
        dirty = np.flatnonzero(np.isin(interval, split) & ~np.isin(all_frames, kept))


def _sign_continuous(q: np.ndarray) -> np.ndarray:
    """Flip quaternion signs along frames (axis 0) so consecutive samples are in one hemisphere."""
    if q.shape[0] < 2:
        return q
    flip = np.sum(q[1:] * q[:-1], axis=-1) < 0.0
    sign = np.concatenate([np.ones((1,) + flip.shape[1:]), np.cumprod(np.where(flip, -1.0, 1.0), axis=0)])
    return q * sign[..., None]


def _interpolated_world(levels, parent, lrot, ltr, kept, time_code, frame):
    """Joint world transforms at the given frames as USD interpolates them from the ``kept`` samples.

    Returns:
        (rotation (len(frame), n, 4), position [m] (len(frame), n, 3), a, b, s): the bracketing
        samples ``a``, ``b`` of each frame and its interpolation parameter ``s``.
    """
    i = np.clip(np.searchsorted(kept, frame, side="right") - 1, 0, max(kept.shape[0] - 2, 0))
    a = kept[i]
    b = kept[np.minimum(i + 1, kept.shape[0] - 1)]
    span = time_code[b] - time_code[a]
    s = np.where(span > 0, (time_code[frame] - time_code[a]) / np.where(span > 0, span, 1.0), 0.0)
    rot = quat_slerp(lrot[a], lrot[b], np.broadcast_to(s[:, None], (frame.shape[0], lrot.shape[1])))
    tr = ltr[a] + s[:, None, None] * (ltr[b] - ltr[a])
    w = np.empty_like(rot)
    x = np.empty_like(tr)
    for depth, nodes in enumerate(levels):  # compose down the tree as UsdSkel does
        if depth == 0:
            w[:, nodes] = rot[:, nodes]
            x[:, nodes] = tr[:, nodes]
        else:
            wp = w[:, parent[nodes]]
            w[:, nodes] = quat_multiply(wp, rot[:, nodes])
            x[:, nodes] = x[:, parent[nodes]] + quat_rotate(wp, tr[:, nodes])
    return w, x, a, b, s


def _frame_error(levels, parent, lrot, ltr, kept, time_code, frames, q_target, angle_tol, frame):
    """Errors at the given frames of the animation USD interpolates from the ``kept`` samples.

    Returns:
        (position error [m], rotation error [rad]), each shape (len(frame),): the largest over
        joints (compared with the simulated nodes) and curve points (linear in time).
    """
    w, x, a, b, s = _interpolated_world(levels, parent, lrot, ltr, kept, time_code, frame)
    target = frames[frame]
    err_pos = np.linalg.norm(x - target, axis=-1).max(axis=1)
    curve = frames[a] + s[:, None, None] * (frames[b] - frames[a])
    err_pos = np.maximum(err_pos, np.linalg.norm(curve - target, axis=-1).max(axis=1))
    err_ang = quat_angle(w, q_target[frame]).max(axis=1) if angle_tol is not None else np.zeros(frame.shape[0])
    return err_pos, err_ang


def _write_skeleton(stage: Usd.Stage, tree: NodeTree, anim: _JointAnimation, root_path: str = ROOT_PATH) -> UsdSkel.Skeleton:
    n = tree.node_count
    width = max(4, len(str(n - 1)))
    names = np.array([f"n{i:0{width}d}" for i in range(n)], dtype=object)
    paths = names.copy()
    parent = tree.node_parent
    for nodes in node_levels(parent)[1:]:  # string paths built one tree level at a time
        paths[nodes] = paths[parent[nodes]] + "/" + names[nodes]
    skel = UsdSkel.Skeleton.Define(stage, f"{root_path}/Skeleton")
    skel.CreateJointsAttr(Vt.TokenArray(list(paths)))
    skel.CreateJointNamesAttr(Vt.TokenArray(list(names)))
    skel.CreateBindTransformsAttr(Vt.Matrix4dArray.FromNumpy(_matrices(anim.rest_rotation, tree.node_position)))
    skel.CreateRestTransformsAttr(
        Vt.Matrix4dArray.FromNumpy(_matrices(anim.rest_local_rotation, anim.rest_local_translation))
    )
    prim = UsdSkel.Animation.Define(stage, f"{root_path}/Skeleton/Animation")
    prim.CreateJointsAttr(Vt.TokenArray(list(paths[anim.animated])))
    UsdSkel.BindingAPI.Apply(skel.GetPrim()).CreateAnimationSourceRel().SetTargets([prim.GetPath()])
    anim.prim = prim
    return skel


def _matrices(rotation: np.ndarray, translation: np.ndarray) -> np.ndarray:
    """Gf (row-vector) 4x4 matrices from quaternions and translations, shape (n, 4, 4)."""
    m = np.zeros((rotation.shape[0], 4, 4))
    m[:, :3, :3] = np.swapaxes(quat_matrix(rotation), 1, 2)
    m[:, 3, :3] = translation
    m[:, 3, 3] = 1.0
    return m


def _define_curves(stage, path, tree, vertex, count) -> UsdGeom.BasisCurves:
    """Linear, nonperiodic BasisCurves over the given node chains, widths = 2 x node radius."""
    curve = UsdGeom.BasisCurves.Define(stage, path)
    curve.CreateTypeAttr(UsdGeom.Tokens.linear)
    curve.CreateWrapAttr(UsdGeom.Tokens.nonperiodic)
    curve.CreateCurveVertexCountsAttr(Vt.IntArray.FromNumpy(np.asarray(count, dtype=np.int32)))
    curve.CreateWidthsAttr(Vt.FloatArray.FromNumpy((2.0 * tree.node_radius[vertex]).astype(np.float32)))
    curve.SetWidthsInterpolation(UsdGeom.Tokens.vertex)
    curve.CreateDisplayColorAttr(Vt.Vec3fArray([Gf.Vec3f(*_BARK_COLOR)]))
    curve.CreatePurposeAttr(UsdGeom.Tokens.guide)  # the mesh is what renders
    return curve


def _write_skinned_mesh(stage, path, skel, point, face_index, face_count, joint_index, joint_weight, color, *,
                        double_sided, normal=None, uv=None, primvars=None):
    mesh = UsdGeom.Mesh.Define(stage, path)
    mesh.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(point.astype(np.float32)))
    mesh.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(np.asarray(face_count, dtype=np.int32)))
    mesh.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(np.asarray(face_index, dtype=np.int32)))
    mesh.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
    mesh.CreateDoubleSidedAttr(bool(double_sided))
    mesh.CreateExtentAttr(Vt.Vec3fArray.FromNumpy(np.stack([point.min(axis=0), point.max(axis=0)]).astype(np.float32)))
    mesh.CreateDisplayColorAttr(Vt.Vec3fArray([Gf.Vec3f(*color)]))
    if normal is not None:  # smooth vertex normals (UsdSkel skins them with the points)
        mesh.CreateNormalsAttr(Vt.Vec3fArray.FromNumpy(normal.astype(np.float32)))
        mesh.SetNormalsInterpolation(UsdGeom.Tokens.vertex)
    api = UsdGeom.PrimvarsAPI(mesh)
    if uv is not None:
        api.CreatePrimvar("st", Sdf.ValueTypeNames.TexCoord2fArray, UsdGeom.Tokens.vertex).Set(
            Vt.Vec2fArray.FromNumpy(uv.astype(np.float32)))
    for name, values in (primvars or {}).items():  # per-vertex values an artist's shader can read
        values = np.asarray(values)
        if np.issubdtype(values.dtype, np.integer):
            api.CreatePrimvar(name, Sdf.ValueTypeNames.IntArray, UsdGeom.Tokens.vertex).Set(
                Vt.IntArray.FromNumpy(values.astype(np.int32)))
        else:
            api.CreatePrimvar(name, Sdf.ValueTypeNames.FloatArray, UsdGeom.Tokens.vertex).Set(
                Vt.FloatArray.FromNumpy(values.astype(np.float32)))
    binding = UsdSkel.BindingAPI.Apply(mesh.GetPrim())
    binding.CreateSkeletonRel().SetTargets([skel.GetPath()])
    size = joint_index.shape[1]
    binding.CreateJointIndicesPrimvar(False, size).Set(Vt.IntArray.FromNumpy(joint_index.astype(np.int32).reshape(-1)))
    binding.CreateJointWeightsPrimvar(False, size).Set(Vt.FloatArray.FromNumpy(joint_weight.astype(np.float32).reshape(-1)))
    binding.CreateGeomBindTransformAttr(Gf.Matrix4d(1.0))
    return mesh


def _write_leaf_records(prim, tree: NodeTree, leaf) -> None:
    """The grown leaf records, one entry per leaf (``read_motion`` reads them back exactly).

    Custom attributes ``treesway:leafPoint`` (joint of each leaf), ``leafPosition`` (blade centre),
    ``leafNormal``, ``leafArea`` [m^2], and ``treesway:leafVertexCount`` (vertices per leaf).
    """
    sk = tree.skeleton
    rec = leaf.leaf_record
    tn = Sdf.ValueTypeNames
    prim.CreateAttribute("treesway:leafVertexCount", tn.Int, custom=True).Set(int(leaf.leaf_vertex_count))
    prim.CreateAttribute("treesway:leafPoint", tn.IntArray, custom=True).Set(
        Vt.IntArray.FromNumpy(tree.point_node[sk.leaf_point[rec]].astype(np.int32)))
    prim.CreateAttribute("treesway:leafPosition", tn.Point3fArray, custom=True).Set(
        Vt.Vec3fArray.FromNumpy(sk.leaf_position[rec].astype(np.float32)))
    prim.CreateAttribute("treesway:leafNormal", tn.Normal3fArray, custom=True).Set(
        Vt.Vec3fArray.FromNumpy(sk.leaf_normal[rec].astype(np.float32)))
    prim.CreateAttribute("treesway:leafArea", tn.FloatArray, custom=True).Set(
        Vt.FloatArray.FromNumpy(sk.leaf_area[rec].astype(np.float32)))


def _read_leaf_records(prim, turn: bool, back: np.ndarray) -> dict:
    """Leaf records of a bake's Leaves prim (from its ``treesway:leaf*`` attributes; older files: quads)."""
    leaves = UsdGeom.Mesh(prim)
    attr = prim.GetAttribute("treesway:leafPoint")
    if attr and attr.HasValue():
        position = np.array(prim.GetAttribute("treesway:leafPosition").Get(), dtype=np.float64).reshape(-1, 3)
        normal = np.array(prim.GetAttribute("treesway:leafNormal").Get(), dtype=np.float64).reshape(-1, 3)
        if turn:
            position, normal = position @ back.T, normal @ back.T
        return dict(
            leaf_point=np.array(attr.Get(), dtype=np.int64),
            leaf_position=position,
            leaf_normal=normal,
            leaf_area=np.array(prim.GetAttribute("treesway:leafArea").Get(), dtype=np.float64),
        )
    quad = np.array(leaves.GetPointsAttr().Get(), dtype=np.float64).reshape(-1, 4, 3)
    if turn:
        quad = quad @ back.T
    joint = np.array(UsdSkel.BindingAPI(prim).GetJointIndicesPrimvar().Get(), dtype=np.int64)
    d1, d2 = quad[:, 2] - quad[:, 0], quad[:, 3] - quad[:, 1]
    normal = np.cross(d1, d2)
    area = 0.5 * np.linalg.norm(normal, axis=1)
    return dict(
        leaf_point=joint.reshape(-1, 4)[:, 0],
        leaf_position=quad.mean(axis=1),
        leaf_normal=normal / np.maximum(2.0 * area, 1e-30)[:, None],
        leaf_area=area,
    )


def _skinned_box(tree, frames, delta, point, joint_index, joint_weight, pad=None) -> np.ndarray:
    """Bounding box of skinned points (each grown by ``pad`` [m]) at every frame, shape (F, 2, 3).

    The compiled kernel (``export.skin_kernels``, the same arithmetic without posing every point) when
    the input is finite; the numpy skinning otherwise (its min/max carry a NaN through).
    """
    if np.all(np.isfinite(frames)) and np.all(np.isfinite(delta)):
        from export.skin_kernels import skinned_box

        return skinned_box(point, joint_index, joint_weight, tree.node_position, frames, delta, pad)
    return _skinned_box_numpy(tree, frames, delta, point, joint_index, joint_weight, pad)


def _skinned_box_numpy(tree, frames, delta, point, joint_index, joint_weight, pad=None) -> np.ndarray:
    """:func:`_skinned_box` by posing the points with ``export.skinning.skin_points`` (the reference)."""
    out = np.empty((frames.shape[0], 2, 3))
    grow = 0.0 if pad is None else pad[:, None]
    for c in range(0, frames.shape[0], _FRAME_CHUNK):  # chunks of frames bound the memory
        posed = skin_points(point, joint_index, joint_weight, tree.node_position, frames[c : c + _FRAME_CHUNK], delta[c : c + _FRAME_CHUNK])
        out[c : c + _FRAME_CHUNK, 0] = (posed - grow).min(axis=1)
        out[c : c + _FRAME_CHUNK, 1] = (posed + grow).max(axis=1)
    return out


def _span_box(box: np.ndarray, kept: np.ndarray) -> np.ndarray:
    """Boxes for the kept samples that hold every frame they interpolate over, shape (kept, 2, 3)."""
    if kept.shape[0] == box.shape[0]:
        out = box.copy()
    else:
        lo = np.minimum.reduceat(box[:, 0], kept, axis=0)  # [kept[i], kept[i+1]) and the last frame
        hi = np.maximum.reduceat(box[:, 1], kept, axis=0)
        # interval i spans kept[i]..kept[i+1] inclusive
        lo_i = np.minimum(lo[:-1], box[kept[1:], 0])
        hi_i = np.maximum(hi[:-1], box[kept[1:], 1])
        out = np.empty((kept.shape[0], 2, 3))
        out[:, 0] = np.minimum(np.concatenate([lo_i[:1], lo_i]), np.concatenate([lo_i, lo_i[-1:]]))
        out[:, 1] = np.maximum(np.concatenate([hi_i[:1], hi_i]), np.concatenate([hi_i, hi_i[-1:]]))
    return out


# -- stage, axes, metadata -------------------------------------------------------------------------

_Y_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])  # -90 deg about X: Z-up -> Y-up


def _to_up_axis(tree: NodeTree, frames: np.ndarray, up: UpAxis) -> tuple[NodeTree, np.ndarray]:
    if up is UpAxis.Z:
        return tree, frames
    r = _Y_UP
    sk = tree.skeleton
    skeleton = dataclasses.replace(
        sk,
        point_position=sk.point_position @ r.T,
        leaf_position=sk.leaf_position @ r.T,
        leaf_normal=sk.leaf_normal @ r.T,
        leaf_axis=sk.leaf_axis @ r.T,
    )
    turned = dataclasses.replace(
        tree, skeleton=skeleton, node_position=tree.node_position @ r.T, root_direction=r @ tree.root_direction
    )
    return turned, frames @ r.T


def _stage_metadata(stage, up: UpAxis, fps: float, time_code: np.ndarray, metadata, motion: Motion, *,
                    first: bool = True) -> None:
    if not first:  # a later tree: same clock and axis (checked), a wider time range
        layer = stage.GetRootLayer()
        stage.SetStartTimeCode(min(float(time_code[0]), stage.GetStartTimeCode()) if layer.HasStartTimeCode()
                               else float(time_code[0]))
        stage.SetEndTimeCode(max(float(time_code[-1]), stage.GetEndTimeCode()) if layer.HasEndTimeCode()
                             else float(time_code[-1]))
        return
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y if up is UpAxis.Y else UsdGeom.Tokens.z)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    stage.SetTimeCodesPerSecond(fps)
    stage.SetFramesPerSecond(fps)
    stage.SetStartTimeCode(float(time_code[0]))
    stage.SetEndTimeCode(float(time_code[-1]))
    data = _plain(metadata or {})
    data["treeswayMotion"] = {
        "status": motion.status.value,
        "message": motion.message,
        "frameCount": int(motion.frame_count),
        "frameRate": float(motion.frame_rate),
        "maxStretch": float(motion.max_stretch),
    }
    stage.GetRootLayer().customLayerData = data


def written_settings(settings: dict | None) -> dict:
    """The part of ``Motion.settings`` a file keeps (all but :data:`UNWRITTEN_SETTINGS`), as plain JSON data."""
    import json

    kept = {k: v for k, v in (settings or {}).items() if k not in UNWRITTEN_SETTINGS}
    return json.loads(json.dumps(kept, default=_json_default))


def _json_default(value):
    if isinstance(value, enum.Enum):
        return value.value
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, tuple):
        return list(value)
    return str(value)


def _tree_record(motion: Motion) -> dict:
    """One tree's own record on its SkelRoot (customData): status and the Motion's settings (as JSON text,
    so every value, None included, reads back exactly)."""
    import json

    return {
        "status": motion.status.value,
        "message": motion.message,
        "frameCount": int(motion.frame_count),
        "frameRate": float(motion.frame_rate),
        "maxStretch": float(motion.max_stretch),
        "settings": json.dumps(written_settings(motion.settings), sort_keys=True),
    }


def _check_root_path(stage: Usd.Stage, root_path) -> str:
    if not isinstance(root_path, str) or not Sdf.Path.IsValidPathString(root_path):
        raise ValueError(f"root_path must be an absolute prim path like '/Tree' or '/Forest/Oak', got {root_path!r}")
    path = Sdf.Path(root_path)
    if not path.IsAbsolutePath() or not path.IsPrimPath() or path == Sdf.Path.absoluteRootPath:
        raise ValueError(f"root_path must be an absolute prim path like '/Tree' or '/Forest/Oak', got {root_path!r}")
    if stage.GetPrimAtPath(path).IsValid():
        kind = stage.GetPrimAtPath(path).GetTypeName() or "prim"
        raise ValueError(f"the stage already has a {kind} at {root_path}; a tree is never written over it: give "
                         f"another root_path (e.g. {root_path}_2)")
    for above in path.GetPrefixes()[:-1]:
        prim = stage.GetPrimAtPath(above)
        if prim.IsValid() and prim.IsA(UsdSkel.Root):
            raise ValueError(f"root_path {root_path} is inside the tree at {above}: give a path outside it")
    return str(path)


def _placement_matrix(transform):
    """``Gf.Matrix4d`` of a placement given as a 4x4 array (``p' = M @ p``) or a Gf matrix; None for None."""
    if transform is None:
        return None
    if isinstance(transform, Gf.Matrix4d):
        m = np.array(transform, dtype=np.float64).T  # Gf's row-vector matrix -> column convention
    else:
        try:
            m = np.array(transform, dtype=np.float64)
        except (TypeError, ValueError):
            raise TypeError(f"transform must be a 4x4 matrix or None, got {type(transform).__name__}") from None
    if m.shape != (4, 4):
        raise ValueError(f"transform must be a 4x4 matrix (metres, p' = M @ p), got shape {m.shape}")
    if not np.all(np.isfinite(m)):
        raise ValueError("transform holds non-finite values")
    if not np.allclose(m[3], [0.0, 0.0, 0.0, 1.0], atol=1e-12):
        raise ValueError(f"transform's last row must be (0, 0, 0, 1) (an affine placement, translation in the last "
                         f"column), got {m[3].tolist()}")
    if abs(np.linalg.det(m[:3, :3])) < 1e-12:
        raise ValueError("transform is singular (its 3x3 part has zero determinant)")
    return Gf.Matrix4d(m.T.tolist())


def _check_same_clock(stage: Usd.Stage, up: UpAxis, fps: float, root_path: str) -> None:
    have_up = UsdGeom.GetStageUpAxis(stage)
    want_up = UsdGeom.Tokens.y if up is UpAxis.Y else UsdGeom.Tokens.z
    if have_up != want_up:
        raise ValueError(f"tree at {root_path}: up axis {up.value} differs from the stage's {have_up}")
    have = float(stage.GetTimeCodesPerSecond())
    if not math.isclose(have, fps, rel_tol=1e-9):
        raise ValueError(f"tree at {root_path}: frame rate {fps:g} differs from the stage's {have:g} time codes per "
                         "second (one stage has one clock: simulate every tree at the same frame rate)")


def _open_stage(source) -> tuple[Usd.Stage, str]:
    if isinstance(source, Usd.Stage):
        return source, str(source.GetRootLayer().identifier)
    p = Path(source)
    if not p.is_file():
        raise FileNotFoundError(f"USD file {str(p)!r} does not exist")
    try:
        stage = Usd.Stage.Open(str(p))
    except Exception as exc:  # pxr raises Tf.ErrorException for unreadable files
        raise ValueError(f"{p}: not a readable USD file ({' '.join(str(exc).split())[:300]})") from None
    return stage, str(p)


def list_trees(source) -> list[str]:
    """The prim paths of the trees in a USD file or stage (SkelRoots with a ``Skeleton`` child), in stage order.

    Trees brought in by references (an assembled stage) are listed at their composed paths.

    Args:
        source: a file path or a ``Usd.Stage``.
    """
    stage, _ = _open_stage(source)
    out = []
    it = iter(Usd.PrimRange.Stage(stage, Usd.TraverseInstanceProxies()))
    for prim in it:
        if prim.IsA(UsdSkel.Root):
            if UsdSkel.Skeleton(prim.GetChild("Skeleton")):
                out.append(str(prim.GetPath()))
            it.PruneChildren()  # no tree inside a tree
    return out


def _plain(value):
    """Metadata as values a USD dictionary holds: dicts, strings, numbers, bools, lists of one kind."""
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items() if v is not None}
    if isinstance(value, enum.Enum):
        return _plain(value.value)
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, numbers.Integral):
        return int(value)
    if isinstance(value, numbers.Real):
        return float(value)
    if isinstance(value, str):
        return value
    if isinstance(value, (list, tuple, np.ndarray)):
        items = [_plain(v) for v in (value.tolist() if isinstance(value, np.ndarray) else value)]
        if items and all(isinstance(v, str) for v in items):
            return Vt.StringArray(items)
        if items and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in items):
            return Vt.DoubleArray([float(v) for v in items])
        return str(items)
    return str(value)


def _positive_or_none(name: str, value) -> float | None:
    if value is None:
        return None
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise TypeError(f"{name} must be a number or None, got {value!r}") from None
    if not (v > 0 and math.isfinite(v)):
        raise ValueError(f"{name} must be > 0 and finite, got {value!r}")
    return v


def _export_layer(stage: Usd.Stage, path: Path) -> None:
    if not stage.GetRootLayer().Export(str(path)):
        raise OSError(f"USD could not write {str(path)!r}")
