"""Branch interference: capsules of the node segments, crossing detection, the per-frame report.

Every node segment ``parent(n) -> n`` is a *capsule*: its axis runs between the two nodes, its
radius goes linearly from the segment's base radius to the node's radius (a lateral's first
segment takes the lateral's own radius at both ends, as in the model's stiffness). Two capsules
*cross* when their depth ``d = r_i(s) + r_j(t) - |P_i(s) - Q_j(t)|`` at the closest points of
their axes is positive.

Left out (they touch at rest by construction): pairs that share a node (parent and child, siblings
at a fork) and every pair whose depth in the rest shape is above ``-rest_clearance (r_i + r_j)``
(by default: closer than their radii), found once from the rest positions.

Detection: a bounding-volume hierarchy built once over the rest shape (median split on the longest
axis) and refitted at every call, queried once per capsule (``O(N log N)`` for well-separated
branches), then the exact segment-segment closest points (parallel and point-like segments
handled). The kernels are compiled with numba (``sway.forces.contact_kernels``, imported on first use);
:func:`crossings_brute_force` is the all-pairs numpy oracle the tests compare them with.

The report (:class:`CrossingReport`) is what :func:`sway.integrate.simulate` records on the Motion
at every frame; :func:`crossing_summary` is the one line ``treesway bake`` prints.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from growth.nodes import NodeTree

__all__ = [
    "BranchCapsules",
    "Crossings",
    "CrossingDetector",
    "CrossingReport",
    "crossings_brute_force",
    "crossing_summary",
    "node_name",
]


def node_name(node: int, node_count: int) -> str:
    """The joint name of a node as the USD skeleton writes it (``n0412``)."""
    width = max(4, len(str(max(int(node_count) - 1, 0))))
    return f"n{int(node):0{width}d}"


def _capsule_base_radius(tree: NodeTree) -> np.ndarray:
    """Radius at the parent end of each node's segment (N,): the parent node's radius along a
    branch, the node's own where a segment starts a new branch (the mother branch is thicker)."""
    parent = tree.node_parent
    r = tree.node_radius
    branch = tree.skeleton.point_branch[tree.node_point]
    out = np.zeros(tree.node_count)
    starts = branch[1:] != branch[parent[1:]]
    out[1:] = np.where(starts, r[1:], r[parent[1:]])
    return out


@dataclass(frozen=True, eq=False)
class Crossings:
    """Capsule pairs found by one detection, sorted by (capsule_a, capsule_b).

    Attributes:
        capsule_a, capsule_b: (K,) int capsule indices, ``capsule_a < capsule_b``.
        node_a, node_b: (K,) int; the node each capsule's segment ends at (its name).
        param_a, param_b: (K,) axis parameters in [0, 1] of the closest points.
        depth: [m], (K,) ``r_a + r_b - distance`` (positive: interpenetrating; a detection with a
            margin also returns near pairs with ``depth > -margin``).
        radius_a, radius_b: [m], (K,) capsule radii at the closest points.
    """

    capsule_a: np.ndarray
    capsule_b: np.ndarray
    node_a: np.ndarray
    node_b: np.ndarray
    param_a: np.ndarray
    param_b: np.ndarray
    depth: np.ndarray
    radius_a: np.ndarray
    radius_b: np.ndarray

    @property
    def count(self) -> int:
        return int(self.depth.shape[0])

    def penetrating(self) -> "Crossings":
        """Only the pairs with depth > 0."""
        keep = self.depth > 0.0
        return Crossings(*(getattr(self, f)[keep] for f in self.__dataclass_fields__))

    @property
    def relative_depth(self) -> np.ndarray:
        """depth / the thinner radius at the contact, (K,)."""
        return self.depth / np.minimum(self.radius_a, self.radius_b)


