"""The fused compiled explicit step (sway.kernels) against the per-node loop oracle and the numpy step."""

from __future__ import annotations

import numpy as np
import pytest

from sway.forces import SpringForce, TimeForce, total_force
from sway.integrate import IntegratorSymplecticEuler, IntegratorVerlet
from sway.kernels import ExplicitKernel
from sway.material import Material
from sway.model import build_model
from sway.reference.model_loop import ModelLoop
from sway.wind import WindGust
from tests.sway.frames import azimuth_frame
from tests.sway.test_model_trees import tree29

WOOD = Material()
TREES = {"tree29": tree29, "azimuth_frame": lambda: azimuth_frame(4)}
# (reading, torsion): both readings, torsion on and off (the literal reading has none)
VARIANTS = [("balanced", True), ("balanced", False), ("literal", False)]
_MODELS: dict = {}


def model_of(tree: str, reading: str, torsion: bool, **kw):
    key = (tree, reading, torsion, tuple(sorted(kw.items())))
    if key not in _MODELS:
        _MODELS[key] = build_model(TREES[tree](), WOOD, reading=reading, torsion=torsion, **kw)
    return _MODELS[key]


def deformed(model, seed: int, scale: float = 0.03):
    rng = np.random.default_rng(seed)
    x = model.rest_position + scale * rng.standard_normal(model.rest_position.shape)
    x[model.node_fixed] = model.rest_position[model.node_fixed]
    v = rng.standard_normal(x.shape)
    v[model.node_fixed] = 0.0
    return x, v, 4.0 * rng.standard_normal(x.shape)


@pytest.mark.parametrize("tree", sorted(TREES))
@pytest.mark.parametrize("reading,torsion", VARIANTS)
def test_compiled_force_equals_the_loop_oracle(tree, reading, torsion):
    model = model_of(tree, reading, torsion)
    assert model.torsion is torsion
    kernel = ExplicitKernel(model)
    oracle = ModelLoop(model)
    for seed in range(2):
        x, v, wind = deformed(model, seed)
        f_loop = oracle.internal_force(x)
        f = kernel.internal_force(x)
        scale = np.abs(f_loop).max()
        assert scale > 1.0  # a real deformation, not a rest state
        assert np.abs(f - f_loop).max() <= 1e-12 * scale
        total_loop = f_loop + oracle.drag_force(x, v, wind) + model.damping_force(v)
        total = kernel.total_force(x, v, wind)
        assert np.abs(total - total_loop).max() <= 1e-12 * np.abs(total_loop).max()
    # at rest the force is exactly what the numpy model gives (zero up to the balance round-off)
    assert np.abs(kernel.internal_force(model.rest_position) - model.internal_force(model.rest_position)).max() \
        <= 1e-12 * scale


def _kernel_run(model, method: str, wind, forces, h: float, steps: int, x0, v0):
    """The step loop of the explicit integrators, driven through the kernel directly."""
    kernel = ExplicitKernel(model)
    x, v = x0.copy(), v0.copy()
    t = 0.0
    if method == "symplectic-euler":
        for _ in range(steps):
            extra = total_force(forces, t, x, v) if forces else None
            kernel.symplectic_euler(x, v, wind.velocity(t, x), extra, h, x, v)
            t += h
        return x, v
    f_int = kernel.internal_force(x)
    x1, vh, vp = (np.empty_like(x) for _ in range(3))
    for _ in range(steps):
        extra = total_force(forces, t, x, v) if forces else None
        kernel.verlet_first_half(x, v, f_int, wind.velocity(t, x), extra, h, x1, vh, vp)
        t += h
        extra = total_force(forces, t, x1, vp) if forces else None
        kernel.verlet_second_half(x1, vp, vh, wind.velocity(t, x1), extra, h, f_int, v)
        x[...] = x1
    return x, v


def _numpy_run(model, cls, wind, forces, h, steps, x0, v0, **options):
    from sway.state import SwayState

    integ = cls(model, forces=forces, **options)
    a = SwayState(0.0, x0.copy(), v0.copy())
    b = a.copy()
    integ.reset(a)
    for _ in range(steps):
        integ.step(a, b, wind, h)
        a, b = b, a
    return a.position, a.velocity


