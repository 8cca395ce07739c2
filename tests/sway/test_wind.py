"""Winds: the paper's gust and sine winds, frozen turbulence (intensity, Taylor delay), registry."""

import math

import numpy as np
import pytest

from sway.wind import (
    VON_KARMAN_PEAK_TO_INTEGRAL,
    WindCalm,
    WindGust,
    WindSine,
    WindTurbulent,
    von_karman_energy_spectrum,
    wind_from_name,
    wind_names,
)

POINTS = np.array([[0.0, 0.0, 0.0], [1.0, 0.5, 2.0], [-3.0, 0.0, 1.0]])


def test_calm_is_zero_and_shaped():
    v = WindCalm().velocity(1.0, POINTS)
    assert v.shape == (3, 3) and not np.any(v)


def test_gust_on_off_times_and_direction():
    w = WindGust(speed=4.0, direction=(0, 2, 0), start=1.0, stop=3.0)
    assert w.direction == (0.0, 1.0, 0.0)
    assert not np.any(w.velocity(0.99, POINTS))
    np.testing.assert_allclose(w.velocity(1.0, POINTS), [[0, 4, 0]] * 3)
    np.testing.assert_allclose(w.velocity(2.99, POINTS), [[0, 4, 0]] * 3)
    assert not np.any(w.velocity(3.0, POINTS))


def test_gust_ramp_is_smooth_and_monotone():
    w = WindGust(speed=2.0, start=0.0, stop=5.0, ramp=1.0)
    s = np.array([w.velocity(t, POINTS[:1])[0, 0] for t in np.linspace(0, 1, 11)])
    assert s[0] == 0.0 and s[-1] == pytest.approx(2.0) and np.all(np.diff(s) > 0)
    assert w.velocity(0.5, POINTS[:1])[0, 0] == pytest.approx(1.0)
    assert w.velocity(5.5, POINTS[:1])[0, 0] == pytest.approx(1.0)
    assert w.velocity(6.01, POINTS[:1])[0, 0] == 0.0


def test_gust_front_travels():
    w = WindGust(speed=5.0, start=1.0, stop=10.0, front_speed=2.0)
    x = np.array([[0.0, 0, 0], [4.0, 0, 0]])
    v = w.velocity(2.0, x)  # front at x = 2 m
    assert v[0, 0] == 5.0 and v[1, 0] == 0.0
    assert w.velocity(3.01, x)[1, 0] == 5.0


def test_sine_strength():
    w = WindSine(mean=2.0, amplitude=1.0, frequency=0.5, direction=(1, 0, 0), start=1.0, stop=4.0)
    for t in (1.0, 1.5, 2.0, 3.7):
        expected = 2.0 + math.sin(2 * math.pi * 0.5 * (t - 1.0))
        np.testing.assert_allclose(w.velocity(t, POINTS)[:, 0], expected)
    assert not np.any(w.velocity(0.5, POINTS)) and not np.any(w.velocity(4.0, POINTS))


@pytest.mark.parametrize(
    "factory, match",
    [
        (lambda: WindGust(speed=-1), "speed"),
        (lambda: WindGust(direction=(0, 0, 0)), "direction"),
        (lambda: WindGust(start=2, stop=1), "stop"),
        (lambda: WindSine(frequency=0), "frequency"),
        (lambda: WindSine(ramp=float("nan")), "ramp"),
        (lambda: WindTurbulent(mean_speed=0), "mean_speed"),
        (lambda: WindTurbulent(length_scale=-1), "length_scale"),
        (lambda: WindTurbulent(mode_count=0), "mode_count"),
        (lambda: WindTurbulent(seed=1, rng=2), "seed or rng"),
    ],
)
def test_bad_options_are_named(factory, match):
    with pytest.raises(ValueError, match=match):
        factory()


def test_bad_position_shape():
    with pytest.raises(ValueError, match="shape"):
        WindGust().velocity(0.0, np.zeros((3, 2)))


def test_registry_and_round_trip():
    assert wind_names() == ["calm", "gust", "sine", "turbulent"]
    with pytest.raises(ValueError, match="calm, gust, sine, turbulent"):
        wind_from_name("hurricane")
    with pytest.raises(TypeError, match="valid options"):
        wind_from_name("gust", sped=3)
    for w in (WindCalm(), WindGust(speed=3, stop=2), WindSine(frequency=2.0), WindTurbulent(rng=4, mode_count=16)):
        back = wind_from_name(**w.to_dict())
        np.testing.assert_array_equal(back.velocity(2.5, POINTS), w.velocity(2.5, POINTS))
        assert isinstance(w.describe(), str) and w.name in w.describe()


def test_turbulent_seeding():
    a = WindTurbulent(rng=7, mode_count=32).velocity(1.0, POINTS)
    b = WindTurbulent(rng=np.random.default_rng(7), mode_count=32).velocity(1.0, POINTS)
    c = WindTurbulent(rng=7, mode_count=32).velocity(1.0, POINTS)
    np.testing.assert_array_equal(a, c)
    assert not np.allclose(a, b)  # a Generator draws a seed; it is recorded
    assert WindTurbulent(rng=np.random.default_rng(7)).seed == WindTurbulent(rng=np.random.default_rng(7)).seed


