"""Old import path of :mod:`sway.integrators.auto` (moved there).

This module *is* that one (``sys.modules`` alias), so patching an attribute here patches the code
that uses it."""

import sys

import sway.integrators.auto as _moved

sys.modules[__name__] = _moved
