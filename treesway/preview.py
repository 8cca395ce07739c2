"""Preview pictures of a sway: side views at several moments, a top view of tip paths, an animated GIF."""

from __future__ import annotations

import io
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from growth.atomic import atomic_output
from growth.nodes import NodeTree
from sway.motion import Motion

__all__ = [
    "PreviewReport",
    "skeleton_point_position",
    "sway_direction",
    "render_preview",
    "render_gif",
    "write_preview",
    "render_tree_sheet",
]

# Colours: wood, the rest pose behind each moment, the ground.
_WOOD = "#5b3a21"
_GHOST = "#c9c9c9"
_GROUND = "#7a8b5a"
_MIN_LINE_WIDTH = 0.35  # [pt]; twigs thinner than this would vanish from the picture
_MAX_GIF_FRAMES = 120
_MAX_TIP_SCALE = 1000.0  # beyond this a magnified path shows round-off, not sway
_MAX_EXAGGERATION = 20.0  # the side views magnify a small sway at most this much (and say so)
_LEAF = "#6f9e3c"
_RADIUS_CAP = 0.02  # branch radii are drawn at most this fraction of the tree's height
_MAX_TIP_PATHS = 80  # tip paths drawn in the top view (evenly chosen); more only clutter it
_TRAIL = "#d2691e"  # motion trails of the tips in the side views
_MAX_LEAF_MARKS = 3000  # leaf marks drawn per moment (more cost time and cover the same crown)
_MAX_TRAILS = 30  # tips whose trails the side views draw (more hide the tree)
_TRAIL_SECONDS = 1.0  # each side view trails the tips over this much of the motion before it
_SWAY_TARGET = 0.20  # a sway smaller than this fraction of the height is magnified (1, 2, 5 steps)


@dataclass(frozen=True)
class PreviewReport:
    """What a preview drew.

    Attributes:
        path: the file written.
        moment_time: [s], shape (moment_count,); the times drawn side by side (PNG) or every frame
            time drawn (GIF).
        max_tip_displacement: [m]; largest distance of any branch tip from its rest position.
        tip_scale: factor the tip paths of the top view are magnified by (1 for the GIF).
        exaggeration: factor the side views magnify displacements by (1 = true scale).
    """

    path: Path
    moment_time: np.ndarray
    max_tip_displacement: float
    tip_scale: float
    exaggeration: float = 1.0


