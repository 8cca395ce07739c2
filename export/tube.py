"""Branch geometry at rest: branch chains, the capped tube mesh with its skin influences, leaf quads.

See :mod:`export.skinning` for how the vertices follow the joints.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from export.skinning import joint_rest_rotation, quat_between, quat_multiply, quat_rotate
from growth.nodes import NodeTree

__all__ = ["BranchChains", "branch_chains", "TubeGeometry", "tube_geometry", "LeafGeometry", "leaf_geometry"]

MIN_TUBE_RADIUS = 1e-5  # [m]; rings of zero-radius tips are opened to this so faces stay proper


@dataclass(frozen=True)
class BranchChains:
    """Branch chains of a tree (skeleton points or nodes): each starts at its parent's vertex.

    Attributes:
        vertex: shape (vertex_count,), int; the chains' vertices one after another. Each chain but
            the one from the root begins with the vertex its branch grows from.
        count: shape (chain_count,), int; vertices per chain (>= 2).
    """

    vertex: np.ndarray
    count: np.ndarray

    @property
    def start(self) -> np.ndarray:
        """Index into ``vertex`` of each chain's first vertex, shape (chain_count,)."""
        return np.concatenate([[0], np.cumsum(self.count)[:-1]]).astype(np.int64)


def branch_chains(parent: np.ndarray, branch: np.ndarray) -> BranchChains:
    """Split a parents-first tree into chains along its branches.

    A vertex continues its parent's chain when it has the parent's branch id and is the first such
    child; every other child starts a chain that begins at the parent.

    Args:
        parent: shape (n,), parents-first.
        branch: shape (n,), int; branch id of each vertex.
    """
    parent = np.asarray(parent, dtype=np.int64)
    branch = np.asarray(branch, dtype=np.int64)
    n = parent.shape[0]
    idx = np.arange(n)
    first_same = np.full(n, n, dtype=np.int64)
    same = np.zeros(n, dtype=bool)
    same[1:] = branch[1:] == branch[parent[1:]]
    np.minimum.at(first_same, parent[1:][same[1:]], idx[1:][same[1:]])
    cont = np.zeros(n, dtype=bool)
    cont[1:] = same[1:] & (first_same[parent[1:]] == idx[1:])
    start = ~cont
    # head of each vertex's chain by pointer jumping (log(depth) vector steps)
    head = np.where(start, idx, parent)
    while True:
        new = np.where(start[head], head, head[head])
        if np.array_equal(new, head):
            break
        head = new
    order = np.lexsort((idx, head))  # chains contiguous, parents-first inside each
    heads, first, own = np.unique(head[order], return_index=True, return_counts=True)
    base = parent[heads]  # -1 for the root chain
    has_base = base >= 0
    count = own + has_base
    total = int(count.sum())
    out_start = np.concatenate([[0], np.cumsum(count)[:-1]])
    vertex = np.empty(total, dtype=np.int64)
    vertex[out_start[has_base]] = base[has_base]
    own_start = out_start + has_base
    pos_in_chain = np.arange(n) - np.repeat(first, own)
    vertex[np.repeat(own_start, own) + pos_in_chain] = order
    keep = count >= 2
    if not np.all(keep):  # a lone root point makes no curve
        keep_v = np.repeat(keep, count)
        vertex, count = vertex[keep_v], count[keep]
    return BranchChains(vertex=vertex, count=count.astype(np.int64))


@dataclass(frozen=True)
class TubeGeometry:
    """The capped tube around every branch chain, at rest, with its skin influences.

    Attributes:
        point: [m], shape (v, 3); rest-pose vertices.
        face: shape (f, 3), int; triangles, outward (counter-clockwise seen from outside).
        joint_index: shape (v, 2), int; influencing joints (nodes), distinct per vertex.
        joint_weight: shape (v, 2); sorted descending, summing to 1.
        ring_point: shape (v,), int; skeleton point of each vertex's ring.
        ring_radius: [m], shape (v,); radius of each vertex's ring.
        chain_vertex_range: shape (chain_count, 2), int; first and past-last vertex of each chain's tube.
    """

    point: np.ndarray
    face: np.ndarray
    joint_index: np.ndarray
    joint_weight: np.ndarray
    ring_point: np.ndarray
    ring_radius: np.ndarray
    chain_vertex_range: np.ndarray


