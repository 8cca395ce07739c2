"""Synthetic trees and motions for the export tests (no simulator needed)."""

from __future__ import annotations

import numpy as np
import pytest

from export.skinning import quat_multiply, quat_rotate
from growth.nodes import NodeTree, node_tree_every_point
from growth.skeleton import TreeSkeleton
from sway.motion import Motion


def branched_skeleton(*, leaves: bool = True) -> TreeSkeleton:
    """A small hand-built tree: a trunk with two laterals, one of which forks again; leaves on tips."""
    pos = [(0, 0, 0), (0, 0, 0.3), (0, 0, 0.6), (0, 0, 0.9), (0, 0, 1.2), (0, 0, 1.5)]  # trunk 0-5
    parent = [-1, 0, 1, 2, 3, 4]
    branch = [0] * 6
    # lateral from point 2 towards +x, up a little: points 6-9
    for i, p in enumerate([(0.2, 0, 0.7), (0.4, 0, 0.8), (0.6, 0, 0.9), (0.8, 0, 1.0)]):
        pos.append(p)
        parent.append(2 if i == 0 else 5 + i)
        branch.append(1)
    # lateral from point 4 towards -y: points 10-12
    for i, p in enumerate([(0, -0.2, 1.3), (0, -0.4, 1.4), (0, -0.6, 1.5)]):
        pos.append(p)
        parent.append(4 if i == 0 else 9 + i)
        branch.append(2)
    # fork from point 7 (on lateral 1): points 13-14
    for i, p in enumerate([(0.45, 0.15, 0.95), (0.5, 0.3, 1.1)]):
        pos.append(p)
        parent.append(7 if i == 0 else 13)
        branch.append(3)
    pos = np.array(pos, dtype=float)
    n = len(pos)
    order = np.array([0] * 6 + [1] * 4 + [1] * 3 + [2] * 2)
    radius = np.where(order == 0, 0.04, np.where(order == 1, 0.02, 0.01))
    radius = radius * np.linspace(1.0, 0.6, n)
    kw = {}
    if leaves:
        tips = np.array([5, 9, 12, 14, 8])
        normal = np.tile([0.0, 0.3, 1.0], (tips.size, 1))
        kw = dict(
            leaf_point=tips,
            leaf_position=pos[tips] + np.array([0.03, 0.0, 0.02]),
            leaf_normal=normal / np.linalg.norm(normal, axis=1, keepdims=True),
            leaf_area=np.full(tips.size, 0.002),
        )
    return TreeSkeleton(
        point_position=pos,
        point_parent=np.array(parent),
        point_radius=radius,
        point_branch=np.array(branch),
        point_order=order,
        **kw,
    )


def coarse_node_tree(skeleton: TreeSkeleton, node_points: np.ndarray) -> NodeTree:
    """A NodeTree with nodes on some points only (tips and forks must be among them).

    Points between two nodes ride on the segment of the node further out.
    """
    n_pt = skeleton.point_count
    is_node = np.zeros(n_pt, dtype=bool)
    is_node[np.asarray(node_points)] = True
    node_of_point = -np.ones(n_pt, dtype=np.int64)
    node_of_point[is_node] = np.arange(is_node.sum())
    node_parent = []
    for p in np.flatnonzero(is_node):
        q = skeleton.point_parent[p]
        while q >= 0 and not is_node[q]:
            q = skeleton.point_parent[q]
        node_parent.append(-1 if q < 0 else node_of_point[q])
    child_count = skeleton.point_child_count
    point_node = np.zeros(n_pt, dtype=np.int64)
    for p in range(n_pt - 1, -1, -1):
        if is_node[p]:
            point_node[p] = node_of_point[p]
        else:
            assert child_count[p] == 1, "forks and tips must carry nodes"
            point_node[p] = point_node[np.flatnonzero(skeleton.point_parent == p)[0]]
    node_point = np.flatnonzero(is_node)
    m = node_point.size
    d = skeleton.point_position[1] - skeleton.point_position[0]
    return NodeTree(
        skeleton=skeleton,
        node_position=skeleton.point_position[node_point],
        node_parent=np.array(node_parent),
        node_radius=np.maximum(skeleton.point_radius[node_point], 1e-6),
        node_fixed=np.arange(m) == 0,
        node_point=node_point,
        point_node=point_node,
        node_rider_volume=np.zeros(m),
        node_rider_area=np.zeros(m),
        node_leaf_area=np.zeros(m),
        root_direction=d / np.linalg.norm(d),
    )


def _axis_angle(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    axis = axis / np.linalg.norm(axis, axis=-1, keepdims=True)
    return np.concatenate([axis * np.sin(angle / 2)[..., None], np.cos(angle / 2)[..., None]], axis=-1)


def sway_motion(
    tree: NodeTree,
    *,
    frame_count: int = 12,
    frame_rate: float = 24.0,
    amplitude: float = 0.15,
    still: np.ndarray | None = None,
    stretch: float = 0.0,
    rng: int = 0,
) -> Motion:
    """A length-preserving kinematic sway: every segment bends by a time-varying angle.

    Args:
        tree: the NodeTree.
        frame_count: frames.
        frame_rate: [1/s].
        amplitude: [rad] bend per segment at the peak.
        still: shape (node_count,), bool; segments that do not bend against their parent.
        stretch: relative random stretch of segments (0 keeps lengths).
        rng: seed.
    """
    gen = np.random.default_rng(rng)
    n = tree.node_count
    t = np.arange(frame_count) / frame_rate
    phase = gen.uniform(0, 2 * np.pi, n)
    axis = gen.normal(size=(n, 3))
    axis[:, 2] *= 0.2
    w = np.ones(n) if still is None else (~np.asarray(still)).astype(float)
    angle = amplitude * w[None, :] * np.sin(2 * np.pi * 0.7 * t[:, None] + phase[None, :])
    q_local = _axis_angle(np.broadcast_to(axis, (frame_count, n, 3)), angle)
    parent = tree.node_parent
    rest = tree.node_position
    q = np.zeros((frame_count, n, 4))
    q[..., 3] = 1.0
    x = np.empty((frame_count, n, 3))
    x[:, 0] = rest[0]
    scale = 1.0 + stretch * gen.uniform(-1, 1, size=(frame_count, n))
    for i in range(1, n):  # test oracle: plain forward kinematics
        p = parent[i]
        q[:, i] = quat_multiply(q[:, p], q_local[:, i])
        x[:, i] = x[:, p] + scale[:, i, None] * quat_rotate(q[:, i], rest[i] - rest[p])
    return Motion(node_tree=tree, frame_time=t, frame_position=x, frame_rate=frame_rate, settings={"wind": "synthetic"})


@pytest.fixture(scope="session")
def skeleton() -> TreeSkeleton:
    return branched_skeleton()


@pytest.fixture(scope="session")
def dense_tree(skeleton) -> NodeTree:
    return node_tree_every_point(skeleton)


@pytest.fixture(scope="session")
def coarse_tree(skeleton) -> NodeTree:
    return coarse_node_tree(skeleton, [0, 2, 4, 5, 7, 9, 10, 12, 14])


@pytest.fixture(scope="session")
def dense_motion(dense_tree) -> Motion:
    return sway_motion(dense_tree, stretch=0.01)


@pytest.fixture(scope="session")
def coarse_motion(coarse_tree) -> Motion:
    return sway_motion(coarse_tree, frame_count=10, amplitude=0.2)
