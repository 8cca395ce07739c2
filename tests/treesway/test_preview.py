"""Preview pictures: skeleton following the nodes, sway direction, PNG strip and GIF read back."""

import numpy as np
import pytest
from PIL import Image

from growth.nodes import cantilever, node_tree_every_point
from growth.skeleton import TreeSkeleton
from sway.motion import Motion
from treesway.preview import (
    render_gif,
    render_preview,
    skeleton_point_position,
    sway_direction,
    write_preview,
)


def forked_tree():
    """A 2 m trunk with two side branches: 9 skeleton points, one node per point."""
    pos = [[0, 0, 0], [0, 0, 0.5], [0, 0, 1.0], [0, 0, 1.5], [0, 0, 2.0],
           [0.3, 0, 1.3], [0.6, 0, 1.6], [-0.3, 0, 1.8], [-0.6, 0, 2.1]]
    par = [-1, 0, 1, 2, 3, 2, 5, 3, 7]
    rad = [0.06, 0.05, 0.04, 0.03, 0.01, 0.02, 0.01, 0.02, 0.01]
    sk = TreeSkeleton(point_position=pos, point_parent=par, point_radius=rad,
                      point_branch=[0, 0, 0, 0, 0, 1, 1, 2, 2], point_order=[0, 0, 0, 0, 0, 1, 1, 1, 1])
    return node_tree_every_point(sk)


def sway_motion(tree, *, axis=(0.0, 1.0, 0.0), amplitude=0.1, frames=24, frame_rate=24.0):
    """Tip-heavy sinusoidal sway along ``axis``; the largest tip displacement is ``amplitude``."""
    t = np.arange(frames) / frame_rate
    z = tree.node_position[:, 2] / tree.node_position[:, 2].max()
    shape = z**2
    s = np.sin(2 * np.pi * 1.0 * t)
    s[np.argmax(np.abs(s))] = 1.0  # so the peak is reached exactly on a frame
    d = amplitude * s[:, None, None] * shape[None, :, None] * np.asarray(axis)[None, None, :]
    return Motion(node_tree=tree, frame_time=t, frame_position=tree.node_position[None] + d,
                  frame_rate=frame_rate, settings={"tree": "forked", "wind": "sine"})


def test_points_follow_rest_nodes_exactly():
    tree = forked_tree()
    np.testing.assert_allclose(skeleton_point_position(tree, tree.node_position), tree.skeleton.point_position)


def test_points_follow_a_rigid_rotation_of_the_tree():
    # Points ride on node segments; a rigid rotation about the base carries them exactly (no roll here).
    tree = cantilever(length=1.0, segment_count=4)
    a = np.radians(20.0)
    R = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
    moved = tree.node_position @ R.T
    np.testing.assert_allclose(skeleton_point_position(tree, moved), tree.skeleton.point_position @ R.T, atol=1e-12)


def test_point_position_rejects_wrong_shape():
    with pytest.raises(ValueError, match="node_position must have shape"):
        skeleton_point_position(forked_tree(), np.zeros((3, 3)))


@pytest.mark.parametrize("axis", [(1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.6, 0.8, 0.0)])
def test_sway_direction_is_the_axis_of_the_motion(axis):
    m = sway_motion(forked_tree(), axis=axis)
    h = sway_direction(m)
    assert abs(abs(h @ np.array(axis)) - 1.0) < 1e-9


