"""The forest scene file: its keys and defaults, and errors that name the file, line, column and key."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from tests.forest.conftest import SCENE_TEXT, TWIG, write_scene
from treesway.config import ConfigError
from treesway.forest.scene import load_scene

ROOT = Path(__file__).resolve().parents[2]


def test_sample_scene_reads():
    scene = load_scene(ROOT / "samples" / "forest_small.toml")
    assert scene.count == 20 and scene.seed == 13
    assert scene.species[0].name == "sapling" and Path(scene.species[0].source).is_file()
    assert scene.camera.vertical_fov == 40.0  # degrees in the file, kept as written
    assert scene.camera.width == 1280 and scene.camera.height == 720
    assert scene.wind.kind == "turbulent" and scene.wind.options["speed"] == 8.0
    assert scene.pixel_tolerance == 0.5 and scene.duration == 0.5 and scene.frame_rate == 12.0


def test_density_gives_the_count_and_defaults(tmp_path):
    text = SCENE_TEXT.replace("count = 20\n", "density = 0.05\n").replace("prototype-count = 2\n", "")
    scene = load_scene(write_scene(tmp_path, text))
    assert scene.count == round(0.05 * 8.0 * 160.0) == 64
    assert scene.density == 0.05 and scene.prototype_count == 3 and scene.pixel_tolerance == 0.5
    assert scene.ground.kind == "flat" and scene.ground.height == 0.0


def test_rule_file_relative_to_the_scene(tmp_path):
    (tmp_path / "rules").mkdir()
    (tmp_path / "rules" / "t.rules").write_text(TWIG.read_text())
    scene = load_scene(write_scene(tmp_path, SCENE_TEXT.replace('"{twig}"', '"rules/t.rules"')))
    assert Path(scene.species[0].source) == tmp_path / "rules" / "t.rules"
    assert scene.species[0].name == "t"


def _error(tmp_path, old: str, new: str) -> ConfigError:
    path = write_scene(tmp_path, SCENE_TEXT.replace(old, new))
    with pytest.raises(ConfigError) as info:
        load_scene(path)
    return info.value


def _line_of(tmp_path, needle: str) -> int:
    lines = (tmp_path / "scene.toml").read_text().splitlines()
    return next(i for i, line in enumerate(lines, start=1) if needle in line)


def test_unknown_top_level_key_is_placed(tmp_path):
    err = _error(tmp_path, "seed = 2\n", "seed = 2\ncuont = 3\n")
    assert err.source.endswith("scene.toml")
    assert err.line == _line_of(tmp_path, "cuont") and err.column == 1
    assert "'cuont'" in str(err) and "count" in str(err)


def test_bad_value_in_a_table_names_key_line_and_column(tmp_path):
    err = _error(tmp_path, "vertical-fov = 40.0", "vertical-fov = 190.0")
    assert err.line == _line_of(tmp_path, "vertical-fov") and err.column == 1
    assert "[camera] vertical-fov" in str(err) and "190" in str(err)
    err = _error(tmp_path, "width = 960", "width = 6.5")
    assert err.line == _line_of(tmp_path, "width") and "integer" in str(err)


def test_second_species_error_points_at_its_table(tmp_path):
    text = SCENE_TEXT + '\n[[species]]\ntree = "no_such_preset"\n'
    path = write_scene(tmp_path, text)
    with pytest.raises(ConfigError) as info:
        load_scene(path)
    lines = path.read_text().splitlines()
    want = max(i for i, line in enumerate(lines, start=1) if line.startswith("tree ="))
    assert info.value.line == want and "#2" in str(info.value) and "no_such_preset" in str(info.value)


def test_missing_rule_file_and_weights(tmp_path):
    err = _error(tmp_path, '"{twig}"', '"missing.rules"')
    assert "file not found" in str(err) and err.line == _line_of(tmp_path, "missing.rules")
    err = _error(tmp_path, "weight = 1.0", "weight = -1.0")
    assert "weight" in str(err) and err.line == _line_of(tmp_path, "weight")


def test_wind_checked_as_a_bake_is(tmp_path):
    err = _error(tmp_path, "intensity = 0.25", "intensity = 0.25\ngustiness = 2.0")
    assert "gustiness" in str(err) and err.line == _line_of(tmp_path, "gustiness")


def test_count_or_density_not_both_nor_neither(tmp_path):
    err = _error(tmp_path, "count = 20\n", "count = 20\ndensity = 0.1\n")
    assert "not both" in str(err) and err.line == _line_of(tmp_path, "density")
    err = _error(tmp_path, "count = 20\n", "")
    assert "count" in str(err) and "density" in str(err)


def test_bake_table_takes_bake_keys_but_not_the_scenes(tmp_path):
    scene = load_scene(write_scene(tmp_path, SCENE_TEXT + '\n[bake]\nintegrator = "modal"\nmesh-sides = 5\n'))
    assert scene.bake.integrator == "modal" and scene.bake.mesh_sides == 5
    err = _error(tmp_path, "intensity = 0.25\n", 'intensity = 0.25\n\n[bake]\nduration = 3.0\n')
    assert "[bake] duration" in str(err) and err.line == _line_of(tmp_path, "duration = 3.0")
    err = _error(tmp_path, "intensity = 0.25\n", 'intensity = 0.25\n\n[bake]\nup-axis = "Y"\n')
    assert "Z-up" in str(err) and err.line == _line_of(tmp_path, "up-axis")
    err = _error(tmp_path, "intensity = 0.25\n", 'intensity = 0.25\n\n[bake]\nmesh-sides = 2\n')
    assert "mesh-sides" in str(err) and err.line == _line_of(tmp_path, "mesh-sides")


def test_height_map_must_cover_the_area(tmp_path):
    from PIL import Image

    Image.new("L", (8, 8), 128).save(tmp_path / "h.png")
    text = SCENE_TEXT + '\n[ground]\nkind = "heightmap"\nimage = "h.png"\nsize = [10.0, 10.0]\n'
    err = _error(tmp_path, SCENE_TEXT, text)
    assert "beyond the height map" in str(err) and err.line == _line_of(tmp_path, "area")
    scene = load_scene(write_scene(tmp_path, text.replace("size = [10.0, 10.0]", "size = [30.0, 330.0]")))
    assert scene.ground.kind == "heightmap" and math.isclose(scene.ground.size[1], 330.0)


def test_bad_toml_is_placed(tmp_path):
    err = _error(tmp_path, "seed = 2", "seed = = 2")
    assert err.line == _line_of(tmp_path, "seed = = 2") and "not valid TOML" in str(err)
