"""Joint frames of a swaying NodeTree and linear-blend skinning: the one scheme USD and static meshes share.

The scheme (documented once here, used by :mod:`export.usd` and :mod:`export.mesh`):

* **One joint per node.** Joint ``n`` sits at node ``n``. Its +Y axis points along node segment
  ``n`` (from ``node_parent[n]`` to ``n``); the root joint's +Y is ``root_direction``.
* **Rest frames** are parallel-transported down the hierarchy, so no joint is twisted against its
  parent: ``Q_0 = M(Y -> root_direction)`` and ``Q_n = M(Q_p Y -> d_n) Q_p``, where ``M(a -> b)`` is
  the minimal rotation taking unit vector ``a`` onto ``b`` and ``d_n`` the rest direction of
  segment ``n``.
* **Animated frames.** The change ``D_n(t)`` of joint ``n``'s frame is composed the same way:
  ``D_0 = I`` (the root is clamped) and ``D_n = M(D_p d_n -> d_n(t)) D_p``: the minimal rotation
  that takes the parent-rotated rest direction onto the current direction, applied after the
  parent's rotation. So the simulation's bending is reproduced with no twist it did not make.
  Joint ``n``'s world transform is rotation ``D_n(t) Q_n`` and translation ``x_n(t)`` (the simulated
  node position), so joint world positions *are* the node positions.
* **Skinning** (linear blend, as UsdSkel does it with bind transforms = rest pose): a vertex at rest
  position ``r`` with influences ``(j, w_j)`` goes to ``sum_j w_j (x_j(t) + D_j(t) (r - x_j_rest))``.
  A skeleton point riding on segment ``n`` is skinned rigidly to joint ``n`` (the joint at the
  segment's *end*, whose +Y follows the segment): it stays exactly on the simulated segment line,
  and differs from "pinned at the segment start" only by the segment's stretch, along the segment.
  A ring on a skeleton point that carries a node is blended 50/50 between the node's joint and the
  joint of the next segment along its branch, so the tube bends smoothly there.

Quaternions are ``(x, y, z, w)`` arrays (the memory order of ``Gf.Quatf``), unit length.
"""

from __future__ import annotations

import numpy as np

from growth.nodes import NodeTree

__all__ = [
    "quat_multiply",
    "quat_conjugate",
    "quat_rotate",
    "quat_between",
    "quat_angle",
    "quat_slerp",
    "quat_matrix",
    "node_levels",
    "joint_rest_rotation",
    "joint_delta_rotation",
    "skin_points",
]

_Y = np.array([0.0, 1.0, 0.0])


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product ``a b`` (apply ``b`` first, then ``a``), broadcasting over leading axes."""
    ax, ay, az, aw = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    bx, by, bz, bw = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    return np.stack(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ],
        axis=-1,
    )


def quat_conjugate(q: np.ndarray) -> np.ndarray:
    """Inverse of unit quaternions ``q`` (..., 4)."""
    out = np.array(q, dtype=np.float64, copy=True)
    out[..., :3] *= -1.0
    return out


def quat_rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vectors ``v`` (..., 3) by unit quaternions ``q`` (..., 4), broadcasting."""
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    vx, vy, vz = v[..., 0], v[..., 1], v[..., 2]
    # v + w t + u x t with t = 2 u x v (written out: np.cross is several times slower)
    tx = 2.0 * (y * vz - z * vy)
    ty = 2.0 * (z * vx - x * vz)
    tz = 2.0 * (x * vy - y * vx)
    return np.stack(
        [vx + w * tx + (y * tz - z * ty), vy + w * ty + (z * tx - x * tz), vz + w * tz + (x * ty - y * tx)],
        axis=-1,
    )


def quat_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Minimal rotation taking unit vectors ``a`` onto ``b`` (..., 3) -> (..., 4).

    Opposite vectors turn by pi about an axis perpendicular to ``a``.
    """
    a, b = np.broadcast_arrays(np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64))
    c = np.cross(a, b)
    w = 1.0 + np.sum(a * b, axis=-1)
    q = np.concatenate([c, w[..., None]], axis=-1)
    flip = w < 1e-9
    if np.any(flip):
        af = a[flip]
        # perpendicular axis: cross with the coordinate axis least aligned with a
        ref = np.eye(3)[np.argmin(np.abs(af), axis=-1)]
        axis = np.cross(af, ref)
        q[flip] = np.concatenate([axis, np.zeros((axis.shape[0], 1))], axis=-1)
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def quat_angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angle [rad] of the rotation between unit quaternions ``a`` and ``b`` (either sign)."""
    d = np.abs(np.sum(a * b, axis=-1))
    return 2.0 * np.arccos(np.clip(d, 0.0, 1.0))


