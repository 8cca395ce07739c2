"""A tiny 20-tree forest scene for the forest tests (a handful of nodes per tree, 0.5 s at 12 fps).

The trees stand in a strip running away from the camera (1 to 160 m), so the level of detail gives
every kind of layer: a simulated tree near the camera, still trees, and prototype instances far off.
"""

from __future__ import annotations

from pathlib import Path

import pytest

DATA = Path(__file__).parent / "data"
TWIG = DATA / "twig.rules"

SCENE_TEXT = """\
name = "test_forest"
seed = 2
count = 20
area = [8.0, 160.0]
center = [0.0, 81.0]
duration = 0.5
frame-rate = 12.0
prototype-count = 2

[[species]]
tree = "{twig}"
weight = 1.0
spacing = 1.2

[camera]
position = [0.0, 0.0, 1.5]
target = [0.0, 100.0, 1.0]
vertical-fov = 40.0
width = 960
height = 540

[wind]
kind = "turbulent"
speed = 8.0
intensity = 0.25
"""


def write_scene(folder: Path, text: str | None = None, **fmt) -> Path:
    path = folder / "scene.toml"
    path.write_text((text or SCENE_TEXT).format(twig=TWIG.as_posix(), **fmt), encoding="utf-8")
    return path


@pytest.fixture
def scene_file(tmp_path) -> Path:
    return write_scene(tmp_path)
