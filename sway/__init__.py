"""sway: the node model of Kono, Sato & Chiba, wind fields and integrators (NodeTree -> Motion)."""

from sway.integrators.auto import IntegratorAuto
from sway.integrators.base import Integrator, max_angular_frequency
from sway.integrators.implicit import ImplicitMethod, IntegratorImplicit
from sway.integrators.modal import IntegratorModal
from sway.integrators.symplectic import IntegratorSymplecticEuler
from sway.integrators.verlet import IntegratorVerlet
from sway.registry import INTEGRATORS, integrator_class, integrator_names, register_integrator
from sway.simulate import simulate
from sway.forces import NodeForce, SpringForce, TimeForce
from sway.material import Material
from sway.model import AxialMode, ModelReading, SagFreeError, SwayModel, build_model
from sway.motion import Motion, SwayDivergedError, SwayStatus
from sway.state import SwayState
from sway.wind import (
    WIND_TYPES,
    Wind,
    WindCalm,
    WindGust,
    WindSine,
    WindTurbulent,
    wind_from_name,
    wind_names,
)

__all__ = [
    "AxialMode",
    "INTEGRATORS",
    "ImplicitMethod",
    "Integrator",
    "IntegratorAuto",
    "IntegratorImplicit",
    "IntegratorModal",
    "IntegratorSymplecticEuler",
    "IntegratorVerlet",
    "Material",
    "ModelReading",
    "Motion",
    "NodeForce",
    "SagFreeError",
    "SpringForce",
    "SwayDivergedError",
    "SwayModel",
    "SwayState",
    "SwayStatus",
    "TimeForce",
    "WIND_TYPES",
    "Wind",
    "WindCalm",
    "WindGust",
    "WindSine",
    "WindTurbulent",
    "build_model",
    "integrator_class",
    "integrator_names",
    "max_angular_frequency",
    "register_integrator",
    "simulate",
    "wind_from_name",
    "wind_names",
]
