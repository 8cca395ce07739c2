"""Old import path of :mod:`sway.forces.torsion` (moved there).

This module *is* that one (``sys.modules`` alias), so patching an attribute here patches the code
that uses it."""

import sys

import sway.forces.torsion as _moved

sys.modules[__name__] = _moved
