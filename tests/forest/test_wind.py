"""One wind for the whole scene: trees downwind see the same gust later by distance / mean speed."""

import math
import pickle
from pathlib import Path

import numpy as np
import pytest

from sway.wind import WindGust, WindTurbulent
from treesway.config import WindSettings
from treesway.forest.wind import WindAtTree, scene_wind, tree_wind
from treesway.pipeline import grow_tree, simulate_tree

SAPLING = str(Path(__file__).resolve().parents[2] / "samples" / "sapling.rules")
FRAME_RATE = 24.0


def test_turbulent_field_is_shared_and_carried_downwind():
    wind = scene_wind(WindSettings(kind="turbulent", options={"mean_speed": 8.0, "direction": 30.0, "seed": 4}))
    assert isinstance(wind, WindTurbulent)
    d = np.array(wind.direction)
    a = tree_wind(wind, (5.0, -2.0, 0.0))
    b = tree_wind(wind, np.array([5.0, -2.0, 0.0]) + 20.0 * d)  # 20 m downwind
    local = np.array([[0.0, 0.0, 1.0], [0.3, -0.2, 1.8]])
    delay = 20.0 / 8.0
    for t in (1.2, 2.0, 3.7):  # after the 1 s ramp: the frozen field is carried at the mean speed
        np.testing.assert_allclose(b.velocity(t + delay, local), a.velocity(t, local), rtol=1e-10, atol=1e-10)
    assert not np.allclose(b.velocity(2.0, local), a.velocity(2.0, local))  # not the same wind at once
    # the tree's frame: a tree turned by yaw feels the same air, turned back into its own frame
    yaw = 0.7
    c, s = math.cos(yaw), math.sin(yaw)
    r = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    turned = tree_wind(wind, (5.0, -2.0, 0.0), yaw=yaw)
    np.testing.assert_allclose(turned.velocity(2.0, local) @ r.T, wind.velocity(2.0, local @ r.T + [5.0, -2.0, 0.0]),
                               rtol=1e-12, atol=1e-12)
    # it pickles (Dask ships it to workers) and records where it stands (the settings hash)
    back = pickle.loads(pickle.dumps(turned))
    np.testing.assert_array_equal(back.velocity(2.0, local), turned.velocity(2.0, local))
    assert back.to_dict() == turned.to_dict() and turned.to_dict() != a.to_dict()
    assert turned.to_dict()["scene"] == wind.to_dict() and "yaw 40.11 deg" in turned.describe()
    with pytest.raises(TypeError, match="scene wind settings"):
        scene_wind("gust")
    with pytest.raises(ValueError, match="position"):
        WindAtTree(wind, (0.0, math.nan, 0.0))


def test_two_trees_20_m_apart_downwind_see_the_gust_delayed_by_distance_over_speed():
    speed = 8.0
    wind = scene_wind(WindSettings(kind="gust", options={"speed": speed, "start": 0.2, "ramp": 0.3}))
    assert isinstance(wind, WindGust) and wind.front_speed == speed  # the front travels with the air
    tree = grow_tree(SAPLING)
    delay = 20.0 / speed  # 2.5 s = 60 frames
    runs = []
    for x in (0.0, 20.0):
        m = simulate_tree(tree, wind=tree_wind(wind, (x, 3.0, 0.0)), integrator="modal", duration=4.0,
                          frame_rate=FRAME_RATE)
        assert m.ok, m.message
        runs.append(np.linalg.norm(m.displacement()[:, tree.tip_nodes], axis=2).mean(axis=1))
    up, down = runs
    assert up.max() > 0.005
    # the gust reaches the downwind tree later: lag of the best match of the two records
    lags = np.arange(0, 80)
    n = up.size
    score = [np.mean((down[k:] - up[: n - k]) ** 2) if k < n - 10 else np.inf for k in lags]
    lag = int(lags[int(np.argmin(score))])
    assert abs(lag / FRAME_RATE - delay) <= 1.0 / FRAME_RATE, (lag, delay * FRAME_RATE)
    onset = [int(np.argmax(r > 0.05 * up.max())) for r in runs]
    assert abs((onset[1] - onset[0]) / FRAME_RATE - delay) <= 1.0 / FRAME_RATE
