"""growth: L-system rewriting, the 3D turtle, and automatic placement of simulation nodes."""

from growth.nodes import NodeTree
from growth.skeleton import TreeSkeleton, TurtleSettings, WidthMode

__all__ = ["NodeTree", "TreeSkeleton", "TurtleSettings", "WidthMode"]
