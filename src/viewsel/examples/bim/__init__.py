"""The shipped example BIMs (Rhino .3dm, IFC, viewsel YAML scenes); installed, the package ``viewsel.examples.bim``.

``build_samples.py`` writes them, and the configs, from their descriptions (`make samples`).
"""
