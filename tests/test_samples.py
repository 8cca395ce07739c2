"""Every sample runs, in a reduced fast mode, so none of them can rot.

TOML configs: `treesway bake --config samples/X.toml` with a short duration (the flag overrides the
file). Python scripts: run with TREESWAY_SAMPLE_QUICK=1, which each script reads to shorten itself.
Forest scenes (`samples/forest_*.toml`, for `treesway forest`): read and placed here (a whole forest
bake is tested on a tiny scene in tests/forest).
"""

import os
import runpy
import tomllib
from pathlib import Path

import pytest

from growth.lsystem import load_rules
from treesway.cli import EXIT_OK, main

SAMPLES = Path(__file__).resolve().parents[1] / "samples"
FORESTS = sorted(SAMPLES.glob("forest_*.toml"))
CONFIGS = sorted(set(SAMPLES.glob("*.toml")) - set(FORESTS))
SCRIPTS = sorted(SAMPLES.glob("*.py"))
RULES = sorted(SAMPLES.glob("*.rules"))


def test_there_are_samples():
    assert len(CONFIGS) >= 3 and len(SCRIPTS) >= 2 and len(RULES) >= 1


@pytest.mark.parametrize("path", RULES, ids=lambda p: p.name)
def test_rule_files_parse(path):
    rules = load_rules(path)
    assert rules.name and rules.description


@pytest.mark.parametrize("path", CONFIGS, ids=lambda p: p.name)
def test_config_bakes(path, tmp_path, monkeypatch, capsys):
    config = tomllib.loads(path.read_text(encoding="utf-8"))
    monkeypatch.chdir(tmp_path)
    code = main(["bake", "--config", str(path), "--duration", "0.2", "--quiet"])
    assert code == EXIT_OK, capsys.readouterr().err
    for key in ("output", "preview", "gif"):
        if config.get(key):
            written = tmp_path / config[key]
            assert written.is_file() and written.stat().st_size > 0, key


@pytest.mark.parametrize("path", FORESTS, ids=lambda p: p.name)
def test_forest_scene_reads_and_places(path):
    from treesway.forest.placement import place_trees
    from treesway.forest.scene import load_scene

    scene = load_scene(path)
    trees = place_trees(scene)
    assert len(trees) == scene.count and {t.species for t in trees} <= {s.name for s in scene.species}


@pytest.mark.parametrize("path", SCRIPTS, ids=lambda p: p.name)
def test_script_runs_quick(path, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("TREESWAY_SAMPLE_QUICK", "1")
    runpy.run_path(str(path), run_name="__main__")
    out = capsys.readouterr().out
    assert out.strip(), "a sample should say what it did"
    for p in tmp_path.iterdir():
        assert p.stat().st_size > 0
    if "wrote" in out:
        assert any(tmp_path.iterdir())
