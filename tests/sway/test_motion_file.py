"""Motion container: validation and the .npz round trip."""

import numpy as np
import pytest

from growth.nodes import cantilever
from sway.motion import Motion, SwayDivergedError, SwayStatus


def make_motion(tree, frames=3):
    pos = np.repeat(tree.node_position[None], frames, axis=0).copy()
    pos[:, -1, 0] += np.arange(frames) * 0.01
    return Motion(node_tree=tree, frame_time=np.arange(frames) / 24.0, frame_position=pos, frame_rate=24.0,
                  settings={"integrator": "test"})


def test_round_trip(tmp_path):
    tree = cantilever(segment_count=3)
    m = make_motion(tree)
    m.save(tmp_path / "m.npz")
    back = Motion.load(tmp_path / "m.npz")
    np.testing.assert_array_equal(back.frame_position, m.frame_position)
    assert back.settings == {"integrator": "test"} and back.ok


def test_nan_never_reaches_a_motion():
    tree = cantilever(segment_count=3)
    pos = np.repeat(tree.node_position[None], 2, axis=0).copy()
    pos[1, 2, 1] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        Motion(node_tree=tree, frame_time=[0, 1], frame_position=pos, frame_rate=1.0)


def test_raise_for_status():
    tree = cantilever(segment_count=3)
    m = Motion(node_tree=tree, frame_time=[0.0], frame_position=tree.node_position[None], frame_rate=1.0,
               status=SwayStatus.DIVERGED, message="diverged at t=0.1 s at node 2; try a smaller step")
    with pytest.raises(SwayDivergedError, match="node 2"):
        m.raise_for_status()


def test_load_rejects_other_files(tmp_path):
    p = tmp_path / "x.npz"
    np.savez(p, a=np.zeros(2))
    with pytest.raises(ValueError, match="not a treesway motion"):
        Motion.load(p)
