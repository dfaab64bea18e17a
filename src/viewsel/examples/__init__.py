"""The shipped example configs: the case study and, in scenarios/, the ten scenarios of the paper's section 6.

Installed, this folder is the package ``viewsel.examples`` (its YAML files are package data), so `viewsel example`
works from a wheel; src/viewsel/examples/bim/ is ``viewsel.examples.bim``.
"""
