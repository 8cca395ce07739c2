"""Automatic node placement: tolerances, twigs riding on node segments, bookkeeping, every preset."""

import math

import numpy as np
import pytest

from growth.lsystem import derive
from growth.nodes import (
    NodePlacement,
    NodeTree,
    node_wood_volume,
    place_nodes,
    segment_silhouette_area,
    segment_wood_volume,
)
from growth.presets import load_preset, preset_names
from growth.skeleton import TreeSkeleton, TurtleSettings
from growth.turtle import interpret
from growth.word import Module


def W(*mods):
    return [Module(m[0], tuple(float(v) for v in m[1:])) for m in mods]


def arc_skeleton(points=200, radius=5.0, angle=math.pi / 2):
    """A quarter circle drawn in small equal steps from the root, rising from +Z toward -X."""
    step = radius * angle / points
    turn = math.degrees(angle / points)
    w = [Module("F", (step,)), Module("+", (turn,))] * points
    return interpret(w, TurtleSettings(width=0.1))


def straight_with_twigs():
    """A 4 m trunk of 40 steps with a thick 1 m branch at 2 m and thin twigs along it."""
    w = W(("!", 0.2))
    for k in range(40):
        w += W(("F", 0.1))
        if k == 19:
            w += W(("[",), ("&", 50), ("!", 0.08)) + W(("F", 0.1)) * 10 + W(("]",))
        if k % 5 == 2:
            w += W(("[",), ("+", 60), ("!", 0.004), ("F", 0.05), ("F", 0.05), ("~", 0.1), ("]",))
    return interpret(w, TurtleSettings())


def is_ancestor(parent, a, b):
    """True if point a is b or an ancestor of b."""
    while b >= 0:
        if a == b:
            return True
        b = parent[b]
    return False


def check_tree(tree: NodeTree, placement: NodePlacement | None = None):
    sk = tree.skeleton
    par = sk.point_parent
    n = tree.node_count
    # parents-first and a clamped root at the skeleton root
    assert tree.node_parent[0] == -1 and np.all(tree.node_parent[1:] < np.arange(1, n))
    assert tree.node_fixed[0] and tree.node_point[0] == 0
    first = np.flatnonzero(par == 0)
    d0 = sk.point_position[first] - sk.point_position[0]
    d0 /= np.linalg.norm(d0, axis=1)[:, None]
    assert np.isclose(np.linalg.norm(tree.root_direction), 1.0)
    assert np.any(np.all(np.isclose(d0, tree.root_direction), axis=1))
    # node parents are the nearest node ancestors on the skeleton
    node_of = {int(p): k for k, p in enumerate(tree.node_point)}
    for k in range(1, n):
        p = par[tree.node_point[k]]
        while p not in node_of:
            p = par[p]
        assert node_of[p] == tree.node_parent[k]
    # branch points and tips of the kept (non-rider) wood are nodes
    own = ~tree.point_rider
    assert own[0]
    kept_children = np.bincount(par[1:][own[1:]], minlength=sk.point_count)
    must = np.flatnonzero(own & (kept_children != 1))
    assert set(must.tolist()) <= set(tree.node_point.tolist())
    # riders hang from their own kind or from kept wood, never the other way round
    assert not np.any(own[1:] & tree.point_rider[par[1:]])
    # point_node: the point lies on (or, for riders, hangs from) its node segment
    for p in range(sk.point_count):
        k = tree.point_node[p]
        if k == 0:
            q = p
            while tree.point_rider[q]:
                q = par[q]
            assert q == 0, f"point {p} rides on the root but is not a root twig"
            continue
        start, end = tree.node_point[tree.node_parent[k]], tree.node_point[k]
        q = p
        while tree.point_rider[q]:
            q = par[q]
        # q is on the path from start (exclusive) to end (inclusive)
        assert is_ancestor(par, q, end) and is_ancestor(par, start, q) and q != start
        if tree.point_rider[p]:
            assert tree.point_node[p] == tree.point_node[q]
    # volumes conserved: skeleton wood = node segments' own wood + riders
    total = segment_wood_volume(sk).sum()
    path = 0.0
    v = segment_wood_volume(sk)
    for k in range(1, n):
        q = tree.node_point[k]
        stop = tree.node_point[tree.node_parent[k]]
        while q != stop:
            path += v[q]
            q = par[q]
    np.testing.assert_allclose(path + tree.node_rider_volume.sum(), total, rtol=1e-10)
    np.testing.assert_allclose(node_wood_volume(tree).sum(), path, rtol=1e-10)
    np.testing.assert_allclose(tree.node_leaf_area.sum(), sk.leaf_area.sum(), rtol=1e-10)
    if placement is not None and placement.node_budget is not None:
        assert n <= placement.node_budget