def tube_geometry(node_tree: NodeTree, *, sides: int = 8) -> TubeGeometry:
    """Build the rest-pose tube of a NodeTree's skeleton (one closed tube per branch chain).

    Args:
        node_tree: the tree; radii come from its skeleton (``point_radius``).
        sides: vertices per ring (>= 3).
    """
    if isinstance(sides, bool) or int(sides) != sides or sides < 3:
        raise ValueError(f"tube sides must be an integer >= 3, got {sides!r}")
    sides = int(sides)
    sk = node_tree.skeleton
    chains = branch_chains(sk.point_parent, sk.point_branch)
    ring_pt = chains.vertex  # one ring per chain vertex
    ring_count = ring_pt.shape[0]
    chain_of_ring = np.repeat(np.arange(chains.count.shape[0]), chains.count)
    start = chains.start
    first_ring = np.zeros(ring_count, dtype=bool)
    first_ring[start] = True
    last_ring = np.zeros(ring_count, dtype=bool)
    last_ring[start + chains.count - 1] = True

    pos = sk.point_position[ring_pt]
    prev_pos = np.where(first_ring[:, None], pos, sk.point_position[ring_pt[np.maximum(np.arange(ring_count) - 1, 0)]])
    nxt = np.minimum(np.arange(ring_count) + 1, ring_count - 1)
    next_pos = np.where(last_ring[:, None], pos, pos[nxt])
    d_in = _unit(pos - prev_pos)
    d_out = _unit(next_pos - pos)
    tangent = np.where(first_ring[:, None], d_out, np.where(last_ring[:, None], d_in, d_in + d_out))
    bad = np.linalg.norm(tangent, axis=1) < 1e-9
    tangent[bad] = d_in[bad]
    tangent = _unit(tangent)

    # radius: the base ring of a lateral takes the lateral's own first radius
    radius = sk.point_radius[ring_pt].copy()
    lateral_base = start[1:] if ring_pt[0] == 0 else start  # the trunk's chain comes first, from point 0
    radius[lateral_base] = sk.point_radius[ring_pt[lateral_base + 1]]
    radius = np.maximum(radius, MIN_TUBE_RADIUS)

    # ring frames: the rest joint frame of the ring's node, turned minimally onto the tangent
    joint = node_tree.point_node[ring_pt]
    q_rest = joint_rest_rotation(node_tree)[joint]
    y_axis = quat_rotate(q_rest, np.array([0.0, 1.0, 0.0]))
    q_ring = quat_multiply(quat_between(y_axis, tangent), q_rest)
    u = quat_rotate(q_ring, np.array([0.0, 0.0, 1.0]))
    v = np.cross(tangent, u)  # u x v = tangent
    angle = 2.0 * np.pi * np.arange(sides) / sides
    offset = np.cos(angle)[None, :, None] * u[:, None, :] + np.sin(angle)[None, :, None] * v[:, None, :]
    ring_vertex = pos[:, None, :] + radius[:, None, None] * offset  # (rings, sides, 3)

    # influences: rigid on the ring's segment, 50/50 at a node point that continues into another segment
    next_joint = np.where(last_ring, joint, joint[nxt])
    at_node = node_tree.node_point[joint] == ring_pt
    blend = at_node & ~last_ring & (next_joint != joint)
    pad = np.where(joint == 0, 1, 0)
    second = np.where(blend, next_joint, pad)
    w1 = np.where(blend, 0.5, 1.0)
    ring_index = np.stack([joint, second], axis=1)
    ring_weight = np.stack([w1, 1.0 - w1], axis=1)

    # vertices: ring vertices, then one cap centre at each chain end
    ring_base = np.arange(ring_count) * sides
    cap_start_v = ring_count * sides + np.arange(chains.count.shape[0]) * 2
    cap_end_v = cap_start_v + 1
    point = np.concatenate(
        [ring_vertex.reshape(-1, 3), np.stack([pos[start], pos[start + chains.count - 1]], axis=1).reshape(-1, 3)]
    )
    s = np.arange(sides)
    s1 = (s + 1) % sides
    body = np.flatnonzero(~last_ring)  # rings followed by another ring of the same chain
    a = ring_base[body][:, None]
    b = a + sides
    side_faces = np.concatenate(
        [np.stack([a + s, a + s1, b + s], axis=-1), np.stack([a + s1, b + s1, b + s], axis=-1)], axis=1
    ).reshape(-1, 3)
    fa = ring_base[start][:, None]
    start_faces = np.stack([fa + s1, fa + s, np.broadcast_to(cap_start_v[:, None], fa.shape[:1] + (sides,))], axis=-1)
    la = ring_base[start + chains.count - 1][:, None]
    end_faces = np.stack([la + s, la + s1, np.broadcast_to(cap_end_v[:, None], la.shape[:1] + (sides,))], axis=-1)
    face = np.concatenate([side_faces, start_faces.reshape(-1, 3), end_faces.reshape(-1, 3)]).astype(np.int64)

    cap_rings = np.stack([start, start + chains.count - 1], axis=1).reshape(-1)
    vert_ring = np.concatenate([np.repeat(np.arange(ring_count), sides), cap_rings])
    chain_first = ring_base[start]
    chain_range = np.stack([chain_first, chain_first + chains.count * sides], axis=1)
    return TubeGeometry(
        point=point,
        face=face,
        joint_index=ring_index[vert_ring],
        joint_weight=ring_weight[vert_ring],
        ring_point=ring_pt[vert_ring],
        ring_radius=radius[vert_ring],
        chain_vertex_range=chain_range,
    )


