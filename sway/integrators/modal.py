"""Reduced modal integrator: keep only the modes a scene can show, each advanced exactly (no step limit).

:class:`IntegratorModal` is built from the node model's *own* linearisation at rest: the stiffness
``K = -dF/dx`` of :meth:`sway.model.SwayModel.stiffness_matrix` and the lumped node masses ``M``, so
it is a reduced version of exactly what the user simulates (not of a different beam model). It
solves ``K phi = omega^2 M phi`` (dense ``eigh`` for small trees, sparse shift-invert ``eigsh``
for large ones), keeps

- modes at or below the cutoff: ``cutoff_frequency`` [Hz], or the Nyquist frequency
  ``frame_rate / 2`` of the frames the scene shows (higher modes cannot be seen, only aliased);
- at most ``mode_count`` modes;
- if a ``tolerance`` [m] and a ``wind`` are given, only modes whose peak displacement under that
  wind (a trial run of every candidate mode under the drag load at rest) reaches the tolerance;

and integrates each kept modal coordinate as a damped oscillator, exactly, under the generalised
load held linear in time over the step (:class:`sway.beam.ModalOscillators`). Any step is stable:
:meth:`IntegratorModal.stable_step` is ``inf``; ``simulate`` takes one step per frame.

Per step: the wind is sampled at the rest positions at the step's start and end; the drag
(that of ``model.drag_force(x, v, wind)``) is evaluated on the current (reconstructed) positions and
velocities, so the aerodynamic damping of relative velocity is kept (lagged by one step); the
node damping ``K_air`` is projected onto the modes (exactly diagonal when ``K_air`` is
proportional to the node mass, else its diagonal is kept and the neglected off-diagonal part is
reported in :attr:`IntegratorModal.damping_coupling`).

Set-up: the eigen-solve is most of it (seconds at 2 000 nodes; :mod:`sway.integrators.modal_eigen`
for large models), so :func:`node_model_modes` keeps its result in the user's cache folder
(:mod:`sway.cache`), keyed by a hash of everything the modes depend on: a second integrator for
the same model (the same tree baked again, another wind, a forest of one species) loads the
modes instead. ``cache=False`` or ``TREESWAY_NO_CACHE=1`` switch that off.

Speed: the drag is computed here with the model's own arithmetic (equal to ``model.drag_force`` to
round-off; tangents once for both winds, no argument checks); still air (:class:`sway.wind.WindCalm`)
takes one drag and one load projection; the turbulent wind at the rest positions is precomputed as
cosines and sines and sampled in chunks of steps; large products go as single matrix-vector
products; small models (up to 45 nodes) do the whole linear part of a step as one dense product.

Where it is wrong:

- it is linear about the rest state: large deflections (a tip moving by more than a few percent of
  the branch length), geometric stiffening and the node model's length constraint are not
  represented; stretch is exactly linear;
- drag is nonlinear in the wind, and the wind is sampled at the rest positions (a branch that has
  swung far sees the wind of where it stood); the state feedback into the load is one step late,
  which at a frame step slightly under-damps strongly drag-damped twigs;
- dropped modes are simply absent: their (small, quasi-static) share of the deflection is lost
  (no static correction), so the tolerance selection is what bounds that error;
- the literal reading of the paper has no real modes (its rest stiffness is not symmetric):
  building a modal integrator from it raises ``ValueError``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy
import scipy.linalg
import scipy.sparse
import scipy.sparse.linalg

import sway.integrators.modal_eigen as modal_eigen
from sway.cache import cache_enabled, digest, load_arrays, store_arrays
from sway.integrators.modal_eigen import EigenSystemPlain, EigenSystemTwist, sliced_eigenpairs
from sway.integrators.oscillators import ModalOscillators
from sway.forces import check_forces, total_force
from sway.forces.drag import drag_parts as _drag_parts
from sway.wind import WindCalm, WindTurbulent

__all__ = ["IntegratorModal", "NodeModes", "node_model_modes"]

#: Above this many free degrees of freedom the eigen-solve goes sparse (shift-invert). Dense up to 1800:
#: trees keep a large share of their modes below the Nyquist frequency (broadleaf, 336 nodes: 530 of
#: 1005 below 12 Hz), where one dense eigh beats the sliced Lanczos solve (integrator set-up 2.2 s
#: against 6.7 s, single-threaded BLAS on the shared box).
DENSE_DOF_LIMIT = 1800

#: Version of what :func:`node_model_modes` computes; part of every cache key (bump it whenever the
#: modes it returns for the same stiffness could change, so that older cache entries are missed).
MODES_VERSION = 1

#: From this many free degrees of freedom on :func:`node_model_modes` caches by default (below it
#: the solve costs less than reading a file: a 100-node tree's dense solve takes milliseconds).
CACHE_MIN_DOF = 600


@dataclass(frozen=True, eq=False)
class NodeModes:
    """Natural modes of a node model's linearisation at rest, lowest first.

    Attributes:
        frequency: [Hz], shape (mode_count,).
        omega: [rad/s], shape (mode_count,).
        node_shape: mass-normalised shapes, shape (mode_count, node_count, 3): for every mode
            ``sum_n m_n |phi_n|^2 = 1``; zero at fixed nodes.
        complete: True when these are all the modes of the model (every free degree of freedom).
    """

    frequency: np.ndarray
    omega: np.ndarray
    node_shape: np.ndarray
    complete: bool

    @property
    def mode_count(self) -> int:
        return int(self.frequency.shape[0])


def _rest_stiffness(model: Any) -> tuple:
    """The model's rest stiffness as it gives it: ``(K,)``, or ``(K_xx, K_xt, K_tt)`` with torsion."""
    if getattr(model, "torsion", False):
        return tuple(model.stiffness_blocks())
    return (model.stiffness_matrix(),)


def _free_system(model: Any, raw: tuple | None = None) -> tuple[np.ndarray, scipy.sparse.csr_matrix, np.ndarray, Any]:
    """Free DOF indices, stiffness over them, their masses (symmetry checked), and the twist blocks.

    With torsion (``model.torsion``) the stiffness is the position block ``K_xx`` and the last item
    ``(K_xt, K_tt)`` over the free DOFs: the modes are those of the condensation ``K_xx - K_xt
    K_tt^-1 K_tx`` (dense on a branched tree, so it is formed only for a dense solve); else None.
    ``raw`` is :func:`_rest_stiffness` of the model when already computed.
    """
    n = int(model.node_count)
    twist = None
    raw = _rest_stiffness(model) if raw is None else raw
    if len(raw) == 3:
        k, k_xt, k_tt = raw
        k = scipy.sparse.csr_matrix(k)
        free_node = ~np.asarray(model.node_fixed, dtype=bool)
        twist = (scipy.sparse.csr_matrix(k_xt)[np.flatnonzero(np.repeat(free_node, 3))], scipy.sparse.csc_matrix(k_tt))
    else:
        k = scipy.sparse.csr_matrix(raw[0])
    if k.shape != (3 * n, 3 * n):
        raise ValueError(f"model.stiffness_matrix() must be (3N, 3N) = ({3 * n}, {3 * n}), got {k.shape}")
    free_node = ~np.asarray(model.node_fixed, dtype=bool)
    free = np.flatnonzero(np.repeat(free_node, 3))
    kf = k[free][:, free]
    scale = abs(kf).max()
    asym = abs(kf - kf.T).max() / scale if scale > 0 else 0.0
    if not asym < 1e-7:
        reading = getattr(model, "reading", None)
        raise ValueError(
            f"the modal method needs a symmetric rest stiffness, but this model's is asymmetric "
            f"(max |K - K^T| / max |K| = {asym:.3g}, reading {getattr(reading, 'value', reading)!r}); the "
            f"literal reading has no real modes: use the balanced reading or another integrator"
        )
    kf = (0.5 * (kf + kf.T)).tocsr()
    mass = np.repeat(np.asarray(model.node_mass, dtype=float), 3)[free]
    if np.any(~(mass > 0)):
        raise ValueError("the modal method needs a positive mass on every free node")
    return free, kf, mass, twist


