"""sway.cache: where the folder is, keys, atomic stores, and files that must not be trusted."""

from pathlib import Path

import numpy as np
import pytest
import scipy.sparse

from sway.cache import (
    CacheWarning,
    cache_dir,
    cache_enabled,
    clear_cache,
    digest,
    load_arrays,
    store_arrays,
)

KEY = digest("test", 1)


def test_the_test_session_never_uses_the_home_cache():
    # tests/conftest.py points the cache at a temporary folder for the whole session
    home = Path.home() / ".cache" / "treesway"
    assert cache_dir() != home
    assert "treesway-cache" in str(cache_dir())


def test_cache_folder_order(monkeypatch, tmp_path):
    monkeypatch.setenv("TREESWAY_CACHE_DIR", str(tmp_path / "own"))
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert cache_dir() == tmp_path / "own"
    monkeypatch.delenv("TREESWAY_CACHE_DIR")
    assert cache_dir() == tmp_path / "xdg" / "treesway"
    monkeypatch.setenv("XDG_CACHE_HOME", "relative/path")  # ignored, as the XDG spec says
    assert cache_dir() == Path.home() / ".cache" / "treesway"
    monkeypatch.delenv("XDG_CACHE_HOME")
    assert cache_dir() == Path.home() / ".cache" / "treesway"


def test_cache_switch(monkeypatch):
    monkeypatch.delenv("TREESWAY_NO_CACHE", raising=False)
    assert cache_enabled() and cache_enabled(True) and not cache_enabled(False)
    monkeypatch.setenv("TREESWAY_NO_CACHE", "1")
    assert not cache_enabled() and cache_enabled(True)
    monkeypatch.setenv("TREESWAY_NO_CACHE", "0")
    assert cache_enabled()
    with pytest.raises(TypeError, match="cache"):
        cache_enabled("yes")


def test_digest_sees_every_difference():
    a = np.arange(6.0).reshape(2, 3)
    base = digest(a, 1.0, "x")
    assert digest(a.copy(), 1.0, "x") == base  # same content, same key
    assert digest(a.reshape(3, 2), 1.0, "x") != base  # shape
    assert digest(a.astype(np.float32), 1.0, "x") != base  # dtype
    b = a.copy()
    b[1, 2] = np.nextafter(b[1, 2], 10.0)  # one bit of one value
    assert digest(b, 1.0, "x") != base
    assert digest(a, np.nextafter(1.0, 2.0), "x") != base
    assert digest(a, 1.0, "y") != base
    assert digest(a, None, "x") != base
    assert digest((a, 1.0), "x") != base  # nesting is part of the key
    # a sparse matrix hashes by value, whatever its storage (duplicates, order, format)
    m = scipy.sparse.coo_matrix(([1.0, 2.0, 0.5], ([0, 1, 0], [1, 0, 1])), shape=(2, 2))
    assert digest(m) == digest(m.tocsr()) == digest(scipy.sparse.csc_matrix([[0.0, 1.5], [2.0, 0.0]]))
    with pytest.raises(TypeError, match="object"):
        digest(np.array([object()]))


def test_store_then_load_gives_the_same_arrays(tmp_path):
    arrays = {"omega": np.linspace(1.0, 2.0, 5), "shape": np.arange(12.0).reshape(2, 2, 3), "flag": np.array(True)}
    path = store_arrays("demo", KEY, arrays, folder=tmp_path)
    assert path == tmp_path / "demo" / f"{KEY}.npz" and path.is_file()
    assert not [p for p in path.parent.iterdir() if p.name != path.name]  # no temporary left behind
    got = load_arrays("demo", KEY, folder=tmp_path)
    assert set(got) == set(arrays)
    for name, value in arrays.items():
        np.testing.assert_array_equal(got[name], value)
        assert got[name].dtype == value.dtype
    assert load_arrays("demo", digest("other"), folder=tmp_path) is None  # absent: a plain miss
    assert clear_cache("demo", folder=tmp_path) == 1
    assert load_arrays("demo", KEY, folder=tmp_path) is None


def _write(path: Path, **arrays) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "wb") as fh:
        np.savez(fh, **arrays)


@pytest.mark.parametrize("damage", ["garbage", "truncated", "empty", "other_key", "no_key", "format", "nan",
                                    "pickle", "check"])