def _minimal_rotation(a: np.ndarray, b: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Rotate vectors ``u`` by the shortest-arc rotation taking unit ``a`` onto unit ``b`` (rowwise).

    Args:
        a: shape (k, 3), unit vectors.
        b: shape (k, 3), unit vectors.
        u: shape (k, 3), vectors to rotate.
    """
    v = np.cross(a, b)
    c = np.einsum("ij,ij->i", a, b)
    # Rodrigues in the form R u = c u + v x u + v (v.u) / (1 + c); near-opposite vectors (c -> -1)
    # do not occur between two frames of a sway, so clamp the denominator instead of branching.
    k = 1.0 / np.maximum(1.0 + c, 1e-12)
    return c[:, None] * u + np.cross(v, u) + v * (np.einsum("ij,ij->i", v, u) * k)[:, None]


def skeleton_point_position(tree: NodeTree, node_position: np.ndarray) -> np.ndarray:
    """Skeleton point positions that follow the nodes: each point rides rigidly on its node segment.

    A point on segment ``parent[n] -> n`` is carried by the segment's translation and by the
    shortest-arc rotation of the rest segment onto its current direction (roll is not drawn).

    Args:
        tree: the node tree (with its skeleton).
        node_position: [m], shape (node_count, 3); current node positions.

    Returns:
        [m], shape (point_count, 3).
    """
    x = np.asarray(node_position, dtype=float)
    if x.shape != tree.node_position.shape:
        raise ValueError(f"node_position must have shape {tree.node_position.shape}, got {x.shape}")
    rest = tree.node_position
    parent = tree.node_parent
    point = tree.skeleton.point_position
    seg = tree.point_node  # segment (ending at node seg) each point rides on; 0 = the root
    out = point.copy()
    moving = seg > 0
    n = seg[moving]
    p = parent[n]
    d0 = rest[n] - rest[p]
    d1 = x[n] - x[p]
    d0 /= np.linalg.norm(d0, axis=1, keepdims=True)
    d1 /= np.maximum(np.linalg.norm(d1, axis=1, keepdims=True), 1e-300)
    out[moving] = x[p] + _minimal_rotation(d0, d1, point[moving] - rest[p])
    return out


def _tip_nodes(tree: NodeTree) -> np.ndarray:
    tips = np.flatnonzero(tree.node_child_count == 0)
    return tips[~tree.node_fixed[tips]]


def sway_direction(motion: Motion) -> np.ndarray:
    """Main horizontal direction of the sway (unit, shape (3,)): the principal axis of tip motion.

    A side view looks across this direction, so the sway shows. Falls back to +X for a tree at rest.
    """
    tips = _tip_nodes(motion.node_tree)
    d = motion.displacement()[:, tips, :2].reshape(-1, 2)
    if d.shape[0] == 0 or not np.any(d):
        return np.array([1.0, 0.0, 0.0])
    cov = d.T @ d
    w, v = np.linalg.eigh(cov)
    h = v[:, int(np.argmax(w))]
    # Point the axis the way the mean displacement goes, so a steady wind blows left to right.
    if h @ d.mean(axis=0) < 0:
        h = -h
    return np.array([h[0], h[1], 0.0])


def _radius_cap(tree: NodeTree) -> float:
    """Largest radius drawn [m]: a few percent of the tree's height (ABOP-scale rules can have trunks
    wider than the tree is tall; real trees stay far below the cap)."""
    height = float(np.ptp(tree.skeleton.point_position[:, 2])) or float(np.ptp(tree.skeleton.point_position))
    return _RADIUS_CAP * max(height, 1e-9)


def _segments(tree: NodeTree, point_position: np.ndarray, coords) -> tuple[np.ndarray, np.ndarray]:
    """2D line segments of the skeleton and their (capped) radii, thickest first."""
    sk = tree.skeleton
    child = np.arange(1, sk.point_count)
    par = sk.point_parent[child]
    a = coords(point_position[par])
    b = coords(point_position[child])
    radius = np.minimum(0.5 * (sk.point_radius[par] + sk.point_radius[child]), _radius_cap(tree))
    order = np.argsort(-radius, kind="stable")
    return np.stack([a, b], axis=1)[order], radius[order]


def _compound_lines(ax, segs: np.ndarray, widths: np.ndarray, color, *, zorder: float, alpha: float = 1.0,
                    classes: int = 10) -> list:
    """Draw 2D segments (k, 2, 2) of the given widths [pt] as a few compound paths, one per width class.

    A LineCollection makes one Path object per segment (tens of thousands for a tree drawn five
    times); segments of similar width (classes a factor ~1.25 apart) share one path here, so the
    drawing costs a few objects. Each sub-path keeps its round caps.
    """
    from matplotlib.collections import PathCollection
    from matplotlib.path import Path as MplPath

    if segs.shape[0] == 0:
        return []
    w = np.maximum(np.asarray(widths, dtype=float), 1e-3)
    lo, hi = float(w.min()), float(w.max())
    if hi / lo > 1.01:
        edges = np.geomspace(lo, hi * 1.0001, classes + 1)
        cls = np.clip(np.searchsorted(edges, w, side="right") - 1, 0, classes - 1)
    else:
        cls = np.zeros(w.shape[0], dtype=int)
    out = []
    for c in np.unique(cls)[::-1]:  # thickest first (under the twigs)
        pick = cls == c
        verts = segs[pick].reshape(-1, 2)
        codes = np.tile(np.array([MplPath.MOVETO, MplPath.LINETO], dtype=np.uint8), int(pick.sum()))
        coll = PathCollection([MplPath(verts, codes)], facecolors="none", edgecolors=[color],
                              linewidths=float(np.median(w[pick])), capstyle="round", joinstyle="round",
                              zorder=zorder, alpha=alpha)
        ax.add_collection(coll, autolim=False)  # the limits are set already (no Bezier walk per segment)
        out.append(coll)
    return out


def _line_widths(ax, radius: np.ndarray) -> np.ndarray:
    """Line widths [pt] that draw a branch of radius [m] at its true width on an equal-aspect axes."""
    return np.maximum(2.0 * radius * _pt_per_m(ax), _MIN_LINE_WIDTH)


def _moment_frames(motion: Motion, moment_count: int) -> np.ndarray:
    if moment_count < 1:
        raise ValueError(f"moment_count must be >= 1, got {moment_count!r}")
    k = min(moment_count, motion.frame_count)
    return np.unique(np.round(np.linspace(0, motion.frame_count - 1, k)).astype(int))


def _check_motion(motion: Motion) -> None:
    if not isinstance(motion, Motion):
        raise TypeError(f"motion must be a sway.motion.Motion, got {type(motion).__name__}")
    if motion.frame_count < 1:
        raise ValueError("motion has no frames to draw")


def _figure_title(motion: Motion, max_tip: float) -> str:
    s = motion.settings or {}
    parts = []
    name = s.get("tree") or s.get("source")
    if name:
        parts.append(str(Path(str(name)).name))
    parts.append(f"{motion.node_tree.node_count} nodes")
    wind = s.get("wind")
    if isinstance(wind, dict):
        wind = wind.get("kind") or wind.get("name")
    if wind:
        parts.append(f"{wind} wind")
    parts.append(f"largest tip sway {max_tip * 100:.1f} cm")
    if not motion.ok:
        parts.append(f"DIVERGED at t = {motion.fail_time} s")
    return "  ·  ".join(parts)


def _auto_tip_scale(span: float, max_tip: float) -> float:
    """Magnification that makes the largest tip path about a quarter of the tree's width (1, 2, 5 steps)."""
    if max_tip <= 0:
        return 1.0
    raw = min(0.25 * span / max_tip, _MAX_TIP_SCALE)
    if raw <= 1.0:
        return 1.0
    exp = np.floor(np.log10(raw))
    for m in (5.0, 2.0, 1.0):
        if m * 10**exp <= raw:
            return float(m * 10**exp)
    return 1.0


