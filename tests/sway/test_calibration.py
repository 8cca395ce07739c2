"""Calibration of the node model to Euler-Bernoulli beam theory on a uniform clamped cantilever.

Frequencies are *measured* from simulated free vibrations (our own small symplectic-Euler loop,
undamped, small amplitude, no gravity): zero crossings of the tip displacement for f1, and the FFT
peak of the tip acceleration (which carries every mode of a tip-loaded start with equal weight) for
f2. Static deflection is found by Newton iteration on the model's own internal force.
"""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest
import scipy.sparse.linalg as spla

from growth.nodes import cantilever
from sway.material import Material
from sway.model import SwayModel, build_model

LENGTH, RADIUS, E, RHO = 1.0, 0.01, 10e9, 700.0
WOOD = Material(youngs_modulus=E, density=RHO)
EI = E * math.pi * RADIUS ** 4 / 4
RHO_A = RHO * math.pi * RADIUS ** 2
F1_EB = 1.8751 ** 2 / (2 * math.pi * LENGTH ** 2) * math.sqrt(EI / RHO_A)  # 10.575 Hz


def rod_model(segments: int, **kwargs) -> SwayModel:
    tree = cantilever(length=LENGTH, radius=RADIUS, segment_count=segments, direction=(0.0, 0.0, 1.0))
    return build_model(tree, WOOD, gravity=False, **kwargs)


def static_solution(model: SwayModel, load: np.ndarray, iterations: int = 20) -> np.ndarray:
    """Equilibrium internal_force(x) + load = 0 by Newton's method with the model's stiffness."""
    x = model.rest_position.copy()
    free = model.free_dof
    for _ in range(iterations):
        r = (model.internal_force(x) + load).reshape(-1)[free]
        if np.abs(r).max() < 1e-12 * np.abs(load).max():
            break
        k = model.stiffness_matrix(x)[free][:, free].tocsc()
        flat = x.reshape(-1)
        flat[free] += spla.spsolve(k, r)
    return x


def free_vibration(model: SwayModel, start: np.ndarray, duration: float, safety: float = 0.8):
    """Undamped symplectic Euler from rest at ``start``; returns dt, tip x-displacement, tip x-force."""
    dt = safety * 2.0 / math.sqrt(model.max_eigenvalue_estimate())
    steps = int(duration / dt)
    x = start.copy()
    v = np.zeros_like(x)
    free = ~model.node_fixed
    inv_m = (1.0 / model.node_mass)[free, None]
    tip_x = np.empty(steps)
    tip_f = np.empty(steps)
    force = np.empty_like(x)
    for s in range(steps):
        model.internal_force(x, force)
        tip_x[s] = x[-1, 0] - model.rest_position[-1, 0]
        tip_f[s] = force[-1, 0]
        v[free] += force[free] * inv_m * dt
        x[free] += v[free] * dt
    return dt, tip_x, tip_f


def zero_crossing_frequency(signal: np.ndarray, dt: float) -> float:
    s = np.signbit(signal)
    idx = np.flatnonzero(s[1:] != s[:-1])
    t = (idx + signal[idx] / (signal[idx] - signal[idx + 1])) * dt  # linear interpolation
    half_periods = np.diff(t)
    return 1.0 / (2.0 * half_periods.mean())


def fft_peak_frequency(signal: np.ndarray, dt: float, lo: float, hi: float) -> float:
    """Frequency of the largest spectral peak in [lo, hi] Hz (Hann window, Gaussian interpolation)."""
    window = np.hanning(signal.size)
    spec = np.abs(np.fft.rfft((signal - signal.mean()) * window, n=8 * signal.size))
    freq = np.fft.rfftfreq(8 * signal.size, dt)
    band = np.flatnonzero((freq >= lo) & (freq <= hi))
    i = band[np.argmax(spec[band])]
    la, lb, lc = np.log(spec[i - 1: i + 2])
    shift = 0.5 * (la - lc) / (la - 2 * lb + lc)
    return float(freq[i] + shift * (freq[1] - freq[0]))


@functools.lru_cache(maxsize=None)
def rod_vibration(segments: int, periods: float):
    """Model and free vibration of a rod released from a small static tip deflection (cached)."""
    model = rod_model(segments)
    return model, free_vibration(model, tip_loaded_start(model), duration=periods / F1_EB)


def tip_loaded_start(model: SwayModel, tip_load: float = 1e-3) -> np.ndarray:
    load = np.zeros((model.node_count, 3))
    load[-1, 0] = tip_load
    return static_solution(model, load)


def test_first_frequency_within_two_percent_and_converging():
    errors = {}
    for segments in (5, 10, 20):
        model, (dt, tip_x, _) = rod_vibration(segments, 3.2)
        errors[segments] = abs(zero_crossing_frequency(tip_x, dt) / F1_EB - 1.0)
    assert errors[10] < 0.02 and errors[20] < 0.02
    assert errors[5] > errors[10] > errors[20]  # converges as nodes are added


def test_second_to_first_frequency_ratio_with_twenty_segments():
    model, (dt, tip_x, tip_f) = rod_vibration(20, 3.2)
    f1 = zero_crossing_frequency(tip_x, dt)
    f2 = fft_peak_frequency(tip_f, dt, 3.5 * f1, 9.0 * f1)
    assert f2 / f1 == pytest.approx(6.267, rel=0.03)
    assert f2 / f1 > 4.0  # a bending beam, not a string (3)