def node_model_modes(
    model: Any, *, max_frequency: float | None = None, count: int | None = None, cache: bool | None = None
) -> NodeModes:
    """Modes of ``K phi = omega^2 M phi`` for a node model's rest linearisation.

    Args:
        model: a :class:`sway.model.SwayModel` (balanced reading).
        max_frequency: [Hz]; return only modes at or below it.
        count: return at most this many (lowest) modes.
        cache: reuse the modes from the user's cache folder (:mod:`sway.cache`) and store them
            there: True always, False never, None (default) for models of at least
            :data:`CACHE_MIN_DOF` free DOFs unless ``TREESWAY_NO_CACHE`` is set. The key is a
            hash of everything the modes depend on (the rest stiffness as the model gives it, the
            masses, the fixed nodes, the twist unknowns, ``max_frequency``, ``count``, the solve
            used, :data:`MODES_VERSION`, numpy's and scipy's versions); a hit gives the very
            arrays the solve gave. A stale or damaged entry is refused with a
            :class:`sway.cache.CacheWarning` and recomputed.

    Returns:
        NodeModes, lowest first.

    Raises:
        ValueError: the rest stiffness is not symmetric (literal reading), has a negative
            eigenvalue, or neither a cutoff nor a count is given for a model too large for a
            dense solve.
    """
    if max_frequency is not None and not (max_frequency > 0 and math.isfinite(max_frequency)):
        raise ValueError(f"max_frequency must be a positive frequency in Hz, got {max_frequency!r}")
    if count is not None and (isinstance(count, bool) or int(count) != count or count < 1):
        raise ValueError(f"count must be an integer >= 1, got {count!r}")
    raw = _rest_stiffness(model)
    fixed = np.asarray(model.node_fixed, dtype=bool)
    ndof = 3 * int(np.count_nonzero(~fixed))
    key = None
    if cache_enabled(cache) and (cache is True or ndof >= CACHE_MIN_DOF):
        key = _modes_key(model, raw, fixed, max_frequency, count, ndof <= DENSE_DOF_LIMIT)
        hit = _load_modes(key, model, fixed, max_frequency, count)
        if hit is not None:
            return hit
    modes = _solve_modes(model, raw, max_frequency, count)
    if key is not None and modes.mode_count:
        store_arrays("modes", key, {"frequency": modes.frequency, "omega": modes.omega,
                                    "node_shape": modes.node_shape, "complete": np.array(modes.complete)})
    return modes


def _modes_key(model: Any, raw: tuple, fixed: np.ndarray, max_frequency: float | None, count: int | None,
               dense: bool) -> str:
    """The cache key of :func:`node_model_modes`: a hash of everything the modes depend on."""
    twist_node = getattr(model, "twist_node", None) if len(raw) == 3 else None
    return digest(
        "sway.modal.node_model_modes", MODES_VERSION, np.__version__, scipy.__version__,
        ("dense",) if dense else ("sliced", int(modal_eigen.SLICE_SIZE), float(modal_eigen.ARPACK_TOL)),
        None if max_frequency is None else float(max_frequency), None if count is None else int(count),
        tuple(scipy.sparse.csr_matrix(m) for m in raw),
        np.asarray(model.node_mass, dtype=float), fixed,
        None if twist_node is None else np.asarray(twist_node, dtype=np.int64),
    )


def _load_modes(key: str, model: Any, fixed: np.ndarray, max_frequency: float | None,
                count: int | None) -> NodeModes | None:
    """The cached modes of ``key``, checked against this model (shapes, order, normalisation), or None."""
    n = int(model.node_count)
    mass = np.asarray(model.node_mass, dtype=float)

    def check(d: dict) -> str | None:
        f, om, shape, complete = d["frequency"], d["omega"], d["node_shape"], d["complete"]
        k = f.shape[0] if f.ndim == 1 else -1
        if k < 1 or om.shape != (k,) or shape.shape != (k, n, 3) or complete.shape != () or complete.dtype != bool:
            return f"its arrays do not fit a {n}-node model (frequency {f.shape}, node_shape {shape.shape})"
        if (count is not None and k > count) or (max_frequency is not None and f[-1] > max_frequency * (1 + 1e-12)):
            return "it holds more modes than asked for"
        if np.any(np.diff(f) < 0) or np.any(om < 0) or not np.allclose(f, om / (2 * math.pi), rtol=1e-12, atol=0.0):
            return "its frequencies are not ascending or disagree with omega"
        if np.any(shape[:, fixed] != 0.0):
            return "its shapes move fixed nodes"
        # spot check: a few modes M-orthonormal (the whole Gram matrix costs k^2 N)
        pick = np.unique(np.linspace(0, k - 1, min(k, 8)).astype(int))
        few = shape[pick].reshape(pick.size, -1)
        gram = (few * np.repeat(mass, 3)[None, :]) @ few.T
        if not np.abs(gram - np.eye(pick.size)).max() <= 1e-6:
            return "its shapes are not mass-normalised modes"
        return None

    d = load_arrays("modes", key, check)
    if d is None:
        return None
    return NodeModes(frequency=d["frequency"], omega=d["omega"], node_shape=d["node_shape"],
                     complete=bool(d["complete"]))


