"""``python -m treesway``: the same as the ``treesway`` command."""

import sys

from treesway.cli import main

__all__: list[str] = []

if __name__ == "__main__":
    sys.exit(main())