def quat_slerp(a: np.ndarray, b: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Shortest-path spherical interpolation from ``a`` (s=0) to ``b`` (s=1), like ``Gf.Slerp``."""
    s = np.asarray(s, dtype=np.float64)[..., None]
    d = np.sum(a * b, axis=-1, keepdims=True)
    b = np.where(d < 0.0, -b, b)
    d = np.abs(d)
    theta = np.arccos(np.clip(d, -1.0, 1.0))
    sin_t = np.sin(theta)
    small = sin_t < 1e-6
    safe = np.where(small, 1.0, sin_t)
    wa = np.where(small, 1.0 - s, np.sin((1.0 - s) * theta) / safe)
    wb = np.where(small, s, np.sin(s * theta) / safe)
    q = wa * a + wb * b
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def quat_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) acting on column vectors, from unit quaternions (..., 4)."""
    x, y, z, w = np.moveaxis(q, -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], axis=-1),
            np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], axis=-1),
            np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], axis=-1),
        ],
        axis=-2,
    )


def node_levels(parent: np.ndarray) -> list[np.ndarray]:
    """Nodes grouped by depth: ``levels[d]`` holds the nodes ``d`` segments below the root.

    Args:
        parent: shape (n,), parents-first (``parent[0] == -1``, ``parent[i] < i``).
    """
    parent = np.asarray(parent, dtype=np.int64)
    depth = np.zeros(parent.shape[0], dtype=np.int64)
    has = parent >= 0
    safe = np.where(has, parent, 0)
    while True:  # one pass per tree level, each a vector operation
        new = np.where(has, depth[safe] + 1, 0)
        if np.array_equal(new, depth):
            break
        depth = new
    order = np.argsort(depth, kind="stable")
    counts = np.bincount(depth)
    return np.split(order, np.cumsum(counts)[:-1])


def _segment_direction(node_tree: NodeTree, position: np.ndarray) -> np.ndarray:
    """Unit direction of every node segment (..., n, 3); the root's entry is ``root_direction``."""
    parent = node_tree.node_parent
    d = np.empty_like(position)
    d[..., 1:, :] = position[..., 1:, :] - position[..., parent[1:], :]
    d[..., 0, :] = node_tree.root_direction
    length = np.linalg.norm(d, axis=-1, keepdims=True)
    return d / np.where(length > 0, length, 1.0), length[..., 0]


def joint_rest_rotation(node_tree: NodeTree) -> np.ndarray:
    """World rotation of every joint at rest, shape (n, 4): +Y along its segment, parallel-transported."""
    d, _ = _segment_direction(node_tree, node_tree.node_position)
    parent = node_tree.node_parent
    q = np.empty((node_tree.node_count, 4))
    q[0] = quat_between(_Y, d[0])
    for nodes in node_levels(parent)[1:]:  # one vector step per tree level
        qp = q[parent[nodes]]
        q[nodes] = quat_multiply(quat_between(quat_rotate(qp, _Y), d[nodes]), qp)
    return q


def joint_delta_rotation(node_tree: NodeTree, node_position: np.ndarray) -> np.ndarray:
    """Rotation of every joint from rest to the given pose, shape (..., n, 4).

    Args:
        node_tree: the tree (rest pose).
        node_position: [m], shape (..., n, 3); node positions of one or many frames.
    """
    position = np.asarray(node_position, dtype=np.float64)
    rest_d, _ = _segment_direction(node_tree, node_tree.node_position)
    cur_d, cur_len = _segment_direction(node_tree, position)
    parent = node_tree.node_parent
    lead = position.shape[:-2]
    q = np.zeros(lead + (node_tree.node_count, 4))
    q[..., 3] = 1.0
    for nodes in node_levels(parent)[1:]:
        qp = q[..., parent[nodes], :]
        carried = quat_rotate(qp, rest_d[nodes])
        target = cur_d[..., nodes, :]
        # a collapsed segment has no direction: it keeps its parent's rotation
        collapsed = (cur_len[..., nodes] <= 1e-12)[..., None]
        target = np.where(collapsed, carried, target)
        q[..., nodes, :] = quat_multiply(quat_between(carried, target), qp)
    return q


def skin_points(
    rest_point: np.ndarray,
    joint_index: np.ndarray,
    joint_weight: np.ndarray,
    node_rest: np.ndarray,
    node_position: np.ndarray,
    joint_delta: np.ndarray,
) -> np.ndarray:
    """Linear-blend skinning of rest-pose points by joint frames (the UsdSkel formula).

    Args:
        rest_point: [m], shape (v, 3); points in the rest pose.
        joint_index: shape (v, k), int; influencing joints (= nodes) of each point.
        joint_weight: shape (v, k); weights, summing to 1 per point.
        node_rest: [m], shape (n, 3); rest node (joint) positions.
        node_position: [m], shape (..., n, 3); posed node positions.
        joint_delta: shape (..., n, 4); joint rotations from rest (:func:`joint_delta_rotation`).

    Returns:
        Posed points [m], shape (..., v, 3).
    """
    out = 0.0
    for c in range(joint_index.shape[1]):  # a few influences, each a vector operation
        j = joint_index[:, c]
        local = rest_point - node_rest[j]
        moved = node_position[..., j, :] + quat_rotate(joint_delta[..., j, :], local)
        out = out + joint_weight[:, c, None] * moved
    return out