def test_straight_rod_gets_only_as_many_nodes_as_its_length_needs():
    sk = interpret([Module("F", (0.1,))] * 100)
    for seg, expected in ((10.0, 2), (5.0, 3), (2.5, 5), (1.0, 11)):
        tree = place_nodes(sk, NodePlacement(max_segment_length=seg))
        assert tree.node_count == expected, (seg, tree.node_count)
        assert tree.segment_length[1:].max() <= seg + 1e-9
        check_tree(tree)
    default = place_nodes(sk)  # default max_segment_length: tree size / 10 = 1 m
    assert default.node_count == 11
    np.testing.assert_allclose(default.root_direction, (0, 0, 1))


def test_a_branch_that_returns_to_its_start_is_cut():
    # up 1 m, turn around, down 1 m: the tip lands on the root, so the chain has a zero chord
    sk = interpret([Module("F", (0.1,))] * 10 + [Module("|", ())] + [Module("F", (0.1,))] * 10)
    tree = place_nodes(sk, NodePlacement(max_segment_length=100.0, max_chord_deviation=0.05))
    check_tree(tree)
    assert tree.node_count >= 3  # the turn-around point is a node
    assert np.isclose(tree.node_position[:, 2].max(), 1.0)


def test_curved_branch_gets_more_nodes_where_it_curves():
    # straight 5 m, then a tight bend, then straight 5 m: nodes cluster in the bend
    w = [Module("F", (0.05,))] * 100
    w += [Module("F", (0.05,)), Module("+", (4.5,))] * 20
    w += [Module("F", (0.05,))] * 100
    sk = interpret(w)
    tree = place_nodes(sk, NodePlacement(max_segment_length=100.0, max_chord_deviation=0.01))
    z_bend = (sk.point_position[100, 2], sk.point_position[120, 2])
    s = np.concatenate(([0.0], np.cumsum(sk.segment_length[1:])))
    s_node = s[tree.node_point]
    in_bend = np.sum((s_node > 4.9) & (s_node < 6.1))
    outside = tree.node_count - in_bend
    assert in_bend >= 4 and outside <= 4, (in_bend, outside, z_bend)
    check_tree(tree)
    # every skeleton point within the tolerance of its node segment
    for p in range(1, sk.point_count):
        k = tree.point_node[p]
        a, b = tree.node_position[tree.node_parent[k]], tree.node_position[k]
        t = np.clip((sk.point_position[p] - a) @ (b - a) / ((b - a) @ (b - a)), 0, 1)
        assert np.linalg.norm(sk.point_position[p] - a - t * (b - a)) <= 0.01 + 1e-12


def test_node_count_falls_as_tolerances_loosen():
    sk = arc_skeleton()
    counts = [place_nodes(sk, NodePlacement(max_segment_length=100.0, max_chord_deviation=d)).node_count
              for d in (0.0005, 0.001, 0.003, 0.01, 0.03, 0.1, 0.3, 1.0, 3.0)]
    assert all(a >= b for a, b in zip(counts, counts[1:])), counts
    assert counts[0] > counts[3] > counts[-1] == 2, counts
    lengths = [place_nodes(sk, NodePlacement(max_segment_length=s, max_chord_deviation=100.0)).node_count
               for s in (0.2, 0.5, 1.0, 2.0, 4.0, 10.0)]
    assert all(a >= b for a, b in zip(lengths, lengths[1:])), lengths
    assert lengths[0] > lengths[2] > lengths[-1], lengths


