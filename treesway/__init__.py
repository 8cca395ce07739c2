"""treesway: the command line and the one-call pipeline (rules -> tree -> motion -> USD)."""

__version__ = "0.1.0"

__all__ = ["__version__", "bake", "grow_tree", "simulate_tree"]

_PIPELINE = {"bake", "grow_tree", "simulate_tree"}


def __getattr__(name: str):
    # The pipeline loads numpy, growth and sway; import it only when it is asked for, so that
    # `import treesway` (and `treesway --help`) stays light.
    if name in _PIPELINE:
        import treesway.pipeline as pipeline

        return getattr(pipeline, name)
    raise AttributeError(f"module 'treesway' has no attribute {name!r}")
