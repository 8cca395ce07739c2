"""`treesway forest`: help, a synchronous run, a re-run that bakes nothing, failures -> exit 1 naming the trees."""

from __future__ import annotations

import pytest

from tests.forest.conftest import write_scene
from treesway.cli import EXIT_FAILED, EXIT_OK, EXIT_USAGE, main


def run(capsys, *args):
    code = main(list(args))
    out, err = capsys.readouterr()
    return code, out, err


def test_help(capsys):
    code, out, _ = run(capsys, "forest", "--help")
    assert code == EXIT_OK
    for text in ("usage: treesway forest", "SCENE-TOML", "--scheduler", "--workers", "--synchronous", "--processes",
                 "--retries", "Exit status"):
        assert text in out
    code, out, _ = run(capsys, "--help")
    assert "forest" in out


def test_usage_errors(capsys, tmp_path):
    scene = write_scene(tmp_path)
    code, _, err = run(capsys, "forest", str(scene), "-o", str(tmp_path / "f.usdz"), "--synchronous")
    assert code == EXIT_USAGE and ".usda or .usdc" in err
    code, _, err = run(capsys, "forest", str(scene), "--synchronous", "--workers", "2")
    assert code == EXIT_USAGE and "--synchronous" in err
    (tmp_path / "bad.toml").write_text("count = 3\nseed = -1\n")
    code, _, err = run(capsys, "forest", str(tmp_path / "bad.toml"), "--synchronous")
    assert code == EXIT_USAGE and "bad.toml:2:1" in err and "seed" in err


def test_bake_rerun_and_failures(capsys, tmp_path, monkeypatch):
    scene = write_scene(tmp_path)
    out = tmp_path / "forest.usda"
    text = scene.read_text().replace("count = 20", "count = 4")
    scene.write_text(text)
    code, stdout, err = run(capsys, "forest", str(scene), "-o", str(out), "--synchronous")
    assert code == EXIT_OK, err
    assert "4 trees of 1 species" in stdout and "baked on synchronous" in stdout and out.is_file()
    code, stdout, err = run(capsys, "forest", str(scene), "-o", str(out), "--synchronous", "-q")
    assert code == EXIT_OK and stdout == ""
    code, stdout, err = run(capsys, "forest", str(scene), "-o", str(out), "--synchronous")
    assert "0 baked" in stdout and "already there" in stdout

    import treesway.forest.bake as forest_bake
    from treesway.forest.scene import load_scene

    _, _, tasks, _ = forest_bake.plan_tasks(load_scene(scene), out)
    victim = tasks[0]
    real = forest_bake.bake_layer

    def broken(task):
        if task.name == victim.name:
            raise ValueError(f"no wood for {task.name}")
        return real(task)

    monkeypatch.setattr(forest_bake, "bake_layer", broken)
    for p in (tmp_path / "forest_trees").glob("*.usdc"):
        p.unlink()
    code, stdout, err = run(capsys, "forest", str(scene), "-o", str(out), "--synchronous", "--retries", "0")
    assert code == EXIT_FAILED
    assert "failed:" in err and f"no wood for {victim.name}" in err and "the stage holds the rest" in err
    assert f"(index {victim.index})" in err
    assert out.is_file()
