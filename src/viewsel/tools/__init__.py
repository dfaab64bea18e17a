"""Commands around the pipeline: sweep, experiments, export, the 3D viewer, inspect, the shipped examples."""