@pytest.mark.parametrize("method,cls", [("symplectic-euler", IntegratorSymplecticEuler), ("verlet", IntegratorVerlet)])
@pytest.mark.parametrize("case", ["torsion", "literal", "inextensible-forces"])
def test_compiled_step_equals_the_numpy_step_over_300_steps(method, cls, case):
    tree = "azimuth_frame" if case == "torsion" else "tree29"
    if case == "literal":
        model = model_of(tree, "literal", False)
    elif case == "torsion":
        model = model_of(tree, "balanced", True)
    else:
        model = model_of(tree, "balanced", True, axial="inextensible")
    forces = ()
    if case == "inextensible-forces":
        tip = int(model.node_count - 1)
        forces = (TimeForce(lambda t: np.array([0.0, 2.0 * np.sin(9.0 * t), 0.0]), [tip]),
                  SpringForce(tip // 2, model.rest_position[tip // 2] + [0.05, 0.0, 0.0], 50.0, damping=0.5))
    wind = WindGust(speed=9.0, direction=(1.0, 0.3, 0.0))
    omega = cls(model).omega_max()
    h = 0.5 * 2.0 / omega
    x0 = model.rest_position.copy()
    v0 = np.zeros_like(x0)
    xa, va = _kernel_run(model, method, wind, forces, h, 300, x0, v0)
    xb, vb = _numpy_run(model, cls, wind, forces, h, 300, x0, v0)
    size = np.abs(x0 - x0[0]).max()
    assert np.abs(xb - x0).max() > 1e-5 * size  # the tree moved
    # equal to round-off: 1e-12 of the tree's size, and the velocity that error makes at omega_max
    assert np.abs(xa - xb).max() <= 1e-12 * size
    assert np.abs(va - vb).max() <= 1e-12 * omega * size


@pytest.mark.parametrize("cls", [IntegratorSymplecticEuler, IntegratorVerlet])
def test_integrators_step_with_the_kernel_by_default_and_equal_their_numpy_path(cls):
    from sway.state import SwayState

    model = model_of("azimuth_frame", "balanced", True)
    tip = int(model.node_count - 1)
    forces = (TimeForce(lambda t: np.array([0.0, 3.0, 0.0]) * (t > 1e-4), [tip]),)
    wind = WindGust(speed=8.0, direction=(0.2, 1.0, 0.0))
    compiled = cls(model, forces=forces)
    numpy_path = cls(model, forces=forces, kernel="numpy")
    assert compiled.kernel == "compiled" and numpy_path.kernel == "numpy"
    assert compiled.to_dict()["kernel"] == "compiled"
    h = compiled.stable_step()
    # in place (state_in is state_out) for the compiled run, ping-pong for the numpy one
    a = model.rest_state()
    b, c = model.rest_state(), model.rest_state()
    for _ in range(200):
        compiled.step(a, a, wind, h)
        numpy_path.step(b, c, wind, h)
        b, c = c, b
    size = np.abs(model.rest_position - model.rest_position[0]).max()
    assert np.abs(b.position - model.rest_position).max() > 1e-6 * size
    assert a.time == pytest.approx(b.time)
    assert np.abs(a.position - b.position).max() <= 1e-12 * size
    assert np.abs(a.velocity - b.velocity).max() <= 1e-12 * compiled.omega_max() * size
    # a state changed from outside between steps is taken as it is (no stale kept force)
    a2 = SwayState(a.time, a.position + 1e-4, a.velocity.copy())
    b2 = SwayState(a.time, a.position + 1e-4, a.velocity.copy())
    compiled.step(a2, a2, wind, h)
    numpy_path.step(b2, b2, wind, h)
    assert np.abs(a2.velocity - b2.velocity).max() <= 1e-12 * compiled.omega_max() * size


def test_kernel_option_is_checked():
    model = model_of("tree29", "balanced", True)
    with pytest.raises(ValueError, match="kernel"):
        IntegratorSymplecticEuler(model, kernel="fortran")
