"""Old import path of :mod:`sway.forces.contact_detect` (moved there).

This module *is* that one (``sys.modules`` alias), so patching an attribute here patches the code
that uses it."""

import sys

import sway.forces.contact_detect as _moved

sys.modules[__name__] = _moved