def _solve_modes(model: Any, raw: tuple, max_frequency: float | None, count: int | None) -> NodeModes:
    """:func:`node_model_modes` without the cache: the eigen-solve itself."""
    free, kf, mass, twist = _free_system(model, raw)
    ndof = free.size
    inv_sqrt_m = 1.0 / np.sqrt(mass)
    # Standard symmetric form A = M^-1/2 K M^-1/2 (M is diagonal).
    a = (scipy.sparse.diags(inv_sqrt_m) @ kf @ scipy.sparse.diags(inv_sqrt_m)).tocsc()
    b = None if twist is None else (scipy.sparse.diags(inv_sqrt_m) @ twist[0]).tocsc()
    if ndof <= DENSE_DOF_LIMIT:
        dense = a.toarray()
        if b is not None:  # static condensation of the twist
            bd = b.toarray()
            dense -= bd @ scipy.linalg.solve(twist[1].toarray(), bd.T, assume_a="pos")
            dense = 0.5 * (dense + dense.T)
        w2, vec = scipy.linalg.eigh(dense)
        complete = True
    else:
        if max_frequency is None and count is None:
            raise ValueError(
                f"a model with {ndof} free degrees of freedom needs a cutoff (max_frequency or frame rate) "
                f"or a mode count for the modal method"
            )
        if b is None:
            system = EigenSystemPlain(a, free)
        else:
            system = EigenSystemTwist(a, b, twist[1], free, np.asarray(model.twist_node, dtype=np.int64))
        w2, vec = sliced_eigenpairs(system, max_frequency, count)
        complete = w2.size == ndof
    if w2.size and w2[0] < -1e-9 * max(abs(w2).max(), 1.0):
        raise ValueError(
            f"the rest stiffness has a negative eigenvalue ({w2[0]:.3g} 1/s^2): the rest state is unstable, "
            f"no modal model exists"
        )
    omega = np.sqrt(np.maximum(w2, 0.0))
    freq = omega / (2 * math.pi)
    keep = np.ones(freq.size, dtype=bool)
    if max_frequency is not None:
        keep &= freq <= max_frequency
    if count is not None:
        keep &= np.arange(freq.size) < count
    if not keep.all():
        complete = False
    vec = vec[:, keep] * inv_sqrt_m[:, None]  # back to physical, M-orthonormal
    n = int(model.node_count)
    shape = np.zeros((vec.shape[1], 3 * n))
    shape[:, free] = vec.T
    return NodeModes(
        frequency=freq[keep], omega=omega[keep], node_shape=shape.reshape(-1, n, 3), complete=complete
    )


