"""Reproducible placement of a scene's trees: species by weight, Poisson-disc spacing by species size, on the ground.

Every random choice comes from one ``numpy.random.Generator`` seeded by the scene's seed, drawn in a
fixed order (species, growth seeds, yaws, then positions), so the same scene file places the same
trees. Positions are drawn by dart throwing (the Poisson-disc process): a tree is accepted where it
keeps the spacing to every tree placed before it, the spacing of two trees being the mean of their
species' spacings; a species' spacing is its crown diameter unless the scene gives one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from treesway.forest.scene import Ground, Scene

__all__ = ["TreePlacement", "place_trees", "species_spacing", "ground_height", "PlacementError",
           "ATTEMPTS_PER_TREE"]

# Candidate positions tried for one tree before the area counts as full.
ATTEMPTS_PER_TREE = 200
# The least spacing of a species [m] (a sapling's crown may be a few centimetres wide).
MIN_SPACING = 0.5


class PlacementError(ValueError):
    """The trees do not fit the area at their spacing."""


@dataclass(frozen=True)
class TreePlacement:
    """One tree of the scene.

    Attributes:
        index: its number in the scene (0 ..).
        species: the species' name (``SpeciesEntry.name``).
        growth_seed: seed of its growth (stochastic rules, Weber-Penn expansion).
        position: [m] (3,) where its root stands, on the ground.
        yaw: [rad] its turn about the vertical axis.
        source: the species' preset name or rule-file path.
        spacing: [m] its species' spacing.
    """

    index: int
    species: str
    growth_seed: int
    position: np.ndarray
    yaw: float
    source: str = ""
    spacing: float = 0.0

    @property
    def name(self) -> str:
        """The prim name of the tree in the forest stage (``Tree_0007``)."""
        return f"Tree_{self.index:04d}"

    def to_dict(self) -> dict:
        return {"index": self.index, "species": self.species, "growthSeed": self.growth_seed,
                "position": [float(v) for v in self.position], "yaw": float(self.yaw), "source": self.source,
                "spacing": float(self.spacing)}


@lru_cache(maxsize=64)
def _grown_crown_diameter(source: str) -> float:
    from treesway.pipeline import grow_tree_report

    tree = grow_tree_report(source).tree
    p = tree.skeleton.point_position
    radial = np.hypot(p[:, 0] - p[0, 0], p[:, 1] - p[0, 1])
    return float(2.0 * radial.max()) if len(p) else 0.0


def species_spacing(entry) -> float:
    """[m] the spacing of a species: its ``spacing``, else the crown diameter of the tree its rules
    grow with their own seed (at least :data:`MIN_SPACING`)."""
    if entry.spacing is not None:
        return float(entry.spacing)
    return max(MIN_SPACING, _grown_crown_diameter(entry.source))


@lru_cache(maxsize=8)
def _height_image(path: str) -> np.ndarray:
    from PIL import Image

    with Image.open(path) as im:
        if im.mode in ("I", "I;16", "I;16B", "I;16L"):
            arr = np.asarray(im.convert("I"), dtype=np.float64) / 65535.0
        elif im.mode == "F":
            arr = np.asarray(im, dtype=np.float64)
            top = arr.max()
            arr = arr / top if top > 0 else arr
        else:
            arr = np.asarray(im.convert("L"), dtype=np.float64) / 255.0
    arr = np.clip(arr, 0.0, 1.0)
    arr.setflags(write=False)
    return arr


def ground_height(ground: Ground, xy: np.ndarray) -> np.ndarray:
    """[m] height of the ground at points ``xy`` [m] (n, 2): flat, or the height map bilinearly.

    The height map's pixel (row r, column c) is centred on x = -size_x/2 + (c + 1/2) size_x / W,
    y = size_y/2 - (r + 1/2) size_y / H (row 0 is the +y edge, as the picture is seen from above);
    black is ``height_range[0]``, white ``height_range[1]``; beyond the outer pixel centres the edge holds.
    """
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    if ground.kind == "flat":
        return np.full(len(xy), float(ground.height))
    img = _height_image(str(ground.image))
    h, w = img.shape
    sx, sy = ground.size
    c = (xy[:, 0] + sx / 2.0) * w / sx - 0.5
    r = (sy / 2.0 - xy[:, 1]) * h / sy - 0.5
    c = np.clip(c, 0.0, w - 1.0)
    r = np.clip(r, 0.0, h - 1.0)
    c0 = np.minimum(np.floor(c).astype(int), max(w - 2, 0))
    r0 = np.minimum(np.floor(r).astype(int), max(h - 2, 0))
    c1 = np.minimum(c0 + 1, w - 1)
    r1 = np.minimum(r0 + 1, h - 1)
    fc, fr = c - c0, r - r0
    v = (img[r0, c0] * (1 - fc) * (1 - fr) + img[r0, c1] * fc * (1 - fr)
         + img[r1, c0] * (1 - fc) * fr + img[r1, c1] * fc * fr)
    lo, hi = ground.height_range
    return lo + (hi - lo) * v


def place_trees(scene: Scene, *, spacing: dict[str, float] | None = None) -> list[TreePlacement]:
    """The trees of ``scene``: species by weight, positions by Poisson-disc dart throwing, on the ground.

    Args:
        scene: the :class:`~treesway.forest.scene.Scene`.
        spacing: [m] species name -> spacing, to override :func:`species_spacing` (e.g. known sizes).

    Raises:
        PlacementError: the trees do not fit the area at their spacing (the message says how many did).
    """
    rng = np.random.default_rng(scene.seed)
    n = scene.count
    weights = np.array([s.weight for s in scene.species], dtype=np.float64)
    kinds = rng.choice(len(scene.species), size=n, p=weights / weights.sum())
    seeds = rng.integers(0, 2**31 - 1, size=n)
    yaws = rng.uniform(0.0, 2.0 * math.pi, size=n)
    given = spacing or {}
    space = np.array([given[s.name] if s.name in given else species_spacing(s) for s in scene.species])
    radius = space[kinds]
    xy = _dart_throw(rng, radius, scene)
    z = ground_height(scene.ground, xy)
    out = []
    for i in range(n):
        entry = scene.species[int(kinds[i])]
        pos = np.array([xy[i, 0], xy[i, 1], z[i]], dtype=np.float64)
        pos.setflags(write=False)
        out.append(TreePlacement(index=i, species=entry.name, growth_seed=int(seeds[i]), position=pos,
                                 yaw=float(yaws[i]), source=entry.source, spacing=float(radius[i])))
    return out


def _dart_throw(rng: np.random.Generator, spacing: np.ndarray, scene: Scene) -> np.ndarray:
    """(n, 2) positions: each accepted where its distance to every earlier one is at least the mean of the
    two spacings; a grid of cells of the largest spacing keeps the check local."""
    n = len(spacing)
    ax, ay = scene.area
    cx, cy = scene.center
    lo = np.array([cx - ax / 2.0, cy - ay / 2.0])
    cell = float(spacing.max()) if n else 1.0
    grid: dict[tuple[int, int], list[int]] = {}
    xy = np.empty((n, 2))
    for i in range(n):
        cand = lo + rng.uniform(0.0, 1.0, size=(ATTEMPTS_PER_TREE, 2)) * (ax, ay)
        placed = False
        for p in cand:
            gx, gy = int((p[0] - lo[0]) // cell), int((p[1] - lo[1]) // cell)
            ok = True
            for dx in (-1, 0, 1):
                for dy in (-1, 0, 1):
                    for j in grid.get((gx + dx, gy + dy), ()):
                        need = 0.5 * (spacing[i] + spacing[j])
                        if (xy[j, 0] - p[0]) ** 2 + (xy[j, 1] - p[1]) ** 2 < need * need:
                            ok = False
                            break
                    if not ok:
                        break
                if not ok:
                    break
            if ok:
                xy[i] = p
                grid.setdefault((gx, gy), []).append(i)
                placed = True
                break
        if not placed:
            raise PlacementError(
                f"placed {i} of {n} trees: the area {ax:g} x {ay:g} m is full at the species' spacing "
                f"({', '.join(f'{s:.3g}' for s in sorted(set(spacing.tolist())))} m): give a larger area, fewer "
                "trees (count, density) or a smaller spacing ([[species]] spacing = ...)")
    return xy
