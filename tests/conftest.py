"""Test-wide fixtures: the user's cache folder is never touched by the tests."""

import os

import pytest


@pytest.fixture(autouse=True, scope="session")
def _private_cache_folder(tmp_path_factory):
    """Point ``TREESWAY_CACHE_DIR`` (sway.cache) at a fresh temporary folder for the whole session.

    Tests that need an empty cache or the cache switched off set their own (monkeypatch); nothing
    here writes to ``~/.cache/treesway``.
    """
    old = {name: os.environ.get(name) for name in ("TREESWAY_CACHE_DIR", "TREESWAY_NO_CACHE")}
    os.environ["TREESWAY_CACHE_DIR"] = str(tmp_path_factory.mktemp("treesway-cache"))
    os.environ.pop("TREESWAY_NO_CACHE", None)
    yield
    for name, value in old.items():
        if value is None:
            os.environ.pop(name, None)
        else:
            os.environ[name] = value