class IntegratorModal:
    """Reduced modal integrator of a node model (see the module docstring for what it neglects).

    Args:
        model: a :class:`sway.model.SwayModel` (balanced reading).
        cutoff_frequency: keep modes at or below this frequency [Hz].
        frame_rate: frames per second the motion will be shown at [1/s]; without
            ``cutoff_frequency`` the cutoff is its Nyquist frequency ``frame_rate / 2``.
        mode_count: keep at most this many (lowest) modes.
        tolerance: [m]; with ``wind``, drop modes whose peak displacement anywhere under that wind
            stays below it.
        wind: the wind used to size modes for ``tolerance`` (any object with ``velocity(t, x)``).
        tolerance_duration: [s]; length of the trial run that sizes the modes (default 10 s or the
            wind's stop plus 5 s).
        dt: fixed step [s] (``None``: ``simulate`` takes one step per frame).
        forces: extra node forces (:mod:`sway.forces`); each step adds the generalised load
            ``Phi^T f`` of ``f(t0, x, v)`` and ``f(t1, x, v)`` (``x, v`` the step's start state) to
            the wind's, held linear over the step: exact for time-only forces, lagged by one step
            for state-dependent ones (a stiff contact spring needs the implicit integrator).
        keep_lengths: write positions with every segment at its grown length (default True):
            the linear shape ``rest + Phi q`` is kept internally and continued, but each frame's
            segments take its directions at their grown lengths (rebuilt from the root). Linear
            kinematics stretch a segment turned by ``theta`` by ``theta^2 / 2`` (measured on
            broadleaf: 1.3 % at 0.16 rad in the default wind, 0.15 % in a 5 m/s breeze); this
            removes that stretch, not the linearisation itself (which ``auto`` watches).
            Velocities stay the linear ones. False: the plain linear positions.
        cache: take the modes from the user's cache folder when this model's were solved before,
            and store them after a solve (see :func:`node_model_modes`: None lets the model's size
            and ``TREESWAY_NO_CACHE`` decide; True / False force it).

    Attributes:
        modes: the kept :class:`NodeModes`.
        candidate_count: modes below the cutoff before the tolerance selection.
        damping_coupling: largest off-diagonal |C_ij| / sqrt(C_ii C_jj) of the projected node
            damping (0 when K_air is mass-proportional; that part is neglected).
        selection: a plain-data note of what was kept and why.
        candidate_peak: [m], peak displacement of each candidate mode in the tolerance trial run
            (None without a tolerance).
        dropped_peak: [m], those of the modes dropped for the tolerance.
    """

    name = "modal"
    #: no step limit (the family's flag: False for unconditionally stable methods).
    explicit = False

    def __init__(
        self,
        model: Any,
        *,
        cutoff_frequency: float | None = None,
        frame_rate: float | None = None,
        mode_count: int | None = None,
        tolerance: float | None = None,
        wind: Any = None,
        tolerance_duration: float | None = None,
        dt: float | None = None,
        forces: Any = None,
        keep_lengths: bool = True,
        cache: bool | None = None,
    ) -> None:
        if frame_rate is not None and not (frame_rate > 0 and math.isfinite(frame_rate)):
            raise ValueError(f"frame_rate must be > 0 frames/s, got {frame_rate!r}")
        if cutoff_frequency is not None and not (cutoff_frequency > 0 and math.isfinite(cutoff_frequency)):
            raise ValueError(f"cutoff_frequency must be > 0 Hz, got {cutoff_frequency!r}")
        if tolerance is not None and not (tolerance > 0 and math.isfinite(tolerance)):
            raise ValueError(f"tolerance must be > 0 m, got {tolerance!r}")
        if tolerance is not None and wind is None:
            raise ValueError("tolerance needs the wind to size the modes under (pass wind=...)")
        if dt is not None and not (dt > 0 and math.isfinite(dt)):
            raise ValueError(f"dt must be > 0 s, got {dt!r}")
        self.model = model
        self.dt = dt
        self.keep_lengths = bool(keep_lengths)
        self._setup_lengths(model)
        #: extra node forces (:mod:`sway.forces`), projected onto the modes every step
        self.forces: tuple = check_forces(forces, int(model.node_count))
        cutoff = cutoff_frequency if cutoff_frequency is not None else (
            0.5 * frame_rate if frame_rate is not None else None
        )
        self.cutoff_frequency = cutoff
        modes = node_model_modes(model, max_frequency=cutoff, count=mode_count, cache=cache)
        self.candidate_count = modes.mode_count
        self.candidate_peak: np.ndarray | None = None
        self.dropped_peak: np.ndarray = np.zeros(0)
        n = int(model.node_count)
        self._rest = np.array(model.rest_position, dtype=float)
        self._mass3 = np.repeat(np.asarray(model.node_mass, dtype=float), 3)
        rest_force = np.asarray(model.internal_force(self._rest), dtype=float).reshape(-1)
        # The linearisation's constant term: zero for a sag-free rest state, else kept as a load.
        self._rest_force = rest_force
        self._damp3 = np.repeat(np.asarray(model.node_damping, dtype=float), 3)
        note = {
            "cutoff_frequency": cutoff,
            "candidates": modes.mode_count,
            "highest_candidate_hz": float(modes.frequency[-1]) if modes.mode_count else None,
        }
        if tolerance is not None and modes.mode_count:
            peak = self._trial_peaks(modes, wind, tolerance_duration, frame_rate or 2.0 * (cutoff or 50.0))
            keep = peak >= tolerance
            self.candidate_peak = peak
            self.dropped_peak = peak[~keep]
            note["tolerance"] = tolerance
            note["dropped_below_tolerance"] = int((~keep).sum())
            note["largest_dropped_peak_m"] = float(peak[~keep].max()) if (~keep).any() else 0.0
            modes = NodeModes(
                frequency=modes.frequency[keep],
                omega=modes.omega[keep],
                node_shape=modes.node_shape[keep],
                complete=modes.complete and bool(keep.all()),
            )
        if modes.mode_count == 0:
            raise ValueError(
                f"the modal method kept no mode (cutoff {cutoff!r} Hz, tolerance {tolerance!r} m): the lowest "
                f"mode lies above the cutoff or moves less than the tolerance; raise the cutoff or lower the tolerance"
            )
        self.modes = modes
        self._phi = modes.node_shape.reshape(modes.mode_count, 3 * n)  # (k, 3n)
        self._phi_m = self._phi * self._mass3[None, :]  # projection: q = phi_m @ u
        c = (self._phi * self._damp3[None, :]) @ self._phi.T
        d = np.sqrt(np.maximum(np.diag(c), 1e-300))
        off = np.abs(c) / d[:, None] / d[None, :]
        np.fill_diagonal(off, 0.0)
        self.damping_coupling = float(off.max()) if off.size else 0.0
        zeta = np.diag(c) / (2.0 * np.maximum(modes.omega, 1e-12))
        self._osc = ModalOscillators(modes.omega, zeta)
        self._rest_load = self._phi @ self._rest_force
        self._wind_cache: tuple[Any, float, np.ndarray] | None = None
        self._sampler: tuple[Any, Any] | None = None
        self._step_cache: dict[float, tuple] = {}
        self._uv = np.empty((2, 3 * n))  # work buffers: [u, v] and the generalised loads
        self._gen = np.empty((modes.mode_count, 2))
        self._last: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None  # last output and its (q, q')
        # Checking and keeping the last output costs a few array passes: worth it only when the
        # projection it saves (k x 3N multiply-adds) is large. Large products also go as separate
        # matrix-vector products (one pass over phi each): OpenBLAS is several times slower on a
        # two-column product of this shape than on two single ones.
        self._reuse = modes.mode_count * 3 * n > 50_000
        self._recon = np.empty((2, 3 * n))
        self._drag = _NodeDrag(model)
        # Small models: the whole linear part of a step (projection, oscillator update, load
        # projection, reconstruction) is one dense (6N, 12N + 1) map of [u, v, f0, f1, 1] (or
        # (6N, 9N + 1) of [u, v, f, 1] in still air): a single product instead of a dozen calls.
        self._composed = 72 * n * n <= 150_000
        self._composed_last: tuple[float, bool, np.ndarray] | None = None
        if self._composed:
            small = []
            for winds in (0, 2):  # still air; two winds (the step's ends)
                blocks = 2 + winds + max(winds, 1)  # u, v, winds, drags (each N rows of 3) + e
                y = np.zeros(3 * n * blocks + 9)
                y[6 * n:6 * n + 9] = np.eye(3).reshape(-1)
                rows = y.reshape(-1, 3)  # (blocks N + 3, 3)
                w = [rows[2 * n + 3 + j * n:2 * n + 3 + (j + 1) * n] for j in range(winds)] + [None, None]
                drag = _SmallNodeDrag(model, winds)
                small.append((y, rows[:n], rows[n:2 * n], w[0], w[1], rows[:drag.src_rows],
                              rows[drag.src_rows:], drag))
            self._small = tuple(small)
            z = np.empty(6 * n)
            self._small_out = (z, z[:3 * n].reshape(n, 3), z[3 * n:].reshape(n, 3))
        note["kept"] = modes.mode_count
        note["highest_kept_hz"] = float(modes.frequency[-1])
        self.selection = note
        # the step map of the step that will be taken (one per frame, or dt) is part of the set-up
        step = dt if dt is not None else (1.0 / frame_rate if frame_rate is not None else None)
        if step is not None:
            if self._composed:
                for calm in (True, False):
                    self._composed_map(float(step), calm)
            else:
                self._coefficients(float(step))

    def _trial_peaks(self, modes: NodeModes, wind: Any, duration: float | None, rate: float) -> np.ndarray:
        """Peak displacement [m] of each candidate mode alone under the drag load at rest."""
        if duration is None:
            stop = getattr(wind, "stop", None)
            duration = 10.0 if stop is None else float(stop) + 5.0
        # Sample four times per period of the highest candidate, capped at 200 Hz: the oscillators
        # are exact at any step, and modes far above the wind's content respond quasi-statically.
        h = 1.0 / max(rate, min(4.0 * float(modes.frequency.max()), 200.0))
        steps = max(2, int(math.ceil(duration / h)))
        n = self._rest.shape[0]
        phi = modes.node_shape.reshape(modes.mode_count, 3 * n)
        zeta = ((phi * self._damp3[None, :]) * phi).sum(axis=1) / (2.0 * np.maximum(modes.omega, 1e-12))
        osc = ModalOscillators(modes.omega, zeta)
        zero = np.zeros_like(self._rest)
        amp = np.linalg.norm(modes.node_shape, axis=2).max(axis=1)  # max node displacement per unit q
        q = np.zeros(modes.mode_count)
        qd = np.zeros(modes.mode_count)
        peak = np.zeros(modes.mode_count)
        f0 = phi @ (self.model.drag_force(self._rest, zero, wind.velocity(0.0, self._rest)).reshape(-1) + self._rest_force)
        for i in range(steps):
            t1 = (i + 1) * h
            f1 = phi @ (self.model.drag_force(self._rest, zero, wind.velocity(t1, self._rest)).reshape(-1) + self._rest_force)
            q, qd = osc.step(q, qd, f0, f1, h)
            np.maximum(peak, np.abs(q), out=peak)
            f0 = f1
        return peak * amp

    # -- the integrator interface ------------------------------------------------------------------

    def stable_step(self) -> float:
        """Largest stable step [s]: unbounded, every kept mode is advanced exactly."""
        return math.inf

    def to_dict(self) -> dict:
        """The integrator's name and what it kept, as plain data (recorded in Motion.settings)."""
        return {"name": self.name, "dt": self.dt, "keep_lengths": self.keep_lengths, **self.selection}

    def _setup_lengths(self, model: Any) -> None:
        """Index data of the length-keeping reconstruction (ancestor sums, or levels for big trees)."""
        from sway.state import SwayState

        n = int(model.node_count)
        tree = model.node_tree
        parent = np.asarray(tree.node_parent, dtype=np.int64)
        self._parent = np.ascontiguousarray(parent[1:])
        self._grown = np.asarray(tree.segment_length, dtype=float)[1:].copy()
        rest = np.asarray(model.rest_position, dtype=float)
        self._linear = SwayState(0.0, rest.copy(), np.zeros_like(rest))
        self._written = rest.copy()
        self._linear_valid = False
        self._ancestors = self._ancestors_dense = None
        self._levels = []
        fixed = np.asarray(model.node_fixed, dtype=bool)
        self._fixed = np.ascontiguousarray(fixed)
        self._rebuild = None
        if n > 64:  # large trees: one compiled pass (the numpy data below stay as its reference)
            from sway.integrators.modal_kernels import rebuild_lengths

            self._rebuild = rebuild_lengths
        depth = np.zeros(n, dtype=np.int64)
        for k in range(1, n):
            depth[k] = depth[parent[k]] + 1
        if fixed[0] and not fixed[1:].any() and int(depth.sum()) <= 4_000_000:
            # x_n = x_root + sum over the segments on the path root -> n of l0 * unit direction
            rows = np.repeat(np.arange(n), depth)
            cols = np.empty(int(depth.sum()), dtype=np.int64)
            pos = np.concatenate([[0], np.cumsum(depth)])
            for k in range(1, n):  # the path of k is its parent's path plus its own segment
                p = parent[k]
                cols[pos[k]:pos[k] + depth[p]] = cols[pos[p]:pos[p] + depth[p]]
                cols[pos[k] + depth[p]] = k - 1
            self._ancestors = scipy.sparse.csr_matrix((np.ones(rows.size), (rows, cols)), shape=(n, max(n - 1, 1)))
            if n <= 64:
                self._ancestors_dense = self._ancestors.toarray()
        else:
            for d in range(1, int(depth.max()) + 1):
                idx = np.flatnonzero((depth == d) & ~fixed)
                if idx.size:
                    self._levels.append((idx, parent[idx]))

    def set_forces(self, forces: Any) -> None:
        """Replace the extra node forces (:mod:`sway.forces`) projected onto the modes."""
        self.forces = check_forces(forces, int(self.model.node_count))

    def reset(self, state: Any = None) -> None:
        """Forget the cached wind sample and last state (``simulate`` calls it before a run)."""
        self._wind_cache = None
        self._last = None
        self._linear_valid = False

    def _wind_at_rest(self, wind: Any, time: float, step: float | None = None) -> np.ndarray:
        if self._sampler is None or self._sampler[0] is not wind:
            self._sampler = (wind, _RestWindSampler.build(wind, self._rest))
        hit = self._wind_cache
        # simulate snaps the state's time to the exact frame time, which may differ from our
        # t0 + dt in the last bits: compare with a tolerance far below any step.
        if hit is not None and hit[0] is wind and abs(hit[1] - time) <= 1e-9 * max(1.0, abs(time)):
            return hit[2]
        fast = self._sampler[1]
        w = fast(time, step) if fast is not None else np.asarray(wind.velocity(time, self._rest), dtype=float)
        self._wind_cache = (wind, time, w)
        return w

    def modal_coordinates(self, state: Any) -> tuple[np.ndarray, np.ndarray]:
        """Project a state onto the kept modes: ``(q, q')``, each shape (mode_count,)."""
        u = (np.asarray(state.position, dtype=float) - self._rest).reshape(-1)
        v = np.asarray(state.velocity, dtype=float).reshape(-1)
        return self._phi_m @ u, self._phi_m @ v

    def _coefficients(self, dt: float) -> np.ndarray:
        """Step map as one (2k, 4k) matrix acting on ``[q, q', f0, f1]`` (cached per step size)."""
        hit = self._step_cache.get(dt)
        if hit is None:
            a, b0, b1 = self._osc.propagator(dt)
            k = self.modes.mode_count
            eye = np.eye(k)
            hit = np.block([
                [eye * a[:, 0, 0], eye * a[:, 0, 1], eye * b0[:, 0], eye * b1[:, 0]],
                [eye * a[:, 1, 0], eye * a[:, 1, 1], eye * b0[:, 1], eye * b1[:, 1]],
            ]) if k <= 64 else None
            # Few modes: one small dense product is cheapest. Many: keep the O(k) diagonal form.
            hit = (hit, a, b0, b1)
            if len(self._step_cache) > 8:
                self._step_cache.clear()
            self._step_cache[dt] = hit
        return hit

    def _composed_map(self, dt: float, calm: bool) -> np.ndarray:
        """``[u', v']`` after a step of ``dt`` as one matrix on the step vector ``[u, v, e, (w0, w1,)
        f0, f1]`` (``[u, v, e, f]`` when ``calm``: equal loads at both ends; ``e`` the flattened
        3 x 3 identity, whose first entry carries the constant load), cached per step size."""
        key = (dt, calm)
        hit = self._step_cache.get(key)
        if hit is not None:
            return hit
        a, b0, b1 = self._osc.propagator(dt)
        phi, phi_m, load = self._phi, self._phi_m, self._rest_load
        k, m = phi.shape
        rows = []
        for r in (0, 1):  # q', then q'' rows of the oscillator update
            const = np.zeros((k, 9))
            const[:, 0] = (b0[:, r] + b1[:, r]) * load
            blocks = [a[:, r, 0, None] * phi_m, a[:, r, 1, None] * phi_m, const]
            if calm:
                blocks.append((b0[:, r] + b1[:, r])[:, None] * phi)
            else:
                blocks += [np.zeros((k, 2 * m)), b0[:, r, None] * phi, b1[:, r, None] * phi]
            rows.append(phi.T @ np.hstack(blocks))
        out = np.ascontiguousarray(np.vstack(rows))
        if len(self._step_cache) > 8:
            self._step_cache.clear()
        self._step_cache[key] = out
        return out

    def _step_composed(self, state_in: Any, state_out: Any, wind: Any, dt: float) -> None:
        """:meth:`step` for small models: the drag in a few dense products (:class:`_SmallNodeDrag`),
        then one product for all the rest; every numpy call counts at this size."""
        t0 = float(state_in.time)
        calm = type(wind) is WindCalm and not self.forces  # extra forces differ at the two ends
        y, u, v, w0, w1, src, f, drag = self._small[0 if calm else 1]
        np.subtract(state_in.position, self._rest, out=u)
        np.copyto(v, state_in.velocity)
        if not calm:
            np.copyto(w0, self._wind_at_rest(wind, t0, dt))
            np.copyto(w1, self._wind_at_rest(wind, t0 + dt, dt))
        drag(src, f)
        if self.forces:
            n = u.shape[0]
            x_in, v_in = state_in.position, state_in.velocity
            total_force(self.forces, t0, x_in, v_in, out=f[:n])
            total_force(self.forces, t0 + dt, x_in, v_in, out=f[n:2 * n])
        last = self._composed_last
        if last is not None and last[0] == dt and last[1] is calm:
            p = last[2]
        else:
            p = self._composed_map(dt, calm)
            self._composed_last = (dt, calm, p)
        z, z_u, z_v = self._small_out
        np.dot(p, y, out=z)
        np.add(self._rest, z_u, out=state_out.position)
        np.copyto(state_out.velocity, z_v)
        state_out.time = t0 + dt

    def step(self, state_in: Any, state_out: Any, wind: Any, dt: float) -> None:
        """Advance ``state_in`` by ``dt`` [s] into ``state_out`` (positions, velocities, time).

        The state is projected onto the kept modes (exact for states this integrator produced;
        any part outside them, e.g. an initial nudge of a dropped mode, is discarded). With
        ``keep_lengths`` the positions written are the linear shape with every segment at its
        grown length (see the class docstring); a state this integrator wrote is continued from
        its linear shape (kept internally), any other state is taken as linear.
        """
        if not (dt > 0 and math.isfinite(dt)):
            raise ValueError(f"dt must be a positive finite step in seconds, got {dt!r}")
        dt = float(dt)
        if not self.keep_lengths:
            self._step_linear(state_in, state_out, wind, dt)
            return
        lin = self._linear
        src = state_in
        if (self._linear_valid and np.array_equal(state_in.position, self._written)
                and np.array_equal(state_in.velocity, lin.velocity) and state_in.time == lin.time):
            src = lin  # our own output: continue from its linear shape
        self._step_linear(src, lin, wind, dt)
        state_out.time = lin.time
        np.copyto(state_out.velocity, lin.velocity)
        self._keep_lengths_into(lin.position, state_out.position)
        np.copyto(self._written, state_out.position)
        self._linear_valid = True

    @property
    def last_linear_position(self) -> np.ndarray | None:
        """[m], (N, 3): the linear (modal) positions of the last step's output, before the
        segment lengths were restored (None before the first step or without keep_lengths)."""
        return self._linear.position if (self.keep_lengths and self._linear_valid) else None

    def _keep_lengths_into(self, linear: np.ndarray, out: np.ndarray) -> None:
        """``out`` = the shape with the segment directions of ``linear`` and the grown lengths."""
        if self._rebuild is not None:  # large trees: one compiled pass, parents first
            self._rebuild(linear, self._parent, self._grown, self._fixed, out)
            return
        d = linear[1:] - linear.take(self._parent, axis=0)
        d *= (self._grown / np.sqrt(np.einsum("ij,ij->i", d, d)))[:, None]
        if self._ancestors is not None:
            np.matmul(self._ancestors_dense, d, out=out) if self._ancestors_dense is not None \
                else np.copyto(out, self._ancestors @ d)
            out += self._rest[0]
            return
        np.copyto(out, linear)
        for idx, par in self._levels:  # parents first: each level from its corrected parents
            out[idx] = out[par] + d[idx - 1]

    def _step_linear(self, state_in: Any, state_out: Any, wind: Any, dt: float) -> None:
        """The linear modal step (positions ``rest + Phi q``)."""
        if self._composed:
            self._step_composed(state_in, state_out, wind, dt)
            return
        t0 = float(state_in.time)
        t1 = t0 + dt
        x = state_in.position
        v = state_in.velocity
        n = self._rest.shape[0]
        phi = self._phi
        k = self.modes.mode_count
        last = self._last
        big = self._reuse
        if last is not None and big and np.array_equal(x, last[0]) and np.array_equal(v, last[1]):
            qq = last[2]  # the state is our own last output: its modal coordinates are known
        else:
            uv = self._uv
            np.subtract(x, self._rest, out=uv[0].reshape(n, 3))
            uv[1] = v.reshape(-1)
            qq = self._phi_m @ uv.T  # (k, 2): projections of u and v
        gen = self._gen
        if type(wind) is WindCalm and not self.forces:
            # no wind: both ends of the step see the same load (one drag, one projection)
            f = self._drag(x, v, None)
            np.matmul(phi, f.reshape(-1), out=gen[:, 0])
            gen[:, 0] += self._rest_load
            gen[:, 1] = gen[:, 0]
        else:
            w0 = self._wind_at_rest(wind, t0, dt)
            w1 = self._wind_at_rest(wind, t1, dt)
            f = self._drag(x, v, w0, w1)  # (2, N, 3)
            if big:
                np.matmul(phi, f[0].reshape(-1), out=gen[:, 0])
                np.matmul(phi, f[1].reshape(-1), out=gen[:, 1])
            else:
                np.matmul(phi, f.reshape(2, -1).T, out=gen)
            gen += self._rest_load[:, None]
            if self.forces:
                gen[:, 0] += phi @ total_force(self.forces, t0, x, v).reshape(-1)
                gen[:, 1] += phi @ total_force(self.forces, t1, x, v).reshape(-1)
        dense, a, b0, b1 = self._coefficients(dt)
        recon = self._recon
        if dense is not None:
            z = dense @ np.concatenate([qq[:, 0], qq[:, 1], gen[:, 0], gen[:, 1]])
            q, qd = z[:k], z[k:]
            np.matmul(z.reshape(2, k), phi, out=recon)
        else:
            q, qd = self._osc.step(qq[:, 0], qq[:, 1], gen[:, 0], gen[:, 1], dt)
            np.matmul(q, phi, out=recon[0])
            np.matmul(qd, phi, out=recon[1])
        np.add(self._rest, recon[0].reshape(n, 3), out=state_out.position)
        state_out.velocity[...] = recon[1].reshape(n, 3)
        state_out.time = t1
        if not big:
            return
        if last is None:
            last = self._last = (np.empty((n, 3)), np.empty((n, 3)), np.empty((k, 2)))
        np.copyto(last[0], state_out.position)
        np.copyto(last[1], state_out.velocity)
        last[2][:, 0] = q
        last[2][:, 1] = qd


