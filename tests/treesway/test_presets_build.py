"""Every built-in preset grows into a node tree that the sway model can build, gravity on.

So `treesway bake PRESET` works for every name `treesway presets` lists: each tree must carry its
own weight near its grown shape (the sag-free rest state).
"""

import numpy as np
import pytest

from growth.presets import preset_names
from sway.material import Material
from sway.model import build_model
from treesway.pipeline import grow_tree


@pytest.mark.parametrize("name", preset_names())
def test_preset_builds_a_sag_free_model(name):
    tree = grow_tree(name)
    model = build_model(tree, Material(), gravity=True)
    force = model.internal_force(model.rest_position)
    assert np.all(np.isfinite(force))
    # the grown shape is the equilibrium under gravity
    weight = float(model.node_mass.max()) * 9.81
    assert np.abs(force).max() <= 1e-6 * weight
