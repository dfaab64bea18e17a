"""Adapting an op's viewpoints to what enters the site while it runs: intrusions (workers, boxes, point clouds) and when they are there."""