class _NodeDrag:
    """``model.drag_force`` for one or two winds at one state, without argument checks (hot path).

    The same arithmetic as :meth:`sway.model.SwayModel.drag_force` (cross-flow area from the
    current segment tangents, half of each segment's silhouette to each end node, isotropic rider
    and leaf parts, zero on fixed nodes), computed once for the tangents and batched over the
    winds; each segment's child-end and parent-end shares are gathered and scattered together.
    Equal to the model to round-off (tests hold it to 1e-12).
    """

    def __init__(self, model: Any) -> None:
        n = int(model.node_count)
        self.n = n
        half, iso = _drag_parts(model.node_tree, model.material)
        self.half = half
        self.iso = iso
        self.scale = np.where(np.asarray(model.node_fixed, dtype=bool), 0.0, 0.5 * model.material.air_density)
        parent = np.ascontiguousarray(np.asarray(model.node_tree.node_parent)[1:], dtype=np.int64)
        self.parent = parent
        seg = np.arange(n - 1)
        # both ends of every segment: child end (node s + 1) first, then parent end
        self.ends = np.concatenate([seg + 1, parent])
        scatter = scipy.sparse.csr_matrix((np.ones(2 * (n - 1)), (self.ends, np.arange(2 * (n - 1)))),
                                          shape=(n, 2 * (n - 1)))
        small = n <= 64
        self.scatter_dense = scatter.toarray().T.copy() if small else None  # (2 (N - 1), N)
        self.scatter = scatter
        self.diff = None
        if small:  # dense (N - 1, N) only for small trees: 32 MB and 0.15 s of set-up at 2 000 nodes
            diff = np.zeros((n - 1, n))  # link = x[child] - x[parent], exact as a product with +-1
            diff[seg, seg + 1] = 1.0
            diff[seg, parent] -= 1.0
            self.diff = diff
        self.rel = np.empty((2, n, 3))
        self.out = np.empty((2, n, 3))
        # large trees: the two-wind drag (every step in wind) as one compiled pass
        self.kernel = None
        if not small:
            from sway.integrators.modal_kernels import drag_two_winds

            self.kernel = drag_two_winds
            self.fixed_scale = np.ascontiguousarray(self.scale, dtype=np.float64)

    def __call__(self, x: np.ndarray, v: np.ndarray, w0: np.ndarray | None, w1: np.ndarray | None = None) -> np.ndarray:
        """Drag [N] at positions ``x`` and velocities ``v`` (N, 3) in wind ``w0`` (and ``w1``).

        Returns (N, 3) for one wind (``w0`` None means still air), (2, N, 3) for two; the result
        is a work buffer, valid until the next call.
        """
        if w1 is not None and self.kernel is not None:
            self.kernel(x, v, w0, w1, self.parent, self.half, self.iso, self.fixed_scale, self.out)
            return self.out
        if w1 is None:
            rel = self.rel[:1]
            if w0 is None:
                np.negative(v, out=rel[0])
            else:
                np.subtract(w0, v, out=rel[0])
        else:
            rel = self.rel
            np.subtract(w0, v, out=rel[0])
            np.subtract(w1, v, out=rel[1])
        speed2 = np.einsum("bnc,bnc->bn", rel, rel)
        coef = np.sqrt(speed2)
        coef *= self.iso
        if self.n > 1:
            link = self.diff @ x if self.diff is not None else x[1:] - x.take(self.parent, axis=0)
            length = np.sqrt(np.einsum("ij,ij->i", link, link))
            unit = link / length[:, None]
            b = rel.shape[0]
            m = unit.shape[0]
            # |u| |sin theta| = sqrt(|u|^2 - (t.u)^2) at both ends of every segment
            tu = np.einsum("bsnc,nc->bsn", rel.take(self.ends, axis=1).reshape(b, 2, m, 3), unit)
            c2 = speed2.take(self.ends, axis=1).reshape(b, 2, m)
            c2 -= tu * tu
            np.maximum(c2, 0.0, out=c2)
            np.sqrt(c2, out=c2)
            c2 *= self.half
            c2 = c2.reshape(b, 2 * m)
            if self.scatter_dense is not None:
                coef += c2 @ self.scatter_dense
            else:
                coef += (self.scatter @ c2.T).T
        coef *= self.scale
        out = self.out[: rel.shape[0]]
        np.multiply(rel, coef[:, :, None], out=out)
        return out[0] if w1 is None else out