def test_a_damaged_file_is_refused_with_a_warning_and_removed(tmp_path, damage):
    path = store_arrays("demo", KEY, {"x": np.arange(4.0)}, folder=tmp_path)
    if damage == "garbage":
        path.write_bytes(b"not an npz file at all" * 10)
    elif damage == "truncated":
        path.write_bytes(path.read_bytes()[:60])
    elif damage == "empty":
        path.write_bytes(b"")
    elif damage == "other_key":  # a stale file under this name: its own key says otherwise
        _write(path, __key__=np.array(digest("other")), __format__=np.array(1), x=np.arange(4.0))
    elif damage == "no_key":
        _write(path, x=np.arange(4.0))
    elif damage == "format":
        _write(path, __key__=np.array(KEY), __format__=np.array(99), x=np.arange(4.0))
    elif damage == "nan":
        _write(path, __key__=np.array(KEY), __format__=np.array(1), x=np.array([1.0, np.nan]))
    elif damage == "pickle":  # an object array needs a pickle to load: never loaded
        _write(path, __key__=np.array(KEY), __format__=np.array(1), x=np.array([{"a": 1}], dtype=object))
    with pytest.warns(CacheWarning, match="ignoring") as record:
        got = load_arrays("demo", KEY, check=(lambda d: "x must have 5 entries" if d["x"].shape != (5,) else None),
                          folder=tmp_path)
    assert got is None
    assert str(path) in str(record[0].message)
    assert not path.exists()  # removed, so the next store writes a good one
    store_arrays("demo", KEY, {"x": np.arange(5.0)}, folder=tmp_path)
    np.testing.assert_array_equal(load_arrays("demo", KEY, folder=tmp_path)["x"], np.arange(5.0))


def test_store_refuses_non_finite_and_bad_names(tmp_path):
    with pytest.raises(ValueError, match="non-finite"):
        store_arrays("demo", KEY, {"x": np.array([np.inf])}, folder=tmp_path)
    with pytest.raises(ValueError, match="identifier"):
        store_arrays("demo", KEY, {"__key__": np.zeros(1)}, folder=tmp_path)
    with pytest.raises(ValueError, match="kind"):
        store_arrays("../up", KEY, {"x": np.zeros(1)}, folder=tmp_path)
    with pytest.raises(ValueError, match="key"):
        load_arrays("demo", "../../etc/passwd", folder=tmp_path)


def test_an_unwritable_cache_folder_warns_and_continues(tmp_path):
    blocked = tmp_path / "not-a-folder"
    blocked.write_text("a file where the cache folder should be")  # fails for root too, unlike chmod
    with pytest.warns(CacheWarning, match="could not write"):
        assert store_arrays("demo", KEY, {"x": np.zeros(2)}, folder=blocked) is None
    assert blocked.read_text().startswith("a file")


def test_a_full_cache_drops_the_least_recently_used_files(monkeypatch, tmp_path):
    import os

    arrays = {"a": np.zeros(25_000)}  # 200 kB each
    keys = [digest("lru", i) for i in range(4)]
    paths = []
    for i, key in enumerate(keys[:3]):
        paths.append(store_arrays("demo", key, arrays, folder=tmp_path))
        os.utime(paths[-1], (1000.0 + i, 1000.0 + i))  # stored in this order, a second apart
    size = paths[0].stat().st_size
    assert load_arrays("demo", keys[0], folder=tmp_path) is not None  # a hit: the oldest becomes the newest
    monkeypatch.setenv("TREESWAY_CACHE_MAX_MB", str(3.5 * size / 1e6))  # room for three files, not four
    store_arrays("demo", keys[3], arrays, folder=tmp_path)
    kept = {p.stem for p in (tmp_path / "demo").glob("*.npz")}
    assert kept == {keys[0], keys[2], keys[3]}  # the least recently used (keys[1]) went
    monkeypatch.setenv("TREESWAY_CACHE_MAX_MB", "0")  # nothing may stay but the file just written
    store_arrays("demo", keys[1], arrays, folder=tmp_path)
    assert {p.stem for p in (tmp_path / "demo").glob("*.npz")} == {keys[1]}
    monkeypatch.setenv("TREESWAY_CACHE_MAX_MB", "lots")
    with pytest.warns(CacheWarning, match="TREESWAY_CACHE_MAX_MB"):
        assert store_arrays("demo", keys[2], arrays, folder=tmp_path) is not None
