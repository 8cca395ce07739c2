"""A picture of a forest scene from its camera, in the preview's style, with a plan of the level of detail."""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from growth.atomic import atomic_output

__all__ = ["LOD_COLOURS", "render_forest", "grown_skeleton"]

#: Plan-view colour of each level-of-detail class.
LOD_COLOURS = {"full": "#b22222", "modal": "#e08a1e", "static": "#8c8c8c", "prototype": "#3b6fb6"}
_SKY_TOP, _SKY_BOTTOM = "#dfe9f3", "#f7f9fb"
_GROUND_FAR, _GROUND_NEAR = "#9aa77a", "#6f7f4c"


def grown_skeleton(settings: Any = None) -> Callable[[Any], Any]:
    """A function ``tree -> TreeSkeleton`` growing ``tree.source`` with ``tree.growth_seed`` (cached per pair)."""
    from treesway.config import BakeSettings
    from treesway.pipeline import grow_tree_report

    s = settings if settings is not None else BakeSettings()
    cache: dict = {}

    def grow(tree):
        key = (str(getattr(tree, "source", "") or tree.species), int(tree.growth_seed))
        if key not in cache:
            cache[key] = grow_tree_report(key[0], placement=s.placement, steps=s.steps, seed=key[1]).tree.skeleton
        return cache[key]

    return grow


