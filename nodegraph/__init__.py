"""nodegraph: a headless dataflow graph engine (the engine knows nothing of geometry)."""
__version__ = "0.1.0"
