"""Forests: a scene file of many trees, their placement, level of detail, shared wind and a distributed bake.

The pieces (each its own module, imported on use so ``treesway --help`` stays light):

- :mod:`treesway.forest.scene`: the scene file (TOML) -> :class:`~treesway.forest.scene.Scene`.
- :mod:`treesway.forest.placement`: reproducible Poisson-disc placement of the trees on the ground.
- :mod:`treesway.forest.camera`, :mod:`treesway.forest.lod`, :mod:`treesway.forest.wind`: the camera,
  the level of detail per tree, and the one wind of the scene sampled where each tree stands.
- :mod:`treesway.forest.bake`: one task per tree (on Dask, or in this process), one layer per tree,
  resumable by settings hash; :mod:`treesway.forest.stage`: the forest stage that payloads them.

See docs/forest.md.
"""

__all__: list[str] = []
