"""export.skinning: joint frames against a per-node reference loop, and quaternion identities."""

from __future__ import annotations

import numpy as np

from export.skinning import (
    joint_delta_rotation,
    joint_rest_rotation,
    node_levels,
    quat_between,
    quat_matrix,
    quat_multiply,
    quat_rotate,
    quat_slerp,
)


def _minimal_rotation_matrix(a, b):
    """Rodrigues' formula for the rotation taking unit a onto unit b (not antiparallel)."""
    v = np.cross(a, b)
    c = float(np.dot(a, b))
    vx = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + vx + vx @ vx / (1.0 + c)


def test_joint_frames_match_a_reference_loop(coarse_motion):
    tree = coarse_motion.node_tree
    parent = tree.node_parent
    x_rest = tree.node_position
    q_rest = quat_matrix(joint_rest_rotation(tree))
    delta = quat_matrix(joint_delta_rotation(tree, coarse_motion.frame_position))
    y = np.array([0.0, 1.0, 0.0])
    ref_rest = np.empty((tree.node_count, 3, 3))
    ref_rest[0] = _minimal_rotation_matrix(y, tree.root_direction)
    for n in range(1, tree.node_count):  # reference: one node at a time, parents first
        d = x_rest[n] - x_rest[parent[n]]
        d /= np.linalg.norm(d)
        ref_rest[n] = _minimal_rotation_matrix(ref_rest[parent[n]] @ y, d) @ ref_rest[parent[n]]
    assert np.allclose(q_rest, ref_rest, atol=1e-12)
    for k in (0, 4, 9):
        x = coarse_motion.frame_position[k]
        ref = np.empty((tree.node_count, 3, 3))
        ref[0] = np.eye(3)
        for n in range(1, tree.node_count):
            d0 = x_rest[n] - x_rest[parent[n]]
            d = x[n] - x[parent[n]]
            carried = ref[parent[n]] @ (d0 / np.linalg.norm(d0))
            ref[n] = _minimal_rotation_matrix(carried, d / np.linalg.norm(d)) @ ref[parent[n]]
            # the joint's +Y follows the current segment
            assert np.allclose(ref[n] @ ref_rest[n] @ y, d / np.linalg.norm(d))
        assert np.allclose(delta[k], ref, atol=1e-12)


def test_quaternion_identities():
    rng = np.random.default_rng(3)
    a = rng.normal(size=(50, 3))
    a /= np.linalg.norm(a, axis=1, keepdims=True)
    b = rng.normal(size=(50, 3))
    b /= np.linalg.norm(b, axis=1, keepdims=True)
    q = quat_between(a, b)
    assert np.allclose(quat_rotate(q, a), b)
    assert np.allclose(np.einsum("nij,nj->ni", quat_matrix(q), a), b)
    # antiparallel vectors still give a proper half turn
    flip = quat_between(a, -a)
    assert np.allclose(quat_rotate(flip, a), -a)
    # composition order: (p q) v = p (q v)
    p = quat_between(b, a)
    assert np.allclose(quat_rotate(quat_multiply(p, q), a), quat_rotate(p, quat_rotate(q, a)))
    mid = quat_slerp(q, p, np.full(50, 0.5))
    assert np.allclose(np.linalg.norm(mid, axis=1), 1.0)
    assert np.allclose(quat_slerp(q, -p, np.ones(50)) * np.sign(np.sum(quat_slerp(q, -p, np.ones(50)) * p, axis=1))[:, None], p)


def test_node_levels_group_by_depth():
    parent = np.array([-1, 0, 1, 0, 3, 4, 2])
    levels = node_levels(parent)
    assert [lv.tolist() for lv in levels] == [[0], [1, 3], [2, 4], [5, 6]]
