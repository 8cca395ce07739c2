"""The reduced modal integrator against a converged run of the same linearised node model."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from growth.nodes import cantilever
from sway.integrate import INTEGRATORS, simulate
from sway.material import Material
from sway.modal import IntegratorModal, node_model_modes
from sway.model import build_model
from sway.wind import WindGust

MAT = Material(youngs_modulus=10e9, density=700.0)
WIND = WindGust(speed=12.0, direction=(1.0, 0.3, 0.0), start=0.1, stop=1.6, ramp=0.8)


@pytest.fixture(scope="module")
def rod():
    return build_model(cantilever(segment_count=8), MAT, gravity=False)


def linear_reference(model, wind, duration, frame_rate):
    """M u'' = F(rest) - K u - C u' + drag(x, u', wind(t, rest)): the modal method's own linearisation,
    integrated by an adaptive 8th-order Runge-Kutta (DOP853) to tight tolerance."""
    n = model.node_count
    free = np.flatnonzero(np.repeat(~model.node_fixed, 3))
    k = model.stiffness_matrix().tocsr()[free][:, free]
    m = np.repeat(model.node_mass, 3)[free]
    c = np.repeat(model.node_damping, 3)[free]
    rest = model.rest_position
    f_rest = model.internal_force(rest).reshape(-1)[free]

    def rhs(t, y):
        u, v = y[: free.size], y[free.size:]
        vel = np.zeros(3 * n)
        vel[free] = v
        x = rest.reshape(-1).copy()
        x[free] += u
        drag = model.drag_force(x.reshape(n, 3), vel.reshape(n, 3), wind.velocity(t, rest)).reshape(-1)[free]
        return np.concatenate([v, (f_rest - k @ u - c * v + drag) / m])

    times = np.arange(int(round(duration * frame_rate)) + 1) / frame_rate
    sol = solve_ivp(rhs, (0.0, times[-1]), np.zeros(2 * free.size), method="DOP853", t_eval=times,
                    rtol=1e-8, atol=1e-11)
    assert sol.success
    u = np.zeros((times.size, 3 * n))
    u[:, free] = sol.y[: free.size].T
    return u.reshape(times.size, n, 3)


def test_all_modes_match_the_linear_reference_within_one_percent(rod):
    ref = linear_reference(rod, WIND, 2.5, 24.0)
    integ = IntegratorModal(rod)  # no cutoff: every mode of the 8-node rod (24 of them)
    assert integ.modes.complete and integ.modes.mode_count == 24
    motion = simulate(rod, WIND, integrator=integ, duration=2.5, frame_rate=24.0)  # one step per frame
    assert motion.ok and motion.settings["substeps_per_frame"] == 1
    u = motion.displacement()
    rms_err = math.sqrt(np.mean(np.sum((u - ref) ** 2, axis=2)))
    rms_amp = math.sqrt(np.mean(np.sum(ref ** 2, axis=2)))
    assert rms_amp > 1e-3  # the wind really bends it (mm), the comparison is not of zeros
    assert rms_err < 0.01 * rms_amp
    tip_err = np.abs(u[:, -1] - ref[:, -1]).max()
    assert tip_err < 0.01 * np.abs(ref[:, -1]).max()


def test_registered_and_runs_through_simulate(rod):
    assert INTEGRATORS["modal"] is IntegratorModal
    motion = simulate(rod, WIND, integrator="modal", integrator_options={"frame_rate": 24.0}, duration=1.0)
    assert motion.ok and motion.frame_count == 25
    assert motion.settings["integrator"]["kept"] == 2  # only the two (x, y) first bending modes < 12 Hz
    assert np.all(np.isfinite(motion.frame_position))
    assert IntegratorModal(rod, frame_rate=24.0).stable_step() == math.inf


def test_nyquist_cutoff_keeps_only_visible_modes(rod):
    full = node_model_modes(rod)
    integ = IntegratorModal(rod, frame_rate=240.0)
    assert np.all(integ.modes.frequency <= 120.0)
    assert integ.modes.mode_count == int(np.sum(full.frequency <= 120.0))
    np.testing.assert_allclose(integ.modes.frequency, full.frequency[: integ.modes.mode_count], rtol=1e-9)
    with pytest.raises(ValueError, match="kept no mode"):
        IntegratorModal(rod, cutoff_frequency=1.0)  # f1 is about 10 Hz


def test_sparse_modes_agree_with_dense(monkeypatch):
    model = build_model(cantilever(segment_count=40), MAT, gravity=False)
    dense = node_model_modes(model, max_frequency=400.0)
    import sway.modal

    monkeypatch.setattr(sway.modal, "DENSE_DOF_LIMIT", 0)
    sliced = node_model_modes(model, max_frequency=400.0)
    assert sliced.mode_count == dense.mode_count >= 6
    np.testing.assert_allclose(sliced.frequency, dense.frequency, rtol=1e-8)
    counted = node_model_modes(model, count=5)
    np.testing.assert_allclose(counted.frequency, dense.frequency[:5], rtol=1e-8)


def test_tolerance_drops_small_modes_and_bounds_the_error(rod):
    full = simulate(rod, WIND, integrator=IntegratorModal(rod), duration=3.0)
    reduced_integ = IntegratorModal(rod, tolerance=2e-5, wind=WIND, tolerance_duration=3.0)
    assert 0 < reduced_integ.modes.mode_count < 24
    assert reduced_integ.dropped_peak.size > 0 and np.all(reduced_integ.dropped_peak < 2e-5)
    reduced = simulate(rod, WIND, integrator=reduced_integ, duration=3.0)
    err = np.linalg.norm(reduced.frame_position - full.frame_position, axis=2).max()
    # Dropped modes are the only difference: their summed trial peaks bound it (plus drag feedback).
    assert err <= 1.2 * reduced_integ.dropped_peak.sum() + 1e-12
    with pytest.raises(ValueError, match="wind"):
        IntegratorModal(rod, tolerance=1e-3)


def test_literal_reading_has_no_modal_model():
    literal = build_model(cantilever(segment_count=6), MAT, gravity=False, reading="literal")
    with pytest.raises(ValueError, match="symmetric"):
        IntegratorModal(literal)


def test_rest_wind_sampler_equals_the_turbulent_wind():
    from sway.modal import _RestWindSampler
    from sway.wind import WindTurbulent

    wind = WindTurbulent(mean_speed=6.0, intensity=0.3, length_scale=5.0, seed=3, start=0.2, ramp=0.5, stop=2.0)
    x = np.random.default_rng(1).uniform(-2.0, 2.0, size=(50, 3))
    sampler = _RestWindSampler.build(wind, x)
    assert sampler is not None
    for t in (0.0, 0.3, 0.7, 1.9, 2.2, 2.6):  # before, during the ramps, steady, after the stop
        np.testing.assert_allclose(sampler(t), wind.velocity(t, x), rtol=1e-10, atol=1e-10)
    assert _RestWindSampler.build(WIND, x) is None  # other winds use their own velocity()
    # runs of equal steps are sampled in chunks: the same values at every step, ramp and steady
    chunked = _RestWindSampler.build(wind, x)
    h = 1.0 / 24.0
    for i in range(40):
        t = 0.1 + i * h
        np.testing.assert_allclose(chunked(t, h), wind.velocity(t, x), rtol=1e-10, atol=1e-10)
    assert chunked._chunk is not None and chunked._chunk[2].shape == (chunked.chunk, 50, 3)


def test_still_air_shortcut_equals_the_general_path(rod):
    from sway.wind import WindCalm

    integ = IntegratorModal(rod, frame_rate=24.0)
    start = rod.rest_state()
    start.velocity[1:] = 0.3  # moving nodes feel drag in still air
    still = WindGust(speed=0.0, direction=(1.0, 0.0, 0.0))  # zero wind through the general path
    a = simulate(rod, WindCalm(), integrator=integ, duration=0.5, start_state=start)
    b = simulate(rod, still, integrator=integ, duration=0.5, start_state=start)
    assert a.ok and b.ok
    assert np.abs(a.displacement()).max() > 1e-3
    np.testing.assert_allclose(a.frame_position, b.frame_position, rtol=0, atol=1e-13)



def _t_tree_model():
    """A 2 m trunk with a 1 m lateral at mid-height: one node has two children (the parent-end sums)."""
    from growth.nodes import node_tree_every_point
    from growth.skeleton import TreeSkeleton

    pos = [np.array([0.0, 0.0, z]) for z in np.linspace(0.0, 2.0, 9)]
    parent, radius, branch = list(range(-1, 8)), [0.05] * 9, [0] * 9
    prev = 4
    for i in range(1, 5):
        pos.append(np.array([i / 4, 0.0, 1.0]))
        parent.append(prev)
        prev = len(pos) - 1
        radius.append(0.02)
        branch.append(1)
    skeleton = TreeSkeleton(point_position=np.array(pos), point_parent=np.array(parent),
                            point_radius=np.array(radius), point_branch=np.array(branch),
                            point_order=np.array(branch))
    return build_model(node_tree_every_point(skeleton), MAT)

def test_fast_drag_equals_the_model_drag(rod):
    from sway.modal import _NodeDrag, _SmallNodeDrag

    rng = np.random.default_rng(3)
    for model in (rod, _t_tree_model(), build_model(cantilever(segment_count=1), MAT, gravity=False)):
        drag = _NodeDrag(model)
        n = model.node_count
        x = model.rest_position + 0.02 * rng.standard_normal((n, 3))
        v = rng.standard_normal((n, 3))
        w0 = 5.0 * rng.standard_normal((n, 3))
        w1 = 5.0 * rng.standard_normal((n, 3))
        both = drag(x, v, w0, w1).copy()
        for w, got in ((w0, both[0]), (w1, both[1])):
            ref = model.drag_force(x, v, w)
            assert np.abs(got - ref).max() <= 1e-12 * max(1.0, np.abs(ref).max())
            assert np.abs(drag(x, v, w) - ref).max() <= 1e-12 * max(1.0, np.abs(ref).max())
        still = model.drag_force(x, v, np.zeros((n, 3)))
        assert np.abs(drag(x, v, None) - still).max() <= 1e-12 * max(1.0, np.abs(still).max())
        # the small-tree form (a few dense products on [u, v, e, winds] rows)
        for winds in ((w0, w1), ()):
            small = _SmallNodeDrag(model, len(winds))
            src = np.concatenate([x - model.rest_position, v, np.eye(3), *winds])
            assert src.shape == (small.src_rows, 3)
            got = np.empty((max(len(winds), 1) * n, 3))
            small(src, got)
            for g, w in zip(got.reshape(-1, n, 3), winds or (np.zeros((n, 3)),)):
                ref = model.drag_force(x, v, w)
                assert np.abs(g - ref).max() <= 1e-12 * max(1.0, np.abs(ref).max())
        assert np.abs(still).max() > 0  # the test means something: the moving nodes feel drag


def test_large_tree_path_equals_the_composed_small_path(rod):
    # small models run one composed dense map per step; large ones project, step the oscillators
    # and reconstruct separately (reusing the last output's modal coordinates): same numbers
    from sway.wind import WindCalm

    start = rod.rest_state()
    start.velocity[1:] = 0.3
    for wind in (WIND, WindCalm()):
        small = IntegratorModal(rod, frame_rate=24.0)
        large = IntegratorModal(rod, frame_rate=24.0)
        assert small._composed
        large._composed, large._reuse = False, True
        a = simulate(rod, wind, integrator=small, duration=1.0, start_state=start)
        b = simulate(rod, wind, integrator=large, duration=1.0, start_state=start)
        assert a.ok and b.ok and np.abs(a.displacement()).max() > 1e-3
        np.testing.assert_allclose(a.frame_position, b.frame_position, rtol=0, atol=1e-12)
