"""IntegratorImplicit's reused factorisations (modified Newton) against the refactor-every-step run."""

from __future__ import annotations

import numpy as np
import pytest

from sway.integrators.implicit import IntegratorImplicit
from sway.model import build_model
from sway.wind import WindTurbulent
from tests.sway.test_model_trees import tree29


def _run(model, wind, dt, steps, **options):
    integ = IntegratorImplicit(model, **options)
    a = model.rest_state()
    b = a.copy()
    integ.reset(a)
    out = []
    for _ in range(steps):
        integ.step(a, b, wind, dt)
        a, b = b, a
        out.append(a.position.copy())
    return np.array(out), integ


@pytest.mark.parametrize("axial, least_reused", [("physical", 50), ("softened", 150)])
def test_reused_factorisations_stay_within_a_hundredth_of_the_truncation_error_over_200_steps(axial, least_reused):
    """200 steps of 1/24 s in turbulent wind: the reused run factors far less often and ends up
    where the refactor-every-step run does, within 1 % of that run's own truncation error (its
    distance to the half-step run) at every step."""
    model = build_model(tree29(), axial=axial)
    wind = WindTurbulent(seed=2, mean_speed=5.0, mode_count=32)
    dt = 1.0 / 24.0
    fresh, f_integ = _run(model, wind, dt, 200, reuse_factorization=False)
    reused, r_integ = _run(model, wind, dt, 200)
    half, _ = _run(model, wind, dt / 2, 400, reuse_factorization=False)
    truncation = np.abs(half[1::2] - fresh).max()
    assert np.abs(fresh - model.rest_position).max() > 20 * truncation  # the tree does sway
    assert f_integ.factorizations >= 200 and f_integ.reused_steps == 0
    assert r_integ.reused_steps >= least_reused
    assert r_integ.factorizations <= 200 - least_reused
    assert np.abs(reused - fresh).max() <= 0.01 * truncation


def test_reuse_options_are_checked():
    model = build_model(tree29())
    for bad in ({"reuse_tolerance": 0.0}, {"reuse_contraction": 1.0}, {"reuse_iterations": 0}):
        with pytest.raises(ValueError, match=next(iter(bad))):
            IntegratorImplicit(model, **bad)
    with pytest.raises(TypeError, match="reuse_factorization"):
        IntegratorImplicit(model, reuse_factorization="yes")
    assert IntegratorImplicit(model).to_dict()["reuse_factorization"] is True
