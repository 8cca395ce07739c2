"""Physical properties of wood, foliage and air that the sway model is built from (SI units)."""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

__all__ = ["Material"]


@dataclass(frozen=True)
class Material:
    """Material and environment of a tree; every value in SI units.

    Attributes:
        youngs_modulus: E of green wood along the grain [Pa].
        density: rho of green wood [kg/m^3].
        poisson_ratio: for the shear/torsion modulus G = E / (2 (1 + nu)) [unitless].
        damping_ratio: modal damping ratio zeta the air-damping term is sized for [unitless].
        leaf_mass_per_area: fresh foliage mass per one-sided leaf area [kg/m^2].
        wood_drag_coefficient: C_d of a branch in cross-flow (a cylinder) [unitless].
        leaf_drag_coefficient: C_d of foliage per one-sided leaf area [unitless].
        air_density: rho_air [kg/m^3].
        gravity: magnitude of gravitational acceleration, acting along -Z [m/s^2].
    """

    youngs_modulus: float = 8.0e9
    density: float = 800.0
    poisson_ratio: float = 0.3
    damping_ratio: float = 0.05
    leaf_mass_per_area: float = 0.15
    wood_drag_coefficient: float = 1.2
    leaf_drag_coefficient: float = 0.4
    air_density: float = 1.225
    gravity: float = 9.81

    def __post_init__(self) -> None:
        positive = ("youngs_modulus", "density", "air_density")
        for f in fields(self):
            value = getattr(self, f.name)
            if not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ValueError(f"Material.{f.name} must be a finite number, got {value!r}")
            if f.name in positive and value <= 0:
                raise ValueError(f"Material.{f.name} must be > 0, got {value!r}")
            if value < 0:
                raise ValueError(f"Material.{f.name} must be >= 0, got {value!r}")
        if not self.poisson_ratio < 0.5:
            raise ValueError(f"Material.poisson_ratio must be < 0.5, got {self.poisson_ratio!r}")

    @property
    def shear_modulus(self) -> float:
        """G = E / (2 (1 + nu)) [Pa]."""
        return self.youngs_modulus / (2.0 * (1.0 + self.poisson_ratio))

    @property
    def wave_speed(self) -> float:
        """Axial wave speed sqrt(E / rho) [m/s]; sets the explicit step for a physical axial stiffness."""
        return math.sqrt(self.youngs_modulus / self.density)
