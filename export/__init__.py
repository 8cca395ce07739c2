"""export: NodeTree + Motion to time-sampled USD (UsdSkel, skinned mesh, BasisCurves) and static meshes."""

# Submodules are imported by name (``export.usd`` needs usd-core; ``export.mesh`` only trimesh).
__all__: list[str] = ["usd", "mesh", "skinning", "tube"]
