"""Wind fields that drive the sway model: calm, the paper's gust and sine winds, and frozen turbulence."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

__all__ = [
    "Wind",
    "WindCalm",
    "WindGust",
    "WindSine",
    "WindTurbulent",
    "WIND_TYPES",
    "wind_names",
    "wind_from_name",
    "von_karman_energy_spectrum",
    "VON_KARMAN_PEAK_TO_INTEGRAL",
    "DEFAULT_WIND_SPEED",
    "DEFAULT_TURBULENCE_INTENSITY",
]

#: k_e * L_u for the von Karman spectrum: the peak wavenumber k_e times the longitudinal integral
#: length scale L_u, sqrt(pi) Gamma(5/6) / Gamma(1/3) (see docs/wind.md).
#: The default wind speed of the toolkit [m/s]: a moderate breeze (Beaufort 4 is 5.5-7.9 m/s). The
#: turbulent wind's mean speed defaults to it, and so do ``treesway.bake``, ``simulate_tree``,
#: ``choose_lod`` and the command line (one source of the default wind).
DEFAULT_WIND_SPEED = 7.0
#: The default turbulence intensity sigma / U [unitless] (open country, IEC 61400-1 class C at 7 m/s is ~0.2).
DEFAULT_TURBULENCE_INTENSITY = 0.2

VON_KARMAN_PEAK_TO_INTEGRAL = math.sqrt(math.pi) * math.gamma(5.0 / 6.0) / math.gamma(1.0 / 3.0)
# integral of x^4 / (1 + x^2)^(17/6) over [0, inf) = Gamma(5/2) Gamma(1/3) / (2 Gamma(17/6))
_VON_KARMAN_SHAPE_INTEGRAL = math.gamma(2.5) * math.gamma(1.0 / 3.0) / (2.0 * math.gamma(17.0 / 6.0))

_UP = np.array([0.0, 0.0, 1.0])


# -- validation --------------------------------------------------------------------------------------


def _finite(cls: str, name: str, value: Any, *, minimum: float | None = None, strict: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise TypeError(f"{cls}.{name} must be a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f"{cls}.{name} must be finite, got {value!r}")
    if minimum is not None and (v <= minimum if strict else v < minimum):
        raise ValueError(f"{cls}.{name} must be {'>' if strict else '>='} {minimum}, got {value!r}")
    return v


def _unit(cls: str, name: str, value: Any) -> tuple[float, float, float]:
    try:
        d = np.asarray(value, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise TypeError(f"{cls}.{name} must be a 3-vector, got {value!r}") from None
    if d.shape != (3,) or not np.all(np.isfinite(d)):
        raise ValueError(f"{cls}.{name} must be a finite 3-vector, got {value!r}")
    n = float(np.linalg.norm(d))
    if n < 1e-12:
        raise ValueError(f"{cls}.{name} must not be the zero vector, got {value!r}")
    return tuple(float(c) for c in d / n)


def _stop(cls: str, start: float, stop: Any) -> float:
    if stop is None:
        return math.inf
    s = _finite(cls, "stop", stop)
    if s < start:
        raise ValueError(f"{cls}.stop ({s} s) must not come before start ({start} s)")
    return s


def _positions(position: Any) -> np.ndarray:
    x = np.asarray(position, dtype=np.float64)
    if x.ndim != 2 or x.shape[1] != 3:
        raise ValueError(f"wind position must have shape (N, 3), got {x.shape}")
    return x


def _envelope(tau: np.ndarray | float, start: float, stop: float, ramp: float) -> np.ndarray | float:
    """On/off envelope of a wind in local time ``tau`` [s]: 0 before ``start``, 1 from
    ``start + ramp`` to ``stop``, 0 after ``stop + ramp``; raised-cosine ramps in between."""
    tau = np.asarray(tau, dtype=np.float64)
    if ramp > 0.0:
        up = np.clip((tau - start) / ramp, 0.0, 1.0)
        down = np.clip((tau - stop) / ramp, 0.0, 1.0) if math.isfinite(stop) else np.zeros_like(tau)
        g = 0.5 * (1.0 - np.cos(np.pi * up)) - 0.5 * (1.0 - np.cos(np.pi * down))
    else:
        g = ((tau >= start) & (tau < stop)).astype(np.float64)
    return g


def _vector_text(v: tuple[float, float, float]) -> str:
    return "(" + ", ".join(f"{c:.3g}" for c in v) + ")"


# -- the winds ---------------------------------------------------------------------------------------


class Wind:
    """Base of the wind family: a velocity field ``velocity(time, position) -> (N, 3)`` [m/s].

    Winds are immutable value objects. ``velocity`` may return a read-only (broadcast) array for a
    spatially uniform wind; copy it before writing into it.
    """

    name: str = ""

    def velocity(self, time: float, position: np.ndarray) -> np.ndarray:  # pragma: no cover - abstract
        """Wind velocity [m/s], shape (N, 3), at time ``time`` [s] and points ``position`` [m] (N, 3)."""
        raise NotImplementedError

    def max_speed(self) -> float:
        """An upper bound of the mean-flow speed [m/s] (used to size divergence checks)."""
        return 0.0

    def describe(self) -> str:
        """One line of text saying what the wind is (for logs and file metadata)."""
        raise NotImplementedError  # pragma: no cover

    def to_dict(self) -> dict:
        """Plain data ``{"name": ..., options...}``; ``wind_from_name(**d)`` rebuilds the wind."""
        raise NotImplementedError  # pragma: no cover


@dataclass(frozen=True)
class WindCalm(Wind):
    """No wind at all."""

    name = "calm"

    def velocity(self, time: float, position: np.ndarray) -> np.ndarray:
        x = _positions(position)
        return np.broadcast_to(np.zeros(3), x.shape)

    def describe(self) -> str:
        return "calm (no wind)"

    def to_dict(self) -> dict:
        return {"name": self.name}


@dataclass(frozen=True)
class WindGust(Wind):
    """The paper's wind (1): constant strength and direction from ``start``, stopping at ``stop``.

    Attributes:
        speed: wind speed while it blows [m/s], >= 0.
        direction: unit 3-vector the air moves toward (normalised on construction).
        start: time the wind sets in [s].
        stop: time the wind begins to stop [s]; None = never stops.
        ramp: duration of the raised-cosine ramps up (after ``start``) and down (after ``stop``)
            [s]; the default 0 is the paper's abrupt on/off.
        front_speed: None (the default, as in the paper) switches the wind on everywhere at once;
            a speed [m/s] makes the on/off fronts travel along ``direction`` from the plane through
            ``front_origin``, so downstream branches are reached later.
        front_origin: [m], a point of the plane where the fronts are at ``start``/``stop``.
    """

    speed: float = 5.0
    direction: tuple[float, float, float] = (1.0, 0.0, 0.0)
    start: float = 0.0
    stop: float | None = None
    ramp: float = 0.0
    front_speed: float | None = None
    front_origin: tuple[float, float, float] = (0.0, 0.0, 0.0)

    name = "gust"

    def __post_init__(self) -> None:
        c = type(self).__name__
        object.__setattr__(self, "speed", _finite(c, "speed", self.speed, minimum=0.0))
        _check_direction_and_timing(c, self)

    def _local_time(self, time: float, x: np.ndarray) -> np.ndarray | float:
        return _front_local_time(self, time, x)

    def velocity(self, time: float, position: np.ndarray) -> np.ndarray:
        x = _positions(position)
        stop = math.inf if self.stop is None else self.stop
        g = _envelope(self._local_time(float(time), x), self.start, stop, self.ramp)
        d = np.asarray(self.direction)
        if np.ndim(g) == 0:
            return np.broadcast_to(self.speed * float(g) * d, x.shape)
        return (self.speed * g)[:, None] * d[None, :]

    def max_speed(self) -> float:
        return self.speed

    def describe(self) -> str:
        stop, front = _timing_text(self)
        return (f"gust: {self.speed:g} m/s toward {_vector_text(self.direction)} from {self.start:g} s, "
                f"{stop} (ramp {self.ramp:g} s{front})")

    def to_dict(self) -> dict:
        return {"name": self.name, "speed": self.speed, "direction": list(self.direction),
                "start": self.start, "stop": self.stop, "ramp": self.ramp,
                "front_speed": self.front_speed, "front_origin": list(self.front_origin)}


@dataclass(frozen=True)
class WindSine(Wind):
    """The paper's wind (2): constant direction, strength ``mean + amplitude sin(2 pi f (t - start))``
    from ``start``, stopping at ``stop``.

    A strength below zero blows the other way (``amplitude > mean`` makes the wind reverse).

    Attributes:
        mean: mean strength [m/s].
        amplitude: amplitude of the sinusoidal strength [m/s], >= 0.
        frequency: f [Hz], > 0.
        direction: unit 3-vector (normalised on construction).
        start, stop, ramp, front_speed, front_origin: as for :class:`WindGust` ([s], [m/s], [m]).
    """

    mean: float = 3.0
    amplitude: float = 3.0
    frequency: float = 0.5
    direction: tuple[float, float, float] = (1.0, 0.0, 0.0)
    start: float = 0.0
    stop: float | None = None
    ramp: float = 0.0
    front_speed: float | None = None
    front_origin: tuple[float, float, float] = (0.0, 0.0, 0.0)

    name = "sine"

    def __post_init__(self) -> None:
        c = type(self).__name__
        object.__setattr__(self, "mean", _finite(c, "mean", self.mean))
        object.__setattr__(self, "amplitude", _finite(c, "amplitude", self.amplitude, minimum=0.0))
        object.__setattr__(self, "frequency", _finite(c, "frequency", self.frequency, minimum=0.0, strict=True))
        _check_direction_and_timing(c, self)

    def velocity(self, time: float, position: np.ndarray) -> np.ndarray:
        x = _positions(position)
        tau = _front_local_time(self, float(time), x)
        stop = math.inf if self.stop is None else self.stop
        g = _envelope(tau, self.start, stop, self.ramp)
        s = (self.mean + self.amplitude * np.sin(2.0 * np.pi * self.frequency * (np.asarray(tau) - self.start))) * g
        d = np.asarray(self.direction)
        if np.ndim(s) == 0:
            return np.broadcast_to(float(s) * d, x.shape)
        return s[:, None] * d[None, :]

    def max_speed(self) -> float:
        return abs(self.mean) + self.amplitude

    def describe(self) -> str:
        stop, front = _timing_text(self)
        return (f"sine: {self.mean:g} + {self.amplitude:g} sin(2 pi {self.frequency:g} Hz t) m/s toward "
                f"{_vector_text(self.direction)} from {self.start:g} s, {stop} (ramp {self.ramp:g} s{front})")

    def to_dict(self) -> dict:
        return {"name": self.name, "mean": self.mean, "amplitude": self.amplitude,
                "frequency": self.frequency, "direction": list(self.direction), "start": self.start,
                "stop": self.stop, "ramp": self.ramp, "front_speed": self.front_speed,
                "front_origin": list(self.front_origin)}


def _check_direction_and_timing(cls: str, wind: Any) -> None:
    """Validate and normalise the fields gust and sine share: direction, start, stop, ramp, fronts."""
    object.__setattr__(wind, "direction", _unit(cls, "direction", wind.direction))
    object.__setattr__(wind, "start", _finite(cls, "start", wind.start))
    object.__setattr__(wind, "stop", None if wind.stop is None else _stop(cls, wind.start, wind.stop))
    object.__setattr__(wind, "ramp", _finite(cls, "ramp", wind.ramp, minimum=0.0))
    _front_check(cls, wind)


def _timing_text(wind: Any) -> tuple[str, str]:
    """The stop and front parts of a gust's or sine's description."""
    stop = "never stopping" if wind.stop is None else f"stopping at {wind.stop:g} s"
    front = "" if wind.front_speed is None else f", fronts travelling at {wind.front_speed:g} m/s"
    return stop, front


def _front_check(cls: str, wind: Any) -> None:
    if wind.front_speed is not None:
        object.__setattr__(wind, "front_speed", _finite(cls, "front_speed", wind.front_speed, minimum=0.0, strict=True))
    try:
        o = np.asarray(wind.front_origin, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise TypeError(f"{cls}.front_origin must be a point (3 numbers), got {wind.front_origin!r}") from None
    if o.shape != (3,) or not np.all(np.isfinite(o)):
        raise ValueError(f"{cls}.front_origin must be a finite point (3 numbers), got {wind.front_origin!r}")
    object.__setattr__(wind, "front_origin", tuple(float(c) for c in o))


def _front_local_time(wind: Any, time: float, x: np.ndarray) -> np.ndarray | float:
    """Local time of each point: ``time`` minus the front's travel time to reach it."""
    if wind.front_speed is None:
        return time
    along = (x - np.asarray(wind.front_origin)) @ np.asarray(wind.direction)
    return time - along / wind.front_speed


