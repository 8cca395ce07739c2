"""export.mesh and export.tube: closed tubes per branch, posed like the USD skin, written by suffix."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from export.mesh import tube_mesh, write_mesh
from export.tube import branch_chains, tube_geometry
from growth.nodes import cantilever


def test_branch_chains_start_at_their_parent(skeleton):
    chains = branch_chains(skeleton.point_parent, skeleton.point_branch)
    assert chains.count.tolist() == [6, 5, 4, 3]  # trunk; laterals and the fork with their base point
    assert chains.vertex[:6].tolist() == [0, 1, 2, 3, 4, 5]
    assert sorted(set(chains.vertex.tolist())) == list(range(skeleton.point_count))
    for s, c in zip(chains.start[1:], chains.count[1:]):
        v = chains.vertex[s : s + c]
        assert np.all(skeleton.point_parent[v[1:]] == v[:-1])
        assert skeleton.point_branch[v[0]] != skeleton.point_branch[v[1]]


def test_tube_is_watertight_per_branch_with_outward_faces(dense_tree):
    mesh = tube_mesh(dense_tree)
    bodies = mesh.split(only_watertight=False)
    chains = branch_chains(dense_tree.skeleton.point_parent, dense_tree.skeleton.point_branch)
    assert len(bodies) == chains.count.size
    for body in bodies:
        assert body.is_watertight and body.is_winding_consistent
        assert body.volume > 0  # outward normals
    assert mesh.is_watertight
    geo = tube_geometry(dense_tree)
    assert geo.joint_index.shape == (mesh.vertices.shape[0], 2)


def test_cantilever_tube_volume_is_a_prism():
    rod = cantilever(length=2.0, radius=0.05, segment_count=4)
    mesh = tube_mesh(rod, sides=16)
    prism = 0.5 * 16 * np.sin(2 * np.pi / 16) * 0.05**2 * 2.0
    assert mesh.volume == pytest.approx(prism, rel=1e-9)
    assert mesh.bounds[1][2] == pytest.approx(2.0)


def test_posed_tube_follows_the_nodes(coarse_motion):
    tree = coarse_motion.node_tree
    k = 7
    x = coarse_motion.frame_position[k]
    posed = tube_mesh(tree, x)
    rest = tube_mesh(tree)
    assert posed.faces.shape == rest.faces.shape and posed.is_watertight
    geo = tube_geometry(tree)
    # each vertex keeps its distance from its (first) joint when rigidly skinned
    rigid = geo.joint_weight[:, 0] == 1.0
    j = geo.joint_index[rigid, 0]
    assert np.allclose(
        np.linalg.norm(posed.vertices[rigid] - x[j], axis=1),
        np.linalg.norm(rest.vertices[rigid] - tree.node_position[j], axis=1),
    )
    assert np.abs(posed.vertices - rest.vertices).max() > 1e-2
    with pytest.raises(ValueError, match="node_position"):
        tube_mesh(tree, x[:-1])


@pytest.mark.parametrize("suffix", [".glb", ".obj", ".ply"])
def test_write_mesh_round_trip(suffix, coarse_motion, tmp_path):
    tree = coarse_motion.node_tree
    path = tmp_path / f"tree{suffix}"
    write_mesh(path, tree, motion=coarse_motion, frame=3)
    loaded = trimesh.load(str(path), force="mesh", process=False)
    expected = tube_mesh(tree, coarse_motion.frame_position[3])
    if suffix == ".glb":  # glTF is Y-up
        expected.vertices = expected.vertices[:, [0, 2, 1]] * [1, 1, -1]
    assert loaded.faces.shape[0] == expected.faces.shape[0]
    assert np.allclose(loaded.bounds, expected.bounds, atol=1e-5)
    assert [p.name for p in tmp_path.iterdir()] == [path.name]


def test_write_mesh_errors_leave_existing_file(coarse_motion, tmp_path, monkeypatch):
    tree = coarse_motion.node_tree
    existing = tmp_path / "tree.obj"
    existing.write_text("keep me")
    with pytest.raises(ValueError, match=r"\.glb, \.obj, \.ply"):
        write_mesh(tmp_path / "tree.stl", tree)
    with pytest.raises(OSError, match="does not exist"):
        write_mesh(tmp_path / "nope" / "tree.obj", tree)
    with pytest.raises(ValueError, match="needs a motion"):
        write_mesh(existing, tree, frame=2)
    with pytest.raises(ValueError, match="out of range"):
        write_mesh(existing, tree, motion=coarse_motion, frame=coarse_motion.frame_count)

    def broken(self, file_obj=None, file_type=None, **kw):
        with open(file_obj, "w") as fh:
            fh.write("half")
        raise OSError("disk full")

    monkeypatch.setattr(trimesh.Trimesh, "export", broken)
    with pytest.raises(OSError, match="disk full"):
        write_mesh(existing, tree)
    assert existing.read_text() == "keep me"
    assert [p.name for p in tmp_path.iterdir()] == ["tree.obj"]


def test_ring_radii_come_from_the_skeleton(dense_tree):
    sk = dense_tree.skeleton
    geo = tube_geometry(dense_tree, sides=6)
    chains = branch_chains(sk.point_parent, sk.point_branch)
    first_vertex = geo.chain_vertex_range[:, 0]
    assert geo.ring_radius[first_vertex[0]] == sk.point_radius[0]  # the trunk starts at the root's radius
    # a lateral's base ring (on its parent's point) takes the lateral's own first radius
    assert np.allclose(geo.ring_radius[first_vertex[1:]], sk.point_radius[chains.vertex[chains.start[1:] + 1]])
    ring_vertices = geo.ring_point.shape[0] - 2 * chains.count.size
    inner = np.setdiff1d(np.arange(chains.vertex.size), chains.start)
    assert np.allclose(geo.ring_radius[inner * 6], sk.point_radius[chains.vertex[inner]])
    # distance of each ring vertex from its ring's point is the ring radius
    d = np.linalg.norm(geo.point[:ring_vertices] - sk.point_position[geo.ring_point[:ring_vertices]], axis=1)
    assert np.allclose(d, geo.ring_radius[:ring_vertices])