def test_png_strip_and_report(tmp_path):
    m = sway_motion(forked_tree(), amplitude=0.1)
    out = tmp_path / "p.png"
    report = render_preview(m, out, moment_count=4)
    assert report.max_tip_displacement == pytest.approx(0.1, rel=1e-9)
    assert len(report.moment_time) == 4 and report.moment_time[0] == 0.0
    assert report.moment_time[-1] == pytest.approx(m.frame_time[-1])
    with Image.open(out) as im:
        assert im.format == "PNG"
        w, h = im.size
        assert 400 < w <= 1200 and 200 < h < 1200
        rgb = np.asarray(im.convert("RGB")).astype(int)
    # The wood colour (#5b3a21) is drawn as four separate trees side by side (one per moment).
    wood = (np.abs(rgb - np.array([0x5B, 0x3A, 0x21])).sum(axis=2) < 40)
    assert wood.sum() > 200
    has_wood = wood.any(axis=0).astype(int)
    runs = int(np.sum(np.diff(np.r_[0, has_wood]) == 1))
    assert runs == 4


def test_png_exaggeration_and_tip_scale_are_options(tmp_path):
    m = sway_motion(forked_tree(), amplitude=0.01)
    auto = render_preview(m, tmp_path / "a.png")
    assert auto.tip_scale > 1  # a 1 cm sway on a 2 m tree is magnified in the top view, and says so
    fixed = render_preview(m, tmp_path / "b.png", tip_scale=1.0, exaggerate=10.0)
    assert fixed.tip_scale == 1.0


def test_gif_frames_and_timing(tmp_path):
    m = sway_motion(forked_tree(), frames=30, frame_rate=10.0)
    out = tmp_path / "s.gif"
    report = render_gif(m, out, max_frames=15, height_pixels=200)
    with Image.open(out) as im:
        assert im.format == "GIF"
        assert im.n_frames == 15
        assert im.size[1] == 200
        assert im.info["duration"] == 200  # every 2nd frame of 10 fps: 0.2 s each, real time
    assert len(report.moment_time) == 15


def test_write_preview_by_suffix_and_bad_input(tmp_path):
    m = sway_motion(forked_tree())
    assert write_preview(m, tmp_path / "x.gif", max_frames=3).path.suffix == ".gif"
    with pytest.raises(ValueError, match=r"\.png or \.gif"):
        write_preview(m, tmp_path / "x.jpg")
    with pytest.raises(ValueError, match="moment_count"):
        render_preview(m, tmp_path / "y.png", moment_count=0)
    with pytest.raises(ValueError, match="exaggerate"):
        render_preview(m, tmp_path / "y.png", exaggerate=-1)
    with pytest.raises(TypeError, match="Motion"):
        render_preview(m.node_tree, tmp_path / "y.png")
    with pytest.raises(FileNotFoundError, match="does not exist"):
        render_preview(m, tmp_path / "no_such_folder" / "y.png")
    assert not (tmp_path / "y.png").exists()


def test_single_frame_motion_draws(tmp_path):
    tree = forked_tree()
    m = Motion(node_tree=tree, frame_time=[0.0], frame_position=tree.node_position[None], frame_rate=24.0)
    report = render_preview(m, tmp_path / "one.png")
    assert report.max_tip_displacement == 0.0
    assert (tmp_path / "one.png").stat().st_size > 1000


def test_absurdly_thick_branches_are_drawn_capped_and_the_picture_says_so(tmp_path):
    from treesway.preview import _radius_cap, _segments

    pos = [[0, 0, 0], [0, 0, 1.0], [0.5, 0, 1.5]]
    sk = TreeSkeleton(point_position=pos, point_parent=[-1, 0, 1], point_radius=[2.0, 1.5, 1.0],
                      point_branch=[0, 0, 0], point_order=[0, 0, 0])
    tree = node_tree_every_point(sk)
    _, radius = _segments(tree, tree.skeleton.point_position, lambda p: p[:, :2])
    assert radius.max() == pytest.approx(_radius_cap(tree)) and _radius_cap(tree) == pytest.approx(0.02 * 1.5)
    m = Motion(node_tree=tree, frame_time=[0.0, 0.1], frame_position=[tree.node_position] * 2, frame_rate=10.0)
    render_preview(m, tmp_path / "thick.png")  # draws, with the cap noted in its title
    assert (tmp_path / "thick.png").stat().st_size > 1000