def test_node_count_is_monotone_on_a_real_preset():
    ls = load_preset("abop_1_24d")  # long chains of F between branch points
    sk = interpret(derive(ls), ls.turtle)
    counts = []
    for scale in (0.02, 0.05, 0.1, 0.2, 0.5, 1.0):
        p = NodePlacement(max_segment_length=scale * 5, max_chord_deviation=scale * 0.5,
                          twig_radius_cutoff=0.0, twig_length_cutoff=0.0)
        counts.append(place_nodes(sk, p).node_count)
    assert all(a >= b for a, b in zip(counts, counts[1:])), counts
    assert counts[0] > counts[-1], counts
    ls = load_preset("honda_2_6b")
    sk = interpret(derive(ls), ls.turtle)
    counts = [place_nodes(sk, NodePlacement(twig_radius_cutoff=r)).node_count for r in (0.0, 0.3, 0.6, 1.0, 2.0)]
    assert all(a >= b for a, b in zip(counts, counts[1:])) and counts[0] > counts[-1], counts


def test_twigs_ride_and_carry_their_volume_area_and_leaves():
    sk = straight_with_twigs()
    tree = place_nodes(sk, NodePlacement(max_segment_length=1.0, twig_radius_cutoff=0.01, twig_length_cutoff=0.0))
    check_tree(tree)
    thin = sk.point_radius < 0.01
    np.testing.assert_array_equal(tree.point_rider, thin)
    # the thick branch keeps nodes (its tip is a node), the twigs none
    assert not np.any(np.isin(np.flatnonzero(thin), tree.node_point))
    branch_tip = np.flatnonzero((sk.point_child_count == 0) & ~thin)
    assert set(branch_tip.tolist()) <= set(tree.node_point.tolist())
    np.testing.assert_allclose(tree.node_rider_volume.sum(), segment_wood_volume(sk)[thin].sum(), rtol=1e-12)
    np.testing.assert_allclose(tree.node_rider_area.sum(), segment_silhouette_area(sk)[thin].sum(), rtol=1e-12)
    # 0.004 m wide twig steps of 0.05 m: cylinders of radius 0.002
    np.testing.assert_allclose(tree.node_rider_volume.sum(), 8 * 2 * math.pi * 0.002**2 * 0.05, rtol=1e-12)
    assert sk.leaf_count == 8 and tree.node_leaf_area.sum() == pytest.approx(sk.leaf_area.sum())
    # without a cutoff the twigs keep nodes: their tips and the trunk points they leave from
    full = place_nodes(sk, NodePlacement(max_segment_length=1.0, twig_radius_cutoff=0.0, twig_length_cutoff=0.0))
    check_tree(full)
    assert full.node_count > tree.node_count
    twig_tips = np.flatnonzero((sk.point_child_count == 0) & thin)
    assert twig_tips.size == 8 and set(twig_tips.tolist()) <= set(full.node_point.tolist())
    assert not full.point_rider.any()


def test_length_cutoff_makes_short_branches_ride():
    sk = straight_with_twigs()
    tree = place_nodes(sk, NodePlacement(twig_radius_cutoff=0.0, twig_length_cutoff=0.5))
    np.testing.assert_array_equal(tree.point_rider, sk.point_radius < 0.01)  # twigs reach 0.1 m, branch 1 m
    tree = place_nodes(sk, NodePlacement(twig_radius_cutoff=0.0, twig_length_cutoff=2.0))
    assert tree.point_rider.sum() == sk.point_count - 41  # everything but the trunk rides
    check_tree(tree)


