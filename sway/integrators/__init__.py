"""The time integrators, one module per method; the names are in :mod:`sway.registry`.

* :mod:`sway.integrators.base` -- :class:`Integrator` (the family's base) and the model's frequencies,
* :mod:`sway.integrators.symplectic` -- semi-implicit (symplectic) Euler,
* :mod:`sway.integrators.verlet` -- velocity Verlet,
* :mod:`sway.integrators.implicit` -- backward Euler / trapezoid / BDF2 with a sparse Newton solve,
* :mod:`sway.integrators.modal` -- modal superposition (eigen-solve of the node model),
* :mod:`sway.integrators.oscillators` -- exact damped modal oscillators (the modal step),
* :mod:`sway.integrators.auto` -- picks modal or implicit from the motion.

Importing this package imports none of them.
"""