class _SmallNodeDrag:
    """The drag of :class:`_NodeDrag` for small trees, as a few dense products on the step's vector.

    The step works on one vector ``y = [u, v, e, w_1 .. w_b, f_1 .. f_b]`` (displacements,
    velocities, the 3 x 3 identity ``e`` that carries constants, the winds at the nodes, then the
    drags to fill in), all (N, 3) blocks. Two products of its first blocks give, row by row,
    ``[l; l; u_end; u_node]`` and ``[l; l_rep; u_end; u_node]`` (segment links ``l = diff (rest +
    u)``, the relative flow ``u = w - v`` at both ends of every segment and at every node), so one
    elementwise product and a sum give ``|l|^2``, ``l . u_end``, ``|u_end|^2`` and ``|u_node|^2``;
    the cross-flow terms ``|u|^2 - (l.u)^2 / |l|^2`` are formed in place and a last product with
    the drag weights (isotropic part, half silhouettes scattered to both end nodes, ``0.5 rho_air``,
    zero on fixed nodes) gives every node's drag coefficient. Equal to
    :meth:`sway.model.SwayModel.drag_force` to round-off (winds ``b`` = 0 means still air).
    """

    def __init__(self, model: Any, winds: int) -> None:
        n = int(model.node_count)
        m = n - 1
        b = max(winds, 1)  # flows (still air is one flow, -v)
        self.n, self.m, self.b = n, m, b
        half, iso = _drag_parts(model.node_tree, model.material)
        scale = np.where(np.asarray(model.node_fixed, dtype=bool), 0.0, 0.5 * model.material.air_density)
        parent = np.asarray(model.node_tree.node_parent)[1:].astype(np.int64)
        rest = np.asarray(model.rest_position, dtype=float)
        seg = np.arange(m)
        ends = np.concatenate([seg + 1, parent])  # child end, then parent end, of every segment
        rows = 4 * b * m + b * n + m  # [l | l . u_end (2bm) | u_end^2 (2bm) | u_node^2 (bn)] after products
        src = 2 * n + 3 + winds * n  # blocks u, v, e, w_j (rows of 3)
        self.src_rows = src
        ri, ci, vi = [], [], []  # COO entries of the stacked gathers [g1; g2]

        def put(r, c, val):
            ri.append(np.asarray(r, dtype=np.int64).reshape(-1))
            ci.append(np.asarray(c, dtype=np.int64).reshape(-1))
            vi.append(np.broadcast_to(np.asarray(val, dtype=float), np.shape(r)).reshape(-1))

        link_rest = rest[1:] - rest[parent]  # (m, 3), carried by the identity block e

        def put_link(r0):  # l = (u_child - u_parent) + rest link
            put(r0 + seg, seg + 1, 1.0)
            put(r0 + seg, parent, -1.0)
            for c in range(3):
                put(r0 + seg, np.full(m, 2 * n + c), link_rest[:, c])

        def put_flow(r0, j, nodes):  # u = w_j - v
            k = nodes.size
            put(r0 + np.arange(k), n + nodes, -1.0)
            if winds:
                put(r0 + np.arange(k), 2 * n + 3 + j * n + nodes, 1.0)

        put_link(0)
        put_link(rows)
        for j in range(b):
            put_link(rows + m + 2 * j * m)  # l_rep against u_end, both ends
            put_link(rows + m + 2 * j * m + m)
            put_flow(m + 2 * j * m, j, ends)
            put_flow(m + 2 * b * m + 2 * j * m, j, ends)
            put_flow(rows + m + 2 * b * m + 2 * j * m, j, ends)
            put_flow(m + 4 * b * m + j * n, j, np.arange(n))
            put_flow(rows + m + 4 * b * m + j * n, j, np.arange(n))
        g12 = scipy.sparse.csr_matrix((np.concatenate(vi), (np.concatenate(ri), np.concatenate(ci))),
                                      shape=(2 * rows, src))
        wr, wc, wv = [], [], []  # sqrt terms -> drag coefficient per node (transposed: node rows)
        for j in range(b):
            wr += [j * n + ends, j * n + np.arange(n)]
            wc += [2 * j * m + np.arange(2 * m), 2 * b * m + j * n + np.arange(n)]
            wv += [np.concatenate([half, half]) * scale[ends], iso * scale]
        weights_t = scipy.sparse.csr_matrix((np.concatenate(wv), (np.concatenate(wr), np.concatenate(wc))),
                                            shape=(b * n, 2 * b * m + b * n))
        self.dense = n <= 64  # small: dense products have less overhead than sparse ones
        self.g12 = g12.toarray() if self.dense else g12
        self.weights = weights_t.T.toarray() if self.dense else weights_t
        self.rows = rows
        self.ones = np.ones(3)
        self.lu = slice(m, m + 2 * b * m)
        self.lu_shape = (2 * b, m)
        self.se_stop = m + 4 * b * m
        self.node_rows = slice(m + 4 * b * m, rows)

    def __call__(self, src: np.ndarray, out: np.ndarray) -> None:
        """Drag [N] into ``out`` (b N, 3) from the step vector's first blocks ``src`` (rows of 3)."""
        m = self.m
        r12 = np.dot(self.g12, src) if self.dense else self.g12 @ src
        r1 = r12[:self.rows]
        q = np.dot(r1 * r12[self.rows:], self.ones)
        if m:
            lu = q[self.lu].reshape(self.lu_shape)
            lu *= lu
            lu /= q[:m]
            z = q[self.se_stop - 2 * self.b * m:]
            z[:lu.size] -= lu.reshape(-1)
            np.maximum(z, 0.0, out=z)
        else:
            z = q
        np.sqrt(z, out=z)
        coef = np.dot(z, self.weights) if self.dense else self.weights @ z
        np.multiply(r1[self.node_rows], coef[:, None], out=out)


