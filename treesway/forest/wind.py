"""One wind for the whole scene, sampled where each tree stands (so a gust crosses the forest).

:func:`scene_wind` builds the scene's one ``sway.wind.Wind`` from the same settings a single bake
takes (:class:`treesway.config.WindSettings`, through :func:`treesway.pipeline.make_wind`).
:func:`tree_wind` gives one tree a view of it in the tree's own frame: the tree's nodes are
tree-local (its root at the origin, turned by its yaw), so the view samples the scene field at
``position + R(yaw) x`` and turns the velocity back into the tree's frame. Every tree therefore
sees the one frozen turbulent field (carried at the mean speed) and the one travelling gust front:
a tree ``s`` metres further downwind sees the same gust ``s / U`` seconds later.

The gust and sine winds switch on everywhere at once unless given a ``front_speed``; a scene's wind
gets ``front_speed`` = its own speed (the air carries the front) when the settings leave it out, so
the gust runs through the forest. A turbulent wind needs nothing: its field is carried at ``U``.

Both objects are frozen dataclasses holding plain data and numpy arrays: they pickle (Dask ships
them to workers) and report ``to_dict()`` (the settings hash of a tree's layer includes where it
stands).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from sway.wind import Wind, WindGust, WindSine

__all__ = ["WindAtTree", "scene_wind", "tree_wind"]


def scene_wind(settings: Any = None, *, seed: int | None = None) -> Wind:
    """The scene's one wind.

    Args:
        settings: a :class:`treesway.config.WindSettings` (the scene's ``[wind]`` table as a bake
            takes it), a ``sway.wind.Wind`` (used as it is, but see below), or None (the default
            wind: turbulent, 7 m/s, intensity 0.2).
        seed: the turbulent wind's seed when the settings give none (default 0, as a bake's).

    A gust or sine wind without a ``front_speed`` gets its own speed (the sine: ``|mean|``) as the
    front speed, so that its front travels through the scene instead of striking every tree at once.
    """
    from treesway.config import WindSettings

    if settings is None:
        settings = WindSettings()
    if isinstance(settings, WindSettings):
        wind = settings.build(seed)
    elif isinstance(settings, Wind):
        wind = settings
    else:
        raise TypeError(f"scene wind settings must be a treesway.config.WindSettings, a sway.wind.Wind or None, "
                        f"got {type(settings).__name__}")
    if isinstance(wind, WindGust) and wind.front_speed is None and wind.speed > 0:
        wind = _replace(wind, front_speed=wind.speed)
    elif isinstance(wind, WindSine) and wind.front_speed is None and abs(wind.mean) > 0:
        wind = _replace(wind, front_speed=abs(wind.mean))
    return wind


def _replace(wind: Wind, **changes) -> Wind:
    import dataclasses

    return dataclasses.replace(wind, **changes)


def _yaw_matrix(yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@dataclass(frozen=True, eq=False)
class WindAtTree(Wind):
    """The scene's wind seen in one tree's frame: ``u_tree(t, x) = R^T u_scene(t, position + R x)``.

    Attributes:
        scene: the scene's wind.
        position: [m] (3,) where the tree's root stands in the scene.
        yaw: [rad] the tree's turn about Z (R turns tree-local vectors into the scene frame).
    """

    scene: Wind
    position: tuple[float, float, float]
    yaw: float = 0.0

    name = "at-tree"

    def __post_init__(self) -> None:
        if not isinstance(self.scene, Wind):
            raise TypeError(f"WindAtTree.scene must be a sway.wind.Wind, got {type(self.scene).__name__}")
        p = np.asarray(self.position, dtype=np.float64).reshape(-1)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise ValueError(f"WindAtTree.position must be 3 finite numbers [m], got {self.position!r}")
        yaw = float(self.yaw)
        if not math.isfinite(yaw):
            raise ValueError(f"WindAtTree.yaw must be finite [rad], got {self.yaw!r}")
        object.__setattr__(self, "position", tuple(float(v) for v in p))
        object.__setattr__(self, "yaw", yaw)

    def velocity(self, time: float, position: np.ndarray) -> np.ndarray:
        x = np.asarray(position, dtype=np.float64)
        if x.ndim != 2 or x.shape[1] != 3:
            raise ValueError(f"wind position must have shape (N, 3), got {x.shape}")
        p = np.asarray(self.position)
        if self.yaw == 0.0:
            return self.scene.velocity(time, x + p)
        r = _yaw_matrix(self.yaw)
        u = np.asarray(self.scene.velocity(time, x @ r.T + p))
        return u @ r  # R^T u for each row

    def max_speed(self) -> float:
        return self.scene.max_speed()

    def describe(self) -> str:
        where = ", ".join(f"{v:.4g}" for v in self.position)
        turn = f", yaw {math.degrees(self.yaw):.4g} deg" if self.yaw else ""
        return f"the scene's wind at ({where}) m{turn}: {self.scene.describe()}"

    def to_dict(self) -> dict:
        return {"name": self.name, "position": list(self.position), "yaw": self.yaw, "scene": self.scene.to_dict()}


def tree_wind(scene: Wind, position, *, yaw: float = 0.0) -> WindAtTree:
    """The scene's wind ``scene`` as the tree standing at ``position`` [m] (3,), turned by ``yaw`` [rad], feels it.

    The tree's nodes are tree-local (root at the origin); the view adds the tree's position (and
    turns by its yaw), so all trees share one field.
    """
    return WindAtTree(scene, tuple(np.asarray(position, dtype=np.float64).reshape(-1)), float(yaw))