class BranchCapsules:
    """The capsules of a NodeTree's wood and the pairs left out because they touch at rest.

    Args:
        tree: the NodeTree.
        rest_position: [m], (N, 3) the rest shape the exclusions are found in (default the grown
            positions ``tree.node_position``, which the sag-free model keeps as its equilibrium).
        rest_clearance: pairs whose rest depth is above ``-rest_clearance (r_a + r_b)`` are left out
            (>= 0; 0: exactly those closer than their radii).

    Attributes:
        capsule_count: S = node_count - 1.
        capsule_node: (S,) the node each capsule ends at (capsule i is the segment of node i + 1).
        capsule_start, capsule_end: (S,) the capsule's end nodes (parent, node).
        radius_start, radius_end: [m], (S,) radii at those ends.
        excluded_pairs: (E, 2) int, rest-touching pairs (a < b) other than those sharing a node.
    """

    def __init__(self, tree: NodeTree, *, rest_position: np.ndarray | None = None,
                 rest_clearance: float = 0.0) -> None:
        if not isinstance(tree, NodeTree):
            raise TypeError(f"BranchCapsules: tree must be a growth.nodes.NodeTree, got {type(tree).__name__}")
        if isinstance(rest_clearance, bool) or not isinstance(rest_clearance, (int, float)) or not (
                math.isfinite(rest_clearance) and rest_clearance >= 0):
            raise ValueError(f"BranchCapsules: rest_clearance must be a finite number >= 0, got {rest_clearance!r}")
        n = tree.node_count
        self.node_tree = tree
        self.node_count = n
        self.rest_clearance = float(rest_clearance)
        self.capsule_node = np.arange(1, n, dtype=np.int64)
        self.capsule_start = np.ascontiguousarray(tree.node_parent[1:], dtype=np.int64)
        self.capsule_end = self.capsule_node.copy()
        self.radius_start = np.ascontiguousarray(_capsule_base_radius(tree)[1:])
        self.radius_end = np.ascontiguousarray(tree.node_radius[1:], dtype=np.float64)
        self.radius_max = np.maximum(self.radius_start, self.radius_end)
        rest = tree.node_position if rest_position is None else np.asarray(rest_position, dtype=np.float64)
        if rest.shape != (n, 3) or not np.all(np.isfinite(rest)):
            raise ValueError(f"BranchCapsules: rest_position must be finite with shape ({n}, 3), got {rest.shape}")
        self.rest_position = np.array(rest)
        for arr in (self.capsule_node, self.capsule_start, self.capsule_end, self.radius_start, self.radius_end,
                    self.radius_max, self.rest_position):
            arr.setflags(write=False)
        self._set_exclusions(np.zeros((0, 2), dtype=np.int64))
        # the rest-touching pairs: one detection at rest with the clearance as margin, nothing excluded yet
        found = CrossingDetector(self).detect(self.rest_position, margin_relative=self.rest_clearance)
        pairs = np.stack([found.capsule_a, found.capsule_b], axis=1) if found.count else np.zeros((0, 2), np.int64)
        self._set_exclusions(pairs)

    @property
    def capsule_count(self) -> int:
        return int(self.capsule_node.shape[0])

    def _set_exclusions(self, pairs: np.ndarray) -> None:
        pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
        s = self.capsule_count
        both = np.concatenate([pairs, pairs[:, ::-1]], axis=0)
        order = np.lexsort((both[:, 1], both[:, 0]))
        both = both[order]
        self.excluded_pairs = pairs.copy()
        self.excluded_pairs.setflags(write=False)
        self._excl_ptr = np.searchsorted(both[:, 0], np.arange(s + 1)).astype(np.int64)
        self._excl_idx = np.ascontiguousarray(both[:, 1])

    def shares_node(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """True for capsule pairs that share an end node (parent/child, siblings), (K,)."""
        sa, ea, sb, eb = self.capsule_start[a], self.capsule_end[a], self.capsule_start[b], self.capsule_end[b]
        return (sa == sb) | (sa == eb) | (ea == sb) | (ea == eb)


class CrossingDetector:
    """Finds crossing capsule pairs at given node positions (BVH broad phase, exact narrow phase).

    The hierarchy is built once from the rest shape and refitted at every :meth:`detect`; the work
    arrays belong to this detector (two detectors on one set of capsules never share them).
    """

    def __init__(self, capsules: BranchCapsules) -> None:
        from sway.forces import contact_kernels as kern

        self._kern = kern
        self.capsules = capsules
        c = capsules
        rest = c.rest_position
        centroid = 0.5 * (rest[c.capsule_start] + rest[c.capsule_end])
        (self._order, self._lo, self._hi, self._left, self._right) = kern.build_bvh(
            np.ascontiguousarray(centroid), kern.LEAF_SIZE)
        order = self._order
        # capsule data in the hierarchy's order: a leaf's capsules lie side by side in memory
        self._sa = np.ascontiguousarray(c.capsule_start[order])
        self._sb = np.ascontiguousarray(c.capsule_end[order])
        self._ra = np.ascontiguousarray(c.radius_start[order])
        self._rb = np.ascontiguousarray(c.radius_end[order])
        self._rmax = np.ascontiguousarray(c.radius_max[order])
        self._seg_box = np.empty((c.capsule_count, 6))
        self._node_box = np.empty((self._lo.shape[0], 6))
        self._inflate_key = None
        self._inflate = None
        self._capacity = 64
        self._alloc(self._capacity)
        empty_i = np.zeros(0, np.int64)
        self._empty = _crossings(c, empty_i, empty_i, np.zeros(0), np.zeros(0), np.zeros(0))

    def _alloc(self, cap: int) -> None:
        self._out_i = np.empty(cap, np.int64)
        self._out_j = np.empty(cap, np.int64)
        self._out_s = np.empty(cap)
        self._out_t = np.empty(cap)
        self._out_d = np.empty(cap)

    def detect(self, position: np.ndarray, *, margin: float = 0.0, margin_relative: float = 0.0) -> Crossings:
        """Capsule pairs with ``depth > -(margin + margin_relative (r_a + r_b))`` at ``position``.

        Args:
            position: [m], (N, 3) node positions.
            margin: [m], >= 0; also report pairs this close to touching.
            margin_relative: >= 0; likewise, relative to the two radii.
        """
        c = self.capsules
        x = np.ascontiguousarray(position, dtype=np.float64)
        if x.shape != (c.node_count, 3):
            raise ValueError(f"CrossingDetector.detect: position must have shape ({c.node_count}, 3), got {x.shape}")
        if not (margin >= 0 and margin_relative >= 0):
            raise ValueError(f"CrossingDetector.detect: margins must be >= 0, got {margin!r}, {margin_relative!r}")
        kern = self._kern
        key = (margin, margin_relative)
        if self._inflate_key != key:
            self._inflate = self._rmax * (1.0 + margin_relative) + 0.5 * margin
            self._inflate_key = key
        inflate = self._inflate
        kern.refit_bvh(x, self._sa, self._sb, inflate, self._lo, self._hi, self._left, self._right, self._seg_box,
                       self._node_box)
        while True:
            found = kern.self_query(x, self._sa, self._sb, self._ra, self._rb, self._order,
                                    self._lo, self._hi, self._left, self._right, self._seg_box, self._node_box,
                                    c._excl_ptr, c._excl_idx, float(margin), float(margin_relative),
                                    self._out_i, self._out_j, self._out_s, self._out_t, self._out_d)
            if found <= self._capacity:
                break
            self._capacity = int(2 * found)
            self._alloc(self._capacity)
        if found == 0:
            return self._empty  # the common case: nothing near, no arrays to build
        i = self._out_i[:found].copy()
        j = self._out_j[:found].copy()
        order = np.lexsort((j, i))
        return _crossings(c, i[order], j[order], self._out_s[:found][order], self._out_t[:found][order],
                          self._out_d[:found][order])


def _crossings(c: BranchCapsules, i, j, s, t, depth) -> Crossings:
    ra = c.radius_start[i] + s * (c.radius_end[i] - c.radius_start[i])
    rb = c.radius_start[j] + t * (c.radius_end[j] - c.radius_start[j])
    return Crossings(capsule_a=i, capsule_b=j, node_a=c.capsule_node[i], node_b=c.capsule_node[j], param_a=s,
                     param_b=t, depth=depth, radius_a=ra, radius_b=rb)


def _closest_parameters_numpy(p0, p1, q0, q1):
    """Vectorised twin of ``contact_kernels.closest_parameters`` over (K, 3) arrays (the oracle)."""
    from sway.forces.contact_kernels import DEGENERATE, PARALLEL

    d1 = p1 - p0
    d2 = q1 - q0
    r = p0 - q0
    a = np.einsum("ij,ij->i", d1, d1)
    e = np.einsum("ij,ij->i", d2, d2)
    f = np.einsum("ij,ij->i", d2, r)
    c = np.einsum("ij,ij->i", d1, r)
    b = np.einsum("ij,ij->i", d1, d2)
    tiny = DEGENERATE * (a + e + np.einsum("ij,ij->i", r, r))
    pa = a <= tiny
    pe = e <= tiny
    with np.errstate(divide="ignore", invalid="ignore"):
        denom = a * e - b * b
        general = denom > PARALLEL * a * e
        s_gen = np.clip((b * f - c * e) / denom, 0.0, 1.0)
        s0 = -c / a
        s1 = (b - c) / a
        lo = np.maximum(np.minimum(s0, s1), 0.0)
        hi = np.minimum(np.maximum(s0, s1), 1.0)
        s_par = np.where(lo <= hi, 0.5 * (lo + hi), np.clip(0.5 * (s0 + s1), 0.0, 1.0))
        s = np.where(general, s_gen, s_par)
        t = (b * s + f) / e
        low = t < 0.0
        high = t > 1.0
        s = np.where(low, np.clip(-c / a, 0.0, 1.0), np.where(high, np.clip((b - c) / a, 0.0, 1.0), s))
        t = np.clip(t, 0.0, 1.0)
        # degenerate segments
        s = np.where(pe & ~pa, np.clip(-c / a, 0.0, 1.0), s)
        t = np.where(pe & ~pa, 0.0, t)
        t = np.where(pa & ~pe, np.clip(f / e, 0.0, 1.0), t)
        s = np.where(pa, 0.0, s)
        t = np.where(pa & pe, 0.0, t)
    return s, t


def crossings_brute_force(capsules: BranchCapsules, position: np.ndarray, *, margin: float = 0.0,
                          margin_relative: float = 0.0, chunk: int = 2_000_000) -> Crossings:
    """The all-pairs oracle of :meth:`CrossingDetector.detect` (numpy, ``O(S^2)``; for tests)."""
    c = capsules
    x = np.asarray(position, dtype=np.float64)
    s_count = c.capsule_count
    ia, ja = np.triu_indices(s_count, k=1)
    keep_i, keep_j, keep_s, keep_t, keep_d = [], [], [], [], []
    excl = set(map(tuple, c.excluded_pairs.tolist()))
    for start in range(0, ia.size, chunk):
        i = ia[start:start + chunk]
        j = ja[start:start + chunk]
        ok = ~c.shares_node(i, j)
        i, j = i[ok], j[ok]
        p0, p1 = x[c.capsule_start[i]], x[c.capsule_end[i]]
        q0, q1 = x[c.capsule_start[j]], x[c.capsule_end[j]]
        s, t = _closest_parameters_numpy(p0, p1, q0, q1)
        d = (p0 + s[:, None] * (p1 - p0)) - (q0 + t[:, None] * (q1 - q0))
        ri = c.radius_start[i] + s * (c.radius_end[i] - c.radius_start[i])
        rj = c.radius_start[j] + t * (c.radius_end[j] - c.radius_start[j])
        depth = ri + rj - np.sqrt(np.einsum("ij,ij->i", d, d))
        hit = depth > -(margin + margin_relative * (ri + rj))
        if excl:
            hit &= np.array([(a, b) not in excl for a, b in zip(i.tolist(), j.tolist())], dtype=bool) if hit.any() else hit
        keep_i.append(i[hit]); keep_j.append(j[hit]); keep_s.append(s[hit]); keep_t.append(t[hit])
        keep_d.append(depth[hit])
    cat = lambda v, dt: np.concatenate(v).astype(dt) if v else np.zeros(0, dt)  # noqa: E731
    return _crossings(c, cat(keep_i, np.int64), cat(keep_j, np.int64), cat(keep_s, float), cat(keep_t, float),
                      cat(keep_d, float))


class CrossingReport:
    """Accumulates the crossings of each frame of a run (what the Motion records).

    Args:
        capsules: the tree's capsules (with their rest exclusions).
        frame_total: frames the run will record (arrays are sized to it and cut by :meth:`result`).
    """

    def __init__(self, capsules: BranchCapsules, frame_total: int) -> None:
        self.capsules = capsules
        self.detector = CrossingDetector(capsules)
        self.frame_count = np.zeros(frame_total, dtype=np.int64)
        self.frame_depth = np.zeros(frame_total)
        self.frame_ratio = np.zeros(frame_total)
        self.first: dict | None = None
        self.deepest: dict | None = None

    def record(self, frame: int, time: float, position: np.ndarray) -> Crossings:
        """Detect the crossings at ``position`` and record them as frame ``frame`` at ``time`` [s]."""
        found = self.detector.detect(position)
        if found.count:
            k = int(np.argmax(found.depth))
            rel = found.relative_depth
            self.frame_count[frame] = found.count
            self.frame_depth[frame] = float(found.depth[k])
            self.frame_ratio[frame] = float(rel.max())
            n = self.capsules.node_count
            where = {"time": float(time), "frame": int(frame), "node_a": int(found.node_a[k]),
                     "node_b": int(found.node_b[k]), "name_a": node_name(found.node_a[k], n),
                     "name_b": node_name(found.node_b[k], n), "depth": float(found.depth[k]),
                     "relative_depth": float(rel[k])}
            if self.first is None:
                self.first = where
            if self.deepest is None or where["depth"] > self.deepest["depth"]:
                self.deepest = where
        return found

    def fields(self, frame_count: int) -> dict:
        """The Motion fields of the first ``frame_count`` frames."""
        return {"frame_crossing_count": self.frame_count[:frame_count].copy(),
                "frame_crossing_depth": self.frame_depth[:frame_count].copy(),
                "frame_crossing_ratio": self.frame_ratio[:frame_count].copy(),
                "first_crossing": self.first, "deepest_crossing": self.deepest}


def _length_text(metres: float) -> str:
    if metres >= 1.0:
        return f"{metres:.2f} m"
    if metres >= 0.01:
        return f"{100 * metres:.1f} cm"
    return f"{1000 * metres:.2g} mm"


def crossing_summary(motion: Any) -> str:
    """One line for the command line, e.g.
    ``branch crossings: 14 frames, deepest 2.1 cm at t = 2.13 s (n0412/n1307)``.

    A motion made without the report (``frame_crossing_count`` is None) says so.
    """
    counts = getattr(motion, "frame_crossing_count", None)
    if counts is None:
        return "branch crossings: not checked"
    frames = int(np.count_nonzero(np.asarray(counts)))
    if frames == 0:
        return f"branch crossings: none in {len(counts)} frames"
    d = motion.deepest_crossing
    f = motion.first_crossing
    line = (f"branch crossings: {frames} frame{'s' if frames != 1 else ''}, deepest {_length_text(d['depth'])} "
            f"({100 * d['relative_depth']:.0f} % of the thinner radius) at t = {d['time']:.2f} s "
            f"({d['name_a']}/{d['name_b']})")
    if f is not None and (f["frame"] != d["frame"] or f["node_a"] != d["node_a"] or f["node_b"] != d["node_b"]):
        line += f", first at t = {f['time']:.2f} s ({f['name_a']}/{f['name_b']})"
    return line
