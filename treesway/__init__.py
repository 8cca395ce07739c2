"""treesway: the command line and the one-call pipeline (rules -> tree -> motion -> USD)."""

__version__ = "0.1.0"

__all__ = ["__version__"]
