"""NodeTree / TreeSkeleton containers: validation and the JSON round trip."""

import numpy as np
import pytest

from growth.nodes import NodeTree, cantilever


def test_cantilever_is_parents_first_and_clamped():
    tree = cantilever(length=2.0, radius=0.02, segment_count=8)
    assert tree.node_count == 9
    assert tree.node_fixed[0] and not tree.node_fixed[1:].any()
    assert np.all(tree.node_parent[1:] < np.arange(1, 9))
    np.testing.assert_allclose(tree.segment_length[1:], 0.25)
    np.testing.assert_allclose(tree.root_direction, [0, 0, 1])


def test_json_round_trip(tmp_path):
    tree = cantilever(segment_count=4)
    path = tmp_path / "tree.json"
    tree.save(path)
    back = NodeTree.load(path)
    np.testing.assert_array_equal(back.node_position, tree.node_position)
    np.testing.assert_array_equal(back.point_node, tree.point_node)
    np.testing.assert_array_equal(back.skeleton.point_parent, tree.skeleton.point_parent)


def test_bad_file_names_itself(tmp_path):
    path = tmp_path / "broken.json"
    path.write_text("{ not json")
    with pytest.raises(ValueError, match="broken.json: line 1, column 3"):
        NodeTree.load(path)


def test_bad_arguments_raise():
    with pytest.raises(ValueError, match="segment_count"):
        cantilever(segment_count=0)
    with pytest.raises(ValueError, match="radius"):
        cantilever(radius=-1)