def _yaw(yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def render_forest(
    trees: Sequence,
    lods: Sequence | None,
    camera,
    path: str | os.PathLike,
    *,
    skeleton_of: Callable[[Any], Any] | None = None,
    title: str | None = None,
    dpi: int = 110,
    plan: bool = True,
) -> Path:
    """Draw the scene from its camera (wood, leaves, ground and sky as the preview draws them) and,
    beside it, a plan of the trees coloured by level of detail with the camera's view.

    A prototype instance is drawn with its prototype's shape (what the stage shows): the skeleton of
    the lowest-index tree of its species that uses the same prototype.

    Args:
        trees: placements (``.index .species .growth_seed .position .yaw``, ``.source``).
        lods: their :class:`treesway.forest.lod.TreeLod` (or None: no plan colours).
        camera: the scene's :class:`treesway.forest.camera.Camera`.
        path: the PNG written (atomically).
        skeleton_of: ``tree -> TreeSkeleton`` (default :func:`grown_skeleton`).
        title: the figure's title (default: counts per class).
        dpi: resolution of the PNG.
        plan: draw the plan beside the view.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from treesway.preview import _LEAF, _WOOD, _compound_lines

    trees = list(trees)
    lods = list(lods) if lods is not None else None
    skeleton_of = skeleton_of or grown_skeleton()
    shown = list(trees)
    if lods is not None:  # a prototype instance shows its prototype's tree
        first: dict = {}
        for t, lod in zip(trees, lods):
            if lod.kind == "prototype":
                key = (t.species, lod.prototype)
                if key not in first or int(t.index) < int(first[key].index):
                    first[key] = t
        shown = [first[(t.species, lod.prototype)] if lod.kind == "prototype" else t for t, lod in zip(trees, lods)]

    w, h = camera.width_px, camera.height_px
    view_w_in = 7.0
    fig_w = view_w_in * (1.45 if plan else 1.0)
    fig_h = view_w_in * h / w + 0.6
    fig = plt.figure(figsize=(fig_w, fig_h), dpi=dpi)
    ax = fig.add_axes([0.0, 0.0, view_w_in / fig_w, (fig_h - 0.6) / fig_h])
    ax.set_xlim(0, w)
    ax.set_ylim(h, 0)
    ax.set_axis_off()
    pt_per_px = view_w_in * 72.0 / w

    # sky and ground: the camera has no roll, so the horizon of level ground is one image row
    fwd, up = camera.forward, camera.up
    horizon = 0.5 * h + camera.focal_px * fwd[2] / up[2] if abs(up[2]) > 1e-9 else -1.0
    sky = np.linspace(0, 1, 64)[:, None]
    ax.imshow(sky, extent=(0, w, max(min(horizon, h), 0), 0), cmap=_two_colour(_SKY_TOP, _SKY_BOTTOM),
              aspect="auto", zorder=-1e9)
    if horizon < h:
        ax.imshow(sky, extent=(0, w, h, max(horizon, 0)), cmap=_two_colour(_GROUND_FAR, _GROUND_NEAR),
                  aspect="auto", zorder=-1e9)

    # trees far to near (each tree's leaves with it, so near wood covers far leaves)
    draws = []
    for t, s in zip(trees, shown):
        sk = skeleton_of(s)
        turn = _yaw(float(t.yaw))
        place = np.asarray(t.position, dtype=float)
        world = sk.point_position @ turn.T + place
        depth = camera.camera_coordinates(world)[:, 2]
        if np.all(depth < camera.near) or not np.any(camera.in_view(world, margin_px=50.0)):
            continue
        draws.append((float(np.median(depth)), sk, world, depth, turn, place))
    draws.sort(key=lambda d: -d[0])
    for k, (zmed, sk, world, depth, turn, place) in enumerate(draws):
        uv = camera.project(world)
        child = np.arange(1, sk.point_count)
        par = sk.point_parent[child]
        ok = (depth[child] > camera.near) & (depth[par] > camera.near)
        finite = np.isfinite(uv[:, 1])
        height_px = float(np.ptp(uv[finite, 1])) if finite.any() else 0.0
        order_cut = 1 if height_px < 25 else (2 if height_px < 80 else 99)  # twigs of a far tree are sub-pixel
        ok &= sk.point_order[child] <= order_cut
        segs = np.stack([uv[par[ok]], uv[child[ok]]], axis=1)
        z = np.maximum(0.5 * (depth[par[ok]] + depth[child[ok]]), camera.near)
        r = 0.5 * (sk.point_radius[par[ok]] + sk.point_radius[child[ok]])
        width_pt = np.maximum(2.0 * r * camera.focal_px / z * pt_per_px, 0.15)
        order = np.argsort(-width_pt, kind="stable")
        _compound_lines(ax, segs[order], width_pt[order], _WOOD, zorder=2 * k, classes=6)
        if sk.leaf_count:
            pick = np.arange(sk.leaf_count)
            most = int(np.clip(height_px * 6, 20, 1500))
            if pick.size > most:
                pick = pick[:: int(math.ceil(pick.size / most))]
            leaf = sk.leaf_position[pick] @ turn.T + place
            luv = camera.project(leaf)
            lz = np.maximum(camera.camera_coordinates(leaf)[:, 2], camera.near)
            size_pt = np.sqrt(sk.leaf_area[pick]) * camera.focal_px / lz * pt_per_px
            size_pt *= math.sqrt(sk.leaf_count / pick.size)  # fewer marks, each for several leaves
            ax.scatter(luv[:, 0], luv[:, 1], s=np.clip(size_pt, 0.3, 30.0) ** 2, c=_LEAF, marker="o",
                       linewidths=0, alpha=0.75, zorder=2 * k + 1)
    if title is None:
        title = _counts_title(lods) if lods is not None else f"{len(trees)} trees"
    fig.text(0.01, 1.0 - 0.3 / fig_h, title, fontsize=9, va="center", ha="left")
    if plan:
        _plan(fig, trees, lods, camera, left=view_w_in / fig_w, fig_w=fig_w, fig_h=fig_h)
    path = Path(path)
    with atomic_output(path) as tmp:
        fig.savefig(tmp, format="png", dpi=dpi)
    plt.close(fig)
    return path


def _two_colour(a: str, b: str):
    from matplotlib.colors import LinearSegmentedColormap

    return LinearSegmentedColormap.from_list("two", [a, b])


def _counts_title(lods) -> str:
    counts = {k: 0 for k in LOD_COLOURS}
    for lod in lods:
        counts[lod.kind] = counts.get(lod.kind, 0) + 1
    total = max(1, len(lods))
    return (f"{len(lods)} trees from the scene's camera; level of detail: "
            + ", ".join(f"{k} {v} ({100.0 * v / total:.0f} %)" for k, v in counts.items()))


def _plan(fig, trees, lods, camera, *, left: float, fig_w: float, fig_h: float) -> None:
    ax = fig.add_axes([left + 0.04, 0.2, 1.0 - left - 0.06, (fig_h - 1.5) / fig_h])
    pos = np.array([np.asarray(t.position, dtype=float)[:2] for t in trees])
    kinds = [lod.kind for lod in lods] if lods is not None else ["static"] * len(trees)
    for kind, colour in LOD_COLOURS.items():
        pick = np.array([k == kind for k in kinds])
        if pick.any():
            ax.scatter(pos[pick, 0], pos[pick, 1], s=6, c=colour, label=f"{kind} ({int(pick.sum())})", linewidths=0)
    c = camera.position[:2]
    span = float(np.ptp(pos, axis=0).max()) if len(pos) > 1 else 10.0
    half = math.atan(0.5 * camera.width_px / camera.focal_px)
    heading = math.atan2(camera.forward[1], camera.forward[0])
    for a in (heading - half, heading + half):
        ax.plot([c[0], c[0] + 1.5 * span * math.cos(a)], [c[1], c[1] + 1.5 * span * math.sin(a)], color="#444444",
                lw=0.6, ls="--")
    ax.plot([c[0]], [c[1]], marker="^", color="black", ms=5)
    lo = np.minimum(pos.min(axis=0), c) - 0.05 * span
    hi = np.maximum(pos.max(axis=0), c) + 0.05 * span
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal")
    ax.tick_params(labelsize=7)
    ax.set_xlabel("x [m]", fontsize=7)
    ax.set_ylabel("y [m]", fontsize=7)
    ax.set_title("plan: level of detail per tree", fontsize=8)
    ax.legend(fontsize=6, loc="upper center", bbox_to_anchor=(0.5, -0.09), ncol=2, markerscale=2, frameon=False)