def _auto_exaggeration(height: float, max_tip: float) -> float:
    """Magnification that makes the largest tip sway about 20 % of the tree's height (1, 2, 5 steps).

    A sway larger than that is drawn at true scale; the factor never exceeds ``_MAX_EXAGGERATION``.
    """
    if max_tip <= 0 or height <= 0:
        return 1.0
    raw = min(_SWAY_TARGET * height / max_tip, _MAX_EXAGGERATION)
    if raw <= 1.0:
        return 1.0
    exp = np.floor(np.log10(raw))
    for m in (5.0, 2.0, 1.0):
        if m * 10**exp <= raw:
            return float(m * 10**exp)
    return 1.0


def _leaf_xy(tree: NodeTree, point_now: np.ndarray, coords) -> tuple[np.ndarray, np.ndarray]:
    """2D leaf centres (carried by their skeleton point's displacement) and leaf sizes [m]."""
    sk = tree.skeleton
    if sk.leaf_count == 0:
        return np.zeros((0, 2)), np.zeros(0)
    moved = sk.leaf_position + (point_now[sk.leaf_point] - sk.point_position[sk.leaf_point])
    return coords(moved), np.sqrt(sk.leaf_area)


def _pt_per_m(ax) -> float:
    """Points per metre of an equal-aspect axes, from its layout (no drawing: a draw of the whole
    figure per call made the preview several times slower)."""
    fig = ax.figure
    ax.apply_aspect()  # the box an equal aspect shrinks the axes to
    x0, x1 = ax.get_xlim()
    width_in = ax.get_position().width * fig.get_figwidth()
    return width_in * 72.0 / (x1 - x0)


