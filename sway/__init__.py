"""sway: the node model of Kono, Sato & Chiba, wind fields and integrators (NodeTree -> Motion)."""

from sway.motion import Motion, SwayDivergedError, SwayStatus

__all__ = ["Motion", "SwayDivergedError", "SwayStatus"]
