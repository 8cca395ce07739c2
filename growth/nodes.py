"""Simulation nodes on a skeleton: the NodeTree that sway simulates, and its automatic placement."""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from growth.atomic import write_text_atomic
from growth.skeleton import TreeSkeleton

__all__ = ["NodeTree", "node_tree_every_point", "cantilever"]

NODE_TREE_FORMAT = "treesway.node_tree/1"


@dataclass(frozen=True, eq=False)
class NodeTree:
    """The simulation nodes of one tree, parents first, with the skeleton they stand on.

    Node 0 is the root. Each non-root node ``n`` ends one *node segment* that starts at
    ``node_parent[n]``. Fixed nodes never move; the root is always fixed and is *clamped*: it holds
    the base direction ``root_direction`` (sway gives fixed nodes an absolute rest frame), so the
    tree does not hinge about its base.

    Attributes:
        skeleton: the fine skeleton the nodes were placed on.
        node_position: [m], shape (node_count, 3); rest positions (world frame, Z up).
        node_parent: shape (node_count,), int; -1 for the root, else ``node_parent[n] < n``.
        node_radius: [m], shape (node_count,); branch radius at the node.
        node_fixed: shape (node_count,), bool; True for nodes that never move (the root at least).
        node_point: shape (node_count,), int; the skeleton point each node sits on.
        point_node: shape (point_count,), int; for every skeleton point, the node ``n`` whose
            segment (``node_parent[n] -> n``) the point rides on. Points that ride on the root
            itself (the root point, twigs on the root) give 0.
        node_rider_volume: [m^3], shape (node_count,); wood of twigs that carry no nodes of their own
            and ride rigidly on this node (added to its mass).
        node_rider_area: [m^2], shape (node_count,); projected (silhouette) area of those twigs.
        node_leaf_area: [m^2], shape (node_count,); one-sided area of leaves lumped onto the node.
        root_direction: shape (3,); unit direction of the trunk at its base (the clamp).
    """

    skeleton: TreeSkeleton
    node_position: np.ndarray
    node_parent: np.ndarray
    node_radius: np.ndarray
    node_fixed: np.ndarray
    node_point: np.ndarray
    point_node: np.ndarray
    node_rider_volume: np.ndarray
    node_rider_area: np.ndarray
    node_leaf_area: np.ndarray
    root_direction: np.ndarray

    def __post_init__(self) -> None:
        conv = {
            "node_position": np.float64,
            "node_parent": np.int64,
            "node_radius": np.float64,
            "node_fixed": bool,
            "node_point": np.int64,
            "point_node": np.int64,
            "node_rider_volume": np.float64,
            "node_rider_area": np.float64,
            "node_leaf_area": np.float64,
            "root_direction": np.float64,
        }
        for name, dtype in conv.items():
            arr = np.array(getattr(self, name), dtype=dtype)
            if name == "node_position":
                arr = arr.reshape(-1, 3)
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        n = self.node_count
        if n < 2:
            raise ValueError(f"NodeTree needs at least 2 nodes (a root and one moving node), got {n}")
        for name in ("node_parent", "node_radius", "node_fixed", "node_point",
                     "node_rider_volume", "node_rider_area", "node_leaf_area"):
            if getattr(self, name).shape != (n,):
                raise ValueError(f"NodeTree.{name} must have shape ({n},), got {getattr(self, name).shape}")
        parent = self.node_parent
        if parent[0] != -1 or np.any(parent[1:] < 0) or np.any(parent[1:] >= np.arange(1, n)):
            raise ValueError("NodeTree.node_parent must be parents-first: -1 for node 0, then parent[n] < n")
        if not self.node_fixed[0]:
            raise ValueError("NodeTree: the root (node 0) must be fixed")
        if self.point_node.shape != (self.skeleton.point_count,):
            raise ValueError(
                f"NodeTree.point_node must have one entry per skeleton point ({self.skeleton.point_count})"
            )
        if self.point_node.size and (self.point_node.min() < 0 or self.point_node.max() >= n):
            raise ValueError("NodeTree.point_node names a node that does not exist")
        if not np.all(np.isfinite(self.node_position)):
            raise ValueError("NodeTree.node_position holds non-finite values")
        if np.any(self.node_radius <= 0):
            raise ValueError("NodeTree.node_radius must be > 0 at every node")
        if self.segment_length[1:].min() <= 0:
            bad = int(np.argmin(self.segment_length[1:])) + 1
            raise ValueError(f"NodeTree: node {bad} coincides with its parent (zero-length segment)")
        d = self.root_direction
        if d.shape != (3,) or not np.isclose(np.linalg.norm(d), 1.0):
            raise ValueError(f"NodeTree.root_direction must be a unit 3-vector, got {d.tolist()}")

    @property
    def node_count(self) -> int:
        return int(self.node_position.shape[0])

    @property
    def segment_length(self) -> np.ndarray:
        """Rest length of the segment ending at each node [m], shape (node_count,); 0 for the root."""
        out = np.zeros(self.node_count)
        out[1:] = np.linalg.norm(self.node_position[1:] - self.node_position[self.node_parent[1:]], axis=1)
        return out

    @property
    def node_child_count(self) -> np.ndarray:
        """Number of child nodes of each node, shape (node_count,)."""
        return np.bincount(self.node_parent[1:], minlength=self.node_count)

    # -- files ---------------------------------------------------------------------------------

    def to_dict(self) -> dict:
        data = {"format": NODE_TREE_FORMAT, "skeleton": self.skeleton.to_dict()}
        for name in _NODE_FIELDS:
            data[name] = getattr(self, name).tolist()
        return data

    @classmethod
    def from_dict(cls, data: dict, *, source: str = "<data>") -> "NodeTree":
        if data.get("format") != NODE_TREE_FORMAT:
            raise ValueError(f"{source}: not a treesway node tree (format {data.get('format')!r}, expected {NODE_TREE_FORMAT!r})")
        missing = [k for k in ("skeleton", *_NODE_FIELDS) if k not in data]
        if missing:
            raise ValueError(f"{source}: node tree lacks {missing}")
        skeleton = TreeSkeleton.from_dict(data["skeleton"])
        return cls(skeleton=skeleton, **{k: data[k] for k in _NODE_FIELDS})

    def save(self, path: str | os.PathLike) -> None:
        """Write the tree as JSON (atomically)."""
        write_text_atomic(path, json.dumps(self.to_dict()))

    @classmethod
    def load(cls, path: str | os.PathLike) -> "NodeTree":
        """Read a tree written by :meth:`save`.

        Raises:
            FileNotFoundError: the file does not exist.
            ValueError: the file is not a treesway node tree (message names the file).
        """
        p = Path(path)
        try:
            data = json.loads(p.read_text(encoding="utf-8"))
        except json.JSONDecodeError as exc:
            raise ValueError(f"{p}: line {exc.lineno}, column {exc.colno}: not valid JSON ({exc.msg})") from None
        if not isinstance(data, dict):
            raise ValueError(f"{p}: not a treesway node tree (top level is not an object)")
        return cls.from_dict(data, source=str(p))