def render_preview(
    motion: Motion,
    path: str | os.PathLike,
    *,
    moment_count: int = 5,
    exaggerate: float | None = None,
    tip_scale: float | None = None,
    width_inches: float = 12.0,
    dpi: int = 100,
) -> PreviewReport:
    """Draw a PNG: the tree from the side at several moments (time left to right) and tip paths from above.

    Args:
        motion: the sway to draw.
        path: output ``.png`` (written atomically).
        moment_count: number of moments side by side (evenly spaced over the motion).
        exaggerate: factor applied to every displacement in the side views; 1 = true scale;
            ``None`` magnifies a sway smaller than 20 % of the tree's height (at most 20 times) so it
            shows. The figure's title says when the factor is not 1.
        tip_scale: magnification of the tip paths in the top view; ``None`` picks one so the paths
            are visible, and labels it.
        width_inches: largest figure width [in] (a slender tree gets a narrower figure).
        dpi: resolution [pixels per inch].

    Returns:
        A :class:`PreviewReport`.
    """
    _check_motion(motion)
    if exaggerate is not None and not (exaggerate > 0 and np.isfinite(exaggerate)):
        raise ValueError(f"exaggerate must be a positive number or None, got {exaggerate!r}")
    if tip_scale is not None and not (tip_scale > 0 and np.isfinite(tip_scale)):
        raise ValueError(f"tip_scale must be a positive number or None, got {tip_scale!r}")
    target = Path(path)
    if target.suffix.lower() != ".png":
        raise ValueError(f"preview path must end in .png, got {str(target)!r} (use render_gif for .gif)")

    from treesway.raster import Canvas, viridis  # numba and Pillow, no matplotlib (it took a second to draw)

    tree = motion.node_tree
    rest = tree.node_position
    frames = _moment_frames(motion, moment_count)
    times = motion.frame_time[frames]
    h = sway_direction(motion)
    side = lambda p: np.stack([p @ h, p[:, 2]], axis=1)  # noqa: E731  (view across the sway)

    tips = _tip_nodes(tree)
    disp = motion.displacement()
    max_tip = float(np.linalg.norm(disp[:, tips], axis=2).max()) if tips.size else 0.0

    # Geometry of every moment (displacements exaggerated for the side views only).
    rest_pts = tree.skeleton.point_position
    if exaggerate is None:
        exaggerate = _auto_exaggeration(float(np.ptp(rest_pts[:, 2])), max_tip)
    moment_pts = [
        skeleton_point_position(tree, rest + exaggerate * disp[f]) for f in frames
    ]
    all_h = np.concatenate([side(p)[:, 0] for p in [rest_pts, *moment_pts]])
    all_z = np.concatenate([side(p)[:, 1] for p in [rest_pts, *moment_pts]])
    r_max = min(float(tree.skeleton.point_radius.max()), _radius_cap(tree))
    h_lo, h_hi = all_h.min() - r_max, all_h.max() + r_max
    z_lo, z_hi = min(0.0, all_z.min()), all_z.max() + r_max
    width = h_hi - h_lo
    height = z_hi - z_lo
    gap = 0.25 * max(width, 0.2 * height)
    pitch = width + gap

    # Top view extent: the rest tree from above.
    top = lambda p: p[:, :2]  # noqa: E731
    xy = top(rest_pts)
    span = float(max(np.ptp(xy[:, 0]), np.ptp(xy[:, 1]), 0.2 * height))
    scale = _auto_tip_scale(span, max_tip) if tip_scale is None else float(tip_scale)

    strip_w = pitch * len(frames) - gap
    # Layout in inches: the strip's axes have exactly the aspect of its data (true shapes), the top
    # view is a square as tall as the strip; the figure is at most ``width_inches`` wide and
    # ``max_height`` tall.
    x_range = strip_w + gap
    y_lo, y_hi = z_lo - 0.10 * height, z_hi + 0.09 * height
    y_range = y_hi - y_lo
    left, mid, right, top_m, bottom_m = 0.1, 0.45, 0.15, 0.45, 0.75
    max_height, min_top = 6.0, 2.4
    panel_h = (width_inches - left - mid - right) / (x_range / y_range + 1.0)
    panel_h = min(panel_h, max_height)
    top_side = 0.86 * panel_h
    if top_side < min_top:  # a wide strip: keep the top view readable, the strip takes the rest
        top_side = min_top
        panel_h = min((width_inches - left - mid - right - top_side / 0.86) * y_range / x_range, max_height)
    strip_in = panel_h * x_range / y_range
    fig_w = left + strip_in + mid + top_side / 0.86 + right
    fig_h = top_m + max(panel_h, top_side / 0.86) + bottom_m
    canvas = Canvas(fig_w, fig_h, dpi)
    strip_bottom = bottom_m + 0.5 * (max(panel_h, top_side / 0.86) - panel_h)  # centred beside the top view
    ground_y = 0.0
    ax = canvas.axes((left / fig_w, strip_bottom / fig_h, strip_in / fig_w, panel_h / fig_h),
                     (h_lo - 0.5 * gap, h_lo + strip_w + 0.5 * gap), (y_lo, y_hi), equal=True)
    cx, cy = xy[:, 0].mean(), xy[:, 1].mean()
    half = 0.65 * span
    ax_top = canvas.axes(((left + strip_in + mid) / fig_w, (bottom_m + 0.02 * panel_h) / fig_h, top_side / fig_w,
                          top_side / fig_h), (cx - half, cx + half), (cy - half, cy + half), equal=True)
    cbar_box = ((left + strip_in + mid) / fig_w, (bottom_m - 0.38) / fig_h, top_side / fig_w, 0.1 / fig_h)

    shown_tips = tips  # tips whose trails the side views draw (evenly chosen, as the top view's)
    if shown_tips.size > _MAX_TIP_PATHS:
        shown_tips = np.unique(tips[np.linspace(0, tips.size - 1, _MAX_TIP_PATHS).astype(int)])

    # --- side views, time running left to right (drawn in matplotlib's z-order: ghost, wood, leaves,
    # trails, the ground's white cover, the ground, the labels)
    ghost_segs, ghost_r = _segments(tree, rest_pts, side)
    pt_per_m = ax.pt_per_unit
    ghost_w = np.maximum(2.0 * ghost_r * pt_per_m, _MIN_LINE_WIDTH)
    trail_len = max(1, int(round(_TRAIL_SECONDS * motion.frame_rate)))
    trail_tips = shown_tips[:: max(1, shown_tips.size // _MAX_TRAILS)] if shown_tips.size else shown_tips
    ghost_all, wood_all, wood_w, trail_all, leaf_all, leaf_d = [], [], [], [], [], []
    for i, (f, pts) in enumerate(zip(frames, moment_pts)):
        dx = i * pitch
        g = ghost_segs.copy()
        g[..., 0] += dx
        ghost_all.append(g)
        segs, rad = _segments(tree, pts, side)
        segs[..., 0] += dx
        wood_all.append(segs)
        wood_w.append(np.maximum(2.0 * rad * pt_per_m, _MIN_LINE_WIDTH))
        # motion trails: where the tips were over the last moments (magnified like the tree)
        if f > 0 and trail_tips.size:
            k0 = max(0, f - trail_len)
            trail = side((rest[None, trail_tips] + exaggerate * disp[k0 : f + 1, trail_tips]).reshape(-1, 3))
            trail = trail.reshape(f + 1 - k0, trail_tips.size, 2)
            tseg = np.stack([trail[:-1], trail[1:]], axis=2).reshape(-1, 2, 2)
            tseg[..., 0] += dx
            trail_all.append(tseg)
        leaf_xy, leaf_size = _leaf_xy(tree, pts, side)
        if leaf_xy.shape[0]:
            # a crown of tens of thousands of leaves: every k-th leaf, k times the area (the same cover)
            k = max(1, int(np.ceil(leaf_xy.shape[0] / _MAX_LEAF_MARKS)))
            leaf_all.append(leaf_xy[::k] + np.array([dx, 0.0]))
            leaf_d.append(np.maximum(leaf_size[::k] * pt_per_m, 1.2) * np.sqrt(k))
        ax.text(dx + 0.5 * (h_lo + h_hi), z_lo - 0.05 * height, f"t = {motion.frame_time[f]:.2f} s",
                ha="center", va="top", size_pt=10, color="#333333")
    ax.lines(np.concatenate(ghost_all), np.tile(ghost_w, len(ghost_all)), _GHOST)
    ax.lines(np.concatenate(wood_all), np.concatenate(wood_w), _WOOD)
    if leaf_all:
        ax.discs(np.concatenate(leaf_all), np.concatenate(leaf_d), _LEAF, alpha=0.6)
    if trail_all:
        ax.lines(np.concatenate(trail_all), 0.8, _TRAIL, alpha=0.75, chain=True)
    # The ground hides the round cap of the trunk's base.
    c0, r0, c1, r1 = ax.clip()
    ground_row = float(ax.to_px(np.array([0.0, ground_y]))[1])
    canvas.rect(c0, ground_row, c1, r1, "#ffffff")
    ax.lines(np.array([[[h_lo - 0.5 * gap, ground_y], [h_lo + strip_w + 0.5 * gap, ground_y]]]), 2.0, _GROUND)
    # the time arrow (an open head 4 pt long, 2 pt each side; the ends 2 pt short, as annotate's)
    a0, a1 = ax.to_px(np.array([[h_lo, z_hi + 0.03 * height], [h_lo + strip_w, z_hi + 0.03 * height]]))
    two_pt = float(canvas.px(2.0))
    a0, a1 = a0 + [two_pt, 0.0], a1 - [two_pt, 0.0]
    head = a1 - [2.0 * two_pt, 0.0]
    arrow = np.array([[a0, a1], [head + [0.0, two_pt], a1], [head - [0.0, two_pt], a1]])
    canvas.lines(arrow, 1.0, "#888888")
    ax.text(h_lo + 0.5 * strip_w, z_hi + 0.045 * height, "time", ha="center", va="bottom", size_pt=9,
            color="#888888")

    # --- top view: rest tree from above, tip paths coloured by time
    c0, r0, c1, r1 = ax_top.clip()
    spine = _frame(c0, r0, c1, r1)
    top_segs, top_r = _segments(tree, rest_pts, top)
    ax_top.lines(top_segs, np.maximum(2.0 * top_r * ax_top.pt_per_unit, _MIN_LINE_WIDTH), _GHOST)
    t_lo = float(motion.frame_time[0])
    t_hi = float(max(motion.frame_time[-1], motion.frame_time[0] + 1e-9))
    shown = tips
    if shown.size > _MAX_TIP_PATHS:
        shown = np.unique(tips[np.linspace(0, tips.size - 1, _MAX_TIP_PATHS).astype(int)])
    if shown.size and motion.frame_count > 1:
        path_xy = rest[None, shown, :2] + scale * disp[:, shown, :2]  # (frames, tips, 2)
        a = path_xy[:-1].transpose(1, 0, 2).reshape(-1, 2)
        b = path_xy[1:].transpose(1, 0, 2).reshape(-1, 2)
        t_mid = np.tile(0.5 * (motion.frame_time[:-1] + motion.frame_time[1:]), shown.size)
        segs_t = np.stack([a, b], axis=1)
        bins = 16  # the paths coloured by time in 16 steps
        step = np.clip(((t_mid - t_lo) / max(t_hi - t_lo, 1e-12) * bins).astype(int), 0, bins - 1)
        for c in range(bins):
            pick = step == c
            if np.any(pick):
                ax_top.lines(segs_t[pick], 1.0, viridis((c + 0.5) / bins), chain=True)
        _colour_bar(canvas, cbar_box, t_lo, t_hi)
    canvas.lines(spine, 0.8, "#bbbbbb")
    # '.' markers of 1.5 pt: a 0.75 pt disc with a 1 pt edge of the same colour
    ax_top.discs(rest[shown, :2], 1.75, "#444444")
    label = "tip paths, from above" + (f"\n(sway ×{scale:g})" if scale != 1 else "")
    if shown.size < tips.size:
        label += f"\n{shown.size} of {tips.size} tips"
    canvas.text(0.5 * (c0 + c1), r0 - float(canvas.px(6.0)), label, size_pt=9, color="#333333", ha="center",
                va="baseline")
    # Scale bar of 1 m (or a tenth of the span for small trees).
    bar = 10 ** np.floor(np.log10(span / 2))
    bx, by = cx - 0.9 * half, cy - 0.9 * half
    bar_px = ax_top.to_px(np.array([[bx, by], [bx + bar, by]]))
    bar_px[:, 1] = np.floor(bar_px[0, 1]) + 0.5  # on a pixel row, as matplotlib snaps a level line
    canvas.lines(bar_px[None], 1.5, "#333333")
    ax_top.text(bx + 0.5 * bar, by + 0.02 * half, f"{bar:g} m", ha="center", va="bottom", size_pt=7, color="#000000")

    title = _figure_title(motion, max_tip)
    if exaggerate != 1:
        title += f"  ·  side views: sway ×{exaggerate:g}"
    if tree.skeleton.point_radius.max() > _radius_cap(tree):
        title += f"  ·  widths drawn at most {2 * _radius_cap(tree):.2g} m"
    canvas.text(left * dpi, 0.12 * dpi, title, ha="left", va="top", size_pt=10, color="#222222")

    with atomic_output(target) as tmp:
        canvas.save_png(tmp)
    return PreviewReport(path=target, moment_time=times, max_tip_displacement=max_tip, tip_scale=scale,
                         exaggeration=float(exaggerate))


def _frame(c0: int, r0: int, c1: int, r1: int) -> np.ndarray:
    """The four sides of a pixel box as lines through the pixel centres of its edge (matplotlib snaps spines so)."""
    a0, b0, a1, b1 = c0 + 0.5, r0 + 0.5, c1 - 0.5, r1 - 0.5
    return np.array([[[a0, b0], [a1, b0]], [[a1, b0], [a1, b1]], [[a1, b1], [a0, b1]], [[a0, b1], [a0, b0]]])


def _colour_bar(canvas, box, t_lo: float, t_hi: float) -> None:
    """A horizontal viridis bar from ``t_lo`` to ``t_hi`` [s] in ``box`` (figure fractions), ticked below, labelled."""
    from treesway.raster import nice_ticks, tick_labels, viridis

    cax = canvas.axes(box, (t_lo, t_hi), (0.0, 1.0))
    c0, r0, c1, r1 = cax.clip()
    if c1 <= c0 or r1 <= r0:
        return
    centre = (np.arange(c0, c1) + 0.5 - cax.x0) / max(cax.w, 1e-9)
    canvas.image(c0, r0, np.broadcast_to(viridis(centre)[None], (r1 - r0, c1 - c0, 3)))
    canvas.lines(_frame(c0, r0, c1, r1), 0.8, "#000000")
    length_pt = cax.w * 72.0 / canvas.dpi
    ticks = nice_ticks(t_lo, t_hi, int(np.clip(np.floor(length_pt / (7 * 3)), 1, 9)))
    tick = float(canvas.px(3.5))
    cols = cax.to_px(np.stack([ticks, np.zeros_like(ticks)], axis=1))[:, 0]
    snapped = np.floor(cols) + 0.5  # thin upright lines on pixel centres, as matplotlib snaps them
    canvas.lines(np.array([[[x, r1], [x, r1 + tick]] for x in snapped]).reshape(-1, 2, 2), 0.8, "#000000")
    for x, text in zip(cols, tick_labels(ticks)):
        canvas.text(float(x), r1 + tick + float(canvas.px(3.5)), text, size_pt=7, ha="center", va="top")
    label_row = r1 + tick + float(canvas.px(3.5)) + canvas.text_height(7) + float(canvas.px(4.0))
    canvas.text(0.5 * (c0 + c1), label_row, "time [s]", size_pt=8, ha="center", va="top")


def render_gif(
    motion: Motion,
    path: str | os.PathLike,
    *,
    exaggerate: float | None = None,
    height_pixels: int = 360,
    max_frames: int = _MAX_GIF_FRAMES,
) -> PreviewReport:
    """Write an animated GIF of the sway, seen from the side across the main sway direction.

    Args:
        motion: the sway to animate.
        path: output ``.gif`` (written atomically).
        exaggerate: factor applied to every displacement (1 = true scale; None = as
            :func:`render_preview`); each frame says when it is not 1.
        height_pixels: picture height [px].
        max_frames: at most this many frames (every k-th frame is kept; the GIF still plays in
            real time).

    Returns:
        A :class:`PreviewReport` (``moment_time`` = the times of the GIF's frames).
    """
    _check_motion(motion)
    if exaggerate is not None and not (exaggerate > 0 and np.isfinite(exaggerate)):
        raise ValueError(f"exaggerate must be a positive number or None, got {exaggerate!r}")
    if int(max_frames) < 1:
        raise ValueError(f"max_frames must be >= 1, got {max_frames!r}")
    target = Path(path)
    if target.suffix.lower() != ".gif":
        raise ValueError(f"animation path must end in .gif, got {str(target)!r}")

    import matplotlib

    matplotlib.use("Agg", force=False)
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.collections import LineCollection
    from matplotlib.figure import Figure
    from PIL import Image

    tree = motion.node_tree
    rest = tree.node_position
    disp = motion.displacement()
    stride = max(1, int(np.ceil(motion.frame_count / int(max_frames))))
    frames = np.arange(0, motion.frame_count, stride)
    h = sway_direction(motion)
    side = lambda p: np.stack([p @ h, p[:, 2]], axis=1)  # noqa: E731
    tips = _tip_nodes(tree)
    max_tip = float(np.linalg.norm(disp[:, tips], axis=2).max()) if tips.size else 0.0
    if exaggerate is None:
        exaggerate = _auto_exaggeration(float(np.ptp(tree.skeleton.point_position[:, 2])), max_tip)
    pts = [skeleton_point_position(tree, rest + exaggerate * disp[f]) for f in frames]
    all2 = np.concatenate([side(p) for p in [tree.skeleton.point_position, *pts]])
    r_max = min(float(tree.skeleton.point_radius.max()), _radius_cap(tree))
    h_lo, h_hi = all2[:, 0].min() - r_max, all2[:, 0].max() + r_max
    z_hi = all2[:, 1].max() + r_max
    z_lo = min(0.0, all2[:, 1].min())
    height = z_hi - z_lo
    pad = 0.08 * height
    w_m = (h_hi - h_lo) + 2 * pad
    h_m = height + 2 * pad
    dpi = 100
    fig_h = height_pixels / dpi
    fig_w = max(fig_h * w_m / h_m, 0.6 * fig_h)  # a slender tree still gets room to sway
    fig = Figure(figsize=(fig_w, fig_h), dpi=dpi)
    FigureCanvasAgg(fig)
    ax = fig.add_axes([0, 0, 1, 1])
    ax.set_xlim(0.5 * (h_lo + h_hi) - 0.5 * fig_w / fig_h * h_m, 0.5 * (h_lo + h_hi) + 0.5 * fig_w / fig_h * h_m)
    ax.set_ylim(z_lo - pad, z_hi + pad)
    ax.set_aspect("equal", adjustable="box")
    ax.axis("off")
    ax.fill_between([-1e3, 1e3], 0.0, z_lo - 10.0 * height, color="white", zorder=3, lw=0)
    ax.plot([-1e3, 1e3], [0, 0], color=_GROUND, lw=2.0, zorder=4)
    ghost_segs, ghost_r = _segments(tree, tree.skeleton.point_position, side)
    ghost = LineCollection(ghost_segs, colors=_GHOST, capstyle="round", zorder=1)
    ax.add_collection(ghost)
    wood = LineCollection(ghost_segs, colors=_WOOD, capstyle="round", zorder=2)
    ax.add_collection(wood)
    label = ax.text(0.03, 0.97, "", transform=ax.transAxes, ha="left", va="top", fontsize=9, color="#333333")
    widths = _line_widths(ax, ghost_r)
    ghost.set_linewidths(widths)
    leaf_xy, leaf_size = _leaf_xy(tree, tree.skeleton.point_position, side)
    leaf_sc = None
    if leaf_xy.shape[0]:
        leaf_sc = ax.scatter(leaf_xy[:, 0], leaf_xy[:, 1], s=np.maximum(leaf_size * _pt_per_m(ax), 1.2) ** 2,
                             c=_LEAF, alpha=0.55, linewidths=0, zorder=2.5)
    images = []
    palette = None
    for f, p in zip(frames, pts):
        segs, rad = _segments(tree, p, side)
        wood.set_segments(segs)
        wood.set_linewidths(_line_widths_fast(widths, ghost_r, rad))
        if leaf_sc is not None:
            leaf_sc.set_offsets(_leaf_xy(tree, p, side)[0])
        text = f"t = {motion.frame_time[f]:.2f} s"
        if exaggerate != 1:
            text += f"  (sway ×{exaggerate:g})"
        label.set_text(text)
        fig.canvas.draw()
        rgba = np.asarray(fig.canvas.buffer_rgba())
        frame_rgb = Image.fromarray(rgba[..., :3].copy())
        if palette is None:  # one palette for every frame: no colour flicker, and smaller files
            palette = frame_rgb.quantize(colors=48, method=Image.Quantize.MEDIANCUT)
        images.append(frame_rgb.quantize(palette=palette, dither=Image.Dither.NONE))
    duration_ms = int(round(1000.0 * stride / motion.frame_rate))
    buf = io.BytesIO()
    images[0].save(buf, format="GIF", save_all=True, append_images=images[1:], duration=max(duration_ms, 20), loop=0,
                   optimize=True)
    with atomic_output(target) as tmp:
        tmp.write_bytes(buf.getvalue())
    return PreviewReport(path=target, moment_time=motion.frame_time[frames], max_tip_displacement=max_tip,
                         tip_scale=1.0, exaggeration=float(exaggerate))


def _line_widths_fast(ref_width: np.ndarray, ref_radius: np.ndarray, radius: np.ndarray) -> np.ndarray:
    """Widths for radii on the same axes as a reference (the scale pt/m is shared)."""
    big = int(np.argmax(ref_radius))
    if ref_radius[big] <= 0:
        return np.full(radius.shape, _MIN_LINE_WIDTH)
    pt_per_m = ref_width[big] / (2.0 * ref_radius[big])
    return np.maximum(2.0 * radius * pt_per_m, _MIN_LINE_WIDTH)


def write_preview(motion: Motion, path: str | os.PathLike, **options) -> PreviewReport:
    """Write a preview chosen by the file's suffix: ``.png`` (moments + tip paths) or ``.gif`` (animation).

    Raises:
        ValueError: for another suffix.
    """
    suffix = Path(path).suffix.lower()
    if suffix == ".png":
        return render_preview(motion, path, **options)
    if suffix == ".gif":
        return render_gif(motion, path, **options)
    raise ValueError(f"preview file must end in .png or .gif, got {str(path)!r}")


def render_tree_sheet(
    trees: list[tuple[str, NodeTree]],
    path: str | os.PathLike,
    *,
    height_inches: float = 4.0,
    dpi: int = 110,
) -> Path:
    """A contact sheet: every tree from the side at rest, side by side at one scale, named and measured.

    Args:
        trees: (name, NodeTree) pairs, drawn left to right.
        path: output ``.png`` (written atomically).
        height_inches: figure height [in]; the width follows from the trees (one metre scale).
        dpi: resolution [pixels per inch].
    """
    if not trees:
        raise ValueError("render_tree_sheet needs at least one tree")
    target = Path(path)
    if target.suffix.lower() != ".png":
        raise ValueError(f"sheet path must end in .png, got {str(target)!r}")
    import matplotlib

    matplotlib.use("Agg", force=False)
    from matplotlib.figure import Figure

    side = lambda p: p[:, [0, 2]]  # noqa: E731  (seen along +Y)
    boxes = []
    for _, tree in trees:
        xy = side(tree.skeleton.point_position)
        boxes.append((xy[:, 0].min(), xy[:, 0].max(), xy[:, 1].max()))
    top = max(b[2] for b in boxes)
    gap = 0.12 * top
    widths = [max(b[1] - b[0], 0.42 * top) for b in boxes]  # room for the labels
    total = sum(widths) + gap * (len(trees) + 1)
    y_lo, y_hi = -0.14 * top, 1.08 * top
    fig_w = height_inches * total / (y_hi - y_lo)
    fig = Figure(figsize=(fig_w, height_inches), dpi=dpi)
    ax = fig.add_axes([0, 0, 1, 1])
    ax.set_xlim(0, total)
    ax.set_ylim(y_lo, y_hi)
    ax.set_aspect("equal", adjustable="box")
    ax.axis("off")
    pt_per_m = _pt_per_m(ax)
    x = gap
    for (name, tree), (x0, x1, z1), w in zip(trees, boxes, widths):
        dx = x + 0.5 * w - 0.5 * (x0 + x1)
        segs, rad = _segments(tree, tree.skeleton.point_position, side)
        segs[..., 0] += dx
        _compound_lines(ax, segs, np.maximum(2.0 * rad * pt_per_m, _MIN_LINE_WIDTH), _WOOD, zorder=2)
        leaf_xy, leaf_size = _leaf_xy(tree, tree.skeleton.point_position, side)
        if leaf_xy.shape[0]:
            ax.scatter(leaf_xy[:, 0] + dx, leaf_xy[:, 1], s=np.maximum(leaf_size * pt_per_m, 0.8) ** 2, c=_LEAF,
                       alpha=0.6, linewidths=0, zorder=2.5)
        height = float(np.ptp(tree.skeleton.point_position[:, 2]))
        ax.text(x + 0.5 * w, -0.04 * top, f"{name}\n{height:.1f} m, {tree.skeleton.leaf_count} leaves",
                ha="center", va="top", fontsize=8, color="#333333", zorder=5)
        x += w + gap
    ax.fill_between([0, total], 0.0, y_lo, color="white", zorder=3, lw=0)
    ax.plot([0, total], [0, 0], color=_GROUND, lw=1.5, zorder=4)
    with atomic_output(target) as tmp:
        fig.savefig(tmp, format="png", dpi=dpi, facecolor="white")
    return target
