"""Branched trees converge to the beam reference as nodes are added (they must not stiffen).

Regression for a flaw found on the broadleaf preset: bending pairs whose aligning link was a child
or sibling could not sense rotation about that link's own axis, so a rigid rotation of a joint
strained them with a stiffness ~ EI / l that grew as segments got shorter (f1 +41 % over the FE beam
at 2 000 nodes). With parent-anchored pairs the node model approaches the FE frequencies.
"""

import numpy as np
import pytest
import scipy.linalg

from growth.nodes import node_tree_every_point
from growth.skeleton import TreeSkeleton
from sway.beam import BeamModel
from sway.material import Material
from sway.model import build_model


def t_tree(segments_per_metre: int) -> "NodeTree":
    """A 2 m trunk (r = 5 cm) with a 1 m horizontal lateral (r = 2 cm) at mid-height."""
    n = segments_per_metre
    z = np.linspace(0.0, 2.0, 2 * n + 1)
    pos = [np.array([0.0, 0.0, zi]) for zi in z]
    parent = list(range(-1, 2 * n))
    radius = [0.05] * (2 * n + 1)
    branch = [0] * (2 * n + 1)
    prev = n  # the trunk point at z = 1 m
    for i in range(1, n + 1):
        pos.append(np.array([i / n, 0.0, 1.0]))
        parent.append(prev)
        prev = len(pos) - 1
        radius.append(0.02)
        branch.append(1)
    skeleton = TreeSkeleton(point_position=np.array(pos), point_parent=np.array(parent),
                            point_radius=np.array(radius), point_branch=np.array(branch),
                            point_order=np.array(branch))
    return node_tree_every_point(skeleton)


def node_model_frequencies(model, count):
    free = model.free_dof
    k = model.stiffness_matrix()[free][:, free].toarray()
    m = model.mass_matrix_diagonal[free]
    vals = scipy.linalg.eigh(0.5 * (k + k.T), np.diag(m), eigvals_only=True, subset_by_index=[0, count - 1])
    return np.sqrt(np.maximum(vals, 0.0)) / (2 * np.pi)


@pytest.mark.parametrize("segments_per_metre", [4, 16])
def test_t_tree_first_modes_match_the_beam_reference(segments_per_metre):
    material = Material()
    tree = t_tree(segments_per_metre)
    fe = np.asarray(BeamModel(tree, material, subdivisions=max(1, 16 // segments_per_metre)).natural_frequencies(2))
    node = node_model_frequencies(build_model(tree, material, gravity=False), 2)
    # the two lowest modes: trunk sway in the lateral's plane and across it (the second one was the
    # one that stiffened: 12.4 Hz at 16 segments/m against FE 10.8 Hz before the fix)
    np.testing.assert_allclose(node, fe, rtol=0.03)


def test_t_tree_does_not_stiffen_with_refinement():
    material = Material()
    coarse = node_model_frequencies(build_model(t_tree(4), material, gravity=False), 2)
    fine = node_model_frequencies(build_model(t_tree(16), material, gravity=False), 2)
    assert fine[1] < coarse[1] * 1.02