def von_karman_energy_spectrum(wavenumber: np.ndarray, *, sigma: float, length_scale: float) -> np.ndarray:
    """Isotropic von Karman energy spectrum E(k) [m^3/s^2].

    ``E(k) = (3/2) sigma^2 / (k_e C) * (k/k_e)^4 / (1 + (k/k_e)^2)^(17/6)`` with
    ``k_e = 0.7468 / length_scale`` and ``C = Gamma(5/2) Gamma(1/3) / (2 Gamma(17/6))``, so that the
    integral of E over k is the turbulent kinetic energy (3/2) sigma^2 and the longitudinal integral
    length scale is ``length_scale``.

    Args:
        wavenumber: k [rad/m], any shape.
        sigma: standard deviation of each velocity component [m/s].
        length_scale: longitudinal integral length scale L_u [m].
    """
    k_e = VON_KARMAN_PEAK_TO_INTEGRAL / length_scale
    q = np.asarray(wavenumber, dtype=np.float64) / k_e
    return 1.5 * sigma**2 / (k_e * _VON_KARMAN_SHAPE_INTEGRAL) * q**4 / (1.0 + q * q) ** (17.0 / 6.0)


@dataclass(frozen=True)
class WindTurbulent(Wind):
    """Frozen (Taylor) turbulence carried by a mean wind: ``u(x, t) = U d + g(t) u'(x - U d (t - start))``.

    The fluctuation ``u'`` is a sum of random Fourier modes (kinematic simulation): mode m has a
    wavenumber ``k_m`` (log-spaced shells from ``k_e / 8`` to ``2 pi / min_length``), a random
    direction ``kappa_m`` uniform on the sphere, a random unit amplitude direction perpendicular to
    ``kappa_m`` (so ``u'`` is divergence free) and a random phase; its amplitude is
    ``2 sqrt(E(k_m) dk_m)`` (variance ``2 E dk``, kinetic energy ``E dk``) for the von Karman spectrum E (see :func:`von_karman_energy_spectrum`,
    docs/wind.md), rescaled so the modes carry the whole variance ``sigma^2 = (intensity U)^2`` per
    component. Because the field is frozen and carried at U, a point downstream by ``dx`` sees the
    same signal later by ``dx / U``: gust fronts "run" through the crown.

    Cost: one evaluation of N points is an (N, M) cosine (M = ``mode_count``), done in chunks.

    Attributes:
        mean_speed: U [m/s], > 0 (default :data:`DEFAULT_WIND_SPEED`, 7 m/s).
        direction: unit 3-vector of the mean wind (normalised).
        intensity: turbulence intensity sigma / U [unitless], >= 0.
        length_scale: longitudinal integral length scale L_u [m], > 0.
        mode_count: number of Fourier modes M (>= 1).
        min_length: smallest eddy wavelength resolved [m], > 0.
        component_ratio: (along, across, vertical) scale of the fluctuation in the mean-wind frame;
            (1, 1, 1) is isotropic; near-ground values are about (1, 0.8, 0.5).
        start: time the wind sets in [s]; ramp: raised-cosine ramp up (and down after ``stop``) [s].
        stop: time the wind begins to stop [s]; None = never.
        seed: integer seed of the modes. ``rng`` (a Generator, int or None) is the constructor's way
            to give it: a Generator or None draws the seed, so ``to_dict`` always records one.
    """

    mean_speed: float = DEFAULT_WIND_SPEED
    direction: tuple[float, float, float] = (1.0, 0.0, 0.0)
    intensity: float = DEFAULT_TURBULENCE_INTENSITY
    length_scale: float = 10.0
    mode_count: int = 128
    min_length: float = 0.5
    component_ratio: tuple[float, float, float] = (1.0, 1.0, 1.0)
    start: float = 0.0
    stop: float | None = None
    ramp: float = 1.0
    seed: int | None = None
    rng: np.random.Generator | int | None = field(default=None, repr=False, compare=False)

    name = "turbulent"

    def __post_init__(self) -> None:
        c = type(self).__name__
        object.__setattr__(self, "mean_speed", _finite(c, "mean_speed", self.mean_speed, minimum=0.0, strict=True))
        object.__setattr__(self, "direction", _unit(c, "direction", self.direction))
        object.__setattr__(self, "intensity", _finite(c, "intensity", self.intensity, minimum=0.0))
        object.__setattr__(self, "length_scale", _finite(c, "length_scale", self.length_scale, minimum=0.0, strict=True))
        object.__setattr__(self, "min_length", _finite(c, "min_length", self.min_length, minimum=0.0, strict=True))
        if isinstance(self.mode_count, bool) or not isinstance(self.mode_count, (int, np.integer)) or self.mode_count < 1:
            raise ValueError(f"{c}.mode_count must be an integer >= 1, got {self.mode_count!r}")
        object.__setattr__(self, "mode_count", int(self.mode_count))
        try:
            ratio = np.asarray(self.component_ratio, dtype=np.float64).reshape(-1)
        except (TypeError, ValueError):
            raise TypeError(f"{c}.component_ratio must be 3 numbers, got {self.component_ratio!r}") from None
        if ratio.shape != (3,) or not np.all(np.isfinite(ratio)) or np.any(ratio < 0):
            raise ValueError(f"{c}.component_ratio must be 3 finite numbers >= 0, got {self.component_ratio!r}")
        object.__setattr__(self, "component_ratio", tuple(float(r) for r in ratio))
        object.__setattr__(self, "start", _finite(c, "start", self.start))
        object.__setattr__(self, "stop", None if self.stop is None else _stop(c, self.start, self.stop))
        object.__setattr__(self, "ramp", _finite(c, "ramp", self.ramp, minimum=0.0))
        # the seed: explicit, or drawn from rng, so that to_dict() always reproduces the field
        if self.seed is not None and self.rng is not None:
            raise ValueError(f"{c}: give either seed or rng, not both")
        if self.seed is not None:
            if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)) or self.seed < 0:
                raise ValueError(f"{c}.seed must be an integer >= 0, got {self.seed!r}")
            seed = int(self.seed)
        elif isinstance(self.rng, (int, np.integer)) and not isinstance(self.rng, bool):
            if self.rng < 0:
                raise ValueError(f"{c}.rng must be an integer >= 0 or a Generator, got {self.rng!r}")
            seed = int(self.rng)
        elif self.rng is None or isinstance(self.rng, np.random.Generator):
            gen = self.rng if self.rng is not None else np.random.default_rng()
            seed = int(gen.integers(0, 2**63 - 1))
        else:
            raise TypeError(f"{c}.rng must be a numpy Generator, an int or None, got {self.rng!r}")
        object.__setattr__(self, "seed", seed)
        object.__setattr__(self, "rng", None)
        self._build_modes()

    def _build_modes(self) -> None:
        gen = np.random.default_rng(self.seed)
        m = self.mode_count
        sigma = self.intensity * self.mean_speed
        k_e = VON_KARMAN_PEAK_TO_INTEGRAL / self.length_scale
        k_lo = k_e / 8.0
        k_hi = max(2.0 * np.pi / self.min_length, 2.0 * k_lo)
        edges = np.geomspace(k_lo, k_hi, m + 1)
        k = np.sqrt(edges[:-1] * edges[1:])
        dk = np.diff(edges)
        energy = von_karman_energy_spectrum(k, sigma=sigma, length_scale=self.length_scale) * dk
        if energy.sum() > 0:
            energy *= 1.5 * sigma**2 / energy.sum()  # the resolved modes carry the whole variance
        amplitude = 2.0 * np.sqrt(energy)  # a mode carries variance |a|^2 / 2 = 2 E dk (TKE E dk)
        # random wave directions, uniform on the sphere
        kappa = gen.normal(size=(m, 3))
        kappa /= np.linalg.norm(kappa, axis=1, keepdims=True)
        # random amplitude direction perpendicular to kappa (divergence-free modes)
        a = gen.normal(size=(m, 3))
        a -= np.sum(a * kappa, axis=1, keepdims=True) * kappa
        a /= np.linalg.norm(a, axis=1, keepdims=True)
        phase = gen.uniform(0.0, 2.0 * np.pi, size=m)
        # anisotropy: scale components in the mean-wind frame (along, across, vertical)
        frame = _wind_frame(np.asarray(self.direction))
        scale = frame.T @ np.diag(self.component_ratio) @ frame
        mode_wavevector = k[:, None] * kappa  # [rad/m], (M, 3)
        mode_amplitude = (amplitude[:, None] * a) @ scale.T  # [m/s], (M, 3)
        d = np.asarray(self.direction)
        for name, arr in (("mode_wavevector", mode_wavevector), ("mode_amplitude", mode_amplitude),
                          ("mode_phase", phase), ("mode_frequency", mode_wavevector @ d * self.mean_speed)):
            arr = np.ascontiguousarray(arr)
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)

    @property
    def sigma(self) -> float:
        """Standard deviation of each fluctuation component before ``component_ratio`` [m/s]."""
        return self.intensity * self.mean_speed

    def fluctuation(self, position: np.ndarray) -> np.ndarray:
        """The frozen fluctuation u'(xi) [m/s], shape (N, 3), at convected points ``xi`` [m] (N, 3)."""
        x = _positions(position)
        return self._sum_modes(x, self.mode_phase)

    def _sum_modes(self, x: np.ndarray, phase0: np.ndarray) -> np.ndarray:
        out = np.empty((x.shape[0], 3))
        kernel = _compiled_sum_modes()
        if kernel is not None:  # one pass per point: no (N, M) phase array, no thin BLAS products
            kernel(np.ascontiguousarray(x, dtype=np.float64), self.mode_wavevector,
                   np.ascontiguousarray(phase0, dtype=np.float64), self.mode_amplitude, out)
            return out
        chunk = max(1, (1 << 20) // self.mode_count)  # about 8 MB of phases at a time
        buf = np.empty((min(chunk, x.shape[0]), self.mode_count))
        for lo in range(0, x.shape[0], chunk):
            hi = min(lo + chunk, x.shape[0])
            ph = buf[: hi - lo]
            np.matmul(x[lo:hi], self.mode_wavevector.T, out=ph)
            ph += phase0
            np.cos(ph, out=ph)
            np.matmul(ph, self.mode_amplitude, out=out[lo:hi])
        return out

    def velocity(self, time: float, position: np.ndarray) -> np.ndarray:
        x = _positions(position)
        t = float(time)
        stop = math.inf if self.stop is None else self.stop
        g = float(_envelope(t, self.start, stop, self.ramp))
        d = np.asarray(self.direction)
        if g == 0.0:
            return np.broadcast_to(np.zeros(3), x.shape)
        # u'(x - U d (t - start)): the convection is a phase shift of every mode
        phase0 = self.mode_phase - self.mode_frequency * (t - self.start)
        out = self._sum_modes(x, phase0)
        out += self.mean_speed * d
        if g != 1.0:
            out *= g
        return out

    def max_speed(self) -> float:
        return self.mean_speed * (1.0 + 3.0 * self.intensity)

    def describe(self) -> str:
        stop = "never stopping" if self.stop is None else f"stopping at {self.stop:g} s"
        return (f"turbulent: {self.mean_speed:g} m/s toward {_vector_text(self.direction)}, intensity "
                f"{self.intensity:g}, von Karman L_u {self.length_scale:g} m, {self.mode_count} modes "
                f"(seed {self.seed}), from {self.start:g} s, {stop} (ramp {self.ramp:g} s)")

    def to_dict(self) -> dict:
        return {"name": self.name, "mean_speed": self.mean_speed, "direction": list(self.direction),
                "intensity": self.intensity, "length_scale": self.length_scale,
                "mode_count": self.mode_count, "min_length": self.min_length,
                "component_ratio": list(self.component_ratio), "start": self.start, "stop": self.stop,
                "ramp": self.ramp, "seed": self.seed}


_SUM_MODES: list = []


def _compiled_sum_modes():
    """The compiled mode sum (:mod:`sway.kernels.wind_modes`), or None without numba (loaded once)."""
    if not _SUM_MODES:
        try:
            from sway.kernels.wind_modes import sum_modes
        except ImportError:  # pragma: no cover - numba is a base dependency
            sum_modes = None
        _SUM_MODES.append(sum_modes)
    return _SUM_MODES[0]


def _wind_frame(d: np.ndarray) -> np.ndarray:
    """Rows: along-wind, across-wind, vertical unit vectors (right-handed, Z up where possible)."""
    up = _UP - (_UP @ d) * d
    if np.linalg.norm(up) < 1e-9:  # a vertical wind: pick X as the "vertical" of the frame
        up = np.array([1.0, 0.0, 0.0]) - d[0] * d
    up /= np.linalg.norm(up)
    across = np.cross(up, d)
    return np.stack([d, across, up])


# -- registry ----------------------------------------------------------------------------------------

#: name -> wind class, the one place text names of winds are resolved.
WIND_TYPES: dict[str, Callable[..., Wind]] = {
    "calm": WindCalm,
    "gust": WindGust,
    "sine": WindSine,
    "turbulent": WindTurbulent,
}


def wind_names() -> list[str]:
    """The valid wind names, sorted."""
    return sorted(WIND_TYPES)


def wind_from_name(name: str, **options: Any) -> Wind:
    """Build a wind from its text name and keyword options (e.g. from the CLI or ``Wind.to_dict()``).

    Raises:
        ValueError: unknown name (the message lists the valid ones) or a bad option value.
        TypeError: an option the wind does not take.
    """
    if not isinstance(name, str) or name not in WIND_TYPES:
        raise ValueError(f"unknown wind {name!r}; valid winds: {', '.join(wind_names())}")
    cls = WIND_TYPES[name]
    try:
        return cls(**options)
    except TypeError as exc:
        if "unexpected keyword" in str(exc):
            import dataclasses

            valid = [f.name for f in dataclasses.fields(cls)]
            raise TypeError(f"wind {name!r} takes no option {exc}; valid options: {', '.join(valid)}") from None
        raise
