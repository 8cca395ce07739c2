"""The compiled skinned-geometry bounds equal the numpy skinning's min/max to the last bit."""

import numpy as np

from export.skinning import joint_delta_rotation, skin_points
from export.skin_kernels import skinned_box
from growth.nodes import cantilever


def test_kernel_box_is_the_numpy_box_exactly():
    tree = cantilever(length=2.0, segment_count=6)
    rng = np.random.default_rng(3)
    frames = tree.node_position[None] + 0.05 * rng.standard_normal((5, tree.node_count, 3))
    frames[:, 0] = tree.node_position[0]
    delta = joint_delta_rotation(tree, frames)
    point = tree.node_position[rng.integers(0, tree.node_count, 40)] + 0.02 * rng.standard_normal((40, 3))
    joint_index = rng.integers(0, tree.node_count, (40, 2))
    w = rng.random((40, 2))
    joint_weight = w / w.sum(axis=1, keepdims=True)
    pad = rng.random(40) * 0.01
    posed = skin_points(point, joint_index, joint_weight, tree.node_position, frames, delta)
    want = np.stack([(posed - pad[:, None]).min(axis=1), (posed + pad[:, None]).max(axis=1)], axis=1)
    got = skinned_box(point, joint_index, joint_weight, tree.node_position, frames, delta, pad)
    assert got.shape == (5, 2, 3)
    np.testing.assert_array_equal(got, want)
    unpadded = skinned_box(point, joint_index, joint_weight, tree.node_position, frames, delta)
    np.testing.assert_array_equal(unpadded, np.stack([posed.min(axis=1), posed.max(axis=1)], axis=1))