@dataclass(frozen=True)
class LeafGeometry:
    """One quad (a diamond of the leaf's area) per leaf, rigidly skinned to its node's joint.

    Attributes:
        point: [m], shape (4 * leaf_count, 3); rest-pose corners.
        face_vertex: shape (leaf_count, 4), int; the quads, normal along ``leaf_normal``.
        joint_index: shape (4 * leaf_count,), int; the joint (node) each corner follows.
    """

    point: np.ndarray
    face_vertex: np.ndarray
    joint_index: np.ndarray


def leaf_geometry(node_tree: NodeTree) -> LeafGeometry:
    """Leaf quads of the skeleton's leaves with area > 0 (empty arrays when there are none)."""
    sk = node_tree.skeleton
    keep = sk.leaf_area > 0
    centre = sk.leaf_position[keep]
    normal = _unit(sk.leaf_normal[keep])
    stem = centre - sk.point_position[sk.leaf_point[keep]]
    along = stem - np.sum(stem * normal, axis=1, keepdims=True) * normal
    weak = np.linalg.norm(along, axis=1) < 1e-9
    if np.any(weak):  # leaf centred on its point: any in-plane direction
        ref = np.eye(3)[np.argmin(np.abs(normal[weak]), axis=1)]
        along[weak] = np.cross(normal[weak], ref)
    along = _unit(along)
    across = np.cross(normal, along)
    half_len = np.sqrt(sk.leaf_area[keep])[:, None]  # diamond: length L = 2 sqrt(A), width L / 2
    half_wid = 0.5 * half_len
    corners = np.stack(
        [centre - half_len * along, centre - half_wid * across, centre + half_len * along, centre + half_wid * across],
        axis=1,
    )  # counter-clockwise about the normal
    m = centre.shape[0]
    return LeafGeometry(
        point=corners.reshape(-1, 3),
        face_vertex=np.arange(4 * m, dtype=np.int64).reshape(m, 4),
        joint_index=np.repeat(node_tree.point_node[sk.leaf_point[keep]], 4),
    )


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.where(n > 0, n, 1.0)

