"""The mutable simulation state of one tree: time, node positions and velocities."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["SwayState"]


@dataclass(eq=False)
class SwayState:
    """Where the nodes are and how fast they move at one instant (the only mutable sway object).

    Attributes:
        time: simulation time [s].
        position: [m], shape (node_count, 3), float64, C-contiguous.
        velocity: [m/s], shape (node_count, 3), float64, C-contiguous.
    """

    time: float
    position: np.ndarray
    velocity: np.ndarray

    def __post_init__(self) -> None:
        if not isinstance(self.time, (int, float, np.floating, np.integer)) or not math.isfinite(float(self.time)):
            raise ValueError(f"SwayState.time must be a finite number of seconds, got {self.time!r}")
        self.time = float(self.time)
        self.position = np.ascontiguousarray(self.position, dtype=np.float64)
        self.velocity = np.ascontiguousarray(self.velocity, dtype=np.float64)
        if self.position.ndim != 2 or self.position.shape[1] != 3:
            raise ValueError(f"SwayState.position must have shape (node_count, 3), got {self.position.shape}")
        if self.velocity.shape != self.position.shape:
            raise ValueError(
                f"SwayState.velocity must have the shape of position {self.position.shape}, got {self.velocity.shape}"
            )

    @property
    def node_count(self) -> int:
        return int(self.position.shape[0])

    def copy(self) -> "SwayState":
        """An independent copy (arrays copied)."""
        return SwayState(self.time, self.position.copy(), self.velocity.copy())

    def assign(self, other: "SwayState") -> None:
        """Copy ``other``'s time, positions and velocities into this state's arrays (no allocation)."""
        if other.position.shape != self.position.shape:
            raise ValueError(f"SwayState.assign: shape {other.position.shape} does not match {self.position.shape}")
        self.time = float(other.time)
        np.copyto(self.position, other.position)
        np.copyto(self.velocity, other.velocity)