def test_von_karman_spectrum_normalisation():
    from scipy.integrate import quad

    sigma, L = 1.3, 7.0
    tke = quad(lambda k: von_karman_energy_spectrum(k, sigma=sigma, length_scale=L), 0, np.inf, limit=200)[0]
    assert tke == pytest.approx(1.5 * sigma**2, rel=1e-6)
    # longitudinal integral scale L_11 = pi / (2 sigma^2) * int E(k) / k dk
    l11 = math.pi / (2 * sigma**2) * quad(
        lambda k: von_karman_energy_spectrum(k, sigma=sigma, length_scale=L) / k, 0, np.inf, limit=200)[0]
    assert l11 == pytest.approx(L, rel=1e-6)
    assert VON_KARMAN_PEAK_TO_INTEGRAL == pytest.approx(0.7468, abs=1e-4)


def test_turbulent_intensity_matches_statistically():
    """Time series at one point, averaged over seeds: std / U of each component ~ intensity."""
    U, I = 6.0, 0.25
    t = np.arange(0.0, 600.0, 0.05)
    var = np.zeros(3)
    mean = np.zeros(3)
    seeds = range(12)
    for s in seeds:
        w = WindTurbulent(mean_speed=U, intensity=I, length_scale=5.0, mode_count=64, ramp=0.0, seed=s,
                          direction=(0.0, 1.0, 0.0))
        # the point's series is the frozen field along a line: evaluate it as many points at once
        xi = np.zeros((t.size, 3))
        xi[:, 1] = -U * t
        u = w.fluctuation(xi)
        var += u.var(axis=0)
        mean += u.mean(axis=0)
    intensity = np.sqrt(var / len(seeds)) / U
    np.testing.assert_allclose(intensity, I, rtol=0.15)
    # and the series through velocity() at a point is the same thing
    w = WindTurbulent(mean_speed=U, intensity=I, length_scale=5.0, mode_count=64, ramp=0.0, seed=3,
                      direction=(0.0, 1.0, 0.0))
    p = np.array([[0.3, 0.2, 1.0]])
    v = np.array([w.velocity(tt, p)[0] for tt in t[:50]])
    xi = p - np.outer(t[:50], [0.0, U, 0.0])
    np.testing.assert_allclose(v, w.fluctuation(xi) + [0.0, U, 0.0], atol=1e-12)


def test_turbulent_downstream_sees_same_signal_delayed():
    U = 4.0
    w = WindTurbulent(mean_speed=U, intensity=0.3, length_scale=3.0, direction=(1.0, 1.0, 0.0), ramp=0.0,
                      seed=11, mode_count=96)
    d = np.array(w.direction)
    x0 = np.array([[0.5, -0.2, 2.0]])
    dx = 2.0
    x1 = x0 + dx * d
    t = np.arange(0.0, 20.0, 0.02)
    a = np.array([w.velocity(tt, x0)[0] for tt in t])
    b = np.array([w.velocity(tt + dx / U, x1)[0] for tt in t])
    np.testing.assert_allclose(b, a, atol=1e-10)  # exactly the same signal, later by dx / U
    # the cross-correlation of the two records peaks at the lag dx / U
    c = np.array([w.velocity(tt, x1)[0] for tt in t])
    ua = a[:, 0] - a[:, 0].mean()
    uc = c[:, 0] - c[:, 0].mean()
    lags = np.arange(-100, 101)
    xc = [np.dot(ua[max(0, -k): t.size - max(0, k)], uc[max(0, k): t.size - max(0, -k)]) for k in lags]
    assert lags[int(np.argmax(xc))] * 0.02 == pytest.approx(dx / U, abs=0.021)
    # while a point across the wind sees a different signal
    e = np.array([w.velocity(tt, x0 + [0, 0, 3.0])[0] for tt in t])
    assert np.abs(e - a).max() > 0.1


def test_turbulent_is_divergence_free_and_uniform_wind_broadcasts():
    w = WindTurbulent(seed=2, mode_count=40, length_scale=2.0)
    x = np.random.default_rng(0).normal(size=(20, 3))
    h = 1e-5
    div = np.zeros(20)
    for i in range(3):
        e = np.zeros(3)
        e[i] = h
        div += (w.fluctuation(x + e)[:, i] - w.fluctuation(x - e)[:, i]) / (2 * h)
    grad_scale = np.abs(w.fluctuation(x + [h, 0, 0]) - w.fluctuation(x - [h, 0, 0])).max() / (2 * h)
    assert np.abs(div).max() < 1e-6 * max(1.0, grad_scale)
    big = np.zeros((100_000, 3))
    assert WindGust(speed=1).velocity(0.5, big).shape == (100_000, 3)
