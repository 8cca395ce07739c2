"""Old import path of :mod:`sway.integrators.modal` (moved there).

This module *is* that one (``sys.modules`` alias), so patching an attribute here patches the code
that uses it."""

import sys

import sway.integrators.modal as _moved

sys.modules[__name__] = _moved
