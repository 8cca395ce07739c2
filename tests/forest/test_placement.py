"""Placement: reproducible, spaced by species size (Poisson disc), species by weight, on flat or mapped ground."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from tests.forest.conftest import SCENE_TEXT, write_scene
from treesway.forest.placement import PlacementError, ground_height, place_trees
from treesway.forest.scene import load_scene


def _positions(trees):
    return np.array([t.position for t in trees])


def test_same_seed_same_trees_other_seed_others(scene_file):
    scene = load_scene(scene_file)
    a, b = place_trees(scene), place_trees(scene)
    assert [t.to_dict() for t in a] == [t.to_dict() for t in b]
    c = place_trees(dataclasses.replace(scene, seed=scene.seed + 1))
    assert not np.allclose(_positions(a), _positions(c))
    assert len({t.growth_seed for t in a}) == len(a)  # each tree its own growth seed
    assert [t.index for t in a] == list(range(20))


def test_spacing_by_species_size_and_inside_the_area(tmp_path):
    text = SCENE_TEXT + '\n[[species]]\ntree = "{twig}"\nname = "big"\nweight = 1.0\nspacing = 3.0\n'
    scene = load_scene(write_scene(tmp_path, text.replace("count = 20", "count = 30")))
    trees = place_trees(scene)
    p = _positions(trees)
    spacing = np.array([t.spacing for t in trees])
    assert set(spacing) == {1.2, 3.0}
    d = np.linalg.norm(p[:, None, :2] - p[None, :, :2], axis=-1)
    need = 0.5 * (spacing[:, None] + spacing[None, :])
    off = ~np.eye(len(p), dtype=bool)
    assert np.all(d[off] >= need[off] - 1e-12)
    assert np.all(np.abs(p[:, 0]) <= 4.0) and np.all(np.abs(p[:, 1] - 81.0) <= 80.0) and np.all(p[:, 2] == 0.0)
    assert {t.species for t in trees} == {"twig", "big"}


def test_species_share_follows_the_weights(tmp_path):
    text = (SCENE_TEXT.replace("count = 20", "count = 400").replace("area = [8.0, 160.0]", "area = [80.0, 80.0]")
            + '\n[[species]]\ntree = "{twig}"\nname = "rare"\nweight = 0.25\nspacing = 1.2\n')
    trees = place_trees(load_scene(write_scene(tmp_path, text)))
    rare = sum(t.species == "rare" for t in trees) / len(trees)
    assert abs(rare - 0.2) < 0.06  # 1 : 4 by weight


def test_a_full_area_says_how_many_fit(tmp_path):
    scene = load_scene(write_scene(tmp_path, SCENE_TEXT.replace("count = 20", "count = 1500")))
    with pytest.raises(PlacementError, match=r"placed \d+ of 1500 trees"):
        place_trees(scene)


def test_height_map_ground(tmp_path):
    from PIL import Image

    # a ramp along x: column c has grey value 10 c (0 .. 250), row 0 = +y edge
    ramp = np.tile((np.arange(26) * 10).astype(np.uint8), (16, 1))
    Image.fromarray(ramp, mode="L").save(tmp_path / "ramp.png")
    text = SCENE_TEXT + '\n[ground]\nkind = "heightmap"\nimage = "ramp.png"\nsize = [26.0, 16.0]\nheight-range = [1.0, 6.1]\n'
    text = text.replace("area = [8.0, 160.0]", "area = [20.0, 12.0]").replace("center = [0.0, 81.0]", "center = [0.0, 0.0]")
    scene = load_scene(write_scene(tmp_path, text))
    # pixel centre of column c is at x = -13 + c + 0.5: height 1 + 5.1 * (10 c / 255)
    x = np.array([-12.5, 0.5, 3.25])
    c = x + 13.0 - 0.5
    want = 1.0 + 5.1 * (10.0 * c / 255.0)
    got = ground_height(scene.ground, np.stack([x, np.zeros(3)], axis=1))
    assert np.allclose(got, want)
    trees = place_trees(scene)
    p = _positions(trees)
    assert np.allclose(p[:, 2], ground_height(scene.ground, p[:, :2]))
    assert p[:, 2].min() > 1.0 and p[:, 2].max() < 6.1
