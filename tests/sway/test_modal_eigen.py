"""The modal method's sparse eigen-solve (spectrum slicing) finds every counted mode, clusters included."""

import numpy as np
import pytest
import scipy.sparse

import sway.integrators.modal_eigen
import sway.integrators.modal
from sway.integrators.modal_eigen import EigenSystemPlain, block_eigenpairs_near, sliced_eigenpairs
from sway.integrators.modal import node_model_modes


class _TwinTwigModel:
    """A stand-in model (the surface node_model_modes reads) whose spectrum has 70-fold eigenvalues.

    ``twigs`` identical, uncoupled 4-node twigs (one random 12 x 12 stiffness block each) and two
    free nodes of distinct stiffness, all 1 kg; node 0 fixed. An L-system tree of identical twigs
    has such clusters, wider than a 60-eigenvalue slice, which bisection on the eigenvalue count
    cannot split.
    """

    torsion = False
    reading = None

    def __init__(self, twigs: int = 70, spread: float = 0.0) -> None:
        rng = np.random.default_rng(0)
        x = rng.standard_normal((12, 12))
        block = x @ x.T + 12.0 * np.eye(12)
        self.node_count = 1 + 4 * twigs + 2
        self.node_fixed = np.zeros(self.node_count, dtype=bool)
        self.node_fixed[0] = True
        self.node_mass = np.ones(self.node_count)
        twig = [block * (1.0 + spread * i) for i in range(twigs)]
        self._k = scipy.sparse.block_diag([np.eye(3)] + twig + [np.diag(np.linspace(0.5, 3.0, 6))], format="csr")
        self.twig_omega2 = np.linalg.eigvalsh(block)

    def stiffness_matrix(self):
        return self._k


@pytest.mark.parametrize("spread", [0.0, 1e-13])
def test_a_cluster_wider_than_a_slice_loses_no_mode(monkeypatch, spread):
    # Measured before the fix (70 twigs, slices of 60, exact 70-fold eigenvalues): the sliced solve
    # returned 146 of the 216 modes below the cutoff, silently (ARPACK answered with eigenvalues
    # from outside the slice, which were dropped); with the twigs 1e-13 apart it returned every
    # frequency but shapes off by 1e-3 (bisection cut the cluster: counts there are round-off).
    # Here the same at a tenth of the size (cheap): 21 twigs, slices of 18.
    model = _TwinTwigModel(twigs=21, spread=spread)
    cutoff = np.sqrt(1.01 * model.twig_omega2[2]) / (2 * np.pi)  # 3 x 21 twig modes and the 6 lone ones
    dense = node_model_modes(model, max_frequency=cutoff)
    assert dense.mode_count == 69
    monkeypatch.setattr(sway.integrators.modal_eigen, "SLICE_SIZE", 18)
    monkeypatch.setattr(sway.integrators.modal, "DENSE_DOF_LIMIT", 0)
    sliced = node_model_modes(model, max_frequency=cutoff)
    assert sliced.mode_count == dense.mode_count
    np.testing.assert_allclose(sliced.frequency, dense.frequency, rtol=1e-8)
    # any basis of a repeated mode is right: check M-orthonormal shapes spanning the dense ones
    n = 3 * model.node_count
    a = sliced.node_shape.reshape(-1, n)
    b = dense.node_shape.reshape(-1, n)
    np.testing.assert_allclose(a @ a.T, np.eye(a.shape[0]), atol=1e-8)
    np.testing.assert_allclose(a.T @ a, b.T @ b, atol=1e-6)


def test_block_lanczos_resolves_a_repeated_eigenvalue():
    # single-vector Lanczos sees one copy of a repeated eigenvalue; a block as wide finds them all
    d = np.concatenate([np.full(25, 4.0), [3.9, 4.1], np.linspace(1.0, 3.0, 200), np.linspace(5.0, 9.0, 200)])
    a = scipy.sparse.diags(d).tocsc()
    sys_ = EigenSystemPlain(a, np.arange(d.size))
    lam, vec, ok = block_eigenpairs_near(sys_.opinv(4.01), d.size, 4.01, 27, rng=1)
    assert ok
    near = np.sort(d[np.argsort(np.abs(d - 4.01), kind="stable")[:27]])
    np.testing.assert_allclose(lam, near, rtol=1e-10)
    np.testing.assert_allclose(vec.T @ vec, np.eye(27), atol=1e-10)
    np.testing.assert_allclose(a @ vec, vec * lam, atol=1e-8)
    assert np.sum(np.isclose(lam, 4.0, rtol=1e-12)) == 25


def test_sliced_eigenpairs_counts_below_a_cutoff_and_raises_on_a_negative_one():
    d = np.linspace(1.0, 50.0, 400) ** 2
    sys_ = EigenSystemPlain(scipy.sparse.diags(d).tocsc(), np.arange(d.size))
    top = 2 * np.pi * 1.0  # 1 Hz -> lambda (2 pi)^2
    w, v = sliced_eigenpairs(sys_, 10.0 / top * 1.0, None, slice_size=20)  # f = sqrt(lambda) / 2 pi
    np.testing.assert_allclose(w, d[d <= (2 * np.pi * 10.0 / top) ** 2], rtol=1e-10)
    neg = EigenSystemPlain(scipy.sparse.diags(np.concatenate([[-1.0], d])).tocsc(), np.arange(d.size + 1))
    with pytest.raises(ValueError, match="negative"):
        sliced_eigenpairs(neg, 1.0, None)


