"""ppad-opt: the shared core (types, geometry, config, world, data, metrics, pipeline, CLI).

Importing this package never imports torch; the torch-facing parts (dataset, pipeline) import
it themselves, so the numpy-only `refine` package can depend on the core.
"""

__version__ = "0.1.0"
