"""Static tube meshes of a tree (at rest or at one frame of its motion) as GLB, OBJ or PLY via trimesh."""

from __future__ import annotations

import operator
import os
from pathlib import Path

import numpy as np
import trimesh

from export.skinning import joint_delta_rotation, skin_points
from export.tube import tube_geometry
from growth.atomic import atomic_output
from growth.nodes import NodeTree
from sway.motion import Motion

__all__ = ["MESH_SUFFIXES", "tube_mesh", "write_mesh"]

MESH_SUFFIXES = (".glb", ".obj", ".ply")
_GLTF_Y_UP = np.array([[1.0, 0, 0, 0], [0, 0, 1.0, 0], [0, -1.0, 0, 0], [0, 0, 0, 1.0]])


def tube_mesh(node_tree: NodeTree, node_position: np.ndarray | None = None, *, sides: int = 8) -> trimesh.Trimesh:
    """The capped tube mesh of every branch, closed (watertight) per branch chain.

    The rest-pose tube is posed with the same joints and skin weights as the USD export
    (:mod:`export.skinning`), so a static mesh of frame k matches the USD skinned mesh at frame k.

    Args:
        node_tree: the tree; radii come from its skeleton.
        node_position: [m], shape (node_count, 3); a pose of the nodes, or None for the rest pose.
        sides: vertices per ring (>= 3).

    Returns:
        A ``trimesh.Trimesh`` (not processed: vertices are not merged, so each branch stays its own
        closed shell).
    """
    if not isinstance(node_tree, NodeTree):
        raise TypeError(f"node_tree must be a growth.nodes.NodeTree, got {type(node_tree).__name__}")
    geo = tube_geometry(node_tree, sides=sides)
    point = geo.point
    if node_position is not None:
        pose = np.asarray(node_position, dtype=np.float64)
        if pose.shape != (node_tree.node_count, 3):
            raise ValueError(f"node_position must have shape ({node_tree.node_count}, 3), got {pose.shape}")
        if not np.all(np.isfinite(pose)):
            raise ValueError("node_position holds non-finite values")
        delta = joint_delta_rotation(node_tree, pose)
        point = skin_points(point, geo.joint_index, geo.joint_weight, node_tree.node_position, pose, delta)
    return trimesh.Trimesh(vertices=point, faces=geo.face, process=False)


def write_mesh(
    path: str | os.PathLike,
    node_tree: NodeTree,
    *,
    motion: Motion | None = None,
    frame: int | None = None,
    sides: int = 8,
) -> Path:
    """Write the tube mesh to ``path`` (format from the suffix: .glb, .obj or .ply), atomically.

    OBJ and PLY keep the tree's Z-up metres; GLB is turned to Y-up, as glTF defines its axes.

    Args:
        path: target file; an existing file is replaced only when the whole write succeeds.
        node_tree: the tree.
        motion: a Motion of this tree; with it, the mesh is posed at ``frame``.
        frame: frame index into ``motion`` (default 0 when a motion is given; negative counts from
            the end); None without a motion means the rest pose.
        sides: vertices per ring.

    Returns:
        The path written.

    Raises:
        ValueError: unknown suffix (the message lists the valid ones), a frame out of range, a
            frame without a motion, or a motion of another tree.
        OSError: the folder does not exist or is not writable.
    """
    target = Path(path)
    suffix = target.suffix.lower()
    if suffix not in MESH_SUFFIXES:
        raise ValueError(f"mesh file {str(target)!r}: unknown suffix {target.suffix!r}; valid: {', '.join(MESH_SUFFIXES)}")
    pose = None
    if motion is None:
        if frame is not None:
            raise ValueError(f"frame={frame!r} needs a motion")
    else:
        if not isinstance(motion, Motion):
            raise TypeError(f"motion must be a sway.motion.Motion, got {type(motion).__name__}")
        if motion.node_tree.node_count != node_tree.node_count:
            raise ValueError(
                f"motion has {motion.node_tree.node_count} nodes but node_tree has {node_tree.node_count}"
            )
        k = 0 if frame is None else frame
        try:
            k = operator.index(k)
        except TypeError:
            raise TypeError(f"frame must be an integer, got {frame!r}") from None
        if not -motion.frame_count <= k < motion.frame_count:
            raise ValueError(f"frame {frame!r} out of range for a motion of {motion.frame_count} frames")
        pose = motion.frame_position[k]
    mesh = tube_mesh(node_tree, pose, sides=sides)
    if suffix == ".glb":  # glTF is Y-up by definition: turn Z-up by -90 degrees about X
        mesh.apply_transform(_GLTF_Y_UP)
    with atomic_output(target) as tmp:
        mesh.export(str(tmp), file_type=suffix[1:])
    return target