_NODE_FIELDS = (
    "node_position",
    "node_parent",
    "node_radius",
    "node_fixed",
    "node_point",
    "point_node",
    "node_rider_volume",
    "node_rider_area",
    "node_leaf_area",
    "root_direction",
)


def node_tree_every_point(skeleton: TreeSkeleton, *, leaf_area_per_point: np.ndarray | None = None) -> NodeTree:
    """A NodeTree with one node on every skeleton point (no reduction): the simplest placement.

    Useful as a reference and for hand-built test trees. Leaves are lumped onto the node of the
    point they hang from.
    """
    n = skeleton.point_count
    leaf_area = np.bincount(skeleton.leaf_point, weights=skeleton.leaf_area, minlength=n).astype(float)
    if leaf_area_per_point is not None:
        leaf_area = leaf_area + np.asarray(leaf_area_per_point, dtype=float)
    radius = np.maximum(skeleton.point_radius, 1e-6)
    fixed = np.zeros(n, dtype=bool)
    fixed[0] = True
    first_children = np.flatnonzero(skeleton.point_parent == 0)
    if first_children.size == 0:
        raise ValueError("skeleton has no segment to place nodes on")
    d = skeleton.point_position[first_children[0]] - skeleton.point_position[0]
    return NodeTree(
        skeleton=skeleton,
        node_position=skeleton.point_position,
        node_parent=skeleton.point_parent,
        node_radius=radius,
        node_fixed=fixed,
        node_point=np.arange(n),
        point_node=np.arange(n),
        node_rider_volume=np.zeros(n),
        node_rider_area=np.zeros(n),
        node_leaf_area=leaf_area,
        root_direction=d / np.linalg.norm(d),
    )


def cantilever(
    *,
    length: float = 1.0,
    radius: float = 0.01,
    segment_count: int = 10,
    direction: tuple[float, float, float] = (0.0, 0.0, 1.0),
) -> NodeTree:
    """A straight uniform rod clamped at its base: ``segment_count + 1`` equally spaced nodes.

    Args:
        length: rod length [m].
        radius: rod radius [m].
        segment_count: number of node segments (>= 1).
        direction: unit direction from the clamped base to the tip.
    """
    if not (length > 0):
        raise ValueError(f"cantilever length must be > 0 m, got {length!r}")
    if not (radius > 0):
        raise ValueError(f"cantilever radius must be > 0 m, got {radius!r}")
    if int(segment_count) != segment_count or segment_count < 1:
        raise ValueError(f"cantilever segment_count must be an integer >= 1, got {segment_count!r}")
    d = np.asarray(direction, dtype=float)
    d = d / np.linalg.norm(d)
    n = int(segment_count) + 1
    pos = np.linspace(0.0, length, n)[:, None] * d[None, :]
    skeleton = TreeSkeleton(
        point_position=pos,
        point_parent=np.arange(-1, n - 1),
        point_radius=np.full(n, radius),
        point_branch=np.zeros(n, dtype=np.int64),
        point_order=np.zeros(n, dtype=np.int64),
    )
    return node_tree_every_point(skeleton)