def test_first_frequency_estimate_used_for_damping_matches_simulation():
    model, (dt, tip_x, _) = rod_vibration(10, 3.2)
    measured = zero_crossing_frequency(tip_x, dt)
    assert model.first_frequency / (2 * math.pi) == pytest.approx(measured, rel=0.005)
    # K_air = 2 zeta omega_1 m: the first mode's damping ratio is the material's
    assert np.allclose(model.node_damping, 2 * WOOD.damping_ratio * model.first_frequency * model.node_mass)


@pytest.mark.parametrize("axial", ["softened", "physical"])
def test_static_tip_deflection_within_two_percent(axial):
    p = 1e-3  # N: a small load, 0.3 % of the length in deflection
    exact = p * LENGTH ** 3 / (3 * EI)
    for segments in (10, 20):
        model = rod_model(segments, axial=axial)
        x = tip_loaded_start(model, p)
        assert (x[-1, 0] - model.rest_position[-1, 0]) == pytest.approx(exact, rel=0.02)


def test_damped_first_mode_decays_at_the_damping_ratio():
    model = rod_model(10)
    start = tip_loaded_start(model)
    dt = 0.8 * 2.0 / math.sqrt(model.max_eigenvalue_estimate())
    x, v = start.copy(), np.zeros_like(start)
    free = ~model.node_fixed
    inv_m = (1.0 / model.node_mass)[free, None]
    steps = int(4.0 / F1_EB / dt)
    disp = np.empty(steps)
    for s in range(steps):
        f = model.internal_force(x) + model.damping_force(v)
        v[free] += f[free] * inv_m * dt
        x[free] += v[free] * dt
        disp[s] = x[-1, 0] - model.rest_position[-1, 0]
    # the largest excursion of each positive lobe (between zero crossings)
    sign = disp > 0
    edges = np.flatnonzero(sign[1:] != sign[:-1]) + 1
    lobes = np.split(disp, edges)
    peaks = [lobe.max() for lobe in lobes if lobe[0] > 0]
    assert len(peaks) >= 3
    decrement = math.log(peaks[0] / peaks[-1]) / (len(peaks) - 1)
    zeta = decrement / math.sqrt(4 * math.pi ** 2 + decrement ** 2)
    assert zeta == pytest.approx(WOOD.damping_ratio, rel=0.1)


def test_tapered_rod_is_handled_with_segment_averaged_stiffness():
    """A non-uniform (tapered, unevenly spaced) rod: frequency close to a fine discretisation of
    the same rod, and the static deflection close to the beam integral."""
    from growth.nodes import node_tree_every_point
    from growth.skeleton import TreeSkeleton

    def tapered(n, uneven):
        s = np.linspace(0.0, 1.0, n + 1)
        if uneven:
            s = s + 0.3 * np.sin(np.pi * s) * (s[1] - s[0]) * np.sin(7 * s)
        r = 0.012 - 0.006 * s
        pos = np.zeros((n + 1, 3))
        pos[:, 2] = s
        sk = TreeSkeleton(point_position=pos, point_parent=np.arange(-1, n), point_radius=r,
                          point_branch=np.zeros(n + 1, int), point_order=np.zeros(n + 1, int))
        return node_tree_every_point(sk)

    # beam integral: tip deflection under tip load P = int_0^L P (L - s)^2 / EI(s) ds
    s = np.linspace(0, 1, 20001)
    ei = E * math.pi * (0.012 - 0.006 * s) ** 4 / 4
    exact = np.trapezoid(1e-3 * (1 - s) ** 2 / ei, s)
    model = build_model(tapered(20, True), WOOD, gravity=False)
    x = tip_loaded_start(model)
    assert x[-1, 0] == pytest.approx(exact, rel=0.02)
    coarse = build_model(tapered(12, True), WOOD, gravity=False).first_frequency
    fine = build_model(tapered(80, False), WOOD, gravity=False).first_frequency
    assert coarse == pytest.approx(fine, rel=0.02)


def test_thin_twig_does_not_soften_the_trunk():
    """Branch-point calibration (star-mesh pair stiffness): a thin twig on the trunk leaves the
    trunk's bending stiffness alone (equal weights per pair would halve the trunk joint there)."""
    from growth.nodes import node_tree_every_point
    from growth.skeleton import TreeSkeleton

    n = 10
    pos = [np.array([0.0, 0.0, z]) for z in np.linspace(0.0, 1.0, n + 1)]
    par = list(range(-1, n))
    rad = [RADIUS] * (n + 1)
    for j in range(3):  # a 1 mm twig of three 5 cm segments at mid-height
        pos.append(pos[5] + np.array([0.05 * (j + 1), 0.0, 0.0]))
        par.append(5 if j == 0 else len(pos) - 2)
        rad.append(0.001)
    m = len(pos)
    branch = np.array([0] * (n + 1) + [1] * 3)  # the twig is branch 1, of order 1
    sk = TreeSkeleton(point_position=np.array(pos), point_parent=np.array(par), point_radius=np.array(rad),
                      point_branch=branch, point_order=branch)
    with_twig = build_model(node_tree_every_point(sk), WOOD, gravity=False)
    bare = rod_model(n)
    tip = []
    for model in (with_twig, bare):
        for axis in (0, 1):  # in the twig's plane and across it
            load = np.zeros((model.node_count, 3))
            load[n, axis] = 1e-3  # at the tip of the trunk
            x = static_solution(model, load)
            tip.append(x[n, axis] - model.rest_position[n, axis])
    assert tip[0] == pytest.approx(tip[2], rel=0.005)
    assert tip[1] == pytest.approx(tip[3], rel=0.005)
