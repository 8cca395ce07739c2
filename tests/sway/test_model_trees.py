"""Hand-built test trees for the sway model tests (a 29-node branched tree), and their sanity checks."""

from __future__ import annotations

import math

import numpy as np

from growth.nodes import NodeTree, node_tree_every_point
from growth.skeleton import TreeSkeleton

__all__ = ["tree29", "rotation_matrix"]


def _direction(elevation_deg: float, azimuth_deg: float) -> np.ndarray:
    el, az = math.radians(elevation_deg), math.radians(azimuth_deg)
    return np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])


def tree29() -> NodeTree:
    """A 29-node tree: a gently curved 9-node trunk, three laterals at different azimuths and two
    sub-branches, radii tapering toward the tips (every skeleton point is a node)."""
    position = [np.zeros(3)]
    parent = [-1]
    radius = [0.05]
    branch = [0]
    order = [0]

    def grow(start: int, count: int, elevation: float, azimuth: float, spacing: float, bend: float,
             r_end: float, branch_id: int, branch_order: int) -> list[int]:
        made = []
        k = start
        r0 = radius[start] * (0.6 if branch_order else 1.0)
        for s in range(count):
            d = _direction(elevation - bend * s, azimuth)
            position.append(position[k] + spacing * d)
            parent.append(k)
            radius.append(r0 + (r_end - r0) * (s + 1) / count)
            branch.append(branch_id)
            order.append(branch_order)
            k = len(position) - 1
            made.append(k)
        return made

    trunk = grow(0, 8, 90.0, 0.0, 0.25, 1.5, 0.012, 0, 0)  # nodes 1..8, leaning a little
    lat1 = grow(trunk[2], 5, 40.0, 30.0, 0.2, 4.0, 0.006, 1, 1)
    lat2 = grow(trunk[4], 5, 35.0, 150.0, 0.2, 4.0, 0.006, 2, 1)
    grow(trunk[6], 4, 45.0, 270.0, 0.18, 3.0, 0.005, 3, 1)
    grow(lat1[1], 3, 20.0, 80.0, 0.15, 2.0, 0.004, 4, 2)
    grow(lat2[2], 3, 25.0, 200.0, 0.15, 2.0, 0.004, 5, 2)
    n = len(position)
    skeleton = TreeSkeleton(
        point_position=np.array(position),
        point_parent=np.array(parent),
        point_radius=np.array(radius),
        point_branch=np.array(branch),
        point_order=np.array(order),
    )
    tree = node_tree_every_point(skeleton)
    assert tree.node_count == n
    return tree


def rotation_matrix(rng: np.random.Generator) -> np.ndarray:
    """A random proper rotation (QR of a Gaussian matrix, sign-fixed)."""
    q, r = np.linalg.qr(rng.standard_normal((3, 3)))
    q = q * np.sign(np.diag(r))[None, :]
    if np.linalg.det(q) < 0:
        q[:, 0] = -q[:, 0]
    return q


def test_tree29_shape():
    tree = tree29()
    assert tree.node_count == 29
    assert np.count_nonzero(tree.node_child_count >= 2) == 5  # five branch points
    assert tree.node_fixed.sum() == 1
    assert np.all(np.diff(tree.node_radius[1:9]) < 0)  # the trunk tapers
