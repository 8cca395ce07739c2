"""The modal method's sparse eigen-solve: the lowest modes of a tree's rest stiffness by spectrum slicing.

``K phi = omega^2 M phi`` in standard form ``a = M^-1/2 K M^-1/2`` (M diagonal) is solved for the
eigenvalues in ``[0, lambda_top]`` (or the lowest ``count``) by **spectrum slicing**: eigenvalue
counts (Sylvester's inertia of an ``L D L^T`` factorisation in the tree's leaves-first order, which
a tree's matrix eliminates with no fill) split the range into slices of at most ``slice_size``
eigenvalues; each slice is solved by shift-invert Lanczos (ARPACK) about its middle, which finds
exactly the slice's eigenvalues (they are the nearest to the shift).

Every slice is checked against its count: ARPACK must return ``k`` orthonormal pairs inside the
slice. Lanczos finds one vector per distinct eigenvalue from one start vector, so a cluster of many
(nearly) equal eigenvalues -- identical twigs of an L-system tree -- can defeat it: it then returns
eigenvalues from outside the slice instead (which were dropped, silently losing low modes, before
this check), or fails to converge. Such a slice is solved again by block Lanczos with a block wider
than the slice (:func:`block_eigenpairs_near`), which resolves a cluster as wide as its block; if
that too fails, :func:`sliced_eigenpairs` raises instead of returning fewer modes than counted.

With torsion the stiffness is condensed over the twist unknowns without forming the (dense)
condensation (:class:`EigenSystemTwist`).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import scipy.sparse
import scipy.sparse.linalg

__all__ = [
    "EigenSystemPlain",
    "EigenSystemTwist",
    "block_eigenpairs_near",
    "sliced_eigenpairs",
]


class EigenSystemPlain:
    """The standard form ``a`` for spectrum slicing: eigenvalue counts, shift-invert, the operator."""

    def __init__(self, a: scipy.sparse.csc_matrix, free: np.ndarray) -> None:
        self.a = a
        self.op = a
        self.shape = a.shape
        # leaves-first elimination order: reverse node order, xyz of a node together
        node = free // 3
        self.order = np.lexsort((free % 3, -node))
        # permuted once (each count and shift is then a diagonal update, not a fancy-index copy)
        self._a_perm = scipy.sparse.csc_matrix(a)[self.order][:, self.order].tocsc()
        self._eye = scipy.sparse.identity(a.shape[0], format="csc")

    def _shifted(self, lam: float) -> scipy.sparse.csc_matrix:
        return (self._a_perm - lam * self._eye).tocsc()

    def count(self, lam: float) -> int:
        return _negative_pivots(self._shifted(lam))

    def opinv(self, sigma: float) -> scipy.sparse.linalg.LinearOperator:
        return _permuted_solver(self._shifted(sigma), self.order, self.shape[0])


class EigenSystemTwist:
    """The twist-condensed standard form ``a_c = a - b K_tt^-1 b^T`` (``b = M^-1/2 K_xt``) without
    forming it: the bordered matrix ``[[a - lam I, b], [b^T, K_tt]]`` (twist unknowns ordered with
    their node, leaves first: no fill) has the inertia of ``K_tt`` (positive definite) plus that of
    ``a_c - lam I``, so its negative pivots count the eigenvalues below ``lam``; its solve with a
    zero twist part is the shift-invert ``(a_c - sigma I)^-1``."""

    def __init__(self, a, b, k_tt, free: np.ndarray, twist_node: np.ndarray) -> None:
        self.a, self.b, self.k_tt = a, b, k_tt
        n = a.shape[0]
        t = k_tt.shape[0]
        self.shape = a.shape
        self.size = n
        major = np.concatenate([-(free // 3), -twist_node])
        minor = np.concatenate([free % 3, np.full(t, 3)])
        self.perm = np.lexsort((minor, major))
        lu_tt = scipy.sparse.linalg.splu(scipy.sparse.csc_matrix(k_tt))

        def apply(v):
            v = np.asarray(v, dtype=float)
            return a @ v - b @ lu_tt.solve(np.asarray(b.T @ v))

        self.op = scipy.sparse.linalg.LinearOperator(a.shape, matvec=apply, matmat=apply, dtype=float)

        big = scipy.sparse.bmat([[a, b], [b.T, k_tt]], format="csc")
        self._big_perm = big[self.perm][:, self.perm].tocsc()  # permuted once
        # lam I on the position unknowns only, in the permuted order (row i is unknown perm[i])
        self._x_diag = scipy.sparse.diags((self.perm < n).astype(float), format="csc")

    def _bordered(self, lam: float) -> scipy.sparse.csc_matrix:
        return (self._big_perm - lam * self._x_diag).tocsc()

    def count(self, lam: float) -> int:
        return _negative_pivots(self._bordered(lam))

    def opinv(self, sigma: float) -> scipy.sparse.linalg.LinearOperator:
        return _permuted_solver(self._bordered(sigma), self.perm, self.size)


def _negative_pivots(shifted: scipy.sparse.csc_matrix) -> int:
    """Negative pivots of a symmetric matrix factored without pivoting (already in its elimination
    order): its number of negative eigenvalues. A shift on an eigenvalue itself (an exactly
    singular factor) is moved by a relative 1e-13."""
    try:
        lu = scipy.sparse.linalg.splu(shifted, permc_spec="NATURAL", diag_pivot_thresh=0.0,
                                      options={"SymmetricMode": True})
    except RuntimeError:  # exactly singular: the shift is an eigenvalue to the last bit
        d = shifted.diagonal()
        bump = 1e-13 * max(float(np.abs(d).max()), 1e-300)
        lu = scipy.sparse.linalg.splu((shifted - bump * scipy.sparse.identity(shifted.shape[0], format="csc")).tocsc(),
                                      permc_spec="NATURAL", diag_pivot_thresh=0.0, options={"SymmetricMode": True})
    return int(np.count_nonzero(lu.U.diagonal() < 0))


def _permuted_solver(shifted: scipy.sparse.csc_matrix, perm: np.ndarray, n: int) -> scipy.sparse.linalg.LinearOperator:
    """``x -> (shifted^-1 [x; 0])[:n]`` in the original order, ``shifted`` given in the order ``perm``
    (its first ``n`` unknowns, before permuting, are the operator's; the rest, e.g. twists, are zero)."""
    lu = scipy.sparse.linalg.splu(shifted, permc_spec="NATURAL", options={"SymmetricMode": True})
    size = perm.size

    def solve(x: np.ndarray) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        full = np.zeros((size,) + x.shape[1:])
        full[:n] = x
        out = np.empty_like(full)
        out[perm] = lu.solve(full[perm])
        return out[:n]

    return scipy.sparse.linalg.LinearOperator((n, n), matvec=solve, matmat=solve, dtype=float)


def block_eigenpairs_near(
    opinv: Any, n: int, sigma: float, k: int, *, rng: np.random.Generator | int | None = 0,
    block: int | None = None, tol: float = 1e-9, max_dim: int | None = None,
) -> tuple[np.ndarray, np.ndarray, bool]:
    """The ``k`` eigenpairs of a symmetric ``A`` nearest ``sigma``, by block Lanczos on ``(A - sigma I)^-1``.

    A block Krylov space (full reorthogonalisation, twice) of the shift-invert operator with
    ``block`` columns (default ``k + 8``) resolves an eigenvalue of multiplicity up to ``block``, where
    single-vector Lanczos finds one copy. Stops when every wanted Ritz pair's residual (in the
    inverted operator) is below ``tol`` times its Ritz value, or the space reaches ``max_dim``.

    Args:
        opinv: ``(A - sigma I)^-1`` applied to an (n, p) block (``opinv @ X``).
        n: the dimension.
        sigma: the shift.
        k: how many eigenpairs.
        rng: the start block's random generator (or seed).

    Returns:
        ``(eigenvalues ascending (k,), orthonormal eigenvectors (n, k), converged)``.
    """
    gen = np.random.default_rng(rng)
    k = int(k)
    p = int(block) if block is not None else min(n, k + 8)
    if n <= max(4 * p, 200):  # small: the whole operator, densely (exact, and cheaper than a Krylov space)
        t = np.asarray(opinv @ np.eye(n), dtype=float)
        theta, s = np.linalg.eigh(0.5 * (t + t.T))
        want = np.argsort(-np.abs(theta))[:k]
        lam = sigma + 1.0 / theta[want]
        idx = np.argsort(lam)
        return lam[idx], s[:, want][:, idx], True
    max_dim = int(max_dim) if max_dim is not None else min(n - p, max(6 * k, k + 10 * p))
    basis = np.empty((n, max_dim + p))
    h = np.zeros((max_dim + p, max_dim + p))
    basis[:, :p] = np.linalg.qr(gen.standard_normal((n, p)))[0]
    m = 0
    while True:
        v = basis[:, :m + p]
        w = np.asarray(opinv @ basis[:, m:m + p], dtype=float)
        c = v.T @ w
        w -= v @ c
        c2 = v.T @ w
        w -= v @ c2
        h[:m + p, m:m + p] = c + c2
        q, r = np.linalg.qr(w)
        t = h[:m + p, :m + p]
        theta, s = np.linalg.eigh(0.5 * (t + t.T))
        want = np.argsort(-np.abs(theta))[:k]
        res = np.linalg.norm(r @ s[m:m + p, want], axis=0)
        converged = want.size == k and bool(np.all(res <= tol * np.abs(theta[want])))
        if converged or m + 2 * p > max_dim:
            lam = sigma + 1.0 / theta[want]
            vec = v @ s[:, want]
            idx = np.argsort(lam)
            return lam[idx], vec[:, idx], converged
        # an invariant subspace found (deficient block): continue with fresh random directions
        small = np.abs(np.diag(r)) <= 1e-12 * max(float(np.abs(r).max()), 1e-300)
        if small.any():
            extra = gen.standard_normal((n, int(small.sum())))
            for _ in range(2):
                extra -= v @ (v.T @ extra)
                extra -= q[:, ~small] @ (q[:, ~small].T @ extra)
            q[:, small] = np.linalg.qr(extra)[0]
            r[small, :] = 0.0
        basis[:, m + p:m + 2 * p] = q
        h[m + p:m + 2 * p, m:m + p] = r
        h[m:m + p, m + p:m + 2 * p] = r.T
        m += p


def _slice_ok(w: np.ndarray, v: np.ndarray, lo: float, hi: float, k: int) -> bool:
    """ARPACK's answer for a slice holds exactly its ``k`` eigenpairs: ``k`` values inside
    ``[lo, hi]`` (to round-off) with orthonormal vectors (so no copy of a repeated one counted twice)."""
    if w.shape[0] != k or not np.all(np.isfinite(w)):
        return False
    slack = 1e-9 * max(abs(hi), 1e-300)
    if not np.all((w >= lo - slack) & (w <= hi + slack)):
        return False
    gram = v.T @ v
    return bool(np.abs(gram - np.eye(k)).max() <= 1e-6)


#: eigenvalues per slice of :func:`sliced_eigenpairs` (read at each call)
SLICE_SIZE = 60
#: ARPACK's relative accuracy of the Ritz values in each slice
ARPACK_TOL = 1e-10


def sliced_eigenpairs(
    system: Any, max_frequency: float | None, count: int | None, *, slice_size: int | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """The lowest eigenpairs of a large sparse symmetric system by spectrum slicing (module docstring).

    Args:
        system: :class:`EigenSystemPlain` or :class:`EigenSystemTwist` (``count``, ``opinv``,
            ``op``, ``shape``).
        max_frequency: [Hz]; the eigenvalues ``lambda = omega^2`` up to ``(2 pi f)^2``.
        count: at most this many (lowest).
        slice_size: eigenvalues per slice (one shift-invert factorisation and Lanczos run each;
            default :data:`SLICE_SIZE`).

    Returns:
        ``(lambda ascending, vectors (ndof, k))`` in the standard form.

    Raises:
        ValueError: the system has a negative eigenvalue (unstable rest state).
        RuntimeError: a slice could not be solved to its counted number of eigenpairs.
    """
    ndof = system.shape[0]
    slice_size = int(SLICE_SIZE if slice_size is None else slice_size)
    if slice_size < 1:
        raise ValueError(f"slice_size must be >= 1, got {slice_size!r}")
    negative = system.count(0.0)
    if negative:
        raise ValueError(
            f"the rest stiffness has {negative} negative eigenvalue(s): the rest state is unstable, "
            f"no modal model exists"
        )
    if max_frequency is not None:
        lam_top = (2 * math.pi * max_frequency) ** 2
        total = system.count(lam_top)
        goal_total = total
        if count is not None and count < total:
            total = int(count)
    else:
        total, lam_top = int(count), None
    total = min(total, ndof - 2)
    if total <= 0:
        return np.zeros(0), np.zeros((ndof, 0))
    if lam_top is None:
        # find an upper bound holding `total` eigenvalues by quadrupling from a Lanczos estimate
        w = scipy.sparse.linalg.eigsh(system.op, k=1, sigma=0.0, which="LM", OPinv=system.opinv(0.0),
                                      return_eigenvectors=False)
        lam_top = max(float(w[0]), 1e-6) * 4.0
        goal_total = system.count(lam_top)
        while goal_total < total:
            lam_top *= 4.0
            goal_total = system.count(lam_top)
    # slice boundaries by bisection on the count (every count kept: each is one factorisation)
    edges, counts = [0.0], [0]
    while counts[-1] < min(goal_total, total):
        lo, hi, c_hi = edges[-1], lam_top, goal_total
        if c_hi - counts[-1] <= slice_size:
            edges.append(hi)
            counts.append(c_hi)
            break
        target = counts[-1] + slice_size
        c_lo = counts[-1]
        tries = 0
        while hi - lo > 1e-7 * hi:  # a cluster narrower than that stays whole (an over-full slice)
            # First guesses interpolate the count linearly in frequency (sqrt(lambda)) between the
            # bracket's ends (a tree's modes are spread roughly evenly in frequency: one count per
            # edge instead of about three); then plain bisection.
            if tries < 2 and c_hi > c_lo:
                f_lo, f_hi = math.sqrt(lo), math.sqrt(hi)
                f = f_lo + (f_hi - f_lo) * (target - slice_size / 6 - c_lo) / (c_hi - c_lo)
                mid = min(max(f * f, lo + 0.05 * (hi - lo)), hi - 0.05 * (hi - lo))
            else:
                mid = 0.5 * (lo + hi)
            tries += 1
            c = system.count(mid)
            if c > target:
                hi, c_hi = mid, c
            else:
                lo, c_lo = mid, c
                if c >= target - slice_size // 3:
                    break
        if lo > edges[-1]:
            edges.append(lo)
            counts.append(c_lo)
        else:  # a cluster wider than a slice that bisection cannot split: an over-full slice
            edges.append(hi)
            counts.append(c_hi)
    values, vectors = [], []
    j = 0
    while j < len(edges) - 1:
        e = j + 1
        while True:
            lo, hi, k = edges[j], edges[e], counts[e] - counts[j]
            if k <= 0:
                break
            w, v = _solve_slice(system, ndof, lo, hi, k, seed=j)
            # An eigenvalue at an inner edge (a cluster the bisection cut through): the count
            # there is not to be trusted (its pivots are round-off); solve the two slices as one.
            if e < len(edges) - 1 and np.any(w >= hi - 1e-9 * hi):
                e += 1
                continue
            values.append(w)
            vectors.append(v)
            break
        j = e
    if not values:
        return np.zeros(0), np.zeros((ndof, 0))
    w2 = np.concatenate(values)
    vec = np.concatenate(vectors, axis=1)
    # the guard of the whole: one orthonormal set (no mode found twice in two slices)
    gram = vec.T @ vec
    np.fill_diagonal(gram, np.diagonal(gram) - 1.0)
    if not np.abs(gram).max() <= 1e-6:
        raise RuntimeError(
            f"the modal eigen-solve found {w2.size} modes that are not orthonormal (max |V^T V - I| = "
            f"{np.abs(gram).max():.2g}): a cluster of nearly equal modes defeated the slicing; lower the cutoff "
            f"or the mode count"
        )
    order_w = np.argsort(w2, kind="stable")
    return w2[order_w][:total], vec[:, order_w][:, :total]


def _solve_slice(system: Any, ndof: int, lo: float, hi: float, k: int, *, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """The ``k`` eigenpairs counted in ``[lo, hi)``: ARPACK about the middle, checked; block Lanczos
    when ARPACK's answer is not exactly the slice (a cluster); RuntimeError when neither is."""
    sigma = 0.5 * (lo + hi)
    opinv = system.opinv(sigma)
    w = v = None
    if k < ndof - 1:
        try:
            # tol 1e-10 (not machine precision): 20-30 % fewer solves on the 2 000-node broadleaf,
            # frequencies equal to 4e-11 and shapes to 3e-15 (measured)
            w, v = scipy.sparse.linalg.eigsh(system.op, k=k, sigma=sigma, which="LM", OPinv=opinv, tol=ARPACK_TOL)
        except scipy.sparse.linalg.ArpackNoConvergence:
            w = v = None
    if w is not None and _slice_ok(w, v, lo, hi, k):
        return w, v
    w, v, converged = block_eigenpairs_near(opinv, ndof, sigma, k, rng=seed)
    if not (converged and _slice_ok(w, v, lo, hi, k)):
        raise RuntimeError(
            f"the modal eigen-solve could not resolve the {k} eigenvalues counted in "
            f"[{math.sqrt(max(lo, 0.0)) / (2 * math.pi):.6g}, {math.sqrt(hi) / (2 * math.pi):.6g}] Hz "
            f"(a cluster of nearly equal modes wider than the solver's block); lower the cutoff or the mode count"
        )
    return w, v
