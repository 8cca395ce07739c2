"""The modal step's compiled kernels (large trees) against the numpy arithmetic they replace."""

import numpy as np
import pytest

from growth.nodes import node_tree_every_point
from growth.skeleton import TreeSkeleton
from sway.model import build_model


def _branched_tree(node_count=150, seed=0):
    """A random branching tree (parents first), 5 cm segments, pipe-model radii."""
    gen = np.random.default_rng(seed)
    parent = np.empty(node_count, dtype=np.int64)
    pos = np.zeros((node_count, 3))
    direction = np.zeros((node_count, 3))
    parent[0], direction[0] = -1, (0.0, 0.0, 1.0)
    tips = [0]
    for i in range(1, node_count):
        if gen.random() < 0.12 and i > 3:
            p = int(gen.integers(1, i))
            tips.append(i)
        else:
            k = int(gen.integers(len(tips)))
            p, tips[k] = tips[k], i
        d = direction[p] + 0.4 * gen.standard_normal(3)
        d[2] = abs(d[2]) + 0.2
        direction[i] = d / np.linalg.norm(d)
        parent[i] = p
        pos[i] = pos[p] + 0.05 * direction[i]
    count = np.ones(node_count)
    for i in range(node_count - 1, 0, -1):
        count[parent[i]] += count[i]
    skel = TreeSkeleton(point_position=pos, point_parent=parent, point_radius=0.002 * np.sqrt(count),
                        point_branch=np.zeros(node_count, dtype=np.int64), point_order=np.zeros(node_count, dtype=np.int64))
    return node_tree_every_point(skel)


@pytest.fixture(scope="module")
def tree_model():
    return build_model(_branched_tree(), gravity=False)


def test_compiled_two_wind_drag_equals_the_model_drag(tree_model):
    from sway.integrators.modal import _NodeDrag

    model = tree_model
    drag = _NodeDrag(model)
    assert drag.kernel is not None  # above 64 nodes: the compiled pass
    rng = np.random.default_rng(1)
    n = model.node_count
    x = model.rest_position + 0.01 * rng.standard_normal((n, 3))
    v = 0.5 * rng.standard_normal((n, 3))
    w0 = 6.0 + rng.standard_normal((n, 3))
    w1 = 6.0 + rng.standard_normal((n, 3))
    w1[:5] = v[:5]  # no relative flow at a few nodes (the |u| = 0 corner)
    got = drag(x, v, w0, w1)
    for g, w in zip(got, (w0, w1)):
        ref = model.drag_force(x, v, w)
        assert np.abs(g - ref).max() <= 1e-12 * np.abs(ref).max()


def test_compiled_length_rebuild_equals_the_ancestor_sums(tree_model):
    from sway.integrators.modal import IntegratorModal

    model = tree_model
    integ = IntegratorModal(model, mode_count=10)
    assert integ._rebuild is not None
    rng = np.random.default_rng(2)
    linear = model.rest_position + 0.02 * rng.standard_normal((model.node_count, 3))
    linear[0] = model.rest_position[0]
    out = np.empty_like(linear)
    integ._keep_lengths_into(linear, out)
    # oracle: rebuild from the root, segment by segment, directions of `linear`, grown lengths
    parent = model.node_tree.node_parent
    grown = model.node_tree.segment_length
    ref = linear.copy()
    for k in range(1, model.node_count):
        d = linear[k] - linear[parent[k]]
        ref[k] = ref[parent[k]] + d * (grown[k] / np.linalg.norm(d))
    np.testing.assert_allclose(out, ref, rtol=0, atol=1e-13)
    seg = np.linalg.norm(out[1:] - out[parent[1:]], axis=1)
    np.testing.assert_allclose(seg, grown[1:], rtol=1e-12)
