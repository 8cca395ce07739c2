"""export: NodeTree + Motion to time-sampled USD (UsdSkel, skinned mesh, BasisCurves) and static meshes."""

__all__: list[str] = []