class _RestWindSampler:
    """Frozen turbulence (:class:`sway.wind.WindTurbulent`) at *fixed* points, cosines precomputed.

    The wind is ``g(t) (U d + sum_m A_m cos(theta_nm - omega_m (t - start)))`` with
    ``theta_nm = k_m . x_n + phi_m``. At fixed points (the modal method samples the rest positions)
    ``cos(theta - omega tau) = cos(theta) cos(omega tau) + sin(theta) sin(omega tau)``, so after
    computing ``cos(theta)`` and ``sin(theta)`` once, each sample is two (N, M) x (M, 3) products and
    no cosine of N x M phases. The envelope ``g(t)`` is read from the wind itself at one point. The
    sampler checks itself against ``wind.velocity`` once when built and is not used if they differ
    (e.g. a future change of the wind's definition), nor for other winds or very large N x M.
    """

    def __init__(self, wind: WindTurbulent, position: np.ndarray) -> None:
        self.wind = wind
        theta = position @ np.asarray(wind.mode_wavevector).T + np.asarray(wind.mode_phase)[None, :]
        self.cos = np.cos(theta)
        self.sin = np.sin(theta)
        self.amplitude = np.asarray(wind.mode_amplitude, dtype=float)
        self.omega = np.asarray(wind.mode_frequency, dtype=float)
        self.start = float(wind.start)
        self.mean = float(wind.mean_speed) * np.asarray(wind.direction, dtype=float)
        self.position = position
        self.ref = position[:1]
        self.cos_sin = np.ascontiguousarray(np.concatenate([self.cos, self.sin], axis=1))  # (N, 2M)
        # where the on/off envelope is exactly 1 (after the ramp up, before the stop)
        self.steady_from = self.start + float(wind.ramp)
        self.steady_to = math.inf if wind.stop is None else float(wind.stop)
        self._chunk: tuple[float, float, np.ndarray] | None = None

    @classmethod
    def build(cls, wind: Any, position: np.ndarray) -> "_RestWindSampler | None":
        if type(wind) is not WindTurbulent or getattr(wind, "front_speed", None) is not None:
            return None
        if position.shape[0] * int(wind.mode_count) > 5_000_000:
            return None
        t_check = float(wind.start) + float(wind.ramp) + 0.37
        if wind.stop is not None and t_check >= float(wind.stop):
            return None
        # the formula is checked on a spread subset of the points (at most 64; the full set costs
        # an (N, M) cosine per check, as much as building the sampler), steady and in the ramp
        probe = position[:: max(1, position.shape[0] // 64)]
        checks = [t_check] + ([float(wind.start) + 0.5 * float(wind.ramp)] if wind.ramp > 0 else [])
        try:
            small = cls(wind, probe)
            for t in checks:
                exact = np.asarray(wind.velocity(t, probe), dtype=float)
                if not np.allclose(small(t), exact, rtol=1e-9, atol=1e-9 * (1.0 + wind.max_speed())):
                    return None
            return cls(wind, position)
        except (AttributeError, TypeError, ValueError):
            return None

    #: samples computed together for a run of equal steps (one matrix product for all of them)
    chunk = 16

    def __call__(self, time: float, step: float | None = None) -> np.ndarray:
        """The wind [m/s] at the points at ``time`` [s], (N, 3).

        With ``step`` [s], the samples at ``time + i step`` for ``i < chunk`` are computed at once
        (one (N, 2M) x (2M, 3 chunk) product instead of ``chunk`` small ones) and later calls at
        those times are answered from them.
        """
        time = float(time)
        hit = self._chunk
        if hit is not None:
            t_first, h, values = hit
            i = int(round((time - t_first) / h))
            if 0 <= i < values.shape[0] and abs(t_first + i * h - time) <= 1e-12 * max(1.0, abs(time)):
                return values[i]
        if step is None or not (step > 0 and math.isfinite(step)):
            return self._sample(np.array([time]))[0]
        values = self._sample(time + float(step) * np.arange(self.chunk))
        self._chunk = (time, float(step), values)
        return values[0]

    def _sample(self, times: np.ndarray) -> np.ndarray:
        """The wind at the points at each of ``times`` [s], (T, N, 3)."""
        tau = times - self.start
        ph = self.omega[:, None] * tau[None, :]  # (M, T)
        coef = np.empty((2 * self.omega.size, times.size, 3))
        m = self.omega.size
        np.multiply(np.cos(ph)[:, :, None], self.amplitude[:, None, :], out=coef[:m])
        np.multiply(np.sin(ph)[:, :, None], self.amplitude[:, None, :], out=coef[m:])
        ungated = (self.cos_sin @ coef.reshape(2 * m, -1)).reshape(-1, times.size, 3)
        out = np.ascontiguousarray(ungated.transpose(1, 0, 2))
        out += self.mean
        for j, t in enumerate(times):
            if self.steady_from <= t <= self.steady_to:
                continue  # the envelope is exactly 1 there
            ref = np.asarray(self.wind.velocity(float(t), self.ref), dtype=float)[0]
            w0 = out[j, 0]
            norm = float(w0 @ w0)
            if norm < 1e-12:  # no way to read the envelope here: evaluate the wind itself
                out[j] = np.asarray(self.wind.velocity(float(t), self.position), dtype=float)
            else:
                out[j] *= float(ref @ w0) / norm
        return out


