"""Old import path of the integrators and :func:`simulate`, kept as a re-export.

The code moved: :mod:`sway.integrators` (one module per method), :mod:`sway.registry` (the names),
:mod:`sway.simulate` (the run loop).
"""

from sway.integrators.base import Integrator, max_angular_frequency
from sway.integrators.implicit import ImplicitMethod, IntegratorImplicit
from sway.integrators.symplectic import IntegratorSymplecticEuler
from sway.integrators.verlet import IntegratorVerlet
from sway.registry import INTEGRATORS, integrator_class, integrator_names, register_integrator
from sway.simulate import simulate

__all__ = [
    "Integrator",
    "IntegratorSymplecticEuler",
    "IntegratorVerlet",
    "IntegratorImplicit",
    "ImplicitMethod",
    "INTEGRATORS",
    "integrator_class",
    "integrator_names",
    "register_integrator",
    "max_angular_frequency",
    "simulate",
]
