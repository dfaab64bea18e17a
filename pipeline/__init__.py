"""viewsel's pipeline: shared modules (config, artifacts, geometry, ogm, robots, bim) and one module per stage."""

__version__ = "0.1.0"