# -- the cache of node_model_modes --------------------------------------------------------------


@pytest.fixture
def empty_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("TREESWAY_CACHE_DIR", str(tmp_path))
    monkeypatch.delenv("TREESWAY_NO_CACHE", raising=False)
    return tmp_path


def _rod(segments=12, youngs_modulus=10e9):
    from growth.nodes import cantilever
    from sway.material import Material
    from sway.model import build_model

    return build_model(cantilever(segment_count=segments), Material(youngs_modulus=youngs_modulus, density=700.0),
                       gravity=False)


def _entries(folder):
    return sorted((folder / "modes").glob("*.npz"))


def test_a_cache_hit_gives_the_very_same_modes(empty_cache, monkeypatch):
    model = _rod()
    first = node_model_modes(model, max_frequency=300.0, cache=True)
    assert len(_entries(empty_cache)) == 1
    # a hit must not solve: make the solver fail if it is called
    monkeypatch.setattr(sway.integrators.modal, "_solve_modes", lambda *a, **k: pytest.fail("solved despite a cache hit"))
    again = node_model_modes(model, max_frequency=300.0, cache=True)
    for name in ("frequency", "omega", "node_shape"):
        np.testing.assert_array_equal(getattr(again, name), getattr(first, name))
    assert again.complete == first.complete
    integ = sway.integrators.modal.IntegratorModal(model, cutoff_frequency=300.0, cache=True)  # the integrator's path too
    np.testing.assert_array_equal(integ.modes.node_shape, first.node_shape)


def test_a_changed_model_or_question_misses(empty_cache):
    base = node_model_modes(_rod(), max_frequency=300.0, cache=True)
    stiffer = node_model_modes(_rod(youngs_modulus=11e9), max_frequency=300.0, cache=True)
    assert stiffer.frequency[0] > base.frequency[0] * 1.04  # a new solve, not the stored one
    fewer = node_model_modes(_rod(), max_frequency=300.0, count=2, cache=True)
    assert fewer.mode_count == 2
    assert len(_entries(empty_cache)) == 3  # three different keys
    # the sparse solve is another key (so a dense-vs-sparse comparison never compares a file with itself)
    sway_limit = sway.integrators.modal.DENSE_DOF_LIMIT
    try:
        sway.integrators.modal.DENSE_DOF_LIMIT = 0
        sparse = node_model_modes(_rod(), max_frequency=300.0, cache=True)
    finally:
        sway.integrators.modal.DENSE_DOF_LIMIT = sway_limit
    np.testing.assert_allclose(sparse.frequency, base.frequency, rtol=1e-8)
    assert len(_entries(empty_cache)) == 4


def test_cache_off_and_small_models_write_nothing(empty_cache, monkeypatch):
    node_model_modes(_rod(), max_frequency=300.0)  # 36 free DOFs: below CACHE_MIN_DOF
    node_model_modes(_rod(), max_frequency=300.0, cache=False)
    monkeypatch.setenv("TREESWAY_NO_CACHE", "1")
    node_model_modes(_rod(), max_frequency=300.0)
    monkeypatch.setattr(sway.integrators.modal, "CACHE_MIN_DOF", 1)
    node_model_modes(_rod(), max_frequency=300.0)  # the environment says no
    assert _entries(empty_cache) == []
    monkeypatch.delenv("TREESWAY_NO_CACHE")
    node_model_modes(_rod(), max_frequency=300.0)
    assert len(_entries(empty_cache)) == 1


@pytest.mark.parametrize("damage", ["garbage", "truncated", "wrong_shape", "nan", "not_normalised", "stale_key"])
def test_a_corrupt_or_stale_entry_is_recomputed_with_a_warning(empty_cache, damage):
    from sway.cache import CacheWarning

    model = _rod()
    good = node_model_modes(model, max_frequency=300.0, cache=True)
    (path,) = _entries(empty_cache)
    with np.load(path) as z:
        data = {k: z[k] for k in z.files}
    if damage == "garbage":
        path.write_bytes(b"\x00" * 100)
    elif damage == "truncated":
        path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    else:
        if damage == "wrong_shape":
            data["node_shape"] = data["node_shape"][:, :-1]
        elif damage == "nan":
            data["node_shape"][0, 3, 1] = np.nan
        elif damage == "not_normalised":
            data["node_shape"] *= 1.5
        elif damage == "stale_key":  # another model's entry under this name
            other = np.load(path)["__key__"]
            data["__key__"] = np.array(str(other)[::-1])
        with open(path, "wb") as fh:
            np.savez(fh, **data)
    with pytest.warns(CacheWarning, match="ignoring") as record:
        again = node_model_modes(model, max_frequency=300.0, cache=True)
    assert str(path) in str(record[0].message)
    np.testing.assert_allclose(again.frequency, good.frequency, rtol=1e-12)
    np.testing.assert_allclose(np.abs(again.node_shape), np.abs(good.node_shape), atol=1e-9)
    # rewritten: the next call is a clean hit
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error", CacheWarning)
        node_model_modes(model, max_frequency=300.0, cache=True)
    assert len(_entries(empty_cache)) == 1
