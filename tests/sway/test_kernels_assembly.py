"""The compiled assembly of the stiffness and velocity Jacobians (sway.kernels.assembly) against the
model's own stiffness (complex-step, sway.model) and a per-node loop of the drag law; the compiled
wind mode sum against the numpy one."""

from __future__ import annotations

import numpy as np
import pytest

from sway.kernels.assembly import JacobianAssembly
from sway.material import Material
from sway.model import build_model
from tests.sway.frames import azimuth_frame
from tests.sway.test_model_trees import tree29

WOOD = Material()
CASES = [("balanced", True), ("balanced", False), ("literal", False)]


def _tree(name):
    return tree29() if name == "tree29" else azimuth_frame(5)  # azimuth_frame: a 3-D branched frame


@pytest.mark.parametrize("tree_name", ["tree29", "azimuth"])
@pytest.mark.parametrize("reading, torsion", CASES)
def test_compiled_stiffness_equals_the_models_to_round_off(tree_name, reading, torsion):
    model = build_model(_tree(tree_name), WOOD, reading=reading, torsion=torsion, gravity=True)
    n = model.node_count
    x = model.rest_position + 0.01 * np.random.default_rng(3).standard_normal((n, 3))
    asm = JacobianAssembly(model)
    big = asm.matrix(asm.stiffness_data(x)).toarray()
    kxx, kxt, ktt = model.stiffness_blocks(x)
    kxx = kxx.toarray()
    scale = np.abs(kxx).max()
    assert np.abs(big[:3 * n, :3 * n] - kxx).max() <= 1e-12 * scale
    if torsion:
        kxt, ktt = kxt.toarray(), ktt.toarray()
        assert asm.size == 3 * n + ktt.shape[0]
        assert np.abs(big[:3 * n, 3 * n:] - kxt).max() <= 1e-12 * np.abs(kxt).max()
        assert np.abs(big[3 * n:, :3 * n] - kxt.T).max() <= 1e-12 * np.abs(kxt).max()
        assert np.abs(big[3 * n:, 3 * n:] - ktt).max() <= 1e-12 * np.abs(ktt).max()
        cond = big[:3 * n, :3 * n] - big[:3 * n, 3 * n:] @ np.linalg.solve(big[3 * n:, 3 * n:], big[3 * n:, :3 * n])
        assert np.abs(cond - model.stiffness_matrix(x).toarray()).max() <= 1e-12 * scale
    else:
        assert kxt is None and asm.size == 3 * n
        assert np.abs(big - model.stiffness_matrix(x).toarray()).max() <= 1e-12 * scale
    # without the axial springs, as stiffness_matrix(axial=False)
    soft = JacobianAssembly(model, axial=False)
    k0 = soft.matrix(soft.stiffness_data(x)).toarray()[:3 * n, :3 * n]
    assert np.abs(k0 - model.stiffness_blocks(x, axial=False)[0].toarray()).max() <= 1e-12 * scale


def _drag_loop(model, x, v, w):
    """Drag + damping per node, written as a loop over the nodes (complex-safe, the oracle)."""
    from sway.forces.drag import drag_parts as _drag_parts

    half, iso = _drag_parts(model.node_tree, model.material)
    parent = model.node_tree.node_parent
    n = model.node_count
    out = np.zeros((n, 3), dtype=v.dtype)
    for i in range(n):
        if model.node_fixed[i]:
            continue
        rel = w[i] - v[i]
        speed2 = rel @ rel
        coef = iso[i] * np.sqrt(speed2)
        segs = [i] if i > 0 else []
        segs += [c for c in range(1, n) if parent[c] == i]
        for c in segs:
            d = x[c] - x[parent[c]]
            t = d / np.sqrt(d @ d)
            coef = coef + half[c - 1] * np.sqrt(speed2 - (t @ rel) ** 2)
        out[i] = 0.5 * model.material.air_density * coef * rel - model.node_damping[i] * v[i]
    return out


@pytest.mark.parametrize("tree_name", ["tree29", "azimuth"])
def test_compiled_velocity_jacobian_equals_the_drag_laws_derivative(tree_name):
    model = build_model(_tree(tree_name), WOOD, gravity=True)
    n = model.node_count
    rng = np.random.default_rng(5)
    x = model.rest_position + 0.02 * rng.standard_normal((n, 3))
    v = 0.5 * rng.standard_normal((n, 3))
    w = np.array([6.0, 1.0, 0.5]) + rng.standard_normal((n, 3))
    f = model.velocity_force(x, v, w)
    assert np.abs(_drag_loop(model, x, v, w) - f).max() <= 1e-12 * np.abs(f).max()  # the loop is the law
    h = 1e-30
    oracle = np.zeros((n, 3, 3))
    for c in range(3):
        vc = v.astype(complex)
        vc[:, c] += 1j * h
        oracle[:, :, c] = -_drag_loop(model, x, vc, w).imag / h
    asm = JacobianAssembly(model)
    big = asm.matrix(asm.velocity_data(x, v, w)).toarray()
    blocks = np.zeros((n, 3, 3))
    for i in range(n):
        blocks[i] = big[3 * i:3 * i + 3, 3 * i:3 * i + 3]
    assert np.abs(blocks - oracle).max() <= 1e-12 * np.abs(oracle).max()
    off = big[:3 * n, :3 * n].copy()
    for i in range(n):
        off[3 * i:3 * i + 3, 3 * i:3 * i + 3] = 0.0
    assert not off.any()  # drag and damping act per node


def test_newton_data_combines_mass_damping_and_stiffness():
    model = build_model(tree29(), WOOD, gravity=True)
    n = model.node_count
    x = model.rest_position.copy()
    v = np.zeros((n, 3))
    w = np.full((n, 3), 5.0)
    asm = JacobianAssembly(model)
    k, c = asm.stiffness_data(x), asm.velocity_data(x, v, w)
    a = 0.02
    got = asm.matrix(asm.newton_data(a, k, c)).toarray()
    want = (np.diag(np.concatenate([np.where(np.repeat(model.node_fixed, 3), 0.0, np.repeat(model.node_mass, 3)),
                                    np.zeros(asm.size - 3 * n)]))
            + a * asm.matrix(c).toarray() + a * a * asm.matrix(k).toarray())
    assert np.abs(got - want).max() <= 1e-14 * np.abs(want).max()


def test_compiled_wind_mode_sum_equals_the_numpy_sum(monkeypatch):
    import sway.wind as wind_module
    from sway.wind import WindTurbulent

    wind = WindTurbulent(seed=4, mean_speed=6.0, mode_count=64)
    x = np.random.default_rng(2).uniform(-3.0, 3.0, (200, 3))
    fast = wind.velocity(0.7, x)
    monkeypatch.setattr(wind_module, "_SUM_MODES", [None])  # the numpy path
    slow = wind.velocity(0.7, x)
    assert np.abs(fast - slow).max() <= 1e-12 * np.abs(slow).max()
