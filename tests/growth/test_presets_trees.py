"""The three real-size tree presets: deterministic from their seed, plausible sizes, tapering radii."""

import dataclasses

import numpy as np
import pytest

from growth.lsystem import derive
from growth.nodes import place_nodes
from growth.presets import load_preset, preset_names
from growth.turtle import interpret

# name: (height range [m], crown width range [m], must have leaves)
TREES = {
    "poplar": ((15.0, 20.0), (2.5, 6.0)),
    "broadleaf": ((9.0, 12.5), (8.0, 13.0)),
    "conifer": ((12.0, 15.5), (3.5, 7.0)),
}


@pytest.fixture(scope="module")
def grown():
    out = {}
    for name in TREES:
        ls = load_preset(name)
        word = derive(ls)
        out[name] = (ls, word, interpret(word, ls.turtle))
    return out


def test_presets_are_shipped_with_name_description_and_seed():
    for name in TREES:
        assert name in preset_names()
        ls = load_preset(name)
        assert ls.name == name
        assert "metres" in ls.description and len(ls.description) > 20
        assert ls.seed is not None and ls.derivation_length > 0


@pytest.mark.parametrize("name", sorted(TREES))
def test_same_seed_same_tree_other_seed_other_tree(grown, name):
    ls, word, sk = grown[name]
    again = derive(ls)
    assert again == word
    other = derive(ls, rng=ls.seed + 1)
    assert other != word  # the rules are stochastic
    sk_other = interpret(other, ls.turtle)
    assert sk_other.point_count != sk.point_count or not np.allclose(sk_other.point_position, sk.point_position)


@pytest.mark.parametrize("name", sorted(TREES))
def test_size_in_metres_is_plausible(grown, name):
    (h_lo, h_hi), (w_lo, w_hi) = TREES[name]
    ls, word, sk = grown[name]
    assert len(word) < 20_000
    p = sk.point_position
    height = p[:, 2].max()
    width = (p[:, :2].max(axis=0) - p[:, :2].min(axis=0)).max()
    assert h_lo <= height <= h_hi, height
    assert w_lo <= width <= w_hi, width
    assert p[:, 2].min() >= -1e-9  # nothing below the ground
    assert sk.leaf_count > 500 and sk.leaf_area.sum() > 10.0  # m^2 of foliage


def test_crown_shapes_differ_as_described(grown):
    def slenderness(name):
        p = grown[name][2].point_position
        return p[:, 2].max() / (p[:, :2].max(axis=0) - p[:, :2].min(axis=0)).max()

    assert slenderness("poplar") > 3.0  # narrow crown
    assert slenderness("broadleaf") < 1.4  # wide crown
    assert slenderness("poplar") > slenderness("conifer") > slenderness("broadleaf")


def lateral_drop(sk):
    """For each first-order branch: height of its attachment minus height of its last point [m]."""
    start, end = {}, {}
    for p in np.flatnonzero(sk.point_order == 1):
        b = int(sk.point_branch[p])
        start.setdefault(b, sk.point_position[sk.point_parent[p], 2])
        end[b] = sk.point_position[p, 2]
    keys = sorted(start)
    return np.array([start[b] for b in keys]), np.array([start[b] - end[b] for b in keys])


def test_conifer_branches_droop_and_trunk_stays_straight(grown):
    ls, word, sk = grown["conifer"]
    trunk = sk.point_branch == 0
    np.testing.assert_allclose(sk.point_position[trunk][:, :2], 0.0, atol=1e-9)
    height = sk.point_position[:, 2].max()
    z0, drop = lateral_drop(sk)
    low = z0 < 0.4 * height
    assert low.sum() > 20 and np.all(drop[low] > 0)  # lower-crown branches hang below their base
    # and it is the tropism that makes them droop: without it, every branch tip rises
    stiff = interpret(word, dataclasses.replace(ls.turtle, elasticity=0.0))
    z0_stiff, drop_stiff = lateral_drop(stiff)
    assert np.all(drop_stiff < 0)
    assert np.all(drop > drop_stiff)


@pytest.mark.parametrize("name", sorted(TREES))
def test_radii_taper_from_trunk_base_to_tips(grown, name):
    ls, word, sk = grown[name]
    r = sk.point_radius
    assert np.all(r[1:] <= r[sk.point_parent[1:]] * (1 + 1e-12))  # never thicker than the parent
    tips = sk.point_child_count == 0
    assert r[0] == r.max()
    assert 0.05 <= r[0] <= 0.3  # trunk base radius [m]
    assert r[0] > 10 * r[tips].max()
    # from the base to the top of the tree the radius falls (never rises) to a fraction of the base
    p = int(np.argmax(sk.point_position[:, 2]))
    path = [p]
    while path[-1] != 0:
        path.append(int(sk.point_parent[path[-1]]))
    along = r[path[::-1]]
    assert np.all(np.diff(along) <= 1e-15)
    assert along[-1] < 0.2 * along[0]


@pytest.mark.parametrize("name", sorted(TREES))
def test_default_node_tree_is_a_few_hundred_nodes(grown, name):
    ls, word, sk = grown[name]
    tree = place_nodes(sk)
    assert 100 <= tree.node_count <= 2000
    assert tree.node_fixed[0] and np.all(tree.node_parent[1:] < np.arange(1, tree.node_count))
    np.testing.assert_allclose(tree.root_direction, (0, 0, 1), atol=1e-12)
    np.testing.assert_allclose(tree.node_leaf_area.sum(), sk.leaf_area.sum(), rtol=1e-12)
