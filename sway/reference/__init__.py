"""Independent references, apart from the production path (nothing outside tests and benchmarks
imports them): :mod:`sway.reference.model_loop` the per-node loop oracle of the node model, and
:mod:`sway.reference.beam` the finite-element yardstick (Euler-Bernoulli frame)."""
