"""Old import path of :mod:`sway.reference.model_loop` (moved there).

This module *is* that one (``sys.modules`` alias), so patching an attribute here patches the code
that uses it."""

import sys

import sway.reference.model_loop as _moved

sys.modules[__name__] = _moved