def test_budget_is_respected_and_keeps_the_structure():
    ls = load_preset("honda_2_6a")
    sk = interpret(derive(ls), ls.turtle)
    free = place_nodes(sk, NodePlacement(twig_radius_cutoff=0.0, twig_length_cutoff=0.0))
    assert free.node_count > 1000
    for budget in (2, 10, 100, 500, 1000):
        placement = NodePlacement(node_budget=budget, twig_radius_cutoff=0.0, twig_length_cutoff=0.0)
        tree = place_nodes(sk, placement)
        assert tree.node_count <= budget
        check_tree(tree, placement)
    # a budget larger than needed changes nothing
    loose = place_nodes(sk, NodePlacement(node_budget=10**6, twig_radius_cutoff=0.0, twig_length_cutoff=0.0))
    np.testing.assert_array_equal(loose.node_point, free.node_point)


def test_budget_spends_nodes_on_the_worst_fit_first():
    sk = arc_skeleton()
    unlimited = place_nodes(sk, NodePlacement(max_segment_length=100.0, max_chord_deviation=0.001))
    limited = place_nodes(sk, NodePlacement(max_segment_length=100.0, max_chord_deviation=0.001, node_budget=9))
    assert limited.node_count == 9 < unlimited.node_count
    # with the budget spent greedily the nodes still spread along the whole arc
    s = np.concatenate(([0.0], np.cumsum(sk.segment_length[1:])))[limited.node_point]
    assert np.diff(s).max() < 2.5 * np.diff(s).min()


def test_every_preset_gives_a_valid_node_tree():
    for name in preset_names():
        ls = load_preset(name)
        sk = interpret(derive(ls), ls.turtle)
        tree = place_nodes(sk)
        assert tree.node_count >= 2, name
        check_tree(tree)


def test_placement_options_are_validated():
    for bad in (dict(max_segment_length=0), dict(max_segment_length=-1.0), dict(max_chord_deviation=math.nan),
                dict(twig_radius_cutoff=-0.1), dict(twig_length_cutoff=math.inf), dict(node_budget=1)):
        name = next(iter(bad))
        with pytest.raises(ValueError, match=name):
            NodePlacement(**bad)
    with pytest.raises(TypeError, match="node_budget"):
        NodePlacement(node_budget=10.5)
    with pytest.raises(TypeError, match="placement"):
        place_nodes(arc_skeleton(10), {"max_segment_length": 1})
    with pytest.raises(TypeError, match="skeleton"):
        place_nodes(None)
    lone = TreeSkeleton(point_position=np.zeros((1, 3)), point_parent=[-1], point_radius=[0.1],
                        point_branch=[0], point_order=[0])
    with pytest.raises(ValueError, match="no segment"):
        place_nodes(lone)


def test_round_trip_keeps_riders(tmp_path):
    tree = place_nodes(straight_with_twigs(), NodePlacement(twig_radius_cutoff=0.01))
    path = tmp_path / "t.json"
    tree.save(path)
    back = NodeTree.load(path)
    np.testing.assert_array_equal(back.point_rider, tree.point_rider)
    np.testing.assert_array_equal(back.point_node, tree.point_node)


@pytest.mark.parametrize("name", ["poplar", "broadleaf", "conifer"])
def test_node_count_falls_with_each_tolerance_on_the_real_trees(name):
    ls = load_preset(name)
    sk = interpret(derive(ls), ls.turtle)
    by_length = [place_nodes(sk, NodePlacement(max_segment_length=s)).node_count for s in (0.1, 0.3, 1.0, 3.0, 10.0)]
    by_chord = [place_nodes(sk, NodePlacement(max_chord_deviation=d)).node_count for d in (0.002, 0.01, 0.05, 0.25)]
    by_twig = [place_nodes(sk, NodePlacement(twig_radius_cutoff=r)).node_count for r in (0.0, 0.005, 0.01, 0.02, 0.05)]
    for counts in (by_length, by_chord, by_twig):
        assert all(a >= b for a, b in zip(counts, counts[1:])), counts
        assert counts[0] > 1.5 * counts[-1], counts
